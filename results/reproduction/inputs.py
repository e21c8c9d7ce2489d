"""The input check of docs/reproduction.md: the racecar's EtE against StS* changes two things at
once, the extractor and what the policy's input treatment is (EtE's lidar normalised by running
statistics, evorobotpy2's; StS*'s features raw × 5, the authors'). A third group, StS* on EtE's
treatment, tells them apart: every pair of the groups that the folders hold, tested on final fitness.

    python results/reproduction/inputs.py results/reproduction/racecar results/reproduction/racecar-running

(refresh.py puts it into docs/reproduction.md.)
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np

from evofeat.analysis.claims import markdown_escaped
from evofeat.analysis.report import analyse
from evofeat.analysis.statistics import compare
from evofeat.config import Config

INPUTS = {"raw": "raw", "running": "running statistics", "buffer": "buffer statistics"}  # docs/design.md#policy-input


def treatment(config: Config) -> str:
    """What the run's policy sees of its input, in the words of the docs."""
    scale = config.policy.input_scale
    return INPUTS[config.policy.input] + (f" × {scale:g}" if scale != 1 else "")


def groups(*folders: Path) -> dict[str, np.ndarray]:
    """Each (condition, input treatment)'s final best fitnesses over the folders' finished runs, in
    the order found; the folders hold one environment between them."""
    finals: dict[str, list[float]] = {}
    envs = set()
    for folder in dict.fromkeys(folders):  # a folder named twice counts once
        for env in analyse(folder).envs:
            envs.add(env.env)
            for condition, runs in env.runs.items():
                for run in runs:
                    finals.setdefault(f"{markdown_escaped(condition)} ({treatment(run.config)})", []).append(run.best)
    if len(envs) != 1:
        found = ", ".join(sorted(envs))
        raise SystemExit(f"inputs.py: the folders hold runs of {len(envs)} environments ({found}); one is compared")
    return {name: np.array(values) for name, values in finals.items()}


def tables(*folders: Path) -> str:
    lines = ["| comparison | medians | U | p | Cliff's δ | runs |", "|---|---|---|---|---|---|"]
    for (a, finals_a), (b, finals_b) in itertools.combinations(groups(*folders).items(), 2):
        if len(finals_a) < 2 or len(finals_b) < 2:
            continue
        test = compare(finals_b, finals_a)  # the later group, StS* on EtE's treatment, against the earlier
        lines.append(
            f"| {b} vs {a} | {test.median_a:.4g} vs {test.median_b:.4g} | {test.u:g} | {test.p:.2g} "
            f"| {test.cliffs_delta:+.2f} | {test.n_a} vs {test.n_b} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(tables(*(Path(a) for a in sys.argv[1:])) if len(sys.argv) > 2 else "usage: inputs.py FOLDER FOLDER [FOLDER ...]")
