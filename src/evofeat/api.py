"""evofeat from Python: train, resume and load runs, run experiments and write their reports.

The command line is a thin layer over these functions, so a run started from a notebook is the
same run, with the same folder and numbers, as one started from a shell. Settings are given as a
config (a TOML path, a shipped preset's name, or a dict of its tables), keywords for the common
run keys, and `overrides` with "section.key" names, as `--set` takes them.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Union

from rich.console import Console

from evofeat import messages
from evofeat.agent import Agent
from evofeat.config import SAME_RUN_IGNORES, Config, changed_settings, did_you_mean, load_config, setting_key
from evofeat.console.progress import ExperimentProgress, TrainingProgress, run_header
from evofeat.errors import EvofeatError
from evofeat.messages import command, count
from evofeat.processes import StdoutGuard
from evofeat.rollout.pool import WorkersUnavailable
from evofeat.rundir.records import record
from evofeat.rundir.runs import RunState, read_run, read_runs
from evofeat.rundir.store import METRICS_COLUMNS, RunExists, RunStore, WriteFailed, run_name

if TYPE_CHECKING:  # torch, the trainer and pandas are imported where used: `evofeat --help` answers at once
    import pandas

    from evofeat.features.cache import PretrainedCache
    from evofeat.training.trainer import Trainer

ConfigSource = Union[str, os.PathLike, Mapping[str, Any], None]
ExistOk = Literal[False, "resume", "restart"]
# what a run may differ in from the call that continues it with exist_ok="resume"
Progress = Union[bool, Console]  # True: print progress to stdout; a Console: print there
# callback(run, row) after every generation (row: its metrics.csv row); False stops the run there
Callback = Callable[["Run", dict[str, Any]], Any]
COUNT_COLUMNS = ("generation", "steps", "steps_es", "steps_post", "steps_features")  # integers in metrics.csv
# keyword -> setting, for the keys a user changes most
RUN_KEYS = {
    "env": ("run", "env"),
    "condition": ("run", "condition"),
    "seed": ("run", "seed"),
    "steps": ("run", "steps"),
    "workers": ("parallel", "workers"),
    "backend": ("parallel", "backend"),
    "ray_address": ("parallel", "ray_address"),
}


class Run:
    """A run directory: its settings, its metrics so far and its best agent."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self._store = RunStore.open(path)
        self.path = self._store.path

    def __repr__(self) -> str:
        state = self.state
        return f"Run({str(self.path)!r}, {state.status}, {state.steps:,}/{state.config.run.steps:,} steps)"

    @property
    def config(self) -> Config:
        """The resolved settings the run trains with (its config.toml)."""
        return self._store.load_config()

    @property
    def state(self) -> RunState:
        return read_run(self.path)

    @property
    def status(self) -> str:
        """finished, running (another process trains it), failed, unfinished or not started."""
        return self.state.status

    @property
    def finished(self) -> bool:
        return self.state.finished

    @property
    def metrics(self) -> pandas.DataFrame:
        """metrics.csv as a DataFrame, one row per generation."""
        import pandas

        frame = pandas.DataFrame(self._store.read_metrics(), columns=list(METRICS_COLUMNS))
        return frame.astype({name: "int64" for name in COUNT_COLUMNS})

    def best_agent(self) -> Agent:
        """The agent with the best post-evaluated fitness so far, set up to play the run's episodes
        (its episode length, action noise and environment options)."""
        from evofeat.training.preflight import evaluator_spec

        agent = Agent.from_arrays(self._store.load_best())
        agent.spec = evaluator_spec(self.config)
        return agent


def load_run(path: str | os.PathLike[str]) -> Run:
    """The run in `path` (a folder with a config.toml)."""
    return Run(path)


