"""What a new user tripped on (issue 31, defects): a resume that started over, a dataset larger
than the budget said nothing, a broken pipe ended a run silently, a full disk left litter and a
traceback, and the Python API spoke in command-line terms."""

import errno
import io
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

import evofeat
from evofeat import messages
from evofeat.config import load_config
from evofeat.errors import EvofeatError
from evofeat.rundir.runlock import RunLock
from evofeat.rundir.store import RunExists, RunStore, WriteFailed
from evofeat.training.budget import budget_notes
from helpers import COMMAND, TINY, TINY_ARGS, assert_one_line_error, start, user_env
from helpers import evofeat as run_cli
from helpers import metrics_without_time as comparable

TINY_API = {f"{section}.{key}": value for (section, key), value in TINY.items() if key != "steps"}
SMALL_FEATURES = {
    "features.random_episodes": 10, "features.pretrain_epochs": 2, "features.continual_epochs": 1,
    "features.hidden": 8, "features.replace_fraction": 0.05,
}


@pytest.fixture(autouse=True)
def python_wording(monkeypatch):
    """Messages in the API's words, whatever an in-process CLI test set before."""
    monkeypatch.setattr(messages, "_command_line", False)


def quiet() -> Console:
    return Console(file=io.StringIO(), width=200)


def api_train(out, steps=700, condition="EtE", **kwargs):
    overrides = {**TINY_API, **(SMALL_FEATURES if condition != "EtE" else {}), **kwargs.pop("overrides", {})}
    return evofeat.train(out=out, steps=steps, condition=condition, overrides=overrides, progress=quiet(), **kwargs)


# -- 1: a missing checkpoint -----------------------------------------------------------------------


def test_a_run_whose_checkpoint_is_missing_is_refused_and_restarts_only_when_asked(tmp_path):
    run = api_train(tmp_path / "a")
    before = run._store.metrics_path.read_bytes()
    run._store.checkpoint_path.unlink()
    with pytest.raises(EvofeatError, match="no checkpoint") as refused:
        evofeat.resume(run.path, steps=1500, progress=quiet())
    assert "restart=True" in str(refused.value)
    assert run._store.metrics_path.read_bytes() == before, "the recorded generations must stay"
    evofeat.resume(run.path, steps=1500, progress=quiet(), restart=True)
    straight = api_train(tmp_path / "b", steps=1500)
    np.testing.assert_equal(comparable(run.path), comparable(straight.path))


@pytest.mark.slow
def test_train_restart_replaces_a_run_and_a_run_with_nothing_recorded_starts_without_asking(tmp_path):
    run = api_train(tmp_path, steps=700)
    again = api_train(tmp_path, steps=1500, exist_ok="restart")
    assert again.config.run.steps == 1500
    np.testing.assert_equal(comparable(again.path), comparable(api_train(tmp_path / "b", steps=1500).path))
    store = RunStore(run.path)
    store.checkpoint_path.unlink()
    store.truncate_metrics(0)  # header only: nothing recorded, nothing to lose
    evofeat.resume(run.path, progress=quiet())
    assert len(store.read_metrics()) >= 2


@pytest.mark.slow
def test_resume_without_a_checkpoint_is_one_line_that_names_restart(tmp_path):
    assert run_cli("train", "--steps", 400, "--out", tmp_path, *TINY_ARGS).returncode == 0
    run = tmp_path / "walker2d-EtE-s1"
    (run / "checkpoint" / "state.npz").unlink()
    assert_one_line_error(run_cli("resume", run, "--steps", 900), "no checkpoint", f"evofeat resume {run} --restart")
    restarted = run_cli("resume", run, "--steps", 900, "--restart", "--backend", "serial")
    assert restarted.returncode == 0, restarted.stderr
    assert RunStore(run).read_metrics()[-1]["steps"] >= 900


# -- 2: a random dataset larger than the budget -----------------------------------------------------


