"""Facts about the YuMi that the station and the systems share (shared/yumi_facts.md)."""

ARM_JOINTS = [1, 2, 7, 3, 4, 5, 6]          # physical order, ABB numbers (facts §1)
ARM_SIDE = {"left": "l", "right": "r"}
# ABB synchronisation pose in physical order (facts §6), degrees.
SYNC_POSE_DEG = {"r": [0, -130, -135, 30, 0, 40, 0], "l": [0, -130, 135, 30, 0, 40, 0]}
TCP_OFFSET = 0.1142                          # along gripper_*_base z (facts §4)