def settings(overrides: Mapping[str, Any] | None = None, **run_keys: Any) -> dict[tuple[str, str], Any]:
    """Keywords and "section.key" overrides as load_config's changes; overrides come last."""
    unknown = sorted(set(run_keys) - set(RUN_KEYS))
    if unknown:
        raise EvofeatError(
            f"unknown keyword {unknown[0]!r}{did_you_mean(unknown[0], RUN_KEYS)}: use {', '.join(RUN_KEYS)} "
            "or overrides={'section.key': value}"
        )
    changes = {RUN_KEYS[key]: _plain(value) for key, value in run_keys.items() if value is not None}
    for key, value in (overrides or {}).items():
        changes[setting_key(key, "overrides")] = _plain(value)
    return changes


def _plain(value: Any) -> Any:
    """A numpy number as the Python number it holds (`for seed in np.arange(3)`): the settings are
    validated strictly, and a numpy integer is not an int."""
    return value.item() if hasattr(value, "item") and hasattr(value, "dtype") and value.ndim == 0 else value


def consoles(progress: Progress) -> tuple[Console, Console]:
    """Where progress and messages go, and where stop messages go."""
    if isinstance(progress, Console):
        return progress, Console(stderr=True, soft_wrap=True, quiet=progress.quiet)
    return Console(file=StdoutGuard(), soft_wrap=True, quiet=not progress), Console(stderr=True, soft_wrap=True, quiet=not progress)


def train(
    config: ConfigSource = None,
    *,
    out: str | os.PathLike[str] | None = None,
    overrides: Mapping[str, Any] | None = None,
    progress: Progress = True,
    pretrained: str | os.PathLike[str] | None = None,
    callback: Callback | None = None,
    exist_ok: ExistOk = False,
    **run_keys: Any,
) -> Run:
    """Train one run (env × condition × seed) into OUT/ENV-CONDITION-sSEED and return it.

    `config`: a TOML path, a shipped preset ("quick/walker2d") or a dict of tables; `out`: the
    parent folder (default: the config's run.out, "runs"); `run_keys`: env, condition, seed, steps,
    workers, backend, ray_address; `overrides`: {"section.key": value}, applied last;
    `pretrained`: a folder of pre-trained extractors to reuse or fill; `callback(run, row)`: called
    after every generation with its metrics row, and returning False stops the run there with a
    checkpoint (`resume` continues it). Ctrl-C keeps the last checkpoint (continue with `resume`)
    and raises KeyboardInterrupt.

    A run folder that exists is refused (RunExists), unless `exist_ok` is "resume": continue it
    (refused if it was made with other settings; a larger `steps` raises its budget), so a
    notebook cell run again goes on where it stopped; or "restart": train it again from zero with
    these settings, replacing what it recorded.
    """
    if exist_ok not in (False, "resume", "restart"):
        raise EvofeatError(f"exist_ok must be False, 'resume' or 'restart', got {exist_ok!r}")
    changes = settings(overrides, **run_keys)
    if out is not None:
        changes = {("run", "out"): str(out), **changes}
    resolved = load_config(config, changes).resolved()
    path = Path(resolved.run.out) / run_name(resolved)
    where = consoles(progress)
    where[0].print(run_header(resolved, path, where[0].width), highlight=False)  # before torch and the environment
    store: RunStore | None = None
    trainer: Trainer | None = None
    with stop_said(where[1], lambda: going_on(store, trainer)):
        from evofeat.features.cache import PretrainedCache
        from evofeat.training.preflight import check_runnable
        from evofeat.training.trainer import Trainer

        check_runnable(resolved)
        made = _created(path, resolved, exist_ok)
        if made is not None:
            store, restart = made
            cache = PretrainedCache(Path(pretrained)) if pretrained is not None else None
            with store.lock():
                if restart:
                    store.save_config(resolved)
                    store.clear()
                record(store.path, "train")
                trainer = Trainer(resolved, store, cache=cache)
                train_with_progress(trainer, store, where, cache, callback)
    return Run(path) if made is not None else _resume_as_called(path, resolved, progress)


def _created(path: Path, config: Config, exist_ok: ExistOk) -> tuple[RunStore, bool] | None:
    """The run directory train writes, and whether it restarts one that exists; None where it
    exists and exist_ok is "resume"."""
    try:
        return RunStore.create(path, config), False
    except RunExists as exists:
        if not exist_ok or exists.held_by is not None:
            raise
        return None if exist_ok == "resume" else (RunStore.open(path), True)


