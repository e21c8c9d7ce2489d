"""Command line: evofeat envs | train | resume | eval | replay | track | experiment | status | report.

Bad input ends with one line on stderr naming the value and what is allowed, exit status 2.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Optional

import typer
from rich.console import Console

from evofeat import __version__, messages
from evofeat.errors import EvofeatError, WriteFailed
from evofeat.messages import command, count
from evofeat.processes import StdoutGuard, exit_status, stop_on_signals

if TYPE_CHECKING:  # the commands import what they use, so that --version and --help answer at once
    import numpy as np

app = typer.Typer(
    help="Evolution strategies for robot control with self-supervised feature extractors "
    "(Milano & Nolfi, 'Autonomous Learning of Features for Control').",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # click's plain help: rich's shows every flag as <bool>
)
console = Console(file=StdoutGuard(), soft_wrap=True)  # `| head`: a closed stdout stops a run cleanly
err_console = Console(stderr=True, soft_wrap=True)  # a command in a message must stay on one line

WorkersOpt = Annotated[Optional[int], typer.Option("--workers", "-w", help="worker processes (default: one per core)")]
BackendOpt = Annotated[Optional[str], typer.Option("--backend", help="serial | processes | ray")]
EnvOpt = Annotated[Optional[str], typer.Option(help="short name (see `evofeat envs`), gymnasium id or module:id")]
ConditionOpt = Annotated[Optional[str], typer.Option(help="EtE, AE, AE-FM, StS, FStS (with * for continuous training)")]
StepsOpt = Annotated[Optional[int], typer.Option(help="budget of environment steps")]
SetOpt = Annotated[Optional[list[str]], typer.Option("--set", help="section.key=value, applied last; repeatable")]
TensorBoardOpt = Annotated[bool, typer.Option("--tensorboard", help="also write the metrics to RUN/tb/ (log.tensorboard)")]
RestartOpt = Annotated[
    bool, typer.Option("--restart", help="train the run again from zero, replacing what it recorded (metrics, checkpoint, best agent)")
]
RayAddressOpt = Annotated[
    Optional[str], typer.Option("--ray-address", help="ray: cluster to join ('auto': the one this machine is in)")
]


def show_version(value: bool) -> None:
    if value:
        console.print(f"evofeat {__version__}", highlight=False)
        raise typer.Exit()


@app.callback()
def _options(
    version: Annotated[
        bool, typer.Option("--version", callback=show_version, is_eager=True, help="print the version and exit")
    ] = False,
) -> None:
    """Evolution strategies for robot control with self-supervised feature extractors."""
    messages.from_command_line()


def fail(message: str) -> None:
    err_console.print(f"error: {message}", highlight=False, markup=False)
    raise typer.Exit(2)


def sets_dict(sets: list[str] | None) -> dict[str, Any]:
    """--set texts as the API's overrides ("section.key": value)."""
    from evofeat.config import parse_override

    return {f"{section}.{name}": value for section, name, value in map(parse_override, sets or [])}


@contextmanager
def exit_on_stop() -> Iterator[None]:
    """The API has said how to go on after a stop; here the stop becomes the exit status."""
    from evofeat.rollout.pool import WorkersUnavailable

    try:
        yield
    except KeyboardInterrupt as stop:
        raise typer.Exit(exit_status(stop)) from None
    except WorkersUnavailable:
        raise typer.Exit(1) from None
    except WriteFailed as err:  # not bad input: the same command works once the disk has space
        err_console.print(f"error: {err}", highlight=False, markup=False)
        raise typer.Exit(1) from None


@app.command()
def envs() -> None:
    """List the environments evofeat knows by short name (any gymnasium id with Box observations and
    Box or Discrete actions works too), with the modes of [env] reward where the environment has
    them (default first)."""
    from rich import box
    from rich.table import Table

    from evofeat.envs import ENVIRONMENTS

    table = Table(box=box.SIMPLE, pad_edge=False, padding=(0, 1, 0, 0))
    for header in ("name", "gymnasium id", "obs", "act", "steps"):  # whole: in 80 columns the reward wraps instead
        table.add_column(header, no_wrap=True)
    table.add_column("reward")
    for info in ENVIRONMENTS.values():
        reward = f"{info.rewards[0]} ({', '.join(info.rewards[1:])})" if info.rewards else "-"
        if info.missing_dependency:
            reward += f"; needs {info.missing_dependency}"
        table.add_row(info.short_name, info.env_id, str(info.obs_dim), str(info.act_dim), str(info.max_episode_steps), reward)
    console.print(table)
    console.print("reward: the modes of --set env.reward=MODE, default first; -: one reward only", highlight=False)


