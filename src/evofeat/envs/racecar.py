"""`evofeat/Racecar-v0`: pybullet's MIT racecar with a 30-ray lidar on a generated track (DESIGN §6.1).

As in the paper: 2 actions (throttle, steering), 30 lidar proximities over the 270° in front,
the track cut into 110 sections with +1 for each new one, episodes of 10,000 steps ended early
when the car is stuck for 100 steps. The car model ships with pybullet; the track is evofeat's
own (`evofeat.envs.track`), since the one of pybullet's demos is not in the pip package.

Speed is the point of most choices here: ground, walls as one static concave triangle mesh, and
the car; rays see the walls alone through collision groups, so they need no filtering afterwards.
A reset after any step restarts the car as loaded (`shared.restart_body`): moving it back alone
would keep pybullet's contact manifolds and broadphase pairs of the episode before, and with them
make an episode depend on what its environment ran before (see lean_walkers.LeanWalkerBase).
Ground and walls are static and keep nothing of an episode, so they are built once (the walls'
triangle mesh is most of the cost of building the world), and again every RELOADS_PER_WORLD
restarts (envs.shared).
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from evofeat.envs.quiet import c_output_silenced
from evofeat.envs.shared import (
    RELOADS_PER_WORLD,
    RENDER_SIZE,
    movable_joints,
    restart_body,
)
from evofeat.envs.track import DEFAULT_TRACK_SEED, SectionProgress, make_track

with c_output_silenced():  # pybullet prints its build time when imported
    import pybullet as pb
    import pybullet_data

TIME_STEP = 0.01  # s
PHYSICS_STEPS = 5  # per control step: the policy acts at 20 Hz
GRAVITY = -10.0
MAX_WHEEL_SPEED = 50.0  # rad/s of the rear wheels at full throttle (radius 5 cm: 2.5 m/s)
WHEEL_FORCE = 20.0
MAX_STEERING = 0.5  # rad of the steering hinges at full lock, + = left
LIDAR_RAYS = 30
LIDAR_ANGLES = np.radians(np.linspace(-135.0, 135.0, LIDAR_RAYS))
LIDAR_RANGE = 8.0  # m
STUCK_STEPS = 100  # control steps without reward that end an episode
START_LATERAL = 0.3  # m either side of the centreline
START_HEADING = np.radians(10.0)  # either side of the track's direction
REST_HEIGHT = 0.001  # m: the car's base height when its wheels rest on the ground

REAR_WHEELS = ("left_rear_wheel_joint", "right_rear_wheel_joint")
STEERING_HINGES = ("left_steering_hinge_joint", "right_steering_hinge_joint")
LASER_LINK = "laser"

# Collision groups (bits). The car touches ground and walls. Bullet lets a ray hit a body when
# the ray's mask has the body's group AND the body's mask has the ray's group, which pybullet
# fixes at 1: so only the walls' mask has bit 1, and rays are cast with the walls' group as mask.
RAY_GROUP, WALL_GROUP, GROUND_GROUP, CAR_GROUP = 1, 2, 4, 8



class RacecarEnv(gymnasium.Env):
    """Observation: 30 lidar proximities, 1 − hit fraction (1 = touching a wall, 0 = nothing
    within 8 m), right to left. Action: [throttle, steering] in [−1, 1]². Reward: +1 for each new
    section reached (across laps). `info`: section (0–109), laps, wall_contact, progress.

    Reset puts the car at a random point of the centreline (±0.3 m aside, heading ±10°) drawn
    from the reset seed; `fixed_start` (constructor or `options={"fixed_start": True}`) puts it
    at the start of the track, on the centreline, heading along it."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1 / (TIME_STEP * PHYSICS_STEPS))}
    evofeat_fresh_reset = True

    def __init__(
        self, render_mode: str | None = None, track_seed: int = DEFAULT_TRACK_SEED, fixed_start: bool = False
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.fixed_start = fixed_start
        self.track = make_track(track_seed)
        self.observation_space = spaces.Box(0.0, 1.0, (LIDAR_RAYS,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._rays = np.stack([np.cos(LIDAR_ANGLES), np.sin(LIDAR_ANGLES), np.zeros(LIDAR_RAYS)], axis=1)
        with c_output_silenced():  # connecting prints "argv[0]=" from C
            self._client = pb.connect(pb.DIRECT)
        self._build_world()
        self._progress = SectionProgress(0)
        self._hint: int | None = None
        self._idle_steps = 0

    def _build_world(self) -> None:
        cid = self._client
        pb.resetSimulation(physicsClientId=cid)
        pb.setGravity(0, 0, GRAVITY, physicsClientId=cid)
        pb.setTimeStep(TIME_STEP, physicsClientId=cid)
        # pairs in a fixed order, so an episode depends on its seed alone
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=cid)
        visual = self.render_mode is not None
        ground = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
        mesh = self.track.walls()
        vertices, indices = mesh.vertices.tolist(), mesh.indices.ravel().tolist()
        self._walls = pb.createMultiBody(
            0,
            pb.createCollisionShape(
                pb.GEOM_MESH,
                vertices=vertices,
                indices=indices,
                flags=pb.GEOM_FORCE_CONCAVE_TRIMESH,
                physicsClientId=cid,
            ),
            pb.createVisualShape(
                pb.GEOM_MESH,
                vertices=vertices,
                indices=indices,
                normals=mesh.normals.tolist(),
                rgbaColor=[0.8, 0.3, 0.2, 1],
                physicsClientId=cid,
            )
            if visual
            else -1,
            physicsClientId=cid,
        )
        for body, group, mask in (
            (ground, GROUND_GROUP, CAR_GROUP),
            (self._walls, WALL_GROUP, CAR_GROUP | RAY_GROUP),
        ):
            pb.setCollisionFilterGroupMask(body, -1, group, mask, physicsClientId=cid)
        self._load_car()
        self._restarts = 0  # of the car in this world

    def _load_car(self) -> None:
        cid = self._client
        self._stepped = False
        self._car = pb.loadURDF(
            os.path.join(pybullet_data.getDataPath(), "racecar", "racecar.urdf"), physicsClientId=cid
        )
        joints = {}
        links = {}
        for j in range(pb.getNumJoints(self._car, physicsClientId=cid)):
            info = pb.getJointInfo(self._car, j, physicsClientId=cid)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        self._joints = list(joints.values())
        self._rear = [joints[name] for name in REAR_WHEELS]
        self._steering = [joints[name] for name in STEERING_HINGES]
        self._laser = links[LASER_LINK]
        for link in [-1, *self._joints]:
            pb.setCollisionFilterGroupMask(self._car, link, CAR_GROUP, GROUND_GROUP | WALL_GROUP, physicsClientId=cid)
        # joints come with velocity motors: free them all (the front wheels stay free); `_apply`
        # then drives the rear wheels and the steering hinges
        for j in self._joints:
            pb.setJointMotorControl2(self._car, j, pb.VELOCITY_CONTROL, targetVelocity=0, force=0, physicsClientId=cid)
        self._movable = movable_joints(cid, self._car)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if self._stepped and self._restarts >= RELOADS_PER_WORLD:
            self._build_world()
        elif self._stepped:
            restart_body(self._client, self._car, self._movable)
            self._stepped = False
            self._restarts += 1
        options = options or {}
        track = self.track
        if options.get("fixed_start", self.fixed_start):
            s, lateral, turn = 0.0, 0.0, 0.0
        else:
            rng = self.np_random
            s = float(rng.uniform(0.0, track.length))
            lateral = float(rng.uniform(-START_LATERAL, START_LATERAL))
            turn = float(rng.uniform(-START_HEADING, START_HEADING))
        xy, heading = track.pose_at(s, lateral)
        cid, car = self._client, self._car
        pb.resetBasePositionAndOrientation(
            car, [xy[0], xy[1], REST_HEIGHT], pb.getQuaternionFromEuler([0, 0, heading + turn]), physicsClientId=cid
        )
        pb.resetBaseVelocity(car, [0, 0, 0], [0, 0, 0], physicsClientId=cid)
        for j in self._joints:
            pb.resetJointState(car, j, 0.0, 0.0, physicsClientId=cid)
        self._apply(np.zeros(2))
        where = track.project(xy)
        self._hint = where.index
        self._progress = SectionProgress(track.section_of(where.s))
        self._idle_steps = 0
        return self._lidar(forward_kinematics=True), self._info(wall_contact=False)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        cid = self._client
        self._stepped = True
        self._apply(np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0))
        for _ in range(PHYSICS_STEPS):
            pb.stepSimulation(physicsClientId=cid)
        position, orientation = pb.getBasePositionAndOrientation(self._car, physicsClientId=cid)
        where = self.track.project(position, self._hint)
        self._hint = where.index
        reward = self._progress.advance(self.track.section_of(where.s))
        self._idle_steps = 0 if reward > 0 else self._idle_steps + 1
        up_z = pb.getMatrixFromQuaternion(orientation)[8]
        terminated = self._idle_steps >= STUCK_STEPS or up_z < 0.0
        wall_contact = bool(pb.getContactPoints(self._car, self._walls, physicsClientId=cid))
        return self._lidar(), float(reward), terminated, False, self._info(wall_contact)

    def _apply(self, action: np.ndarray) -> None:
        cid, car = self._client, self._car
        speed = float(action[0]) * MAX_WHEEL_SPEED
        pb.setJointMotorControlArray(
            car, self._rear, pb.VELOCITY_CONTROL, targetVelocities=[speed, speed], forces=[WHEEL_FORCE] * 2,
            physicsClientId=cid,
        )
        angle = float(action[1]) * MAX_STEERING
        pb.setJointMotorControlArray(
            car, self._steering, pb.POSITION_CONTROL, targetPositions=[angle, angle], physicsClientId=cid
        )

    def _lidar(self, forward_kinematics: bool = False) -> np.ndarray:
        state = pb.getLinkState(
            self._car, self._laser, computeForwardKinematics=forward_kinematics, physicsClientId=self._client
        )
        origin, orientation = np.asarray(state[4]), state[5]
        rotation = np.asarray(pb.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        ends = origin + LIDAR_RANGE * (self._rays @ rotation.T)
        hits = pb.rayTestBatch(
            [origin.tolist()] * LIDAR_RAYS, ends.tolist(), collisionFilterMask=WALL_GROUP, physicsClientId=self._client
        )
        return np.fromiter((1.0 - hit[2] for hit in hits), np.float32, LIDAR_RAYS)

    def _info(self, wall_contact: bool) -> dict[str, Any]:
        progress = self._progress
        return {
            "section": progress.section,
            "laps": progress.laps,
            "progress": progress.best,
            "wall_contact": wall_contact,
        }

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        cid = self._client
        position, orientation = pb.getBasePositionAndOrientation(self._car, physicsClientId=cid)
        yaw = pb.getEulerFromQuaternion(orientation)[2]
        forward = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        target = np.asarray(position) + 2.0 * forward + np.array([0.0, 0.0, 0.2])
        eye = np.asarray(position) - 1.8 * forward + np.array([0.0, 0.0, 1.0])
        width, height = RENDER_SIZE
        view = pb.computeViewMatrix(eye.tolist(), target.tolist(), [0, 0, 1], physicsClientId=cid)
        projection = pb.computeProjectionMatrixFOV(70, width / height, 0.05, 60.0, physicsClientId=cid)
        _, _, rgba, _, _ = pb.getCameraImage(
            width, height, view, projection, renderer=pb.ER_TINY_RENDERER, physicsClientId=cid
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]

    def close(self) -> None:
        if self._client >= 0:
            pb.disconnect(physicsClientId=self._client)
            self._client = -1