def _resume_as_called(path: Path, config: Config, progress: Progress) -> Run:
    """train(exist_ok="resume") on a run that exists: the run, continued, if it is the one asked for."""
    made = RunStore.open(path).load_config()
    changed = changed_settings(made, config, SAME_RUN_IGNORES)
    if changed:
        raise EvofeatError(
            f"{path} was trained with other settings ({'; '.join(changed)}): use them, exist_ok='restart' "
            f"to train it again from zero with these, or {messages.new_run()}"
        )
    p = config.parallel
    steps = config.run.steps if config.run.steps > made.run.steps else None
    return _resume(
        path, steps, progress=progress, workers=p.workers, backend=p.backend, ray_address=p.ray_address, callback=None,
        restart=False, header=False,
    )


def resume(
    path: str | os.PathLike[str],
    steps: int | None = None,
    *,
    progress: Progress = True,
    workers: int | None = None,
    backend: str | None = None,
    ray_address: str | None = None,
    callback: Callback | None = None,
    restart: bool = False,
) -> Run:
    """Continue a stopped run from its last checkpoint (the numbers are those of a run that never
    stopped); `steps` raises its budget, `callback` is train's. A run stopped before its first
    checkpoint starts again. A run whose metrics.csv has generations but whose checkpoint is
    missing is refused (starting again would write over them), unless `restart`: then it trains
    again from zero, replacing its metrics, best agent and checkpoint."""
    return _resume(
        path, steps, progress=progress, workers=workers, backend=backend, ray_address=ray_address, callback=callback,
        restart=restart, header=True,
    )


def _resume(
    path: str | os.PathLike[str], steps: int | None, *, progress: Progress, workers: int | None, backend: str | None,
    ray_address: str | None, callback: Callback | None, restart: bool, header: bool,
) -> Run:
    """resume; `header` False where train(exist_ok="resume") has printed the run's first line."""
    store = RunStore.open(path)
    out, err = consoles(progress)
    trainer: Trainer | None = None
    with store.lock(), stop_said(err, lambda: going_on(store, trainer)):
        if restart:
            store.clear()
        recorded = store.load_config()
        data = recorded.model_dump()
        for (section, key), value in settings(workers=workers, backend=backend, ray_address=ray_address).items():
            data[section][key] = value
        if steps is not None:
            data["run"]["steps"] = steps
        config = load_config(data)
        if header:
            out.print(run_header(config, store.path, out.width), highlight=False)  # before torch and the environment

        from evofeat.training.trainer import Trainer

        trainer = Trainer(config, store)  # refuses a checkpoint made under other settings
        if steps is not None and steps < trainer.steps:
            raise EvofeatError(
                f"a budget of {steps:,} steps is below the {trainer.steps:,} that {store.path} has done: "
                "give a larger one (a run cannot be shortened)"
            )
        if config.run.steps != recorded.run.steps:
            store.raise_budget(config.run.steps)
        if trainer.tally.stopped_early:
            out.print(f"{store.path} already finished, stopped early after generation {trainer.es.generation}: "
                      f"{trainer.tally.early_stop['reason']} (raise steps to go on)", highlight=False)
        elif trainer.finished:
            out.print(f"{store.path} already finished: {trainer.steps:,} of {config.run.steps:,} steps (raise steps to go on)", highlight=False)
        else:
            record(store.path, "resume")
            train_with_progress(trainer, store, (out, err), callback=callback)
    return Run(store.path)