def test_a_random_dataset_larger_than_the_budget_is_said_before_training(tmp_path):
    out = io.StringIO()
    evofeat.train(
        out=tmp_path, steps=700, condition="AE", overrides={**TINY_API, **SMALL_FEATURES, "features.random_episodes": 30},
        progress=Console(file=out, width=300),
    )
    said = out.getvalue()
    assert "random-action dataset can take up to 1,200 steps (30 episodes of up to 40 steps)" in said
    assert said.index("budget of 700") < said.index("gen 1")
    lines = io.StringIO()  # 10 episodes of up to 40 steps fit
    evofeat.train(out=tmp_path / "b", steps=900, condition="AE", overrides={**TINY_API, **SMALL_FEATURES}, progress=Console(file=lines))
    assert "random-action dataset" not in lines.getvalue()


def test_a_budget_of_es_steps_alone_notes_neither_the_dataset_nor_post_evaluation():
    """run.budget_counts = "es" (the authors' way): the random dataset and the post-evaluations do
    not count, so neither can exceed the budget; one generation's samples still can."""
    asked = {("features", "random_episodes"): 30, ("eval", "max_steps"): 40, ("es", "sample_size"): 3,
             ("eval", "post_episodes"): 2, ("run", "condition"): "AE"}
    everything = budget_notes(load_config(None, {**asked, ("run", "steps"): 250}))
    assert len(everything) == 2 and "up to 320 steps" in everything[0] and "dataset can take up to 1,200" in everything[1]
    es = {**asked, ("run", "budget_counts"): "es"}
    assert budget_notes(load_config(None, {**es, ("run", "steps"): 250})) == []  # 240 steps of samples fit
    assert budget_notes(load_config(None, {**es, ("run", "steps"): 200})) == [
        "note: one generation can take up to 240 steps (6 samples × 1 episode, up to 40 steps each), more than the "
        "budget of 200; the run ends only after a whole generation, so it may use more"
    ]


@pytest.mark.slow
def test_plan_and_experiment_say_the_dataset_exceeds_the_budget(tmp_path):
    planned = run_cli("plan", "--env", "Pendulum-v1", "--condition", "AE", "--steps", 20000)
    assert planned.returncode == 0, planned.stderr
    assert "random-action dataset can take up to 200,000 steps (1,000 episodes of up to 200 steps)" in planned.stdout
    grid = tmp_path / "grid.toml"
    grid.write_text(
        '[run]\nsteps = 400\n[es]\nsample_size = 3\n[eval]\nmax_steps = 40\npost_episodes = 2\n[parallel]\nbackend = "serial"\n'
        "[features]\nrandom_episodes = 20\npretrain_epochs = 1\nhidden = 8\n"
        '[experiment]\nconditions = ["EtE", "AE"]\n'
    )
    done = run_cli("experiment", grid, "--out", tmp_path / "exp")
    assert done.returncode == 0, done.stderr
    assert "walker2d AE: note: the random-action dataset can take up to 800 steps" in done.stdout
    assert "walker2d EtE: note: the random" not in done.stdout


# -- 3: a broken pipe ------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_closed_stdout_stops_the_run_with_its_checkpoint_and_the_resume_line(tmp_path):
    """`evofeat train … | head -2`: the reader goes away, the run stops as on SIGPIPE."""
    process = start("train", "--steps", 10_000_000, "--out", tmp_path, *TINY_ARGS)
    first = [process.stdout.readline() for _ in range(2)]
    assert first[1].startswith("gen 1"), first
    process.stdout.close()  # what head does after two lines
    err = process.stderr.read()
    process.wait(timeout=120)
    run = tmp_path / "walker2d-EtE-s1"
    assert process.returncode == 141, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "broken pipe" in lines[0] and f"continue with `evofeat resume {run}`" in lines[0], err
    generation = RunStore(run).checkpoint_generation()
    assert f"after generation {generation};" in lines[0] and generation >= 1
    assert len(RunStore(run).read_metrics()) >= generation