@app.command()
def train(
    preset: Annotated[Optional[str], typer.Argument(help="TOML config or shipped preset, e.g. presets/quick/walker2d.toml")] = None,
    env: EnvOpt = None,
    condition: ConditionOpt = None,
    steps: StepsOpt = None,
    seed: Annotated[Optional[int], typer.Option(help="run seed")] = None,
    out: Annotated[Optional[str], typer.Option(help="parent folder of the run directory")] = None,
    set_: SetOpt = None,
    workers: WorkersOpt = None,
    backend: BackendOpt = None,
    ray_address: RayAddressOpt = None,
    tensorboard: TensorBoardOpt = False,
    pretrained: Annotated[
        Optional[Path], typer.Option(help="folder of pre-trained extractors to reuse, or to fill (e.g. EXPERIMENT/pretrained)")
    ] = None,
    restart: RestartOpt = False,
) -> None:
    """Train one run (env × condition × seed) into OUT/ENV-CONDITION-sSEED (StS* runs: ENV-StS-star-sSEED).

    Examples:

    \b
    evofeat train presets/quick/walker2d.toml --out runs
    evofeat train presets/paper/walker2d.toml --condition 'StS*' --seed 3 --set features.device=cuda
    evofeat train --env mypackage.envs:Reacher-v0 --condition AE --steps 200000
    evofeat train --env CartPole-v1 --steps 100000 --set run.stop_fitness=500
    """
    from evofeat import api

    overrides = {"log.tensorboard": True} if tensorboard else {}
    overrides.update(sets_dict(set_))
    with exit_on_stop():
        api.train(
            preset, out=out, overrides=overrides, progress=console, pretrained=pretrained, env=env, condition=condition,
            steps=steps, seed=seed, workers=workers, backend=backend, ray_address=ray_address,
            exist_ok="restart" if restart else False,
        )


@app.command()
def plan(
    preset: Annotated[Optional[str], typer.Argument(help="TOML config or shipped preset")] = None,
    env: EnvOpt = None,
    condition: ConditionOpt = None,
    steps: StepsOpt = None,
    set_: SetOpt = None,
    workers: WorkersOpt = None,
) -> None:
    """What a run would cost: steps by purpose, generations, extractor updates and wall time,
    from a few seconds of measurement on this machine. Nothing is written.

    Example:

    \b
    evofeat plan presets/paper/walker2d.toml --condition 'StS*'
    """
    from evofeat import api
    from evofeat.config import load_config
    from evofeat.console.estimate import describe, estimate
    from evofeat.training.budget import budget_notes

    changes = api.settings(sets_dict(set_), env=env, condition=condition, steps=steps, workers=workers)
    config = load_config(preset, changes).resolved()
    for line in [*describe(estimate(config), f"{config.run.env} {config.run.condition}"), *budget_notes(config)]:
        console.print(line, highlight=False)


@app.command()
def resume(
    run_dir: Annotated[Path, typer.Argument(help="run directory to continue")],
    steps: Annotated[Optional[int], typer.Option(help="new step budget (default: the run's own)")] = None,
    workers: WorkersOpt = None,
    backend: BackendOpt = None,
    ray_address: RayAddressOpt = None,
    restart: RestartOpt = False,
) -> None:
    """Continue a stopped run from its last checkpoint; the numbers are those of a run that never
    stopped. A run stopped before its first checkpoint starts again from the beginning; one with
    metrics but no checkpoint is refused unless --restart.

    Examples:

    \b
    evofeat resume runs/walker2d-StS-star-s3
    evofeat resume runs/walker2d-EtE-s1 --steps 2000000 --workers 8
    """
    from evofeat import api

    with exit_on_stop():
        api.resume(run_dir, steps, progress=console, workers=workers, backend=backend, ray_address=ray_address, restart=restart)


def print_episodes(returns: np.ndarray, steps: np.ndarray) -> None:
    for i, (ret, n) in enumerate(zip(returns, steps)):
        console.print(f"episode {i + 1:3d}: return {ret:10.2f}  steps {int(n)}", highlight=False)