def train_with_progress(
    trainer: Trainer,
    store: RunStore,
    where: tuple[Console, Console],
    cache: PretrainedCache | None = None,
    callback: Callback | None = None,
) -> None:
    """Run to the budget with a progress line (after the caller's run_header). On
    WorkersUnavailable the last checkpoint stays, a line says how to go on, and it is raised again
    (a stop is the caller's stop_said). At the end, lines say what to run next."""
    from evofeat.training.budget import budget_notes, update_cap
    from evofeat.training.pretraining import pretraining_key

    console, err_console = where
    c = trainer.config
    if trainer.steps == 0:
        for note in budget_notes(c):
            console.print(note, highlight=False)
    if trainer.features_ready and trainer.es.generation > 0:
        console.print(
            f"going on from generation {trainer.es.generation}: {trainer.steps:,} of {c.run.steps:,} steps done, "
            f"best post-evaluated fitness {trainer.tally.best_post_fitness:.2f}",
            highlight=False,
        )
    cached = cache.path(pretraining_key(c)[0]) if cache is not None else None
    if not trainer.features_ready and cached is not None and cached.is_file():
        console.print(f"{c.run.condition}: reusing the random-action dataset and pre-training in {cached.parent}", highlight=False)
    elif not trainer.features_ready:
        f = c.features
        done = trainer.pretrained_epochs
        if done is None:
            doing = f"collecting {f.random_episodes:,} random-action episodes, then pre-training for {count(f.pretrain_epochs, 'epoch')}"
        else:
            doing = f"pre-training from epoch {done} of {f.pretrain_epochs}, on the random-action episodes of the checkpoint"
        console.print(f"{c.run.condition}: {doing}{update_cap(f)}", highlight=False)
    run = Run(store.path)
    try:
        with TrainingProgress(console, c.run.steps, trainer.steps) as progress:

            def generation_done(row: dict[str, Any]) -> Any:
                progress(row)
                return callback(run, row) if callback is not None else None

            trainer.run(generation_done, progress.phase)
    except WorkersUnavailable as err:
        err_console.print(
            f"error: {err}; the checkpoint of generation {store.checkpoint_generation()} stays: continue with "
            f"{messages.resume(store.path)} once workers can run (--ray-address local for a Ray on this machine)",
            highlight=False, markup=False,
        )
        raise
    except WriteFailed as err:  # the files before it are whole: say so, and how to go on
        err.args = (f"{err}; the run stopped {going_on(store, trainer)} once there is space",)
        raise
    if not trainer.finished:  # the callback said stop
        console.print(
            f"stopped by the callback after generation {trainer.es.generation}, checkpointed: "
            f"{messages.resume(store.path)} continues it",
            highlight=False,
        )
        return
    if trainer.tally.stopped_early:
        console.print(f"stopped early after generation {trainer.es.generation}: {trainer.tally.early_stop['reason']}", highlight=False)
    console.print(
        f"done: {count(trainer.es.generation, 'generation')}, {trainer.steps:,} steps, "
        f"best post-evaluated fitness {trainer.tally.best_post_fitness:.2f}",
        highlight=False,
    )
    console.print(f"run directory: {store.path}  (metrics.csv, best.npz, checkpoint/)", highlight=False)
    reported = report_folder(store.path)
    console.print(
        f"next: `{command('eval', store.path)}` (fresh episodes), "
        f"`{command('replay', store.path, '--out', store.path / 'replay.gif')}` (an animation), "
        f"`{command('report', reported)}` "
        + (f"(figures of the runs in {reported})" if reported != store.path else "(figures of this run)"),
        highlight=False,
    )


def report_folder(run_dir: Path) -> Path:
    """What the closing line's `report` names: the run's folder with the runs beside it, where
    `report` takes them together, else the run alone (a folder that also holds runs of other
    budgets or settings is refused, and a hint must work)."""
    from evofeat.analysis.report import refuse_mixed

    try:
        refuse_mixed(run_dir.parent, read_runs(run_dir.parent))
    except EvofeatError:
        return run_dir
    return run_dir.parent


@contextmanager
def stop_said(err_console: Console, standing: Callable[[], str]) -> Iterator[None]:
    """A stop (Ctrl-C, SIGTERM, SIGHUP, a closed stdout) prints one line, why and `standing()`
    (where the run stands then, and how to go on), and is raised again: from the first line on,
    also while torch loads and the trainer is built, when the folder may hold no checkpoint yet."""
    try:
        yield
    except KeyboardInterrupt as stop:
        err_console.print(messages.stopped(stop, standing()), highlight=False, markup=False)
        raise


