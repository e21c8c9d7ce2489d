"""evofeat from Python (evofeat.api) and what goes with it: the README's notebook blocks as written,
Agent.act against the evaluator, TensorBoard scalars across a resume, report formats, the 80-column
progress line, and workers that never load torch whatever started them."""

import io
import math
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

import evofeat
from evofeat.console.progress import BAR_WIDTH, TrainingProgress
from evofeat.envs.make import make_env
from evofeat.errors import EvofeatError
from evofeat.rundir.store import METRICS_COLUMNS, RunStore
from evofeat.seeding import Purpose, episode_seeds
from helpers import assert_one_line_error, fake_run, tiny_settings, wait_for
from helpers import evofeat as evofeat_cli

USAGE = Path(__file__).parents[2] / "docs" / "usage.md"  # its "From Python" section
TINY = tiny_settings(**{"features.random_episodes": 20, "features.pretrain_epochs": 2, "features.hidden": 16})


@pytest.mark.slow
def test_the_usage_pages_python_blocks_run_as_written(tmp_path, monkeypatch):
    section = USAGE.read_text().split("## From Python", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 2
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(USAGE), "exec"), namespace)
    assert namespace["run"].finished and len(namespace["runs"]) == 4
    assert all(r.status == "finished" for r in namespace["runs"])
    assert (tmp_path / "exps/notebook/report/curves-walker2d.svg").is_file()


@pytest.mark.parametrize("condition", [pytest.param("AE-FM", marks=pytest.mark.slow), "StS"])
def test_agent_act_plays_the_evaluators_episodes_exactly(tmp_path, condition):
    """Agent.act one observation at a time (with the forward model's LSTM state or the encoder's
    window) gives the returns of Agent.evaluate, which `evofeat eval` prints, bit for bit."""
    run = evofeat.train(env="walker2d", condition=condition, steps=1500, out=tmp_path, overrides=TINY,
                        backend="serial", progress=False)
    assert run.finished and run.status == "finished" and run.config.run.condition == condition
    frame = run.metrics
    rows = RunStore(run.path).read_metrics()
    assert list(frame.columns) == list(METRICS_COLUMNS) and len(frame) == len(rows)
    assert frame["steps"].dtype == np.int64 and frame["steps"].tolist() == [int(r["steps"]) for r in rows]
    assert frame["best_post_fitness"].tolist() == [r["best_post_fitness"] for r in rows]

    agent = run.best_agent()
    assert (agent.env_id, agent.condition) == ("evofeat/Walker2DBullet-v0", condition)
    expected = agent.evaluate(episodes=2, seed=7)
    played = []
    for seed in episode_seeds(7, Purpose.EVAL_EPISODES, 0, 2):
        env = make_env(agent.env_id)
        obs, _ = env.reset(seed=int(seed))
        agent.reset()
        total = 0.0
        for _ in range(run.config.eval.max_steps):
            obs, reward, terminated, truncated, _ = env.step(agent.act(obs))
            total += reward
            if terminated or truncated:
                break
        env.close()
        played.append(total)
    assert played == expected.tolist()
    assert evofeat.load_run(run.path).best_agent().evaluate(episodes=2, seed=7).tolist() == expected.tolist()


def test_keywords_and_overrides_are_checked(tmp_path):
    with pytest.raises(EvofeatError, match="unknown keyword 'sead' \\(did you mean 'seed'\\?\\)"):
        evofeat.train(sead=3, out=tmp_path, progress=False)
    with pytest.raises(EvofeatError, match=r"unknown setting 'es.sigmaa' \(did you mean 'sigma'\?\): \[es\] has"):
        evofeat.train(overrides={"es.sigmaa": 0.1}, out=tmp_path, progress=False)
    with pytest.raises(EvofeatError, match="run.seed cannot be set"):
        evofeat.experiment(None, out=tmp_path, overrides={"run.seed": 3}, progress=False)
    assert not any(tmp_path.iterdir())