@app.command("eval")
def eval_(
    run_dir: Annotated[Path, typer.Argument(help="run directory whose best.npz to evaluate")],
    episodes: Annotated[int, typer.Option(min=1, help="number of episodes")] = 10,
    seed: Annotated[int, typer.Option(help="seed of the evaluation episodes")] = 0,
    workers: WorkersOpt = None,
    backend: BackendOpt = None,
) -> None:
    """Re-evaluate a run's best agent on fresh episodes and print mean and std of the return.

    Example:

    \b
    evofeat eval runs/walker2d-EtE-s1 --episodes 20 --seed 7
    """
    from evofeat import api

    run = api.load_run(run_dir)
    config = run.config
    agent = run.best_agent()
    results = agent.play(
        episodes, seed, workers or int(config.parallel.workers), backend or config.parallel.backend, config.parallel.ray_address
    )
    print_episodes(results.returns, results.steps)
    console.print(
        f"{agent.env_id} {agent.condition} (generation {agent.generation}): mean return "
        f"{results.returns.mean():.2f} ± {results.returns.std():.2f} over {count(episodes, 'episode')}",
        highlight=False,
    )


@app.command()
def replay(
    run_dir: Annotated[Path, typer.Argument(help="run directory whose best agent to play")],
    episodes: Annotated[int, typer.Option(min=1, help="number of episodes")] = 1,
    out: Annotated[Optional[Path], typer.Option(help="write the animation here (.gif or .mp4)")] = None,
    seed: Annotated[int, typer.Option(help="seed of the episodes")] = 0,
    every: Annotated[int, typer.Option(min=1, help="keep every N-th frame")] = 2,
    fps: Annotated[int, typer.Option(min=1, help="frames per second of the animation")] = 25,
) -> None:
    """Play a run's best agent, print each episode's return, and write an animation.

    Examples:

    \b
    evofeat replay runs/walker2d-EtE-s1 --out walker.gif
    evofeat replay runs/walker2d-StS-star-s3 --episodes 3 --seed 7 --every 1 --fps 50 --out walker.mp4
    """
    from evofeat import api
    from evofeat.console.replay import check_animation_path, play, write_animation
    from evofeat.seeding import Purpose, episode_seeds

    if out is not None:
        check_animation_path(out)
    agent = api.load_run(run_dir).best_agent()
    spec = replace(agent.evaluator_spec(), render_mode="rgb_array" if out is not None else None)
    result = play(agent, spec, episode_seeds(seed, Purpose.EVAL_EPISODES, 0, episodes), every=every)
    print_episodes(result.returns, result.steps)
    if out is not None:
        written = write_animation(result.frames, out, fps)
        merged = f" ({len(result.frames)} rendered; a GIF keeps identical frames in a row as one)" if written < len(result.frames) else ""
        console.print(f"wrote {count(written, 'frame')} to {out}{merged}", highlight=False)


@app.command()
def track(
    out: Annotated[Path, typer.Option(help="image file (.png, .pdf, .svg)")] = Path("track.png"),
    seed: Annotated[Optional[int], typer.Option(help="track seed (default: the fixed track)")] = None,
) -> None:
    """Draw the racecar track from above: walls, centreline, the 110 sections and the start.

    Examples:

    \b
    evofeat track --out track.png
    evofeat track --seed 7 --out track-7.pdf
    """
    from evofeat.analysis.track_figure import draw_track
    from evofeat.envs.track import DEFAULT_TRACK_SEED, make_track

    if out.suffix.lower() not in (".png", ".pdf", ".svg"):
        fail(f"cannot write {str(out)!r}: use a .png, .pdf or .svg file")
    if seed is not None and seed < 0:
        fail(f"track seed must be a non-negative integer, got {seed}")
    chosen = make_track(DEFAULT_TRACK_SEED if seed is None else seed)
    draw_track(chosen, out)
    console.print(f"wrote {out}: track {chosen.seed}, {chosen.length:.1f} m, tightest turn {chosen.min_radius:.1f} m", highlight=False)