@pytest.mark.slow
def test_a_shell_pipe_into_head_ends_the_run_cleanly(tmp_path):
    command = " ".join([*COMMAND[:2], repr(COMMAND[2]), "train", "--steps", "10000000", "--out", str(tmp_path), *TINY_ARGS])
    shell = subprocess.run(
        ["bash", "-c", f"{command} | head -2; echo status ${{PIPESTATUS[0]}} >&2"],
        capture_output=True, text=True, timeout=300, env=dict(os.environ, COLUMNS="200"),
    )
    assert len(shell.stdout.splitlines()) == 2
    assert "status 141" in shell.stderr and "broken pipe" in shell.stderr and "Traceback" not in shell.stderr, shell.stderr
    assert "Exception ignored" not in shell.stderr


# -- 6 and 7: the API's words; a run held by another process ----------------------------------------


def test_training_into_an_existing_run_from_python_names_python_and_exist_ok_resumes_it(tmp_path):
    first = api_train(tmp_path, steps=700)
    with pytest.raises(RunExists) as exists:
        api_train(tmp_path, steps=700)
    message = str(exists.value)
    assert f"evofeat.resume({str(first.path)!r})" in message and "out=" in message and "exist_ok='resume'" in message
    assert "--out" not in message and "`evofeat" not in message
    said = quiet()
    again = evofeat.train(out=tmp_path, steps=700, condition="EtE", overrides=TINY_API, progress=said, exist_ok="resume")
    np.testing.assert_equal(comparable(again.path), comparable(first.path))  # the cell run again: nothing to do
    assert said.file.getvalue().count(f"run {again.path}") == 1  # one first line, train's, not resume's too
    further = api_train(tmp_path, steps=1500, exist_ok="resume")  # a larger budget goes on
    np.testing.assert_equal(comparable(further.path), comparable(api_train(tmp_path / "b", steps=1500).path))
    with pytest.raises(EvofeatError, match="policy.hidden"):
        api_train(tmp_path, steps=1500, exist_ok="resume", overrides={"policy.hidden": 8})
    with pytest.raises(EvofeatError, match="exist_ok"):
        api_train(tmp_path, exist_ok=True)


def test_train_on_a_run_another_process_trains_says_who_holds_it(tmp_path):
    run = api_train(tmp_path, steps=300)
    with RunLock(run.path):
        for exist_ok in (False, "resume", "restart"):
            with pytest.raises(RunExists, match=f"being trained by another process \\(pid {os.getpid()} on"):
                api_train(tmp_path, steps=300, exist_ok=exist_ok)


@pytest.mark.slow
def test_cli_train_on_a_held_run_names_the_holder_and_not_resume(tmp_path):
    assert run_cli("train", "--steps", 100, "--out", tmp_path, *TINY_ARGS).returncode == 0
    with RunLock(tmp_path / "walker2d-EtE-s1"):
        refused = run_cli("train", "--steps", 100, "--out", tmp_path, *TINY_ARGS)
    assert_one_line_error(refused, "being trained", f"pid {os.getpid()}")
    assert "evofeat resume" not in refused.stderr


# -- 9: a full disk ---------------------------------------------------------------------------------


