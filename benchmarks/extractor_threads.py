"""Milliseconds per minibatch update of each extractor with 1 and 2 torch threads, alternating in one
invocation (not a test: prints numbers, asserts nothing). Why features.threads defaults to 1.

    python benchmarks/extractor_threads.py --threads 1,2 --repeats 2
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from evofeat.config import Condition, FeaturesSection
from evofeat.training.feature_phase import FeatureLearning
from evofeat.training.preflight import set_threads

OBS, ACT, EPISODES, LENGTH, UPDATES = 22, 6, 200, 20, 200


def ms_per_update(kind: str, threads: int) -> float:
    rng = np.random.default_rng(0)
    settings = FeaturesSection(threads=threads)
    set_threads(settings)
    learning = FeatureLearning(Condition.parse(kind), settings, OBS, ACT, seed=1)
    for _ in range(EPISODES):
        learning.buffer.add(rng.normal(size=(LENGTH + 1, OBS)), rng.uniform(-1, 1, (LENGTH, ACT)))
    learning.extractor.set_standardization(learning.buffer.all_observations())
    started = time.perf_counter()
    updates = learning.extractor.fit(learning.buffer, 1, UPDATES, np.random.default_rng(1))
    return 1000 * (time.perf_counter() - started) / updates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", default="1,2")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    counts = [int(t) for t in args.threads.split(",")]
    for kind in ("AE", "AE-FM", "StS", "FStS"):
        times = {t: [] for t in counts}
        for _ in range(args.repeats):
            for t in counts:
                times[t].append(ms_per_update(kind, t))
        shown = "  ".join(f"{t} thread(s): {', '.join(f'{x:.2f}' for x in v)} ms" for t, v in times.items())
        print(f"{kind:6s} {shown}", flush=True)


if __name__ == "__main__":
    main()
