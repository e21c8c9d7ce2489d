"""Walker2D and HalfCheetah on pybullet with the rewards used for evolution strategies.

The pybullet_envs_gymnasium versions add alive bonus, electricity and collision costs tuned for
reinforcement learning; the authors' ES setup (Pagliuca, Milano & Nolfi 2020) keeps only the
progress term (and, for HalfCheetah, the joints-at-limit penalty). We reuse the simulation and the
observation of the reference classes and replace reward and termination (DESIGN §6).
"""

from __future__ import annotations

from evofeat.envs.quiet import c_output_silenced
from evofeat.envs.shared import HALFCHEETAH_MIN_TORSO_Z, JOINT_AT_LIMIT_PENALTY

with c_output_silenced():  # pybullet prints its build time when imported
    from pybullet_envs_gymnasium.gym_locomotion_envs import HalfCheetahBulletEnv, Walker2DBulletEnv



class _ESWalkerBase:
    """Reset fixes shared by both walkers."""

    def reset(self, seed=None, options=None):
        if self.physicsClientId < 0:
            with c_output_silenced():  # the first reset connects to pybullet, which prints
                obs, info = super().reset(seed=seed, options=options)
        else:
            obs, info = super().reset(seed=seed, options=options)
        # On an environment's first reset the parent computes the starting potential before it
        # adds the floor to the parts whose mean position defines progress; later resets include
        # it. Recompute it so an episode's rewards depend on its seed alone, not on the history.
        self.robot.calc_state()
        self.potential = self.robot.calc_potential()
        return obs, info


class Walker2DBulletES(_ESWalkerBase, Walker2DBulletEnv):
    """Reward = progress toward the target; terminate when the torso falls (z <= 0.8 or |pitch| >= 1)."""

    def step(self, action):
        obs, _, terminated, truncated, info = super().step(action)
        progress = self.rewards[1]
        info["progress"] = progress
        return obs, progress, terminated, truncated, info


class HalfCheetahBulletES(_ESWalkerBase, HalfCheetahBulletEnv):
    """Reward = progress − 0.1 × joints at a limit; terminate on a fall, |pitch| >= 1, or a
    non-foot part (fshin, fthigh, bshin, bthigh) touching the ground."""

    def step(self, action):
        obs, _, _, truncated, info = super().step(action)
        robot = self.robot
        progress = self.rewards[1]
        reward = progress - JOINT_AT_LIMIT_PENALTY * robot.joints_at_limit
        # The parent evaluates alive_bonus before it refreshes the foot contacts of this step;
        # evaluate it again so termination reacts to the contacts of the current step.
        fell = robot.body_xyz[2] < HALFCHEETAH_MIN_TORSO_Z
        terminated = bool(fell or robot.alive_bonus(0.0, robot.body_rpy[1]) < 0)
        info["progress"] = progress
        info["joints_at_limit"] = int(robot.joints_at_limit)
        return obs, float(reward), terminated, truncated, info
