"""Constants more than one environment module uses: the ES walkers' termination and penalty (the
lean walkers and the pybullet_envs-based reference walkers must agree on them, DESIGN §6), the
size of rendered frames, and how often the pybullet environments empty their world."""

WALKER_MIN_TORSO_Z = 0.8  # Walker2D falls below this torso height
HALFCHEETAH_MIN_TORSO_Z = 0.3
MAX_PITCH = 1.0  # rad: |torso pitch| at or above this ends an episode
JOINT_AT_LIMIT_PENALTY = 0.1  # HalfCheetah: per joint at its limit, per step

RENDER_SIZE = (320, 240)  # width, height of rgb_array frames

# A reset after a step removes the robot (car) and loads it again, but pybullet keeps some 14 KB
# (18 KB for the car) of each removed body until its world is emptied: every this many reloads
# the whole world is built again, which gives the same episodes and bounds the memory to ~15 MB.
RELOADS_PER_WORLD = 1000