def test_tensorboard_scalars_match_metrics_once_each_after_a_stop_and_resume(tmp_path, monkeypatch):
    """A stop after generation 3's events were written but before its checkpoint: the resume runs
    generation 3 again, and TensorBoard's reader still sees every generation once."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    saves = []
    original = RunStore.save_checkpoint

    def stop_at_third(self, state):
        saves.append(1)
        if len(saves) == 3:
            raise KeyboardInterrupt
        original(self, state)

    monkeypatch.setattr(RunStore, "save_checkpoint", stop_at_third)
    settings = {**TINY, "log.tensorboard": True, "run.steps": 2000, "run.checkpoint_s": 0}  # every generation
    with pytest.raises(KeyboardInterrupt):
        evofeat.train(out=tmp_path, overrides=settings, backend="serial", progress=False)
    monkeypatch.setattr(RunStore, "save_checkpoint", original)
    run = evofeat.resume(tmp_path / "walker2d-EtE-s1", progress=False)
    rows = RunStore(run.path).read_metrics()
    assert run.finished and len(rows) > 4

    events = EventAccumulator(str(run.path / "tb"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert tags == {c for c in METRICS_COLUMNS if c not in ("generation", "steps") and not math.isnan(rows[0][c])}
    for tag in tags:
        scalars = events.Scalars(tag)
        assert [s.step for s in scalars] == [int(r["steps"]) for r in rows], tag
        assert [s.value for s in scalars] == [float(np.float32(r[tag])) for r in rows], tag


@pytest.mark.slow
def test_report_writes_each_figure_format_asked_for(tmp_path):
    for seed in (1, 2):
        fake_run(tmp_path, "EtE", seed, final=5.0 + seed)
        fake_run(tmp_path, "StS*", seed, final=9.0 + seed)
    written = {p.name for p in evofeat.report(tmp_path, formats="pdf,svg")}
    assert {"curves-walker2d.svg", "curves-walker2d.pdf", "mse-walker2d.svg", "mse-walker2d.pdf"} <= written
    assert "curves-walker2d.png" not in written  # the pages show the SVG
    assert (tmp_path / "report/curves-walker2d.pdf").read_bytes().startswith(b"%PDF")
    assert "data:image/svg+xml;base64," in (tmp_path / "report/report.html").read_text()
    assert "(curves-walker2d.svg)" in (tmp_path / "report/report.md").read_text()
    assert_one_line_error(evofeat_cli("report", tmp_path, "--format", "png,tiff"), "'tiff'", "png, pdf, svg")


ROW = {"generation": 12345, "steps": 45_234_567, "steps_es": 40_000_000, "steps_post": 5_000_000, "best_post_fitness": -1234.56, "gen_post_fitness": -999.9,
       "feature_mse_policy": 0.1234, "feature_train_time": 12.5}


def test_the_progress_line_fits_80_columns_with_its_eta_and_logs_print_it_too():
    terminal = Console(file=io.StringIO(), width=80, force_terminal=True)
    shown = TrainingProgress(terminal, 50_000_000, 0)
    shown._start = (time.perf_counter() - 100.0, 0)
    line = shown._describe(ROW)
    assert len(line) + 1 + BAR_WIDTH <= 80, line
    assert line.startswith("gen 12345  45.2M/50M  best -1234.6") and "steps/s  ETA 00:00:" in line
    wide = Console(file=io.StringIO(), width=200, force_terminal=True)
    assert "mse 0.1234" in TrainingProgress(wide, 50_000_000, 0)._describe(ROW)

    log = io.StringIO()
    piped = TrainingProgress(Console(file=log, width=80, soft_wrap=True), 1000, 0, log_every_s=0.0)  # as the CLI
    with piped:
        piped({**ROW, "generation": 1, "steps": 400})
        piped({**ROW, "generation": 2, "steps": 800})
    lines = log.getvalue().splitlines()
    assert len(lines) == 2 and all("ETA" in line and "mse 0.1234" in line for line in lines)


def test_a_finished_phase_on_a_terminal_is_one_plain_line_without_its_bar():
    out = io.StringIO()
    terminal = Console(file=out, width=100, force_terminal=True)
    with TrainingProgress(terminal, 1000, 0) as shown:
        shown.phase("dataset", "random-action episodes 5/20", 5, 20)
        shown.phase("dataset", "random-action episodes 20/20", 20, 20)
        shown.phase("pretraining", "pre-training epoch 3/3", 3, 3)
        shown({**ROW, "generation": 1, "steps": 400})
    lines = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "\n", out.getvalue()).splitlines()  # each frame's lines
    for done in ("random-action episodes 20/20", "pre-training epoch 3/3"):
        assert any(line.strip() == done for line in lines), done
        assert not [line for line in lines if done in line and "━" in line], "a finished phase keeps no bar"
    assert len(shown._progress.tasks) == 1  # the generation line alone stays live


@pytest.mark.slow
def test_every_command_help_has_examples():
    for command in ("train", "resume", "eval", "experiment", "report", "plan"):
        shown = evofeat_cli(command, "--help")
        assert shown.returncode == 0 and "evofeat " + command in shown.stdout.split("Usage", 1)[1], command
        assert "Example" in shown.stdout, command


def _children(pid):
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _maps(pid):
    try:
        return Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return ""


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="reads /proc/PID/maps")
def test_workers_of_the_console_script_never_load_torch(tmp_path):
    """Spawned workers used to run the console script again and with it evofeat.cli and torch
    (~190 MB each); now they import only what they run."""
    script = Path(sys.executable).parent / "evofeat"
    if not script.is_file():
        pytest.skip("the evofeat console script is not installed beside this python")
    process = subprocess.Popen(
        [str(script), "train", "--condition", "StS", "--steps", "100000", "--out", str(tmp_path), "--workers", "2",
         "--set", "features.random_episodes=400", "--set", "features.pretrain_epochs=50"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        workers = []

        def stepping():
            workers[:] = [c for c in _children(process.pid) if "pybullet" in _maps(c)]
            return len(workers) == 2

        wait_for(stepping, timeout=120)
        assert "libtorch" in _maps(process.pid)  # the driver trains the extractor
        for pid in workers:
            assert "libtorch" not in _maps(pid), f"worker {pid} loaded torch"
    finally:
        process.terminate()
        process.wait(timeout=60)


@pytest.mark.slow
def test_a_stdin_script_can_use_the_process_pool(tmp_path):
    """`python -` has no main file for spawned workers to import again; they must not try."""
    code = (
        "import evofeat\n"
        f"run = evofeat.train(steps=600, out={str(tmp_path)!r}, backend='processes', workers=2, progress=False,\n"
        "                    overrides={'es.sample_size': 3, 'eval.max_steps': 40})\n"
        "print(run.finished)\n"
    )
    result = subprocess.run([sys.executable, "-"], input=code, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and result.stdout.strip() == "True", result.stderr
