"""Short names, gymnasium ids and registration of the paper's environments."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium


@dataclass(frozen=True)
class EnvInfo:
    short_name: str
    env_id: str
    entry_point: str
    max_episode_steps: int


ENVIRONMENTS: dict[str, EnvInfo] = {
    info.short_name: info
    for info in (
        EnvInfo(
            "walker2d",
            "evofeat/Walker2DBullet-v0",
            "evofeat.envs.bullet_walkers:Walker2DBulletES",
            1000,
        ),
        EnvInfo(
            "halfcheetah",
            "evofeat/HalfCheetahBullet-v0",
            "evofeat.envs.bullet_walkers:HalfCheetahBulletES",
            1000,
        ),
    )
}


def register_all() -> None:
    for info in ENVIRONMENTS.values():
        if info.env_id not in gymnasium.registry:
            gymnasium.register(
                id=info.env_id, entry_point=info.entry_point, max_episode_steps=info.max_episode_steps
            )


def resolve_env_id(name: str) -> str:
    """A short name or any registered gymnasium id -> gymnasium id; ValueError naming what exists."""
    if name in ENVIRONMENTS:
        return ENVIRONMENTS[name].env_id
    if name in gymnasium.registry:
        return name
    raise ValueError(
        f"unknown environment {name!r}: use a short name ({', '.join(ENVIRONMENTS)}) "
        "or a registered gymnasium id"
    )
