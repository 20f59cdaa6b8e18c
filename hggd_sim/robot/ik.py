"""Inverse kinematics of the UR5e to a pose of the gripper's pinch site, with mink.

Design choice: IK runs on a separate *arm-only* kinematic model, not on the scene model.
It is the same Menagerie UR5e + gripper with the gripper's joints, tendon, equalities and
actuators removed (fingers fixed open), plus a copy of the scene's ``table`` geom. So the
configuration is exactly the 6 arm joints (nq = nv = 6): the gripper and the objects
cannot move by construction, the QP is 6x6 and one solve takes well under a millisecond.
The robot base pose and the table geom are copied from the scene model, so the two
models agree on the world frame. The compiled template is cached per table geom (type,
size, pose) and gripper, so a new scene on the same table costs a model copy, not a recompile.

Tasks and limits: a ``FrameTask`` on the pinch site, a ``PostureTask`` with a small cost
towards home (it only matters near singularities) and a ``ConfigurationLimit``. Steps are
full Gauss-Newton steps (dt = 1) scaled down to at most ``max_step_rad`` per joint.

Table avoidance (``IKOptions.avoid_table``, a mink ``CollisionAvoidanceLimit`` between the
forearm/wrist/gripper geoms and the table) is available but off by default, because here
it does not help: the arm has 6 joints and the target is a full 6-D pose, so the solution
is fixed up to the IK branch and the limit cannot steer to another, collision-free one; it
can only make the solve fail. It does not guarantee clearance either: a ~0.4 rad step can
carry a geom from beyond the detection distance into the table. It adds about 0.3 ms per
solve. Table and object collisions are checked where it is exact, in
:func:`hggd_sim.robot.planning.path_collision`, with the real geoms along the whole path.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.grippers import default_gripper
from hggd_sim.robot.arm import ARM_JOINTS, BASE_BODY, PREFIX, load_arm_with_gripper, pinch_site
from hggd_sim.scene.names import TABLE_GEOM
from hggd_sim.transforms import rotation_angle

#: Bodies whose collision geoms the IK keeps away from the table (IK-model names).
_AVOIDING_BODIES = ("forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link", "gripper/")


@dataclass(frozen=True)
class IKOptions:
    """Settings of the IK solver.

    Attributes:
        pos_tol_m, rot_tol_rad: a solution counts as converged within these errors.
        stop_pos_tol_m, stop_rot_tol_rad: iterations stop once within these (tighter) errors.
        max_iterations: Gauss-Newton steps at most per target.
        posture_cost: cost of the posture task towards home, per radian (0 disables it).
        avoid_table: add the table collision-avoidance limit (off by default: see below).
        table_clearance_m: minimum distance kept between the avoiding geoms and the table.
        table_detection_m: distance below which the table limit becomes active.
        damping: Levenberg-Marquardt damping of the QP.
        max_step_rad: largest joint change of one step; a longer Gauss-Newton step is scaled
            down (large rotation errors make full steps overshoot).
        stall_iterations: give up after this many steps that shrink the error by < 1 %.
        solver: qpsolvers back end.
    """

    pos_tol_m: float = 1e-3
    rot_tol_rad: float = float(np.deg2rad(1.0))
    stop_pos_tol_m: float = 1e-4
    stop_rot_tol_rad: float = 1e-3
    max_iterations: int = 40
    posture_cost: float = 1e-3
    avoid_table: bool = False
    table_clearance_m: float = 0.002
    table_detection_m: float = 0.03
    damping: float = 1e-4
    max_step_rad: float = 0.4
    stall_iterations: int = 8
    solver: str = "daqp"


@dataclass(frozen=True)
class IKResult:
    """Result of one IK solve.

    Attributes:
        q: (6,) arm joint angles in radians (the last iterate, even if not converged).
        converged: within ``pos_tol_m`` and ``rot_tol_rad`` of the target.
        pos_err_m: distance between the reached and the target pinch position.
        rot_err_rad: geodesic angle between the reached and the target orientation.
        iterations: Gauss-Newton steps taken.
    """

    q: np.ndarray
    converged: bool
    pos_err_m: float
    rot_err_rad: float
    iterations: int


class ArmIK:
    """IK of the arm of a scene model (see the module docstring for the design).

    Args:
        scene_model: compiled scene holding the robot (names from ``hggd_sim.robot.arm``)
            and, optionally, the geom ``table``.
        home_q: (6,) joint angles the posture task pulls towards.
        options: solver settings.
        gripper: the model of the gripper on the arm (None: the registry's default).
    """

    def __init__(
        self,
        scene_model: mujoco.MjModel,
        home_q: np.ndarray,
        options: IKOptions = IKOptions(),
        gripper: GripperModel | None = None,
    ) -> None:
        gripper = gripper if gripper is not None else default_gripper()
        self.options = options
        scene_data = mujoco.MjData(scene_model)
        mujoco.mj_kinematics(scene_model, scene_data)
        table_id = mujoco.mj_name2id(scene_model, mujoco.mjtObj.mjOBJ_GEOM, TABLE_GEOM)
        table_key = None
        if table_id >= 0:
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, scene_data.geom_xmat[table_id])
            table_key = (
                int(scene_model.geom_type[table_id]),
                *(float(v) for v in scene_model.geom_size[table_id]),
                *(float(v) for v in scene_data.geom_xpos[table_id]),
                *(float(v) for v in quat),
            )
        self.model = copy.copy(_arm_template(gripper, table_key))
        # The base is a moving body for MuJoCo, so its pose can be set after compiling;
        # static world geoms such as the table cannot (their poses are fixed at compile).
        base = scene_model.body(BASE_BODY).id
        ik_base = self.model.body(BASE_BODY.removeprefix(PREFIX)).id
        self.model.body_pos[ik_base] = scene_data.xpos[base]
        self.model.body_quat[ik_base] = scene_data.xquat[base]
        self.configuration = mink.Configuration(self.model)
        site = pinch_site(gripper).removeprefix(PREFIX)
        self._site = self.model.site(site).id
        self._frame_task = mink.FrameTask(site, "site", position_cost=1.0, orientation_cost=1.0)
        self._tasks: list[mink.Task] = [self._frame_task]
        if options.posture_cost > 0:
            posture = mink.PostureTask(self.model, cost=options.posture_cost)
            posture.set_target(np.asarray(home_q, dtype=np.float64))
            self._tasks.append(posture)
        self._limits: list[mink.Limit] = [mink.ConfigurationLimit(self.model)]
        if options.avoid_table and table_id >= 0:
            self._limits.append(
                mink.CollisionAvoidanceLimit(
                    self.model,
                    [(_avoiding_geoms(self.model), [TABLE_GEOM])],
                    minimum_distance_from_collisions=options.table_clearance_m,
                    collision_detection_distance=options.table_detection_m,
                )
            )

    def forward(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) world pose of the pinch site at arm joint angles ``q`` (6,)."""
        self.configuration.update(np.asarray(q, dtype=np.float64))
        return self._site_pose()

    def solve(self, T_world_pinch: np.ndarray, q_seed: np.ndarray) -> IKResult:
        """Joint angles putting the pinch site at ``T_world_pinch`` (4, 4), from ``q_seed`` (6,)."""
        opt = self.options
        target = np.asarray(T_world_pinch, dtype=np.float64)
        self.configuration.update(np.asarray(q_seed, dtype=np.float64).copy())
        self._frame_task.set_target(mink.SE3.from_matrix(target))
        best = np.inf
        stalled = 0
        iterations = 0
        while True:
            pos_err, rot_err = self._errors(target)
            if pos_err <= opt.stop_pos_tol_m and rot_err <= opt.stop_rot_tol_rad:
                break
            # A step that does not shrink the error by 1 % counts towards a stall.
            score = pos_err + 0.1 * rot_err
            stalled = stalled + 1 if score > 0.99 * best else 0
            best = min(best, score)
            if iterations >= opt.max_iterations or stalled >= opt.stall_iterations:
                break
            try:
                v = mink.solve_ik(
                    self.configuration,
                    self._tasks,
                    dt=1.0,
                    solver=opt.solver,
                    damping=opt.damping,
                    limits=self._limits,
                )
            except mink.NoSolutionFound:
                break
            step = float(np.max(np.abs(v)))
            if step > opt.max_step_rad:
                v *= opt.max_step_rad / step
            self.configuration.integrate_inplace(v, 1.0)
            iterations += 1
        converged = pos_err <= opt.pos_tol_m and rot_err <= opt.rot_tol_rad
        return IKResult(self.configuration.q, bool(converged), pos_err, rot_err, iterations)

    def solve_path(self, T_world_pinch: np.ndarray, q_seed: np.ndarray) -> list[IKResult]:
        """Solve waypoints (K, 4, 4) in order, each seeded with the previous solution.

        Stops at the first waypoint that does not converge (it is the last result), so the
        path converged if and only if ``len(results) == K`` and the last one converged.
        """
        results: list[IKResult] = []
        q = np.asarray(q_seed, dtype=np.float64)
        for T in T_world_pinch:
            result = self.solve(T, q)
            results.append(result)
            if not result.converged:
                break
            q = result.q
        return results

    def _site_pose(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.configuration.data.site_xmat[self._site].reshape(3, 3)
        T[:3, 3] = self.configuration.data.site_xpos[self._site]
        return T

    def _errors(self, target: np.ndarray) -> tuple[float, float]:
        data = self.configuration.data
        pos_err = float(np.linalg.norm(data.site_xpos[self._site] - target[:3, 3]))
        R = data.site_xmat[self._site].reshape(3, 3)
        return pos_err, float(rotation_angle(R, target[:3, :3]))


@functools.lru_cache(maxsize=4)
def _arm_template(gripper: GripperModel, table_key: tuple[float, ...] | None) -> mujoco.MjModel:
    """The arm-only model: the UR5e + ``gripper`` with the fingers fixed, and a table geom.

    ``table_key`` is (geom type, size (3), world position (3), world quaternion (4)).
    """
    spec = load_arm_with_gripper(gripper)
    for element in [*spec.actuators, *spec.tendons, *spec.equalities, *spec.sensors]:
        spec.delete(element)
    arm_joints = {name.removeprefix(PREFIX) for name in ARM_JOINTS}
    for joint in list(spec.joints):
        if joint.name not in arm_joints:
            spec.delete(joint)
    if table_key is not None:
        geom_type, *rest = table_key
        spec.worldbody.add_geom(
            name=TABLE_GEOM,
            type=mujoco.mjtGeom(geom_type),
            size=rest[0:3],
            pos=rest[3:6],
            quat=rest[6:10],
        )
    model = spec.compile()
    names = tuple(PREFIX + model.joint(j).name for j in range(model.njnt))
    assert names == ARM_JOINTS, f"the IK model must hold the arm joints only, got {names}"
    return model


def _avoiding_geoms(model: mujoco.MjModel) -> list[int]:
    geoms = []
    for g in range(model.ngeom):
        body = model.body(model.geom_bodyid[g]).name
        collides = model.geom_contype[g] or model.geom_conaffinity[g]
        if collides and body.startswith(_AVOIDING_BODIES):
            geoms.append(g)
    return geoms
