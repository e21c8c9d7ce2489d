"""Shared by the test modules (`from helpers import ...`; tests/ is on pytest's path): the tiny
config, running and comparing runs, and the console command as a user runs it."""

import csv
import importlib.util
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from evofeat.config import load_config
from evofeat.rundir.store import METRICS_COLUMNS, RunStore, run_name
from evofeat.training.trainer import Trainer

# the one tiny config: a walker2d run of a few generations with short episodes (seconds, not minutes)
TINY = {
    ("run", "steps"): 700,
    ("es", "sample_size"): 3,
    ("eval", "max_steps"): 40,
    ("eval", "post_episodes"): 2,
    ("policy", "normalize_fraction"): 0.5,
    ("parallel", "backend"): "serial",
}


# [features] for runs with an extractor that take seconds (tiny_config's keys)
FEATURES = {
    "features__random_episodes": 30,
    "features__pretrain_epochs": 3,
    "features__continual_epochs": 3,
    "features__replace_fraction": 0.05,
    "features__hidden": 16,
    "run__steps": 2000,
}
CLOCK_COLUMNS = ("wall_time", "feature_train_time")  # the metrics that measure time, not the run



def tiny(**changes):
    """The tiny config with changes given as section__key=value."""
    overrides = dict(TINY)
    overrides.update({tuple(k.split("__")): v for k, v in changes.items()})
    return load_config(None, overrides)


def tiny_settings(**extra):
    """The tiny config as the API's overrides ({"section.key": value}) for evofeat.train; its
    budget and backend are the call's."""
    return {".".join(key): value for key, value in TINY.items() if key[0] not in ("run", "parallel")} | extra


# the tiny config as command-line flags: TINY_SETS leaves budget and backend to the command
TINY_SETS = [
    arg
    for (section, key), value in TINY.items()
    if section not in ("run", "parallel")
    for arg in ("--set", f"{section}.{key}={value}")
]
TINY_ARGS = [*TINY_SETS, "--backend", "serial"]
COMMAND = [sys.executable, "-c", "from evofeat.cli import main; main()"]


def train(tmp_path, name, config, backend=None):
    store = RunStore.create(tmp_path / name, config.resolved())
    Trainer(config, store, backend).run()
    return store


def train_with_versions(tmp_path, name, config):
    """A run trained to its end, its Trainer, and the extractor version after each generation."""
    store = RunStore.create(tmp_path / name, config.resolved())
    trainer = Trainer(config, store)
    versions = []
    trainer.run(lambda row: versions.append(trainer.features.extractor.version))
    return store, trainer, versions


def stop_after(generations):
    """A generation callback that stops the run, as Ctrl-C would, once `generations` have run."""
    seen = []

    def callback(row):
        seen.append(row)
        if len(seen) == generations:
            raise KeyboardInterrupt

    return callback


def metrics_without_time(run):
    """A run's metrics.csv rows (from its RunStore or its folder) without the clock columns: what two
    runs that should agree must agree on exactly."""
    store = run if isinstance(run, RunStore) else RunStore(Path(run))
    return [{k: v for k, v in row.items() if k not in CLOCK_COLUMNS} for row in store.read_metrics()]


def metrics_text_without_time(store: RunStore) -> list[dict[str, str]]:
    """metrics.csv's rows as the text written, without the clock columns: a resumed run's file, whose
    kept rows were written again, must read as an uninterrupted run's, not only parse to the same floats."""
    with open(store.metrics_path, newline="") as fh:
        return [{k: v for k, v in row.items() if k not in CLOCK_COLUMNS} for row in csv.DictReader(fh)]


def user_env(**extra):
    """The environment of a user who typed `evofeat`: the venv's bin on PATH, so messages name the
    command so."""
    env = dict(os.environ, **extra)
    env["PATH"] = os.pathsep.join([os.path.dirname(sys.executable), env.get("PATH", "")])
    return env


def as_from_a_terminal() -> None:
    """Ctrl-C and hang-up as a terminal's command gets them. A suite started under `nohup` or as a
    shell's background job (`&`) passes its children SIGHUP or SIGINT ignored, and evofeat keeps
    an ignored signal ignored, as it should for a user's own `nohup evofeat train`."""
    for sig in (signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


def start(*args, cwd=None, env=None):
    """`evofeat ARGS` as a user starts it from a terminal, unbuffered so its output can be read as
    it comes; `env`: variables to add to the user's (COLUMNS too: 200 unless given)."""
    env = user_env(**{"COLUMNS": "200", "PYTHONUNBUFFERED": "1", **(env or {})})
    return subprocess.Popen(
        [*COMMAND, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd,
        preexec_fn=as_from_a_terminal,
    )


def evofeat(*args, cwd=None, env=None):
    """`evofeat ARGS` run to its end."""
    process = start(*args, cwd=cwd, env=env)
    out, err = process.communicate(timeout=300)
    return subprocess.CompletedProcess(process.args, process.returncode, out, err)


def assert_one_line_error(result, *fragments):
    assert result.returncode == 2, result.stderr + result.stdout
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    for fragment in fragments:
        assert fragment in lines[0]


def wait_for(predicate, timeout=120.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


FAKE_BUDGET = 1000


def fake_run(
    folder, condition, seed, final, budget=FAKE_BUDGET, generations=4, mse=0.5, reached=1.0, counts="all", wall_times=None,
    env="walker2d", settings=None, best=None,
):
    """A run directory that got to `reached` of its budget (of `counts` steps, run.budget_counts),
    its best fitness so far climbing linearly to `final` (or best(generation)); `wall_times`: each
    generation's wall_time (default 0); `settings`: more of them, {(section, key): value}."""
    settings = {("run", "condition"): condition, ("run", "seed"): seed, ("run", "steps"): budget, ("run", "env"): env,
                **(settings or {})}
    config = load_config(None, {**settings, ("run", "budget_counts"): counts})
    store = RunStore.create(folder / run_name(config), config)
    extractor = condition != "EtE"
    for g in range(1, generations + 1):
        steps = round(reached * budget * g / generations)
        row = {k: 0.0 for k in METRICS_COLUMNS}
        row.update(generation=g, steps=steps, best_post_fitness=final * g / generations if best is None else best(g))
        if wall_times is not None:
            row["wall_time"] = wall_times[g - 1]
        row.update({k: (mse * g if extractor else math.nan) for k in ("feature_mse_policy", "feature_mse_buffer")})
        row["feature_drift"] = (0.1 / g if condition.endswith("*") else 0.0) if extractor else math.nan
        store.append_metrics(row)
    return store


def load_script(path: Path):
    """A script that is not in a package (results/reproduction/*.py), as a module."""
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
