"""Extractor training speed (not a test: prints numbers, asserts nothing): ms per minibatch update
and training samples per second for AE, AE-FM, StS and FStS, with torch autograd and Adam (the
reference, features.training = "torch") and with the numpy updates where evofeat has them
(features.training = "numpy", StS and FStS), in one run on one thread (torch's and numpy's BLAS), with the FLOP floor of an
update at this machine's measured matmul speed. With --device cuda, torch's training on the GPU
(features.device = "cuda") as well, against the CPU reference of the same run.

    python benchmarks/features.py [--updates 300] [--obs 22 --act 6 --hidden 50] [--device cuda]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def random_buffer(obs_dim: int, act_dim: int, episodes: int = 100, length: int = 200):
    from evofeat.features import EpisodeBuffer

    rng = np.random.default_rng(0)
    buffer = EpisodeBuffer()
    for _ in range(episodes):
        buffer.add(rng.normal(size=(length + 1, obs_dim)), rng.uniform(-1, 1, (length, act_dim)))
    return buffer


def ms_per_update(
    kind: str, training: str, buffer, obs_dim: int, act_dim: int, hidden: int, updates: int, device: str = "cpu"
) -> tuple[float, int]:
    """Best of three timed runs of `updates` updates (after a warm-up), and samples per update."""
    from evofeat.config import FeaturesSection
    from evofeat.features import EXTRACTORS, ExtractorSettings

    settings = ExtractorSettings.of(FeaturesSection(hidden=hidden, training=training, device=device))
    synchronize = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    extractor = EXTRACTORS[kind](obs_dim, act_dim, settings, seed=0)
    extractor.set_standardization(np.random.default_rng(1).normal(size=(1000, obs_dim)))
    rng = np.random.default_rng(2)
    extractor.fit(buffer, epochs=1, max_updates=20, rng=rng)
    best = float("inf")
    for _ in range(3):
        synchronize()
        start = time.perf_counter()
        extractor.fit(buffer, epochs=10**6, max_updates=updates, rng=rng)
        synchronize()  # the GPU's queue drained: the updates are done, not only launched
        best = min(best, (time.perf_counter() - start) / updates)
    samples = settings.batch_size if kind != "AE-FM" else max(1, settings.batch_size // settings.sequence_steps) * settings.sequence_steps
    return best * 1e3, samples


def sequence_flops(obs: int, hidden: int, window: int, batch: int) -> float:
    """Multiply-adds × 2 of one StS update as the numpy version computes it (the decoder's input
    projected once, no recurrent product at a zero state), backward counted as twice forward."""
    gates = 4 * hidden
    forward = (
        batch * window * obs * gates  # encoder input projection
        + batch * (window - 1) * hidden * gates  # encoder recurrence
        + batch * hidden * gates  # decoder input projection, once
        + batch * (window - 1) * hidden * gates  # decoder recurrence
        + batch * window * hidden * obs  # output layer
    )
    return 2 * 3 * forward


def matmul_gflops(hidden: int, batch: int) -> float:
    """float32 matmul speed at an update's shapes, one thread."""
    a = np.random.default_rng(0).normal(size=(batch, hidden)).astype(np.float32)
    w = np.random.default_rng(1).normal(size=(hidden, 4 * hidden)).astype(np.float32)
    reps = 20000
    start = time.perf_counter()
    for _ in range(reps):
        a @ w
    return 2 * batch * hidden * 4 * hidden * reps / (time.perf_counter() - start) / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--obs", type=int, default=22, help="observation size (walker2d: 22)")
    parser.add_argument("--act", type=int, default=6)
    parser.add_argument("--hidden", type=int, default=50)
    parser.add_argument("--device", default="cpu", help="cuda: also torch's training on the GPU")
    args = parser.parse_args()
    if args.device != "cpu" and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: this machine has no CUDA device")
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)  # as a run's driver has them (features.threads = 1)
    threadpool_limits(limits=1, user_api="blas")
    buffer = random_buffer(args.obs, args.act)
    print(f"one thread, obs {args.obs}, act {args.act}, hidden {args.hidden}, {args.updates} updates per timing (best of 3)")
    print(f"  {'extractor':<9} {'training':<8} {'ms/update':>9} {'samples/s':>10} {'speed-up':>8}")
    for kind in ("AE", "AE-FM", "StS", "FStS"):
        reference, samples = ms_per_update(kind, "torch", buffer, args.obs, args.act, args.hidden, args.updates)
        print(f"  {kind:<9} {'torch':<8} {reference:9.3f} {samples / reference * 1e3:10,.0f}")
        if args.device != "cpu":
            gpu, _ = ms_per_update(kind, "torch", buffer, args.obs, args.act, args.hidden, args.updates, args.device)
            print(f"  {kind:<9} {args.device:<8} {gpu:9.3f} {samples / gpu * 1e3:10,.0f} {reference / gpu:8.2f}")
        if kind in ("StS", "FStS"):
            fast, _ = ms_per_update(kind, "numpy", buffer, args.obs, args.act, args.hidden, args.updates)
            print(f"  {kind:<9} {'numpy':<8} {fast:9.3f} {samples / fast * 1e3:10,.0f} {reference / fast:8.2f}")
    flops = sequence_flops(args.obs, args.hidden, 5, 50)
    rate = matmul_gflops(args.hidden, 50)
    print(f"StS/FStS FLOP floor: {flops / 1e6:.1f} MFLOP per update; at {rate:.1f} GFLOP/s (float32 matmul at these shapes) "
          f"{flops / rate / 1e6:.3f} ms")


if __name__ == "__main__":
    main()