def going_on(store: RunStore | None, trainer: Trainer | None) -> str:
    """Where a stopped run stands and the call that continues it, for the line a stop prints;
    `store` is None before the run directory is made, `trainer` before it is built."""
    if store is None:
        return "before its run directory was made; nothing was written"
    if not store.has_checkpoint():
        return f"before the first checkpoint; start it again from the beginning with {messages.resume(store.path)}"
    if trainer is None:
        return f"with the checkpoint of generation {store.checkpoint_generation()}; continue with {messages.resume(store.path)}"
    if not trainer.features_ready:
        return f"during pre-training; its random dataset and last whole epoch are checkpointed: go on with {messages.resume(store.path)}"
    return f"after generation {store.checkpoint_generation()}; continue with {messages.resume(store.path)}"


def experiment(
    config: ConfigSource,
    *,
    out: str | os.PathLike[str],
    conditions: str | Iterable[str] | None = None,
    seeds: str | Iterable[int] | None = None,
    overrides: Mapping[str, Any] | None = None,
    parallel_runs: int = 1,
    workers_per_run: int | None = None,
    progress: Progress = True,
    workers: int | None = None,
    backend: str | None = None,
    ray_address: str | None = None,
) -> list[Run]:
    """Train every env × condition × seed of a grid into `out`, one folder per run; called again,
    it skips finished runs and resumes the others. `config` may carry an [experiment] table
    (conditions, seeds, envs); `conditions` ("EtE,StS*" or a list) and `seeds` ("1-5" or a list)
    replace it. A budget above an existing run's raises its budget: it goes on from where it ended.
    `parallel_runs` runs train at once with `workers_per_run` workers each. Failed runs
    leave RUN/error.txt and the others go on: check each Run's status."""
    from evofeat.experiments.grid import plan_experiment
    from evofeat.experiments.local import run_at_once, run_experiment
    from evofeat.training.budget import budget_notes

    workers = run_workers(parallel_runs, workers_per_run, workers)
    console, _ = consoles(progress)
    plan = plan_experiment(
        config, out, _listed(conditions), _listed(seeds),
        settings(overrides, workers=workers, backend=backend, ray_address=ray_address),
    )
    grid = plan.grid
    console.print(
        f"experiment {out}: {count(len(grid.envs), 'env')} × {count(len(grid.conditions), 'condition')} × "
        f"{count(len(grid.seeds), 'seed')} = {count(len(grid), 'run')}  ({', '.join(grid.conditions)}; seeds {', '.join(map(str, grid.seeds))})"
        + (f"; {parallel_runs} at once with {count(workers, 'worker')} each" if parallel_runs > 1 else ""),
        highlight=False,
    )
    if plan.raised:
        console.print(
            f"raised the budget to {plan.configs[0].run.steps:,} steps, going on from where they ended: {', '.join(plan.raised)}",
            highlight=False,
        )
    for config in {(c.run.env, c.run.condition): c for c in plan.configs}.values():
        for note in budget_notes(config):
            console.print(f"{config.run.env} {config.run.condition}: {note}", highlight=False)
    on_cluster = plan.configs[0].parallel.backend == "ray" and plan.configs[0].parallel.ray_address not in (None, "local")
    with ExperimentProgress(console, plan.states()) as shown:
        if parallel_runs > 1 and on_cluster:
            from evofeat.experiments.ray_cluster import run_on_ray

            states = run_on_ray(plan, parallel_runs, shown)
        elif parallel_runs > 1:
            states = run_at_once(plan, parallel_runs, shown)
        else:
            states = run_experiment(plan, shown)
    running = [r for r in states if r.status == "running"]
    console.print(f"{sum(r.finished for r in states)} of {len(states)} runs finished; `{command('report', out)}` makes the figures", highlight=False)
    if running:
        console.print(f"{count(len(running), 'run')} left to the other processes training them: {', '.join(r.path.name for r in running)}", highlight=False)
    return [Run(state.path) for state in states]