class FullDisk:
    """ENOSPC for the files whose name contains `name` (their temporary files too) once `saves`
    writes of them went through: metrics.csv's next row is written half-way, then fails (as a disk
    fills up within a write); an npz archive fails at its fsync. `free()` makes space again."""

    def __init__(self, monkeypatch, name: str, saves: int) -> None:
        self.name, self.saves, self.full, self.cut = name, saves, True, False
        real_write, real_fsync = os.write, os.fsync

        def failing(fd: int) -> bool:
            if not self.full or self.name not in Path(os.readlink(f"/proc/self/fd/{fd}")).name:
                return False
            self.saves -= 1
            return self.saves < 0

        def write(fd, data):
            if failing(fd):
                if not self.cut:
                    self.cut = True
                    return real_write(fd, bytes(data)[: len(data) // 2])
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return real_write(fd, data)

        def fsync(fd):
            if failing(fd):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return real_fsync(fd)

        monkeypatch.setattr(os, "write", write)
        monkeypatch.setattr(os, "fsync", fsync)

    def free(self) -> None:
        self.full = False


@pytest.mark.parametrize(
    "name, saves, condition",
    [
        ("state.npz", 0, "EtE"),  # generation 0's checkpoint
        ("state.npz", 1, "EtE"),  # generation 1's
        ("state.npz", 2, "StS*"),  # after the dataset and the pre-training: generation 1's
        ("best.npz", 0, "EtE"),
        ("metrics.csv", 2, "EtE"),
        ("metrics.csv", 1, "StS*"),
        ("pretrained.npz", 0, "StS*"),
    ],
)
def test_a_full_disk_is_one_message_leaves_no_temporary_file_and_resume_gives_the_uninterrupted_run(
    tmp_path, monkeypatch, name, saves, condition
):
    straight = api_train(tmp_path / "a", steps=1500, condition=condition)
    disk = FullDisk(monkeypatch, name, saves)
    with pytest.raises(WriteFailed) as failed:
        api_train(tmp_path / "b", steps=1500, condition=condition, pretrained=tmp_path / "cache")
    disk.free()
    message = str(failed.value)
    run = tmp_path / "b" / straight.path.name
    assert message.startswith("cannot write ") and name in message and "No space left on device" in message, message
    assert f"evofeat.resume({str(run)!r})" in message and "\n" not in message
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]
    assert RunStore(run).has_checkpoint() or not RunStore(run).read_metrics()  # whole rows only, never without a checkpoint
    evofeat.resume(run, progress=quiet())
    np.testing.assert_equal(comparable(run), comparable(straight.path))


def test_a_metrics_row_cut_short_by_a_killed_process_does_not_make_the_run_unresumable(tmp_path):
    straight = api_train(tmp_path / "a", steps=1500)
    run = api_train(tmp_path / "b", steps=700)
    rows = RunStore(run.path).read_metrics()
    metrics = RunStore(run.path).metrics_path
    metrics.write_bytes(metrics.read_bytes() + b"5,990,700,2")
    np.testing.assert_equal(RunStore(run.path).read_metrics(), rows)
    evofeat.resume(run.path, steps=1500, progress=quiet())
    np.testing.assert_equal(comparable(run.path), comparable(straight.path))


@pytest.mark.slow
def test_a_full_tmpfs_ends_the_command_with_one_line_and_the_resume_command(tmp_path):
    """A real full disk: a 200 KB tmpfs in a mount namespace of its own (nothing outside it sees
    the mount), room for one checkpoint of this StS* run (136 KB) but not for the next beside it."""
    if subprocess.run(["unshare", "-rm", "true"], capture_output=True).returncode != 0:
        pytest.skip("no user and mount namespaces here")
    mount = tmp_path / "small"
    mount.mkdir()
    args = [
        "train", "--condition", "StS*", "--steps", 3000, "--out", mount, *TINY_ARGS, "--set", "features.random_episodes=40",
        "--set", "features.pretrain_epochs=1", "--set", "features.hidden=8",
    ]
    command = " ".join(map(repr, [*COMMAND, *map(str, args)]))
    script = f"mount -t tmpfs -o size=200k tmpfs {mount} && {{ {command}; s=$?; echo files:; find {mount} -type f; exit $s; }}"
    done = subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True, timeout=300, env=user_env())
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 1, done.stderr
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert "cannot write " in lines[0] and "state.npz: No space left on device" in lines[0], lines[0]
    assert "continue with `evofeat resume " in lines[0], lines[0]
    files = done.stdout.split("files:")[1].split()
    assert any(f.endswith("checkpoint/state.npz") for f in files) and not any(f.endswith(".tmp") for f in files), files


