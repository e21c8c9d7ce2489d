"""Walker2D and HalfCheetah on pybullet with ES rewards, at little more than the cost of the physics.

The reference classes (bullet_walkers.py, built on pybullet_envs_gymnasium) spend most of a step in
Python (docs/benchmarks.md#environments): one pybullet call per body part, joint and foot, small
numpy arrays per value.
These environments build the same world (same MJCF, flags, floor, physics settings, load order)
and compute the same observation, reward and termination with the same floating-point operations,
but read the state with three batched queries per step (joints, links, robot-floor contacts),
with few numpy calls, and restart the robot between episodes without loading it again. For the
same seed and actions an episode is the reference's, bit for bit (tests/envs/test_lean_walkers.py), so
the two are interchangeable in a run.

Quirks of the reference reproduced on purpose, so that numbers match (DESIGN §6):
- the mean x/y position that defines the potential averages the robot's links AND the floor,
  which the reference registers as one more body part (at the origin);
- the observation's contact block is the previous step's (the reference reads contacts after
  building the observation), whereas HalfCheetah's termination uses the current step's;
- speeds are rotated by -yaw; the observation is clipped to ±5 and float32.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium
import numpy as np
import pybullet_data

from evofeat.envs.quiet import c_output_silenced
from evofeat.envs.shared import (
    HALFCHEETAH_MIN_TORSO_Z,
    JOINT_AT_LIMIT_PENALTY,
    MAX_PITCH,
    RELOADS_PER_WORLD,
    RENDER_SIZE,
    WALKER_MIN_TORSO_Z,
    movable_joints,
    restart_body,
)

with c_output_silenced():  # pybullet prints its build time when imported
    import pybullet as pb

GRAVITY = 9.8
FRAME_SKIP = 4
DT = 0.0165 / FRAME_SKIP * FRAME_SKIP  # the reference's scene.dt, computed as it does
SOLVER_ITERATIONS = 5
CONTACT_ERP = 0.9
FLOOR_FRICTION = 0.8
FLOOR_RESTITUTION = 0.5
TARGET_X, TARGET_Y = 1e3, 0.0  # walk target 1 km ahead: potential = -distance / dt
ROBOT_FLAGS = (
    pb.URDF_USE_SELF_COLLISION
    | pb.URDF_USE_SELF_COLLISION_EXCLUDE_ALL_PARENTS
    | pb.URDF_GOOGLEY_UNDEFINED_COLORS
)
DEFAULT_POWER_COEF = 100.0
INITIAL_JOINT_RANGE = 0.1  # initial joint positions uniform in ±0.1 rad (or m)
JOINT_LIMIT_FRACTION = 0.99  # |scaled position| above this counts as at the limit
JOINT_LIMIT_FRACTION_F32 = float(np.float32(JOINT_LIMIT_FRACTION))  # as numpy compares it with float32
OBS_CLIP = 5.0
SPEED_SCALE = 0.3
JOINT_SPEED_SCALE = 0.1
PAIRWISE_BLOCK, PAIRWISE_MAX = 8, 128  # numpy's pairwise sum: its unrolling, and its block
# The reference's joint-name conventions in MJCF files converted by pybullet.
PASSIVE_PREFIX, FIXED_PREFIX = "ignore", "jointfix"


def numpy_sum(values: list[float]) -> float:
    """`np.add.reduce` of 8 to 128 float64 values, bit for bit, in Python floats.

    numpy sums pairwise: eight running sums over blocks of eight, added as a tree, then the rest
    one by one, onto its identity 0.0. After a pybullet step has emptied the CPU caches one numpy
    call costs more than these twenty additions (tests/envs/test_lean_walkers.py checks the bits)."""
    if not PAIRWISE_BLOCK <= len(values) <= PAIRWISE_MAX:
        raise ValueError(f"numpy_sum takes {PAIRWISE_BLOCK} to {PAIRWISE_MAX} values, got {len(values)}")
    sums = values[:PAIRWISE_BLOCK]
    stop = len(values) - len(values) % PAIRWISE_BLOCK
    for start in range(PAIRWISE_BLOCK, stop, PAIRWISE_BLOCK):
        sums = [s + v for s, v in zip(sums, values[start : start + PAIRWISE_BLOCK])]
    total = ((sums[0] + sums[1]) + (sums[2] + sums[3])) + ((sums[4] + sums[5]) + (sums[6] + sums[7]))
    for v in values[stop:]:
        total += v
    return 0.0 + total


@dataclass(frozen=True)
class RobotModel:
    """What tells the robots apart: the reference's Walker2D / HalfCheetah robot classes."""

    xml: str
    body: str  # the link whose pose and speed the observation reports
    power: float
    power_coefs: dict[str, float]  # per actuated joint; the others get DEFAULT_POWER_COEF
    feet: tuple[str, ...]  # links whose floor contacts form the contact block, in this order