def run_workers(parallel_runs: int, workers_per_run: int | None, workers: int | None) -> int | None:
    """Each run's workers: `workers_per_run`, else `workers`, else the cores shared among the runs
    at once (None: the config's own, for one run at a time)."""
    if parallel_runs < 1:
        raise EvofeatError(f"parallel_runs must be at least 1, got {parallel_runs}")
    if parallel_runs > 1 or workers_per_run is not None:
        return workers_per_run or workers or max(1, (os.cpu_count() or 1) // parallel_runs)
    return workers


def _listed(value: str | Iterable[Any] | None) -> str | list[Any] | None:
    return value if value is None or isinstance(value, str) else list(value)


def claims_table(
    *paths: str | os.PathLike[str], allow_mixed: bool = False, at: Sequence[int] = ()
) -> str:
    """The paper's claims (a)-(e) tested on the finished runs in `paths` (experiment folders,
    each analysed on its own, a claim's rows gathered from all and, with several, named by their
    folder's name), as a markdown table with one line per comparison and each claim's verdict
    (docs/reproduction.md#the-claims). `at`: budgets (steps) at which to read the runs instead, a
    longer run up to each (runs.as_of); then each claim's verdicts side by side, and each
    budget's table."""
    from evofeat.analysis.claims import claims, claims_by_budget, claims_summary, merged
    from evofeat.analysis.report import analyse

    if not paths:
        raise EvofeatError("claims_table needs at least one experiment folder")
    if bad := [b for b in at if b <= 0]:
        raise EvofeatError(f"claims at {bad[0]:,} steps: a budget is a positive number of steps")

    def found_at(budget: int | None) -> list:
        return merged([(Path(path).name, claims(analyse(path, allow_mixed, at=budget).envs)) for path in paths])

    if not at:
        return "\n".join(claims_summary(found_at(None)))
    by_budget = {budget: found_at(budget) for budget in dict.fromkeys(at)}
    lines = claims_by_budget(by_budget)
    for budget, found in by_budget.items():
        lines += ["", f"At {budget:,} steps:", "", *claims_summary(found)]
    return "\n".join(lines)


def inputs_table(*paths: str | os.PathLike[str], allow_mixed: bool = False) -> str:
    """The input ablation of the finished runs in `paths` (experiment folders, a folder named twice
    counted once): per environment, the median final fitness of each condition × policy input
    treatment, a Mann–Whitney test for each pair of cells that differ in the extractor alone or
    in the treatment alone, and which factor carries the difference (docs/reproduction.md#the-input-ablation)."""
    from evofeat.analysis.factors import factor_tables

    if not paths:
        raise EvofeatError("inputs_table needs at least one experiment folder")
    return "\n".join(factor_tables(*paths, allow_mixed=allow_mixed))


def report(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    *,
    formats: str | Iterable[str] = ("png",),
    allow_mixed: bool = False,
    x: str = "steps",
    mse_scale: str = "auto",
    marks: Sequence[int] = (),
) -> list[Path]:
    """Figures (in each of `formats`: png, pdf, svg), Mann–Whitney U tests, report.md and
    report.html of the experiment in `path`, written to `out` (default: PATH/report).
    `mse_scale`: the MSE figure's axis, log, linear or auto (log where the values span decades).
    `marks`: steps drawn as dashed lines on the curves (an earlier budget of a grid taken further)."""
    from evofeat.analysis.report import write_report

    scales = {"auto": None, "log": True, "linear": False}
    if mse_scale not in scales:
        raise EvofeatError(f"unknown MSE scale {mse_scale!r}: use {', '.join(scales)}")
    chosen = formats.split(",") if isinstance(formats, str) else list(formats)
    return write_report(
        path, out if out is not None else Path(path) / "report", allow_mixed=allow_mixed, x=x, formats=chosen,
        mse_log=scales[mse_scale], marks=marks,
    )
