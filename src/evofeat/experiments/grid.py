"""Experiments (DESIGN §7), planned: a base run config and a grid env × condition × seed, each run in its own
directory under the experiment folder.

Starting an experiment again continues it: finished runs are skipped, unfinished ones resume from
their checkpoint (the Trainer does that), failed ones are tried again. A run that fails leaves its
traceback in RUN/error.txt and the others go on. Pre-training is shared through
EXPERIMENT/pretrained/ (features.cache.PretrainedCache).

An experiment file is a run config (the sections of a preset) with an optional table, which
`evofeat train` ignores:
    [experiment]
    conditions = ["EtE", "StS*"]     # default: [run] condition
    seeds = "1-10"                   # or [1, 2, 3]; default: [run] seed
    envs = ["walker2d"]              # default: [run] env
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from evofeat.config import (
    SAME_RUN_IGNORES,
    Condition,
    Config,
    build_config,
    changed_settings,
    load_config,
    read_toml,
    resolve_preset_path,
)
from evofeat.envs import resolve_env_id
from evofeat.errors import EvofeatError
from evofeat.rundir.runs import RunState, read_run
from evofeat.rundir.store import RunExists, RunStore, run_name
from evofeat.schema import SCHEMA
from evofeat.training.preflight import check_runnable

GRID_KEYS = ("conditions", "seeds", "envs")
SET_BY_GRID = ("env", "condition", "seed", "out")  # [run] keys the grid and --out decide
PRETRAINED_DIR = "pretrained"


@dataclass(frozen=True)
class Grid:
    envs: tuple[str, ...]
    conditions: tuple[str, ...]
    seeds: tuple[int, ...]

    def __len__(self) -> int:
        return len(self.envs) * len(self.conditions) * len(self.seeds)


# -- reading the grid ----------------------------------------------------------------------------


def _items(value: str | int | list[Any]) -> list[str]:
    """A TOML list, or a comma-separated string as given on the command line."""
    return [str(v).strip() for v in (value if isinstance(value, list) else str(value).split(","))]


def parse_seeds(value: str | int | list[Any]) -> tuple[int, ...]:
    """'1-5', '1,3,7-9', 4 or [1, 2] -> sorted distinct non-negative seeds."""
    seeds: set[int] = set()
    for part in _items(value):
        first, dash, last = part.partition("-")
        try:
            low = int(first)
            high = int(last) if dash else low
        except ValueError:
            low, high = -1, -1
        if low >= 0 and high < low:
            raise EvofeatError(f"bad seeds {str(value)!r}: the range {part} is reversed, write {high}-{low}")
        if low < 0:
            raise EvofeatError(
                f"bad seeds {str(value)!r}: use non-negative integers and ranges, e.g. 1-10 or 1,3,5-7"
            )
        seeds.update(range(low, high + 1))
    return tuple(sorted(seeds))


def parse_conditions(value: str | list[Any]) -> tuple[str, ...]:
    """'EtE,StS*' or a list -> the conditions in the order given, each checked."""
    names = []
    for name in _items(value):
        try:
            names.append(Condition.parse(name).name)
        except ValueError as err:
            raise EvofeatError(f"{err} (in the experiment)") from None
    return tuple(dict.fromkeys(names))


def parse_envs(value: str | list[Any]) -> tuple[str, ...]:
    names = _items(value)
    for name in names:
        try:
            resolve_env_id(name)
        except ValueError as err:
            raise EvofeatError(f"{err} (in the experiment's envs)") from None
    return tuple(dict.fromkeys(names))


def read_grid(source: str | os.PathLike[str] | Mapping[str, Any]) -> dict[str, Any]:
    """The [experiment] table of a preset, an experiment file or a config dict ({} if it has none)."""
    where = "the config" if isinstance(source, Mapping) else str(resolve_preset_path(source))
    data = source if isinstance(source, Mapping) else read_toml(resolve_preset_path(source))
    grid = data.get("experiment", {})
    if not isinstance(grid, dict):
        raise EvofeatError(f"{where}: experiment must be a table: [experiment] {', '.join(GRID_KEYS)}")
    unknown = sorted(set(grid) - set(GRID_KEYS))
    if unknown:
        raise EvofeatError(f"{where}: unknown key {unknown[0]!r} in [experiment]: use {', '.join(GRID_KEYS)}")
    return grid


def load_experiment(
    source: str | os.PathLike[str] | Mapping[str, Any],
    conditions: str | list[str] | None = None,
    seeds: str | list[int] | None = None,
    overrides: dict[tuple[str, str], Any] | None = None,
    sets: list[str] | None = None,
) -> tuple[Config, Grid]:
    """The base config (file < `overrides` < `sets`) and the grid (file < --conditions / --seeds)."""
    keys = [".".join(key) for key in overrides or {}] + [text.partition("=")[0].strip() for text in sets or []]
    for key in keys:
        if key in {f"run.{name}" for name in SET_BY_GRID}:
            raise EvofeatError(
                f"{key} cannot be set for an experiment: the grid decides it (use --conditions, --seeds, "
                "[experiment] envs and --out)"
            )
    grid = read_grid(source)
    envs = parse_envs(grid["envs"]) if "envs" in grid else ()
    # every run's env is the grid's, so the base is validated on one of them: a setting of the
    # grid's envs alone (env.reward on MuJoCo tasks) must not be checked against the default env
    first_env = {("run", "env"): envs[0]} if envs else {}
    base = load_config(source, {**first_env, **(overrides or {})}, sets)
    return base, Grid(
        envs=envs or (base.run.env,),
        conditions=parse_conditions(conditions if conditions is not None else grid.get("conditions", [base.run.condition])),
        seeds=parse_seeds(seeds if seeds is not None else grid.get("seeds", [base.run.seed])),
    )


def run_configs(base: Config, grid: Grid, out: Path) -> list[Config]:
    """One resolved config per run of the grid, all validated before anything is written."""
    configs = []
    for env in grid.envs:
        for condition in grid.conditions:
            for seed in grid.seeds:
                data = base.model_dump()
                data["run"].update(env=env, condition=condition, seed=seed, out=str(out))
                configs.append(build_config(data, unversioned=SCHEMA).resolved())
    return configs


@dataclass(frozen=True)
class Plan:
    """The runs of one invocation: their configs (with this invocation's [parallel]) and stores."""

    out: Path
    grid: Grid
    configs: list[Config]
    stores: list[RunStore]
    raised: list[str]  # the existing runs whose budget this invocation raised: they go on from where they ended

    def states(self) -> list[RunState]:
        return [read_run(store.path) for store in self.stores]


def plan_experiment(
    path: str | os.PathLike[str] | Mapping[str, Any],
    out: str | os.PathLike[str],
    conditions: str | list[str] | None = None,
    seeds: str | list[int] | None = None,
    overrides: dict[tuple[str, str], Any] | None = None,
    sets: list[str] | None = None,
) -> Plan:
    """Validate every run's config, then create the run directories that do not exist yet (so
    `status` lists every planned run) and check that existing ones were made with the same settings.
    A larger budget than an existing run's raises it, so that a grid can be extended."""
    out = Path(out)
    base, grid = load_experiment(path, conditions, seeds, overrides, sets)
    configs = run_configs(base, grid, out)
    for config in {(c.run.env, c.condition.uses_extractor): c for c in configs}.values():
        check_runnable(config)
    dirs = [out / run_name(config) for config in configs]
    raised = []
    for config, run_dir in zip(configs, dirs):
        if (run_dir / "config.toml").is_file():
            made = RunStore.open(run_dir).load_config()
            changed = changed_settings(made, config, SAME_RUN_IGNORES)
            if changed:
                raise EvofeatError(
                    f"{run_dir} was started with other settings ({'; '.join(changed)}): "
                    "use another --out or the same settings"
                )
            if made.run.steps > config.run.steps:
                raise EvofeatError(
                    f"{run_dir} has a budget of {made.run.steps:,} steps, above the {config.run.steps:,} asked now "
                    f"(a run cannot be shortened): use another --out or --set run.steps={made.run.steps}"
                )
            if made.run.steps < config.run.steps:
                raised.append((run_dir, config.run.steps))
    for run_dir, steps in raised:  # only once every existing run has been checked
        RunStore.open(run_dir).raise_budget(steps)
    return Plan(out, grid, configs, [_created(d, c) for c, d in zip(configs, dirs)], [d.name for d, _ in raised])


def _created(run_dir: Path, config: Config) -> RunStore:
    """The run's store, created unless it exists (or another experiment process creates it first,
    which is as good)."""
    try:
        return RunStore.create(run_dir, config)
    except RunExists:
        return RunStore.open(run_dir)
