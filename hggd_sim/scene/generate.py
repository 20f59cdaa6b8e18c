"""Seeded scene generation: choose objects, place them (pile or packed), settle, check.

The same (recipe, seed) gives the same scene on one machine. Candidate ``k`` of a seed is
drawn from ``SeedSequence([seed, k])``; a candidate is rejected (and the next one drawn)
when the physics fails or fewer than the minimum number of objects stay in the workspace.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from hggd_sim.errors import HggdSimError, SceneError, SimulationError
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.grippers import default_gripper
from hggd_sim.objects.decompose import DecompositionParams
from hggd_sim.objects.library import ObjectPhysics, SimObject, load_object
from hggd_sim.objects.sets import resolve_objects
from hggd_sim.objects.source import ObjectSource
from hggd_sim.robot.arm import RobotPlacement, set_home
from hggd_sim.scene import names
from hggd_sim.scene.builder import build_spec
from hggd_sim.scene.recipe import SceneRecipe, SettleSpec
from hggd_sim.scene.scene import Scene

log = logging.getLogger(__name__)


class ObjectPool:
    """The sources of a set, loaded (prepared and decomposed) on first use and kept."""

    def __init__(
        self,
        sources: Sequence[ObjectSource],
        physics: ObjectPhysics = ObjectPhysics(),
        params: DecompositionParams = DecompositionParams(),
    ) -> None:
        if not sources:
            raise HggdSimError("the object set is empty")
        self.sources = list(sources)
        self.physics, self.params = physics, params
        self._loaded: dict[int, SimObject] = {}
        self._bad: dict[int, str] = {}

    @classmethod
    def from_recipe(cls, recipe: SceneRecipe) -> ObjectPool:
        return cls(resolve_objects(recipe.objects), recipe.object_physics, recipe.decomposition)

    def __len__(self) -> int:
        return len(self.sources)

    def get(self, i: int) -> SimObject | None:
        """Object i, or None (with one warning) if its mesh is bad."""
        if i in self._bad:
            return None
        if i not in self._loaded:
            try:
                self._loaded[i] = load_object(self.sources[i], self.physics, self.params)
            except HggdSimError as exc:
                self._bad[i] = str(exc)
                log.warning("skipping object %s: %s", self.sources[i].label, exc)
                return None
        return self._loaded[i]

    def sample(self, n: int, rng: np.random.Generator) -> list[SimObject]:
        """n objects drawn without replacement (with replacement if the set is smaller)."""
        chosen = []
        for obj in self.draw(rng):
            chosen.append(obj)
            if len(chosen) == n:
                return chosen
        raise HggdSimError(self.unusable_message())

    def none_loads(self) -> bool:
        """True once every object of the set has been tried and failed to load."""
        return len(self._bad) == len(self.sources)

    def unusable_message(self) -> str:
        """Why no scene can be drawn from this pool: none of its objects loads.

        One loadable object is enough for any scene (objects repeat when the set holds fewer
        than a scene draws), so the message names the set, its failures and what to change.
        """
        sets = ", ".join(dict.fromkeys(s.set_name for s in self.sources))
        first = next(iter(self._bad.values()), "not loaded")
        return (
            f"object set '{sets}': none of its {len(self.sources)} objects can be loaded "
            f"(first failure: {first}); a scene needs at least one usable object (objects repeat when "
            "the set holds fewer than the scene draws): fix the meshes, or choose another set with "
            "the task's scene.objects or --objects"
        )

    def draw(self, rng: np.random.Generator):
        """Objects in a random order: every loadable object once, then with replacement."""
        for i in rng.permutation(len(self.sources)):
            obj = self.get(int(i))
            if obj is not None:
                yield obj
        while len(self._bad) < len(self.sources):
            obj = self.get(int(rng.integers(0, len(self.sources))))
            if obj is not None:
                yield obj


def _radius(obj: SimObject) -> float:
    return float(np.max(np.linalg.norm(obj.mesh.vertices, axis=1)))


def pile_poses(objects: Sequence[SimObject], recipe: SceneRecipe, box_half: float, rng: np.random.Generator):
    """Random orientations, stacked in the box so that no two start overlapping."""
    poses, z = [], names.TABLE_TOP_Z + recipe.drop_height_m
    for obj in objects:
        r = _radius(obj)
        span = max(box_half - r, 0.0)
        xy = rng.uniform(-span, span, size=2)
        quat = Rotation.random(random_state=rng).as_quat()[[3, 0, 1, 2]]
        poses.append((np.array([xy[0], xy[1], z + r]), quat))
        z += 2 * r + 0.005
    return poses


def packed_poses(pool: ObjectPool, n: int, recipe: SceneRecipe, rng: np.random.Generator):
    """Upright objects with random yaws, placed one by one where they overlap nothing.

    Objects are drawn from the pool in random order; one that finds no free spot in 100
    tries is passed over, so the scene fills with up to ``n`` objects. Returns the objects
    and their poses.
    """
    half = recipe.workspace_m / 2
    placed: list[tuple[np.ndarray, float]] = []
    objects, poses = [], []
    for tried, obj in enumerate(pool.draw(rng)):
        if len(objects) == n or tried >= 4 * n:
            break
        yaw = rng.uniform(-np.pi, np.pi)
        quat = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        v = obj.mesh.vertices
        r = float(np.max(np.linalg.norm(v[:, :2], axis=1)))
        z = names.TABLE_TOP_Z - float(v[:, 2].min()) + 0.002
        for _ in range(100):
            xy = rng.uniform(-half + r, half - r, size=2) if half > r else np.zeros(2)
            if all(np.linalg.norm(xy - c) >= r + rc + recipe.packed_gap_m for c, rc in placed):
                placed.append((xy, r))
                objects.append(obj)
                poses.append((np.array([xy[0], xy[1], z]), quat))
                break
    return objects, poses


def settle(scene: Scene, spec: SettleSpec, chunk_steps: int = 10) -> float:
    """Step until every active object is at rest for ``hold_s``; returns the sim time used.

    Raises SimulationError on NaN or when the objects never come to rest.
    """
    m, d = scene.model, scene.data
    start, still = d.time, 0.0
    active = scene.active_indices()
    dofs = np.concatenate([np.arange(scene._dof_adr[i], scene._dof_adr[i] + 6) for i in active])
    lin = dofs.reshape(-1, 6)[:, :3].ravel()
    ang = dofs.reshape(-1, 6)[:, 3:].ravel()
    while d.time - start < spec.max_time_s:
        mujoco.mj_step(m, d, nstep=chunk_steps)
        if not np.all(np.isfinite(d.qpos)):
            raise SimulationError("NaN in qpos while settling")
        v = d.qvel
        at_rest = (
            np.max(np.abs(v[lin]).reshape(-1, 3).sum(1)) < spec.lin_vel_tol
            and np.max(np.abs(v[ang]).reshape(-1, 3).sum(1)) < spec.ang_vel_tol
        )
        still = still + chunk_steps * m.opt.timestep if at_rest else 0.0
        if still >= spec.hold_s:
            return d.time - start
    raise SimulationError(f"objects still moving after {spec.max_time_s} s")


def _candidate(
    pool: ObjectPool,
    recipe: SceneRecipe,
    seed: int,
    k: int,
    robot: RobotPlacement | None,
    gripper: GripperModel,
) -> Scene | None:
    rng = np.random.default_rng(np.random.SeedSequence([seed, k]))
    lo, hi = recipe.num_objects
    n = int(rng.integers(lo, hi + 1))
    box_half = None
    if recipe.layout == "pile":
        objects = pool.sample(n, rng)
        box_half = 0.6 * recipe.workspace_m / 2
        poses = pile_poses(objects, recipe, box_half, rng)
    else:
        objects, poses = packed_poses(pool, n, recipe, rng)
        if not objects and pool.none_loads():
            raise HggdSimError(pool.unusable_message())
        if len(objects) < lo:
            return None
    spec = build_spec(objects, poses, recipe.camera, recipe.physics, robot, box_half, gripper)
    model = spec.compile()
    data = mujoco.MjData(model)
    scene = Scene(model, data, objects, recipe, seed, robot, np.ones(len(objects), dtype=bool), k)
    if robot is not None:
        set_home(model, data, robot, gripper)
    mujoco.mj_forward(model, data)
    try:
        settle(scene, recipe.settle)
        if recipe.layout == "pile":
            scene.remove_pile_box()
            settle(scene, recipe.settle)
    except SimulationError as exc:
        log.info("scene seed %d candidate %d rejected: %s", seed, k, exc)
        return None
    for i in scene.active_indices():
        if not scene.in_workspace(i):
            scene.remove_object(i)
    if scene.active.sum() < lo:
        return None
    # Forget the settling history, keep the settled state.
    scene.data.time = 0.0
    return scene


def build_scene(
    recipe: SceneRecipe,
    seed: int,
    pool: ObjectPool | None = None,
    robot: RobotPlacement | None = RobotPlacement(),
    gripper: GripperModel | None = None,
) -> Scene:
    """A settled scene of ``recipe`` for ``seed`` (deterministic on one machine), its robot
    carrying ``gripper`` (None: the registry's default; a task passes its ``gripper_model``)."""
    pool = pool if pool is not None else ObjectPool.from_recipe(recipe)
    gripper = gripper if gripper is not None else default_gripper()
    for k in range(recipe.max_resamples):
        scene = _candidate(pool, recipe, seed, k, robot, gripper)
        if scene is not None:
            return scene
    raise SceneError(f"no valid {recipe.layout} scene for seed {seed} in {recipe.max_resamples} candidates")
