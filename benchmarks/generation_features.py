"""A * generation's extractor work on a full buffer, by extractor (not a test: prints numbers).

Each generation of a * run measures the extractor's error on 2,048 of the buffer's samples
(feature_mse_buffer) and trains it for `features.continual_max_updates` minibatches (the authors'
10). Both once built every sample of the buffer first; this times the two on a buffer of
`--episodes` random episodes of `--length` steps, for each extractor, best of `--rounds`, and with
`--trees` for several checkouts' src in turn (PYTHONPATH), so that a before/after pair is measured
in one invocation:

    python benchmarks/generation_features.py --trees /tmp/base/src,src
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

KINDS = ("AE", "AE-FM", "StS", "FStS")


def measure(args: argparse.Namespace) -> dict[str, dict[str, float]]:
    """In this process (the tree on sys.path): ms of the error and of the capped training."""
    import numpy as np
    import torch

    from evofeat.config import FeaturesSection
    from evofeat.features import EXTRACTORS, EpisodeBuffer, ExtractorSettings

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    buffer = EpisodeBuffer()
    for _ in range(args.episodes):
        buffer.add(rng.normal(size=(args.length + 1, 22)), rng.uniform(-1, 1, (args.length, 6)))
    out = {}
    for kind in KINDS:
        ex = EXTRACTORS[kind](22, 6, ExtractorSettings.of(FeaturesSection(training="numpy-aefm")), seed=0)
        ex.set_standardization(buffer.all_observations())
        best = {"mse buffer": float("inf"), "training": float("inf")}
        for _ in range(args.rounds):
            begin = time.perf_counter()
            ex.mse(buffer, 2048, np.random.default_rng(1))
            middle = time.perf_counter()
            ex.fit(buffer, 10, args.updates, np.random.default_rng(2))
            end = time.perf_counter()
            best = {"mse buffer": min(best["mse buffer"], middle - begin), "training": min(best["training"], end - middle)}
        out[kind] = {k: 1000 * v for k, v in best.items()}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--length", type=int, default=18, help="steps per episode (Walker2D's random ones: 15-20)")
    parser.add_argument("--updates", type=int, default=10, help="the generation's minibatch updates")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--trees", default="", help="comma-separated src folders, measured in turn")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child or not args.trees:
        print(json.dumps(measure(args)))
        return
    trees = args.trees.split(",")
    results: dict[str, dict] = {}
    for tree in trees * 2:  # two turns each, the best kept
        env = dict(os.environ, PYTHONPATH=os.path.abspath(tree), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        done = subprocess.run([sys.executable, __file__, "--child", *sys.argv[1:]], env=env, capture_output=True, text=True, check=True)
        got = json.loads(done.stdout.splitlines()[-1])
        kept = results.setdefault(tree, got)
        for kind in got:
            for part, ms in got[kind].items():
                kept[kind][part] = min(kept[kind][part], ms)
    print("| extractor | part | " + " | ".join(f"ms ({t})" for t in trees) + " | ratio |")
    print("|---|---|" + "---|" * (len(trees) + 1))
    for kind in KINDS:
        for part in ("mse buffer", "training"):
            values = [results[t][kind][part] for t in trees]
            print(f"| {kind} | {part} | " + " | ".join(f"{v:.1f}" for v in values) + f" | {values[-1] / values[0]:.2f} |")


if __name__ == "__main__":
    main()