@app.command()
def experiment(
    file: Annotated[str, typer.Argument(help="experiment file or preset: a run config with an optional [experiment] grid")],
    out: Annotated[
        Optional[Path], typer.Option(help="experiment folder: one run directory per env × condition × seed (not for --dry-run)")
    ] = None,
    conditions: Annotated[Optional[str], typer.Option(help="replace the grid's conditions, e.g. EtE,StS*")] = None,
    seeds: Annotated[Optional[str], typer.Option(help="replace the grid's seeds, e.g. 1-5 or 1,3,7")] = None,
    set_: Annotated[Optional[list[str]], typer.Option("--set", help="section.key=value for every run; repeatable")] = None,
    workers: WorkersOpt = None,
    backend: BackendOpt = None,
    ray_address: RayAddressOpt = None,
    parallel_runs: Annotated[int, typer.Option(min=1, help="runs trained at once, each in its own process")] = 1,
    workers_per_run: Annotated[
        Optional[int], typer.Option(min=1, help="workers of each run (default: --workers, or the cores / --parallel-runs)")
    ] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="print what the grid would cost and stop")] = False,
    tensorboard: TensorBoardOpt = False,
) -> None:
    """Run every env × condition × seed of the grid; started again, it skips finished runs and resumes the others.

    Examples:

    \b
    evofeat experiment presets/experiments/quick-walker2d.toml --out exps/quick
    evofeat experiment presets/paper/walker2d.toml --conditions EtE,StS* --seeds 1-10 --parallel-runs 4 --out exps/paper
    evofeat experiment presets/paper/walker2d.toml --dry-run
    """
    from evofeat import api
    from evofeat.rollout.pool import WorkersUnavailable

    overrides = {"log.tensorboard": True} if tensorboard else {}
    overrides.update(sets_dict(set_))
    if dry_run:
        workers = api.run_workers(parallel_runs, workers_per_run, workers)
        return grid_cost(file, conditions, seeds, api.settings(overrides, workers=workers, backend=backend), parallel_runs)
    if out is None:
        fail("experiment needs --out FOLDER, where its run directories go (only --dry-run goes without)")
    try:
        runs = api.experiment(
            file, out=out, conditions=conditions, seeds=seeds, overrides=overrides, parallel_runs=parallel_runs,
            workers_per_run=workers_per_run, progress=console, workers=workers, backend=backend, ray_address=ray_address,
        )
    except KeyboardInterrupt as stop:
        err_console.print(messages.stopped(stop, f"with its checkpoints; run the same command again to continue (see `{command('status', out)}`)"))
        raise typer.Exit(exit_status(stop)) from None
    except WorkersUnavailable as err:
        err_console.print(
            f"error: {err}; checkpoints stay: run the same command again once workers can run", highlight=False, markup=False
        )
        raise typer.Exit(1) from None
    except WriteFailed as err:
        err_console.print(
            f"error: {err}; checkpoints stay: run the same command again once there is space", highlight=False, markup=False
        )
        raise typer.Exit(1) from None
    failed = [r for r in runs if r.status == "failed"]
    if failed:
        err_console.print(f"{count(len(failed), 'run')} failed: {', '.join(r.path.name for r in failed)} (error.txt in each says why)")
        raise typer.Exit(1)


def grid_cost(file: str, conditions: str | None, seeds: str | None, overrides: dict, at_once: int) -> None:
    """experiment --dry-run: one estimate per env × condition (seeds cost alike), summed."""
    from evofeat.console.estimate import describe, grid_estimates
    from evofeat.experiments.grid import load_experiment, run_configs
    from evofeat.training.budget import budget_notes

    base, grid = load_experiment(file, conditions, seeds, overrides)
    total_s = core_hours = 0.0
    configs = run_configs(base, grid, Path(base.run.out))
    by_pair = {(c.run.env, c.run.condition): c for c in configs}  # the notes do not depend on the seed
    for (env, condition), cost in grid_estimates(configs).items():
        lines = [*describe(cost, f"{env} {condition} (each of {len(grid.seeds)} seeds)"), *budget_notes(by_pair[env, condition])]
        for line in lines:
            console.print(line, highlight=False)
        total_s += cost.wall_s * len(grid.seeds)
        core_hours += cost.core_hours * len(grid.seeds)
    console.print(
        f"grid of {count(len(grid), 'run')}: about {total_s / 3600 / at_once:,.1f} h with {count(at_once, 'run')} at once, "
        f"{core_hours:,.1f} core-hours",
        highlight=False,
    )


@app.command()
def status(folder: Annotated[Path, typer.Argument(help="experiment folder, or one run directory")]) -> None:
    """Condition × seed table of an experiment (or of one run): best fitness so far, steps done / budget, finished or not.

    Examples:

    \b
    evofeat status exps/quick
    evofeat status runs/walker2d-EtE-s1
    """
    from evofeat.console.status import status_summary, status_table
    from evofeat.rundir.runs import read_runs

    runs = read_runs(folder)
    console.print(status_table(runs))
    console.print(status_summary(runs), highlight=False)


