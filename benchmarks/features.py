"""Extractor training speed (not a test: prints numbers, asserts nothing): ms per minibatch update
and training samples per second for AE, AE-FM, StS and FStS, with torch autograd and Adam (the
reference, features.training = "torch") and with the numpy updates where evofeat has them
(features.training = "numpy" for StS and FStS, "numpy-aefm" for AE-FM, and where numba is
installed "numba" for StS and FStS, "numba-aefm" for AE-FM), in one run on one thread (torch's and
numpy's BLAS), with the FLOP floor of an update at this machine's measured matmul speed. The variants of an extractor take turns, best of --rounds, so that a busy machine slows
them alike. With --before CHECKOUT, that checkout's StS/FStS numpy update (its
features/sequence_update.py) takes its turn too: before and after in the same run. With --device
cuda, torch's training on the GPU (features.device = "cuda") as well, against the CPU reference of
the same run.

    python benchmarks/features.py [--updates 300] [--rounds 5] [--obs 22 --act 6 --hidden 50]
                                  [--before /tmp/base] [--device cuda]
"""

from __future__ import annotations

import argparse
import importlib.util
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


def timed_variants(
    kind: str, variants: dict[str, tuple[str, str]], buffer, obs_dim: int, act_dim: int, hidden: int, updates: int,
    rounds: int, before=None,
) -> tuple[dict[str, float], int]:
    """ms per update of each variant (label: (features.training, device); training "before": the
    numpy update of module `before`), taking turns, best of `rounds` after a warm-up; and the
    samples per update."""
    from evofeat.config import FeaturesSection
    from evofeat.features import EXTRACTORS, ExtractorSettings
    from evofeat.features import extractors as extractors_module

    runs = {}
    for label, (training, device) in variants.items():
        settings = ExtractorSettings.of(
            FeaturesSection(hidden=hidden, training="numpy" if training == "before" else training, device=device)
        )
        extractor = EXTRACTORS[kind](obs_dim, act_dim, settings, seed=0)
        extractor.set_standardization(np.random.default_rng(1).normal(size=(1000, obs_dim)))
        runs[label] = (extractor, np.random.default_rng(2), training == "before", device.startswith("cuda"))
    best = dict.fromkeys(variants, float("inf"))
    current = extractors_module.SequenceUpdate
    for round_ in range(rounds + 1):
        for label, (extractor, rng, is_before, cuda) in runs.items():
            extractors_module.SequenceUpdate = before.SequenceUpdate if is_before else current
            try:
                if cuda:
                    torch.cuda.synchronize()
                start = time.perf_counter()
                extractor.fit(buffer, epochs=10**6, max_updates=updates if round_ else 20, rng=rng)
                if cuda:
                    torch.cuda.synchronize()  # the GPU's queue drained: the updates are done, not only launched
            finally:
                extractors_module.SequenceUpdate = current
            if round_:  # round 0 warms up
                best[label] = min(best[label], (time.perf_counter() - start) / updates * 1e3)
    settings = runs[next(iter(runs))][0].settings
    samples = settings.batch_size if kind != "AE-FM" else max(1, settings.batch_size // settings.sequence_steps) * settings.sequence_steps
    return best, samples


def load_before(checkout: str):
    """Another checkout's features/sequence_update.py as a module of its own (it imports the
    models of this one, which it shares)."""
    import importlib.util
    from pathlib import Path

    path = Path(checkout) / "src/evofeat/features/sequence_update.py"
    spec = importlib.util.spec_from_file_location("before_sequence_update", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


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


def sequence_fixed_ms(obs: int, hidden: int, window: int, batch: int) -> tuple[float, float]:
    """What a StS/FStS numpy update that keeps its bits cannot leave out, timed at its shapes: its
    gemms (each one as it is: merging gemms changes the sums' order) and its exp and tanh (one
    exp over the gates and a tanh over g and over c per LSTM step). Returns ms (gemms, exp+tanh)."""
    rng = np.random.default_rng(0)
    f = lambda *shape: rng.normal(size=shape).astype(np.float32)
    rows, gates, recurrent = batch * window, 4 * hidden, window - 1
    shapes = (
        [(rows, obs, gates), (batch, hidden, gates), (rows, hidden, obs), (obs, rows, hidden), (rows, obs, hidden)]
        + [(batch, hidden, gates)] * (2 * recurrent)  # forward recurrences
        + [(gates, batch, hidden), (batch, gates, hidden)] * (2 * recurrent)  # dW_hh and dh per step
        + [(batch, gates, hidden), (gates, rows, obs), (gates, batch, hidden)]
    )
    pairs = [(f(m, k), f(k, n)) for m, k, n in shapes]
    gate_values, cell = f(batch, gates), f(batch, hidden)
    out_gates, out_cell = np.empty_like(gate_values), np.empty_like(cell)

    def transcendentals() -> None:
        for _ in range(2 * window):
            np.exp(gate_values, out=out_gates)
            np.tanh(gate_values[:, 2 * hidden : 3 * hidden], out=out_gates[:, 2 * hidden : 3 * hidden])
            np.tanh(cell, out=out_cell)

    def best(work) -> float:
        fastest = float("inf")
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(100):
                work()
            fastest = min(fastest, (time.perf_counter() - start) / 100)
        return fastest * 1e3

    return best(lambda: [a @ b for a, b in pairs]), best(transcendentals)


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
    parser.add_argument("--rounds", type=int, default=5, help="timings of each variant, taking turns; the best counts")
    parser.add_argument("--before", help="a checkout whose StS/FStS numpy update is timed in the same run")
    parser.add_argument("--device", default="cpu", help="cuda: also torch's training on the GPU")
    args = parser.parse_args()
    if args.device != "cpu" and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: this machine has no CUDA device")
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)  # as a run's driver has them (features.threads = 1)
    threadpool_limits(limits=1, user_api="blas")
    buffer = random_buffer(args.obs, args.act)
    before = load_before(args.before) if args.before else None
    print(f"one thread, obs {args.obs}, act {args.act}, hidden {args.hidden}, {args.updates} updates per timing "
          f"(best of {args.rounds}, variants taking turns)")
    print(f"  {'extractor':<9} {'training':<12} {'ms/update':>9} {'samples/s':>10} {'speed-up':>8}")
    numpy_value = {"AE-FM": "numpy-aefm", "StS": "numpy", "FStS": "numpy"}
    for kind in ("AE", "AE-FM", "StS", "FStS"):
        variants = {"torch": ("torch", "cpu")}
        if args.device != "cpu":
            variants[args.device] = ("torch", args.device)
        if before is not None and kind in ("StS", "FStS"):
            variants["numpy before"] = ("before", "cpu")
        if kind in numpy_value:
            variants[numpy_value[kind]] = (numpy_value[kind], "cpu")
        if kind in numpy_value and importlib.util.find_spec("numba") is not None:
            compiled = "numba-aefm" if kind == "AE-FM" else "numba"  # "numba" compiles AE-FM as numba-aefm
            variants[compiled] = (compiled, "cpu")
        times, samples = timed_variants(
            kind, variants, buffer, args.obs, args.act, args.hidden, args.updates, args.rounds, before
        )
        for label, ms in times.items():
            speed_up = f"{times['torch'] / ms:8.2f}" if label != "torch" else ""
            print(f"  {kind:<9} {label:<12} {ms:9.3f} {samples / ms * 1e3:10,.0f} {speed_up}")
    flops = sequence_flops(args.obs, args.hidden, 5, 50)
    rate = matmul_gflops(args.hidden, 50)
    print(f"StS/FStS FLOP floor: {flops / 1e6:.1f} MFLOP per update; at {rate:.1f} GFLOP/s (float32 matmul at these shapes) "
          f"{flops / rate / 1e6:.3f} ms")
    gemms, transcendentals = sequence_fixed_ms(args.obs, args.hidden, 5, 50)
    print(f"StS/FStS work a bit-identical update keeps: its gemms {gemms:.3f} ms, its exp and tanh {transcendentals:.3f} ms")


if __name__ == "__main__":
    main()
