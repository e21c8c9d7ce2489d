"""Play a saved agent with rendering and write the frames as an animation (GIF or MP4)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evofeat.agent import Agent
from evofeat.errors import EvofeatError
from evofeat.rollout.batch import EvaluatorSpec
from evofeat.rollout.lockstep import LockstepEvaluator

ANIMATION_SUFFIXES = (".gif", ".mp4")


@dataclass
class Replay:
    returns: np.ndarray
    steps: np.ndarray
    frames: list[np.ndarray]


def check_animation_path(path: Path) -> None:
    if path.suffix.lower() not in ANIMATION_SUFFIXES:
        raise EvofeatError(f"cannot write {str(path)!r}: the animation must end in {' or '.join(ANIMATION_SUFFIXES)}")


def play(agent: Agent, spec: EvaluatorSpec, seeds: np.ndarray, every: int = 1) -> Replay:
    """Episodes one after the other (a single rendering environment), keeping every `every`-th frame."""
    evaluator = LockstepEvaluator(spec)
    frames: list[np.ndarray] = []
    counter = [0]

    def grab(_: int, env) -> None:
        if counter[0] % every == 0:
            frame = env.render()
            if frame is not None:
                frames.append(np.asarray(frame, dtype=np.uint8))
        counter[0] += 1

    try:
        results = [evaluator.run(agent.episodes(np.array([seed])), on_step=grab) for seed in seeds]
    finally:
        evaluator.close()
    return Replay(
        np.concatenate([r.returns for r in results]), np.concatenate([r.steps for r in results]), frames
    )


def write_animation(frames: list[np.ndarray], path: Path, fps: int) -> int:
    """Returns the frames the file holds: a GIF keeps identical frames in a row as one longer
    frame (an agent standing still), so it may hold fewer than were rendered."""
    import imageio.v2 as imageio

    check_animation_path(path)
    if not frames:
        raise EvofeatError("the environment rendered no frames")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() != ".gif":
        imageio.mimsave(path, frames, fps=fps, macro_block_size=1)
        return len(frames)
    imageio.mimsave(path, frames, duration=1000 / fps, loop=0)
    from PIL import Image

    with Image.open(path) as gif:
        return int(gif.n_frames)