@app.command()
def report(
    folders: Annotated[list[Path], typer.Argument(help="experiment folder (several only with --claims or --inputs)", show_default=False)],
    out: Annotated[Optional[Path], typer.Option(help="report folder (default: FOLDER/report)")] = None,
    allow_mixed: Annotated[
        bool, typer.Option(help="accept a condition's runs with different budgets or settings as one sample")
    ] = False,
    x: Annotated[
        str, typer.Option("--x", help="curves against all environment steps (steps) or the ES samples' only (es-steps)")
    ] = "steps",
    formats: Annotated[str, typer.Option("--format", help="figure formats, comma-separated: png, pdf, svg")] = "png",
    mse_scale: Annotated[
        str, typer.Option("--mse-scale", help="MSE axis: log, linear, or auto (log where the values span decades)")
    ] = "auto",
    claims: Annotated[
        bool, typer.Option("--claims", help="print only the paper's claims table (markdown) of the folders and write nothing")
    ] = False,
    inputs: Annotated[
        bool,
        typer.Option(
            "--inputs", help="print only the input ablation (markdown): condition × input treatment, one factor per test"
        ),
    ] = False,
    at: Annotated[
        Optional[str],
        typer.Option(
            "--at",
            help="budgets, comma-separated steps: with --claims the claims at each (a longer run read up to each), "
            "else dashed lines there on the curves",
        ),
    ] = None,
) -> None:
    """Figures (curves, mse), Mann–Whitney U tests and report.md / report.html of an experiment.
    With --claims, the claims table of one or more experiments (a main grid, extractor pairs,
    other environments): each folder is analysed on its own and a claim gathers their rows.
    With --inputs, the input ablation of the folders' runs: per environment, medians by condition
    × policy input treatment, and a test for each pair of cells that differ in one factor.
    With --claims --at 1000000,2000000, the claims at each budget side by side: a run of a larger
    budget is read up to each, as a run of that budget would have been. Without --claims, --at
    marks those steps on the curves.

    Example:

    \b
    evofeat report exps/quick --format png,pdf
    evofeat report exps/quick --claims
    evofeat report exps/paper exps/quick --claims
    evofeat report exps/paper --claims --at 10000000,50000000
    evofeat report exps/paper --at 10000000
    evofeat report exps/quick exps/quick --inputs
    """
    from evofeat import api

    if claims and inputs:
        raise EvofeatError("--claims and --inputs print different tables: ask for one")
    if at is not None and inputs:
        raise EvofeatError("--at gives the claims at those budgets (with --claims) or marks them on the curves, not --inputs")
    if claims:
        typer.echo(api.claims_table(*folders, allow_mixed=allow_mixed, at=_budgets(at) if at is not None else ()))
        return
    if inputs:
        typer.echo(api.inputs_table(*folders, allow_mixed=allow_mixed))
        return
    if len(folders) > 1:
        raise EvofeatError(
            f"report writes one folder's report, got {len(folders)} folders: give one, or add --claims or --inputs "
            "for their tables"
        )
    marks = _budgets(at) if at is not None else ()
    for path in api.report(folders[0], out, formats=formats, allow_mixed=allow_mixed, x=x, mse_scale=mse_scale, marks=marks):
        console.print(f"wrote {path}", highlight=False)


def _budgets(text: str) -> list[int]:
    """--at's comma-separated step counts (1000000 or 1_000_000 or 1e6)."""
    budgets = []
    for part in text.split(","):
        try:
            value = float(part.strip().replace("_", ""))
        except ValueError:
            value = math.nan
        if not (value.is_integer() and value > 0):
            raise EvofeatError(f"--at {text!r}: {part.strip()!r} is not a number of steps (give e.g. 1000000,2000000)")
        budgets.append(int(value))
    return budgets


def main() -> None:
    """Entry point: usage errors are click's (exit 2); EvofeatError is one line on stderr, exit 2.
    SIGTERM and SIGHUP stop a run as Ctrl-C does."""
    stop_on_signals()
    try:
        app()
    except EvofeatError as err:
        err_console.print(f"error: {err}", highlight=False, markup=False)
        sys.exit(2)