WALKER2D = RobotModel(
    xml="walker2d.xml",
    body="torso",
    power=0.40,
    power_coefs={"foot_joint": 30.0, "foot_left_joint": 30.0},
    feet=("foot", "foot_left"),
)
HALFCHEETAH = RobotModel(
    xml="half_cheetah.xml",
    body="torso",
    power=0.90,
    power_coefs={"bthigh": 120.0, "bshin": 90.0, "bfoot": 60.0, "fthigh": 140.0, "fshin": 60.0, "ffoot": 30.0},
    feet=("ffoot", "fshin", "fthigh", "bfoot", "bshin", "bthigh"),
)


@dataclass(frozen=True)
class RobotIndex:
    """Link and joint indices of a loaded robot, in the orders the reference uses.

    `part_links` follows the reference's dict of body parts (whose insertion order fixes the
    summation order of the mean position); the floor is one more part after them.
    """

    part_links: list[int]
    body_row: int  # row of `model.body` in part_links
    joints: list[int]  # actuated joints, in the reference's ordered_joints order
    lower: tuple[float, ...]
    span: tuple[float, ...]  # upper - lower
    gains: tuple[float, ...]  # power * power_coef: torque per unit of action
    feet: list[int]


def connect() -> int:
    """A DIRECT pybullet client with the reference's physics settings (its prints silenced)."""
    with c_output_silenced():
        client = pb.connect(pb.DIRECT)
    empty_world(client)
    return client


def empty_world(client: int) -> None:
    """Delete everything in the client's world, broadphase and contact caches included, and apply
    the reference's physics settings: afterwards the client is as good as a new one."""
    pb.resetSimulation(physicsClientId=client)
    pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=client)
    pb.setGravity(0, 0, -GRAVITY, physicsClientId=client)
    pb.setDefaultContactERP(CONTACT_ERP, physicsClientId=client)
    pb.setPhysicsEngineParameter(
        fixedTimeStep=DT,
        numSolverIterations=SOLVER_ITERATIONS,
        numSubSteps=FRAME_SKIP,
        physicsClientId=client,
    )


def load_floor(client: int) -> int:
    """The reference's stadium floor, loaded before the robot as there: the load order fixes the body
    ids, hence the order of contact pairs in the solver. (Its colour, which the reference sets, is
    left alone: nothing is rendered.)"""
    path = os.path.join(pybullet_data.getDataPath(), "plane_stadium.sdf")
    (floor,) = pb.loadSDF(path, physicsClientId=client)
    pb.changeDynamics(
        floor, -1, lateralFriction=FLOOR_FRICTION, restitution=FLOOR_RESTITUTION, physicsClientId=client
    )
    return floor


def load_robot(client: int, model: RobotModel) -> int:
    """Load the MJCF and zero-force position motors on every joint, as the reference does once."""
    path = os.path.join(pybullet_data.getDataPath(), "mjcf", model.xml)
    (robot,) = pb.loadMJCF(path, flags=ROBOT_FLAGS, physicsClientId=client)
    for j in range(pb.getNumJoints(robot, physicsClientId=client)):
        pb.setJointMotorControl2(
            robot, j, pb.POSITION_CONTROL, targetPosition=0, targetVelocity=0,
            positionGain=0.1, velocityGain=0.1, force=0, physicsClientId=client,
        )
    return robot


