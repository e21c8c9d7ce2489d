"""What more than one environment module uses: the ES walkers' termination and penalty (the lean
walkers and the pybullet_envs-based reference walkers must agree on them, DESIGN §6), the size of
rendered frames, and the exact restart of a pybullet body between episodes."""

from __future__ import annotations

from evofeat.envs.quiet import c_output_silenced

with c_output_silenced():  # pybullet prints its build time when imported
    import pybullet as pb

WALKER_MIN_TORSO_Z = 0.8  # Walker2D falls below this torso height
HALFCHEETAH_MIN_TORSO_Z = 0.3
MAX_PITCH = 1.0  # rad: |torso pitch| at or above this ends an episode
JOINT_AT_LIMIT_PENALTY = 0.1  # HalfCheetah: per joint at its limit, per step

RENDER_SIZE = (320, 240)  # width, height of rgb_array frames

# Every this many restarts of its robot (car) an environment empties its world and builds it
# again, which gives the same episodes (tests/determinism/test_episode_history.py). This bounded the memory
# pybullet kept of removed robots when a reset loaded the robot again; a restart keeps nothing
# that grows (docs/benchmarks.md#environments), so it now only restarts the broadphase too.
RELOADS_PER_WORLD = 1000


def movable_joints(client: int, body: int) -> list[int]:
    """The body's joints that have a position (all but the fixed ones), in index order."""
    count = pb.getNumJoints(body, physicsClientId=client)
    return [j for j in range(count) if pb.getJointInfo(body, j, physicsClientId=client)[2] != pb.JOINT_FIXED]


def restart_body(client: int, body: int, movable: list[int]) -> None:
    """Put a body that was loaded at the origin back in the state it was loaded in, with no
    trace of the episodes it ran, at a fraction of the cost of removing and loading it again.

    Poses and speeds are set back exactly: the base at the origin, every joint at 0, at rest.
    What moving a body back keeps is in the collision pipeline: the contact manifolds (with the
    warm-start impulses of the last contacts) and the broadphase pairs of its links. Bullet drops
    both when a link's broadphase proxy is destroyed, and `setCollisionFilterPair` destroys and
    creates again the proxies of the bodies it names, in link order, with the filter groups and
    masks they had, as a load creates them. It does so at the load pose, so that the new
    proxies' boxes and pairs are those of a load. The rule it sets (the base with itself) is a
    pair that never occurs.
    """
    pb.resetBasePositionAndOrientation(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], physicsClientId=client)
    pb.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=client)
    zeros = [[0.0]] * len(movable)
    pb.resetJointStatesMultiDof(body, movable, zeros, zeros, physicsClientId=client)
    pb.setCollisionFilterPair(body, body, -1, -1, 1, physicsClientId=client)