# -- 4: wrong types in a config ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, fragments",
    [
        ('[run]\nsteps = "1000"\n', ["run.steps", "valid integer", "'1000'"]),
        ("[es]\nsample_size = 2.5\n", ["es.sample_size", "2.5"]),
        ('[policy]\nnormalize = "yes"\n', ["policy.normalize", "'yes'"]),
        ("[run]\nenv = 3\n", ["run.env", "valid string"]),
    ],
)
def test_a_value_of_the_wrong_type_is_refused_in_a_file_and_in_set(tmp_path, text, fragments):
    from evofeat.config import load_config

    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(EvofeatError) as refused:
        load_config(path)
    for fragment in fragments:
        assert fragment in str(refused.value)
    section = text.splitlines()[0].strip("[]")
    key, value = text.splitlines()[1].split(" = ")
    with pytest.raises(EvofeatError, match=f"{section}.{key}"):
        load_config(None, sets=[f"{section}.{key}={value}"])


def test_integers_stand_for_floats_and_every_shipped_and_committed_config_loads():
    from evofeat.api import settings
    from evofeat.config import PRESETS_DIR, load_config

    assert load_config(None, sets=["es.sigma=1", "parallel.lost_workers_timeout_s=5"]).es.sigma == 1.0
    assert settings(seed=np.int64(3)) == {("run", "seed"): 3}
    presets = sorted(PRESETS_DIR.glob("*/*.toml"))
    committed = sorted((Path(__file__).parents[2] / "results").glob("*/*/config.toml"))
    assert len(presets) >= 10 and committed
    for path in presets:
        load_config(path)
    for path in committed:
        load_config(path)  # a file without `schema` is schema 1


# -- 8 and 11: an agent from Python -----------------------------------------------------------------


def test_an_agent_acts_on_a_batch_as_separate_agents_act_on_its_rows(tmp_path):
    import gymnasium

    agent = api_train(tmp_path, steps=900, condition="StS").best_agent()  # an extractor with a window of state
    assert len(repr(agent)) < 200 and "StS" in repr(agent) and "generation" in repr(agent)
    n = 3
    envs = [gymnasium.make(agent.env_id) for _ in range(n)]
    alone = [type(agent).from_arrays(agent.to_arrays()) for _ in range(n)]
    obs = np.stack([env.reset(seed=i)[0] for i, env in enumerate(envs)])
    agent.reset()
    for step in range(25):
        if step == 12:  # row 1's episode ends: it starts again, the others go on
            obs[1] = envs[1].reset(seed=7)[0]
            agent.reset(rows=[1])
            alone[1].reset()
        batched = agent.act(obs)
        separate = np.stack([a.act(o) for a, o in zip(alone, obs)])
        assert batched.shape == (n, envs[0].action_space.shape[0])
        np.testing.assert_array_equal(batched, separate)
        obs = np.stack([env.step(a)[0] for env, a in zip(envs, batched)])
    with pytest.raises(EvofeatError, match="reset"):
        agent.act(obs[:2])
    agent.reset()
    assert agent.act(obs[:2]).shape[0] == 2


def test_dir_of_the_package_lists_its_api():
    listed = dir(evofeat)
    for name in ("train", "resume", "load_run", "experiment", "report", "Run", "Agent"):
        assert name in listed and getattr(evofeat, name) is not None


# -- 11: words --------------------------------------------------------------------------------------


def test_counts_agree_with_their_nouns_and_a_reversed_seed_range_is_named():
    from evofeat.analysis.report import _reachability
    from evofeat.analysis.statistics import compare
    from evofeat.console.estimate import Estimate, describe
    from evofeat.experiments.grid import parse_seeds

    one = Estimate(1000, 1, 0, 10.0, 100.0, 1, 0, 0, 0.0, 0.1, 0.0)
    assert describe(one, "walker2d EtE")[0] == "walker2d EtE: budget 1,000 steps with 1 worker"
    note = _reachability([compare(np.arange(3.0), np.arange(3.0) + 5)])[0]
    assert "the smallest possible p is 0.1 with 3 runs against 3." in note and "(" not in note
    with pytest.raises(EvofeatError, match="the range 3-1 is reversed, write 1-3"):
        parse_seeds("1,3-1")
    with pytest.raises(EvofeatError, match="non-negative integers"):
        parse_seeds("x")