def index_robot(client: int, robot: int, model: RobotModel) -> RobotIndex:
    """Indices in the reference's orders (see XmlBasedRobot.addToScene)."""
    count = pb.getNumJoints(robot, physicsClientId=client)
    infos = [pb.getJointInfo(robot, j, physicsClientId=client) for j in range(count)]
    parts: dict[str, int] = {}
    for j, info in enumerate(infos):
        parts[info[12].decode()] = j
        if j == 0 and model.body not in parts:
            parts[model.body] = -1  # a placeholder for the body; its slot stays, its link comes later
    if -1 in parts.values():
        raise ValueError(f"{model.xml}: the reference's base-link parts are not supported")
    names = [info[1].decode() for info in infos]
    actuated = [j for j, name in enumerate(names) if not name.startswith((PASSIVE_PREFIX, FIXED_PREFIX))]
    links = {info[12].decode(): j for j, info in enumerate(infos)}
    lower = [infos[j][8] for j in actuated]
    upper = [infos[j][9] for j in actuated]
    coefs = [model.power_coefs.get(names[j], DEFAULT_POWER_COEF) for j in actuated]
    return RobotIndex(
        part_links=list(parts.values()),
        body_row=list(parts).index(model.body),
        joints=actuated,
        lower=tuple(lower),
        span=tuple(u - low for u, low in zip(upper, lower)),
        gains=tuple(model.power * c for c in coefs),
        feet=[links[name] for name in model.feet],
    )


