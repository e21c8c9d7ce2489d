"""Constants more than one environment module uses: the ES walkers' termination and penalty (the
lean walkers and the pybullet_envs-based reference walkers must agree on them, DESIGN §6), and the
size of rendered frames."""

WALKER_MIN_TORSO_Z = 0.8  # Walker2D falls below this torso height
HALFCHEETAH_MIN_TORSO_Z = 0.3
MAX_PITCH = 1.0  # rad: |torso pitch| at or above this ends an episode
JOINT_AT_LIMIT_PENALTY = 0.1  # HalfCheetah: per joint at its limit, per step

RENDER_SIZE = (320, 240)  # width, height of rgb_array frames
