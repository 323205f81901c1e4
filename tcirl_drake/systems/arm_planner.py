"""Inverse kinematics for one YuMi arm's TCP, with the other arm held where it is.

The planner has its own plant (the YuMi and the desk, welded as in the station) so IK
does not carry the station's free bodies as variables. For a target TCP pose it solves
``InverseKinematics`` with: the TCP position within ``position_tolerance``, its
orientation within ``angle_tolerance``, every collision pair (arm against arm, body and
desk) at least ``min_distance`` apart, joint limits, and a cost to stay near the seed. It
tries several seeds (the current configuration, the synchronisation pose, then seeded
random ones) and returns the first solution that checks out, or raises UnreachableTarget
naming the arm and what it was asked to reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.solvers import Solve
from pydrake.systems.framework import DiagramBuilder

from tcirl_drake.models.package import PACKAGE_NAME, YUMI_URL, add_model_package
from tcirl_drake.models.yumi import ARM_JOINTS, ARM_SIDE, SYNC_POSE_DEG


def add_robot_and_desk(plant, yumi_pose: RigidTransform, robot_url: str = YUMI_URL) -> Parser:
    """The YuMi and the desk, welded as in the station, into a planning plant (with no
    free bodies unless the caller adds them with the returned parser)."""
    parser = Parser(plant)
    add_model_package(parser)
    parser.AddModels(url=robot_url)
    parser.AddModels(url=f"package://{PACKAGE_NAME}/workspace/desk.sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("yumi_body"), yumi_pose)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("desk"))
    return parser


class UnreachableTarget(RuntimeError):
    """No arm configuration reaches the target within the tolerances."""


@dataclass(frozen=True)
class IkSolution:
    q: np.ndarray                 # all 18 YuMi positions (plant order)
    position_error: float         # m
    angle_error: float            # rad
    min_distance: float           # m, closest collision pair


class ArmPlanner:
    def __init__(self, yumi_pose: RigidTransform, robot_url: str = YUMI_URL,
                 min_distance: float = 0.01, position_tolerance: float = 0.002,
                 angle_tolerance: float = math.radians(2.0), seeds: int = 12, seed: int = 0):
        builder = DiagramBuilder()
        self.plant, self.scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        add_robot_and_desk(self.plant, yumi_pose, robot_url)
        self.plant.Finalize()
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = self.plant.GetMyMutableContextFromRoot(self.context)
        self.min_distance = min_distance
        self.position_tolerance, self.angle_tolerance = position_tolerance, angle_tolerance
        self.seeds, self._rng = seeds, np.random.default_rng(seed)
        self.lower = self.plant.GetPositionLowerLimits()
        self.upper = self.plant.GetPositionUpperLimits()

    def arm_indices(self, arm: str) -> list[int]:
        side = ARM_SIDE[arm]
        return [self.plant.GetJointByName(f"yumi_joint_{k}_{side}").position_start()
                for k in ARM_JOINTS]

    def tcp_pose(self, q: np.ndarray, arm: str) -> RigidTransform:
        self.plant.SetPositions(self.plant_context, q)
        return self.plant.CalcRelativeTransform(self.plant_context, self.plant.world_frame(),
                                                self.plant.GetFrameByName(f"tcp_{ARM_SIDE[arm]}"))

    def closest_distance(self, q: np.ndarray) -> float:
        self.plant.SetPositions(self.plant_context, q)
        query = self.scene_graph.get_query_output_port().Eval(
            self.scene_graph.GetMyContextFromRoot(self.context))
        pairs = query.ComputeSignedDistancePairwiseClosestPoints(0.5)
        return min((p.distance for p in pairs), default=math.inf)

    def solve(self, arm: str, X_WT: RigidTransform, q_seed: np.ndarray, what: str = "the target",
              near_seed: bool = False) -> IkSolution:
        """q reaching TCP pose X_WT with ``arm``; every other joint stays at q_seed. With
        ``near_seed`` only q_seed starts the solver (no restarts from elsewhere), for a
        waypoint that must stay on the same IK branch as its neighbours."""
        q_seed = np.asarray(q_seed, float)
        arm_q = self.arm_indices(arm)
        seeds = [q_seed] if near_seed else [q_seed, self.with_arm_at_sync(q_seed, arm)]
        for _ in range(0 if near_seed else self.seeds - 2):
            random = q_seed.copy()
            random[arm_q] = self._rng.uniform(self.lower[arm_q], self.upper[arm_q])
            seeds.append(random)
        best_failure = None
        for guess in seeds:
            solution = self._solve_once(arm, X_WT, q_seed, guess, arm_q)
            if solution is not None:
                return solution
            best_failure = best_failure or "no configuration within the tolerances"
        p = X_WT.translation()
        raise UnreachableTarget(
            f"the {arm} arm cannot reach {what} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m: "
            f"{best_failure} (tried {len(seeds)} starting configurations)")

    def with_arm_at_sync(self, q: np.ndarray, arm: str) -> np.ndarray:
        """q with ``arm`` in the synchronisation pose (the YuMi's home, tucked back)."""
        out = q.copy()
        out[self.arm_indices(arm)] = np.radians(SYNC_POSE_DEG[ARM_SIDE[arm]])
        return out

    def _solve_once(self, arm, X_WT, q_fixed, guess, arm_q) -> IkSolution | None:
        ik = InverseKinematics(self.plant, self.plant_context)
        q = ik.q()
        tcp = self.plant.GetFrameByName(f"tcp_{ARM_SIDE[arm]}")
        tol = self.position_tolerance
        p = X_WT.translation()
        ik.AddPositionConstraint(tcp, np.zeros(3), self.plant.world_frame(), p - tol, p + tol)
        ik.AddOrientationConstraint(self.plant.world_frame(), X_WT.rotation(), tcp,
                                    RotationMatrix(), self.angle_tolerance)
        ik.AddMinimumDistanceLowerBoundConstraint(self.min_distance, self.min_distance + 0.04)
        prog = ik.get_mutable_prog()
        others = [k for k in range(self.plant.num_positions()) if k not in arm_q]
        prog.AddBoundingBoxConstraint(q_fixed[others], q_fixed[others], q[others])
        prog.AddQuadraticErrorCost(np.eye(len(arm_q)), q_fixed[arm_q], q[arm_q])
        prog.SetInitialGuess(q, guess)
        result = Solve(prog)
        if not result.is_success():
            return None
        q_sol = result.GetSolution(q)
        X = self.tcp_pose(q_sol, arm)
        position_error = float(np.linalg.norm(X.translation() - p))
        angle_error = float(X.rotation().InvertAndCompose(X_WT.rotation()).ToAngleAxis().angle())
        distance = self.closest_distance(q_sol)
        if position_error > 0.005 or angle_error > math.radians(5) or distance < self.min_distance - 1e-4:
            return None
        return IkSolution(q_sol, position_error, angle_error, distance)


def top_down(position) -> RigidTransform:
    """A TCP pose above ``position`` with the tool axis pointing straight down."""
    return RigidTransform(RotationMatrix.MakeXRotation(math.pi), list(position))