def test_a_run_of_one_generation_says_one_generation(tmp_path):
    out = io.StringIO()
    evofeat.train(out=tmp_path, steps=100, overrides=TINY_API, progress=Console(file=out, width=300))
    assert "done: 1 generation," in out.getvalue()


def test_replay_says_how_many_frames_the_gif_holds(tmp_path):
    from PIL import Image

    from evofeat.console.replay import write_animation

    still, moving = np.zeros((8, 8, 3), np.uint8), np.full((8, 8, 3), 200, np.uint8)
    path = tmp_path / "a.gif"
    assert write_animation([still] * 5 + [moving] * 3 + [still], path, 25) == 3
    with Image.open(path) as gif:
        assert gif.n_frames == 3


# -- 10: the report's figures -----------------------------------------------------------------------


def test_figures_fit_their_titles_share_the_fitness_axis_log_wide_mse_and_draw_runs_below_a_band(tmp_path):
    from PIL import Image

    from evofeat.analysis.figures import curves_figure, mse_figure
    from evofeat.analysis.report import analyse, write_report
    from helpers import fake_run

    mse = {"StS": [np.array([0.5, 0.6]), np.array([0.4, 0.5]), np.array([0.4, 0.4])],
           "StS*": [np.array([0.5, 0.6]), np.array([1e-3, 2e-3]), np.array([1e-4, 3e-4])]}
    for fig in (mse_figure("walker2d", ["start", "middle", "end"], mse), curves_figure(*_tiny_curves(), 0.9, "steps")):
        fig.canvas.draw()
        title = fig._suptitle.get_window_extent()
        assert 0 <= title.x0 and title.x1 <= fig.bbox.x1, "the title is clipped"
    assert all(ax.get_yscale() == "log" for ax in mse_figure("walker2d", ["start", "middle", "end"], mse).axes)
    assert mse_figure("w", ["start"], {"StS": [np.array([0.5, 0.6])]}).axes[0].get_yscale() == "linear"
    assert mse_figure("w", ["start"], {"StS": [np.array([0.5, 0.6])]}, log=True).axes[0].get_yscale() == "log"

    for seed in (1, 2):
        fake_run(tmp_path, "StS", seed, final=10.0 + seed)
        fake_run(tmp_path, "StS*", seed, final=20.0 + seed)
    (env,) = analyse(tmp_path).envs
    assert np.isnan(env.bands["StS*"][1]).all() and np.isfinite(env.bands["StS*"][0][-1]), "no band from 2 runs"
    fig = curves_figure(env.env, env.grid, env.bands, env.curves, 0.9, "steps")
    top, bottom = fig.axes
    assert top.get_shared_y_axes().joined(top, bottom)
    assert not [c for ax in fig.axes for c in ax.collections], "no band drawn"
    assert len(top.lines) == 3 and "too few for a band" in top.get_legend().get_texts()[0].get_text()
    assert "band" not in fig._suptitle.get_text()

    for path in write_report(tmp_path, tmp_path / "report"):
        if path.suffix == ".png":
            with Image.open(path) as image:
                assert round(image.info["dpi"][0]) >= 150


def _tiny_curves():
    grid = np.linspace(0, 1000, 11)
    runs = {c: np.array([grid / 100 + k for k in range(6)]) for c in ("EtE", "StS", "StS*")}
    from evofeat.analysis.statistics import bootstrap_mean_band

    return "walker2d", grid, {c: bootstrap_mean_band(v) for c, v in runs.items()}, runs
