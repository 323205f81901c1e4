"""Inverse kinematics for one YuMi arm's TCP, with the other arm held where it is.

The planner has its own plant (the YuMi and the desk, welded as in the station) so IK
does not carry the station's free bodies as variables. For a target TCP pose it first
solves ``InverseKinematics`` without collision constraints, the other arm and the fingers
locked (``Joint.Lock``), from several seeds (the current configuration, the
synchronisation pose, then seeded random ones): about 2 ms a solve. It keeps the first
solution within the tolerances that is clear of collisions: by the PlanningModel's
collision checker when it has one, else by its own SceneGraph (the robot and the desk,
``min_distance`` apart). Only when no seed gives one does it make one collision-constrained
solve, capped at CONSTRAINED_ITERATIONS of SNOPT, from the colliding solution nearest the
seed, then from up to CONSTRAINED_STARTS colliding ones on other IK branches, so a target
that cannot be reached fails in about a second; then it raises UnreachableTarget naming
the arm, the target and what the solutions that reached it collided with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.solvers import SnoptSolver, Solve, SolverOptions
from pydrake.systems.framework import DiagramBuilder

from tcirl_drake.models.package import PACKAGE_NAME, YUMI_URL, add_model_package
from tcirl_drake.models.yumi import ARM_JOINTS, ARM_SIDE, SYNC_POSE_DEG

CONSTRAINED_ITERATIONS = 50     # SNOPT major iterations of a constrained solve: a failing
                                # solve then takes about 0.3 s instead of 1.5 s
CONSTRAINED_STARTS = 3          # constrained solves from that many other IK branches at most


def _distinct(qs: list[np.ndarray], most: int, apart: float = 0.5) -> list[np.ndarray]:
    """Up to ``most`` of qs, each more than ``apart`` rad (in some joint) from those before."""
    out = []
    for q in qs:
        if len(out) < most and all(np.max(np.abs(q - p)) > apart for p in out):
            out.append(q)
    return out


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
                 angle_tolerance: float = math.radians(2.0), seeds: int = 16, seed: int = 0,
                 model=None):
        """``model``: a PlanningModel whose collision checker judges the solutions."""
        self.model = model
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

    def farthest_forward(self, q: np.ndarray, arm: str) -> float:
        """The largest x (towards the person) of ``arm``'s elbow, forearm, wrist, gripper
        and TCP at q (their frames' origins, m)."""
        side = ARM_SIDE[arm]
        self.plant.SetPositions(self.plant_context, q)
        bodies = [f"yumi_link_{k}_{side}" for k in (4, 5, 6, 7)] + [f"gripper_{side}_base"]
        frames = [self.plant.GetBodyByName(b).body_frame() for b in bodies] + \
            [self.plant.GetFrameByName(f"tcp_{side}")]
        return max(float(f.CalcPoseInWorld(self.plant_context).translation()[0]) for f in frames)

    def closest_distance(self, q: np.ndarray) -> float:
        self.plant.SetPositions(self.plant_context, q)
        query = self.scene_graph.get_query_output_port().Eval(
            self.scene_graph.GetMyContextFromRoot(self.context))
        pairs = query.ComputeSignedDistancePairwiseClosestPoints(0.5)
        return min((p.distance for p in pairs), default=math.inf)

    def solve(self, arm: str, X_WT: RigidTransform, q_seed: np.ndarray, what: str = "the target",
              near_seed: bool = False, fallback: bool = True, clear=None) -> IkSolution:
        """q reaching TCP pose X_WT with ``arm``; every other joint stays at q_seed. With
        ``near_seed`` only q_seed starts the solver (no restarts from elsewhere), for a
        waypoint that must stay on the same IK branch as its neighbours. Without
        ``fallback`` no collision-constrained solve follows the free ones (for a waypoint
        the plan can do without). ``clear(q)``, when given, is the collision test a
        solution must pass instead of the robot's own (with the objects in it, say): it
        returns a planning_model.Clearance."""
        q_seed = np.asarray(q_seed, float)
        arm_q = self.arm_indices(arm)
        seeds = [q_seed] if near_seed else [q_seed, self.with_arm_at_sync(q_seed, arm)]
        for _ in range(0 if near_seed else self.seeds - 2):
            random = q_seed.copy()
            random[arm_q] = self._rng.uniform(self.lower[arm_q], self.upper[arm_q])
            seeds.append(random)
        blocked = None                 # what the first solution that reached the target hit
        colliding = []                 # free solutions that reach the target but collide

        def check(q):
            nonlocal blocked
            solution, hit = self._checked(arm, X_WT, q, clear)
            blocked = blocked or hit
            if hit is not None:
                colliding.append(q)
            return solution
        for guess in seeds:
            if (solution := check(self._solve_free(arm, X_WT, q_seed, guess, arm_q))) is not None:
                return solution
            if len(colliding) == 1 and fallback and guess is q_seed:
                # the solution nearest the seed collides: pushed out of collision from
                # there it stays on the seed's IK branch, which a restart may not
                if (solution := check(self._solve_constrained(arm, X_WT, q_seed, colliding[0], arm_q))) is not None:
                    return solution
        if fallback:   # pushed out of collision from the other branches found, or the seed
            starts = _distinct(colliding[1:], CONSTRAINED_STARTS) if colliding else [q_seed]
            for start in starts:
                if (solution := check(self._solve_constrained(arm, X_WT, q_seed, start, arm_q))) is not None:
                    return solution
        p = X_WT.translation()
        why = "no configuration within the tolerances" if blocked is None else \
            f"every configuration found that reaches it {blocked}"
        raise UnreachableTarget(
            f"the {arm} arm cannot reach {what} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m: "
            f"{why} (tried {len(seeds)} starting configurations"
            f"{' and a collision-constrained solve' if fallback else ''})")

    def with_arm_at_sync(self, q: np.ndarray, arm: str) -> np.ndarray:
        """q with ``arm`` in the synchronisation pose (the YuMi's home, tucked back)."""
        out = q.copy()
        out[self.arm_indices(arm)] = np.radians(SYNC_POSE_DEG[ARM_SIDE[arm]])
        return out

    def _locked_context(self, plant, context, q_fixed: np.ndarray, arm_q: list[int]):
        """``context`` with the plant at q_fixed and every joint but ``arm``'s locked."""
        plant.SetPositions(context, q_fixed)
        moving = set(arm_q)
        for j in plant.GetJointIndices():
            joint = plant.get_joint(j)
            if joint.num_positions():
                if joint.position_start() in moving:
                    joint.Unlock(context)
                else:
                    joint.Lock(context)
        return context

    def _pose_program(self, plant, context, arm: str, X_WT: RigidTransform, q_fixed, arm_q):
        ik = InverseKinematics(plant, context)
        tcp = plant.GetFrameByName(f"tcp_{ARM_SIDE[arm]}")
        tol = self.position_tolerance
        p = X_WT.translation()
        ik.AddPositionConstraint(tcp, np.zeros(3), plant.world_frame(), p - tol, p + tol)
        ik.AddOrientationConstraint(plant.world_frame(), X_WT.rotation(), tcp,
                                    RotationMatrix(), self.angle_tolerance)
        q = ik.q()
        ik.get_mutable_prog().AddQuadraticErrorCost(np.eye(len(arm_q)), q_fixed[arm_q], q[arm_q])
        return ik

    def _solve_free(self, arm, X_WT, q_fixed, guess, arm_q) -> np.ndarray | None:
        """IK without collision constraints (milliseconds); None when it fails."""
        context = self._locked_context(self.plant, self.plant_context, q_fixed, arm_q)
        ik = self._pose_program(self.plant, context, arm, X_WT, q_fixed, arm_q)
        start = q_fixed.copy()
        start[arm_q] = guess[arm_q]
        ik.get_mutable_prog().SetInitialGuess(ik.q(), start)
        result = Solve(ik.prog())
        return result.GetSolution(ik.q()) if result.is_success() else None

    def _solve_constrained(self, arm, X_WT, q_fixed, start, arm_q) -> np.ndarray | None:
        """One IK solve from ``start`` with the robot's collision pairs (against itself and
        the desk) at least ``min_distance`` apart, capped at CONSTRAINED_ITERATIONS. It
        runs on this planner's own plant (18 variables; on the checker's plant, with its
        249, one solve took 1.2 s); the PlanningModel's checker then judges the result."""
        options = SolverOptions()
        options.SetOption(SnoptSolver.id(), "Major iterations limit", CONSTRAINED_ITERATIONS)
        context = self._locked_context(self.plant, self.plant_context, q_fixed, arm_q)
        ik = self._pose_program(self.plant, context, arm, X_WT, q_fixed, arm_q)
        ik.AddMinimumDistanceLowerBoundConstraint(self.min_distance, self.min_distance + 0.04)
        ik.get_mutable_prog().SetInitialGuess(ik.q(), start)
        result = Solve(ik.prog(), None, options)
        return result.GetSolution(ik.q()) if result.is_success() else None

    def _errors(self, arm: str, X_WT: RigidTransform, q: np.ndarray) -> tuple[float, float]:
        X = self.tcp_pose(q, arm)
        return (float(np.linalg.norm(X.translation() - X_WT.translation())),
                float(X.rotation().InvertAndCompose(X_WT.rotation()).ToAngleAxis().angle()))

    def _reaches(self, arm: str, X_WT: RigidTransform, q: np.ndarray) -> bool:
        position_error, angle_error = self._errors(arm, X_WT, q)
        return position_error <= 0.005 and angle_error <= math.radians(5)

    def _checked(self, arm: str, X_WT: RigidTransform, q: np.ndarray | None, clear=None):
        """(q as an IkSolution, None) if it is within the tolerances and clear; (None, the
        Clearance it failed) if it reaches the target but collides; else (None, None)."""
        if q is None or not self._reaches(arm, X_WT, q):
            return None, None
        position_error, angle_error = self._errors(arm, X_WT, q)
        if clear is not None or self.model is not None:
            clearance = clear(q) if clear is not None else self.model.robot_clear(q, arm)
            if not clearance.ok:
                return None, clearance
            distance = self.closest_distance(q)
        else:
            distance = self.closest_distance(q)
            if distance < self.min_distance - 1e-4:
                return None, f"comes within {1e3 * distance:.0f} mm of the robot or the desk"
        return IkSolution(q, position_error, angle_error, distance), None


def top_down(position) -> RigidTransform:
    """A TCP pose above ``position`` with the tool axis pointing straight down."""
    return RigidTransform(RotationMatrix.MakeXRotation(math.pi), list(position))