class LeanWalkerBase(gymnasium.Env):
    """One pybullet client per instance; each episode starts on a robot in the state of a new one.

    pybullet's restoreState puts back poses and speeds but keeps the contact manifolds (with their
    warm-start impulses) and the broadphase's pairs of the episode before, so an episode run after
    another one differs in the last bits, then in its return, from the same episode on a new
    environment (the reference has this flaw). Which episodes an environment ran before depends
    on how a generation was split among workers, so a reset after any step restarts the robot
    (`shared.restart_body`): poses and speeds as loaded, and every manifold and pair it was in
    dropped. The static floor keeps nothing of the episode, and an episode depends on its seed and
    actions alone (tests/determinism/test_episode_history.py). Every RELOADS_PER_WORLD restarts the whole
    world is built again, which gives the same episodes. `evofeat_fresh_reset` tells the
    evaluator that reset guarantees this.

    Subclasses set MODEL and define `_outcome` (reward, termination and info of a step). After a
    reset or step, `torso_z`, `torso_rpy`, `mean_xy` and `contacts` describe the current state.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": round(1 / DT)}
    MODEL: ClassVar[RobotModel]
    evofeat_fresh_reset: ClassVar[bool] = True

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self._client = connect()
        self._load_world()
        index = self._index = index_robot(self._client, self._robot, self.MODEL)
        self._movable = movable_joints(self._client, self._robot)
        n_joints, n_feet = len(index.joints), len(index.feet)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (n_joints,), np.float32)
        obs_dim = 8 + 2 * n_joints + n_feet
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self._joint_positions = slice(8, 8 + 2 * n_joints, 2)
        # the floor is one more part, after the robot's, which never moves
        self._floor_xy = pb.getBasePositionAndOrientation(self._floor, physicsClientId=self._client)[0][:2]
        self._rotation = np.eye(3)  # rotation by -yaw, filled in place
        self._to_target = np.zeros(2)
        self._finite = True  # whether the observation has no NaN
        self._contacts = [0.0] * n_feet
        self._initial_z: float | None = None
        self._target_distance = 0.0
        self._potential = 0.0
        self.torso_z = 0.0
        self.torso_rpy = (0.0, 0.0, 0.0)
        self.mean_xy = (0.0, 0.0)

    def _load_world(self) -> None:
        """Floor and robot into the empty world, in the reference's order (the floor is body 0, the
        robot 1): the state the reference saves and restores at each reset."""
        self._floor = load_floor(self._client)
        self._robot = load_robot(self._client, self.MODEL)
        self._stepped = False
        self._restarts = 0  # of the robot in this world

    def render(self) -> np.ndarray | None:
        """A side view following the robot, drawn by pybullet's TinyRenderer (no display needed)."""
        if self.render_mode != "rgb_array":
            return None
        width, height = RENDER_SIZE
        view = pb.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=[self.mean_xy[0], 0.0, max(self.torso_z, 0.5)],
            distance=3.0, yaw=0.0, pitch=-15.0, roll=0.0, upAxisIndex=2, physicsClientId=self._client,
        )
        projection = pb.computeProjectionMatrixFOV(60.0, width / height, 0.1, 100.0, physicsClientId=self._client)
        _, _, rgba, _, _ = pb.getCameraImage(
            width, height, view, projection, renderer=pb.ER_TINY_RENDERER, physicsClientId=self._client
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]

    @property
    def contacts(self) -> np.ndarray:
        """Floor contacts of MODEL.feet at this step (the observation shows the previous step's)."""
        return np.array(self._contacts, np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Put the robot back as loaded if it has been stepped (see the class docstring), then set
        the joint positions drawn with the reference's np_random calls."""
        super().reset(seed=seed)
        if self._stepped and self._restarts >= RELOADS_PER_WORLD:
            empty_world(self._client)
            self._load_world()
        elif self._stepped:
            restart_body(self._client, self._robot, self._movable)
            self._stepped = False
            self._restarts += 1
        joints = self._index.joints
        positions = [
            [self.np_random.uniform(low=-INITIAL_JOINT_RANGE, high=INITIAL_JOINT_RANGE)] for _ in joints
        ]
        # one call: a single resetJointState costs about as much as all joints at once
        pb.resetJointStatesMultiDof(
            self._robot, joints, positions, [[0.0]] * len(joints), physicsClientId=self._client
        )
        self._contacts = [0.0] * len(self._contacts)
        self._initial_z = None
        obs = self._observe()
        self._potential = -self._target_distance / DT
        return obs, {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """In the reference's order: act, simulate, observe (with the previous step's contacts),
        progress, then this step's contacts, which HalfCheetah's termination uses."""
        self._apply(action)
        self._stepped = True
        pb.stepSimulation(physicsClientId=self._client)
        obs = self._observe()
        potential = -self._target_distance / DT
        progress = float(potential - self._potential)
        self._potential = potential
        self._read_contacts()
        reward, terminated, info = self._outcome(obs, progress)
        return obs, reward, terminated, False, info

    def close(self) -> None:
        if self._client >= 0:
            pb.disconnect(physicsClientId=self._client)
            self._client = -1

    def _outcome(self, obs: np.ndarray, progress: float) -> tuple[float, bool, dict]:
        raise NotImplementedError

    def _apply(self, action: np.ndarray) -> None:
        """Torques power * power_coef * clip(a, -1, 1), all joints in one call.

        Python floats: the same IEEE operations as numpy's, without its per-call overhead (a numpy
        call costs more than the whole loop over six joints)."""
        values = np.asarray(action, dtype=np.float64).tolist()
        if not all(map(math.isfinite, values)):
            raise ValueError(f"non-finite action {values}")
        forces = [gain * min(max(v, -1.0), 1.0) for gain, v in zip(self._index.gains, values)]
        pb.setJointMotorControlArray(
            self._robot, self._index.joints, pb.TORQUE_CONTROL, forces=forces, physicsClientId=self._client
        )

    def _observe(self) -> np.ndarray:
        """The reference's calc_state: the same values through the same operations and roundings
        (numpy's where its results could differ from Python's: sums, BLAS products, sin, cos and
        arctan2), from two queries (links, joints), clipped as Python floats (the same values:
        rounding to float32 and clipping to the float32 bounds ±OBS_CLIP commute) and written in
        one numpy call. The numpy calls cost more than the arithmetic, so there are few of them."""
        client, robot, index = self._client, self._robot, self._index
        links = pb.getLinkStates(robot, index.part_links, computeLinkVelocity=1, physicsClientId=client)
        joints = pb.getJointStates(robot, index.joints, physicsClientId=client)
        angle = self._observe_position(links)
        body = links[index.body_row]
        (_, _, z), orientation = body[:2]
        if self._initial_z is None:
            self._initial_z = z
        self.torso_z = z
        self.torso_rpy = roll, pitch, yaw = pb.getEulerFromQuaternion(orientation)
        angle -= yaw
        cos, sin = float(np.cos(-yaw)), float(np.sin(-yaw))
        self._rotation[:2, :2] = (cos, -sin), (sin, cos)  # by -yaw, as the reference builds it
        vx, vy, vz = self._rotation.dot(body[6]).tolist()
        high, low = OBS_CLIP, -OBS_CLIP
        # sines, cosines, roll (within ±pi), pitch (±pi/2) and contacts (0, 1) need no clip
        values = [
            min(max(v, low), high)
            for v in (
                z - self._initial_z, SPEED_SCALE * vx, SPEED_SCALE * vy, SPEED_SCALE * vz,
                *[
                    value
                    for (position, speed, _, _), lower, span in zip(joints, index.lower, index.span)
                    for value in (2 * (position - lower) / span - 1.0, JOINT_SPEED_SCALE * speed)
                ],
            )
        ]
        values[1:1] = (float(np.sin(angle)), float(np.cos(angle)))
        values[6:6] = roll, pitch
        values += self._contacts
        self._finite = sum(values) == sum(values)  # NaN is the one non-finite value a clip leaves
        return np.array(values, np.float32)

    def _observe_position(self, links: tuple) -> float:
        """Mean x, y of the parts and the floor (numpy's summation order, as the reference) and the
        distance to the target, which defines the potential; returns the direction to the target."""
        floor_x, floor_y = self._floor_xy
        count = len(links) + 1
        x = numpy_sum([link[0][0] for link in links] + [floor_x]) / count
        y = numpy_sum([link[0][1] for link in links] + [floor_y]) / count
        self.mean_xy = (x, y)
        to_target = self._to_target
        to_target[:] = TARGET_Y - y, TARGET_X - x
        self._target_distance = math.sqrt(to_target.dot(to_target))  # np.linalg.norm's operations
        return float(np.arctan2(TARGET_Y - y, TARGET_X - x))

    def _read_contacts(self) -> None:
        """Which feet touch the floor now: one query for all robot-floor contact points."""
        points = pb.getContactPoints(self._robot, self._floor, physicsClientId=self._client)
        touching = {point[3] for point in points}
        self._contacts = [float(link in touching) for link in self._index.feet]


class LeanWalker2D(LeanWalkerBase):
    """Reward = progress toward the target; terminate when the torso falls (z <= 0.8 or |pitch| >= 1)."""

    MODEL = WALKER2D

    def _outcome(self, obs: np.ndarray, progress: float) -> tuple[float, bool, dict]:
        # as the reference: the height tested is the observation's float32 (z - z0), plus z0
        z = float(obs[0]) + self._initial_z
        alive = z > WALKER_MIN_TORSO_Z and abs(self.torso_rpy[1]) < MAX_PITCH
        terminated = not alive or not self._finite
        return progress, terminated, {"progress": progress}


class LeanHalfCheetah(LeanWalkerBase):
    """Reward = progress − 0.1 × joints at a limit; terminate on a fall, |pitch| >= 1, or a
    non-foot part (fshin, fthigh, bshin, bthigh) touching the floor at this step."""

    MODEL = HALFCHEETAH
    NON_FOOT = [HALFCHEETAH.feet.index(name) for name in ("fshin", "fthigh", "bshin", "bthigh")]

    def _outcome(self, obs: np.ndarray, progress: float) -> tuple[float, bool, dict]:
        # counted on the float32 values, as the reference: both sides of > rounded to float32 (the
        # clip to ±OBS_CLIP changes no |position| > JOINT_LIMIT_FRACTION)
        at_limit = sum(abs(p) > JOINT_LIMIT_FRACTION_F32 for p in obs[self._joint_positions].tolist())
        reward = progress - JOINT_AT_LIMIT_PENALTY * at_limit
        knees_down = any(self._contacts[i] for i in self.NON_FOOT)
        fell = self.torso_z < HALFCHEETAH_MIN_TORSO_Z or not abs(self.torso_rpy[1]) < MAX_PITCH
        info = {"progress": progress, "joints_at_limit": at_limit}
        return float(reward), bool(fell or knees_down), info
