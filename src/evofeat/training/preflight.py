"""What a run settles before its first episode: the spec its workers build their evaluators from,
the checks that would otherwise fail after its run directory is written, and the threads of its
extractor training."""

from __future__ import annotations

import torch
from threadpoolctl import threadpool_limits

from evofeat.config import Config, FeaturesSection
from evofeat.envs.make import env_dimensions
from evofeat.features.extractors import COMPILED_TRAINING
from evofeat.errors import EvofeatError
from evofeat.rollout.batch import EvaluatorSpec
from evofeat.training.tb_log import check_tensorboard


def evaluator_spec(config: Config) -> EvaluatorSpec:
    return EvaluatorSpec(
        env_id=config.env_id,
        hidden=config.policy.hidden,
        max_steps=int(config.eval.max_steps),
        action_noise=config.policy.action_noise,
        env_kwargs=tuple(sorted(config.env_kwargs.items())),
        rows=config.parallel.rows,
        kernels=config.eval.kernels,
    )


def check_runnable(config: Config) -> tuple[int, int]:
    """What can fail before the first episode, checked before a run directory is written: the
    environment's spaces, the extractor's device and the TensorBoard package when it is asked for.
    Returns the observation and action sizes."""
    dims = env_dimensions(config.env_id)  # made anew each time: a notebook may register the id again
    if config.log.tensorboard:
        check_tensorboard()
    wants_numba = config.eval.kernels == "numba"
    training = config.features.training
    # the condition's own update: under numba-aefm, StS* trains with numpy and needs no numba
    wants_compiled_training = config.condition.kind in COMPILED_TRAINING.get(training, ())
    if wants_numba or wants_compiled_training:  # numba's import alone takes most of a second: only when asked for
        from evofeat.nets.numba_support import compiled_training, require_numba

        if wants_numba:
            require_numba()
        if wants_compiled_training:
            require_numba(*compiled_training(training))
    device = config.features.device
    if config.condition.uses_extractor and device.startswith("cuda") and not torch.cuda.is_available():
        raise EvofeatError(f"features.device = {device!r} but this machine has no CUDA device: use cpu")
    return dims


def set_threads(features: FeaturesSection) -> None:
    """The extractor's threads, for the whole process: torch's float reductions give other last
    bits with other thread counts, so the count is a setting rather than the machine's cores; one
    thread is also the fastest at these sizes (two threads on busy cores made an update many times
    slower). numpy's BLAS, which the StS/FStS updates use, gets the same count: with several runs
    at once its default of one thread per core made a grid of StS* runs slower than one run at a
    time (docs/benchmarks.md#extractor-threads, #runs-at-once)."""
    torch.set_num_threads(features.threads)
    threadpool_limits(limits=features.threads, user_api="blas")
