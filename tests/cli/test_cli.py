"""The command line as a user meets it: real subprocesses, exit codes, one-line errors."""

import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from evofeat.rundir.store import RunStore
from helpers import TINY_ARGS as TINY
from helpers import COMMAND, assert_one_line_error, evofeat, user_env


@pytest.mark.parametrize(
    "args, fragments",
    [
        (["--env", "nope"], ["'nope'", "walker2d"]),
        (["--condition", "XYZ"], ["'XYZ'", "StS*"]),
        (["--set", "features.device=tpu"], ["features.device", "cuda"]),
        (["--steps", "0"], ["run.steps", "greater than 0"]),
        (["--set", "es.nonsense=1"], ["es.nonsense", "sample_size"]),
        (["--set", "es.sample_size=many"], ["es.sample_size", "'many'"]),
        (["--set", "es.strategy=nes"], ["es.strategy", "'nes'", "'sep-cma-es'"]),
        (["--set", "es.strategy=snes", "--set", "es.weight_decay=0.1"], ["es.weight_decay", '"snes" takes', "center_lr"]),
        (["--set", "nosuch.key=1"], ["'nosuch'", "policy"]),
        (["--set", "justtext"], ["section.key=value"]),
        (["no/such/preset.toml"], ["no/such/preset.toml", "presets/GROUP/NAME.toml"]),
        (["presets/quick/walkr2d.toml"], ["did you mean 'presets/quick/walker2d.toml'?"]),
        (["--condition", "StS-star"], ["did you mean 'StS*'?"]),
        (["--set", "env.reward=es"], ["env.reward", "walker2d-mujoco", "not to 'walker2d'"]),
        (["--env", "hopper-mujoco", "--set", "env.reward=alive"], ["env.reward", "'standard'", "'alive'"]),
    ],
)
def test_bad_train_input_is_one_line_and_exit_2(tmp_path, args, fragments):
    result = evofeat("train", *args, "--out", tmp_path)
    assert_one_line_error(result, *fragments)
    assert not any(tmp_path.iterdir()), "nothing may be written for bad input"


def test_train_resume_eval_and_protection_of_existing_runs(tmp_path):
    straight = evofeat("train", "--steps", 900, "--seed", 2, "--out", tmp_path / "a", *TINY)
    assert straight.returncode == 0, straight.stderr
    assert "run directory:" in straight.stdout

    short = evofeat("train", "--steps", 400, "--seed", 2, "--out", tmp_path / "b", *TINY)
    assert short.returncode == 0, short.stderr
    run = tmp_path / "b" / "walker2d-EtE-s2"
    resumed = evofeat("resume", run, "--steps", 900, "--backend", "serial")
    assert resumed.returncode == 0, resumed.stderr

    a = RunStore(tmp_path / "a" / "walker2d-EtE-s2").read_metrics()
    b = RunStore(run).read_metrics()
    for rows in (a, b):
        for row in rows:
            row.pop("wall_time")
    assert len(a) >= 3
    np.testing.assert_equal(a, b)  # NaN (no extractor in EtE) equals NaN here

    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    again = evofeat("train", "--steps", 900, "--seed", 2, "--out", tmp_path / "b", *TINY)
    assert_one_line_error(again, "already exists", "evofeat resume")
    assert before == {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}

    evaluated = evofeat("eval", run, "--episodes", 3, "--backend", "serial")
    assert evaluated.returncode == 0, evaluated.stderr
    assert "mean return" in evaluated.stdout and evaluated.stdout.count("episode ") == 3


@pytest.mark.parametrize("command", ["resume", "eval", "replay", "status", "report"])
def test_a_path_that_does_not_exist_is_called_so_not_an_empty_folder(tmp_path, command):
    missing = tmp_path / "no" / "such" / "dir"
    refused = evofeat(command, missing)
    assert_one_line_error(refused, f"{missing} does not exist")
    assert "config.toml" not in refused.stderr


def test_resume_and_eval_refuse_missing_or_corrupt_runs(tmp_path):
    (tmp_path / "empty").mkdir()
    assert_one_line_error(evofeat("resume", tmp_path / "empty"), "empty", "not an evofeat run directory (no config.toml)")

    ok = evofeat("train", "--steps", 100, "--out", tmp_path, *TINY)
    assert ok.returncode == 0, ok.stderr
    run = tmp_path / "walker2d-EtE-s1"
    (run / "checkpoint" / "state.npz").write_bytes(b"not a zip file")
    (run / "best.npz").write_bytes(b"garbage")
    assert_one_line_error(evofeat("resume", run, "--steps", 1000), "corrupted")
    assert_one_line_error(evofeat("eval", run), "corrupted")
    assert (run / "best.npz").read_bytes() == b"garbage"


def test_envs_lists_the_paper_walkers():
    result = evofeat("envs")
    assert result.returncode == 0, result.stderr
    for fragment in ("walker2d", "evofeat/Walker2DBullet-v0", "halfcheetah", "26"):
        assert fragment in result.stdout
    assert result.stderr == ""
    mujoco = [line.split() for line in result.stdout.splitlines() if "-mujoco" in line]
    assert [row[:2] for row in mujoco[:2]] == [["walker2d-mujoco", "evofeat/Walker2d-v5"], ["halfcheetah-mujoco", "evofeat/HalfCheetah-v5"]]
    assert all(row[-2:] == ["standard", "(es)"] for row in mujoco) and len(mujoco) == 5


def test_envs_in_80_columns_shows_every_id_whole_and_says_what_the_reward_column_is():
    from evofeat.envs import ENVIRONMENTS

    result = evofeat("envs", env={"COLUMNS": "80"})
    assert result.returncode == 0, result.stderr
    assert all(len(line) <= 80 for line in result.stdout.splitlines())
    shown = {line.split()[1] for line in result.stdout.splitlines() if line.split()[:1] and line.split()[0] in ENVIRONMENTS}
    assert shown == {info.env_id for info in ENVIRONMENTS.values()}
    assert "reward: the modes of --set env.reward=MODE, default first; -: one reward only" in result.stdout


def test_a_mujoco_task_trains_from_the_command_line_with_the_es_reward(tmp_path):
    result = evofeat("train", "presets/quick/walker2d-mujoco.toml", "--steps", "600", "--set", "env.reward=es", *TINY, "--out", tmp_path)
    assert result.returncode == 0, result.stderr
    run = RunStore(tmp_path / "walker2d-mujoco-EtE-s1")
    assert run.load_config().env.reward == "es" and len(run.read_metrics()) >= 2


def test_presets_resolve_and_validate():
    from evofeat.config import load_config

    for name in ("presets/paper/walker2d.toml", "paper/halfcheetah", "presets/quick/walker2d.toml", "mujoco/ant"):
        config = load_config(name)
        assert config.run.condition == "EtE"
    paper = load_config("presets/paper/walker2d.toml")
    assert paper.run.steps == 50_000_000 and paper.eval.episodes == 1 and paper.eval.post_episodes == 3
    assert np.isclose(paper.es.sigma, 0.02)


def test_a_bare_preset_name_resolves_when_one_preset_has_it(tmp_path):
    from evofeat.config import PRESETS_DIR, resolve_preset_path

    assert resolve_preset_path("mujoco-ete") == PRESETS_DIR / "experiments" / "mujoco-ete.toml"
    assert resolve_preset_path("walker2d-treatments.toml") == PRESETS_DIR / "reproduction" / "walker2d-treatments.toml"
    dry = evofeat("experiment", "quick-walker2d", "--out", tmp_path, "--dry-run")
    assert dry.returncode == 0, dry.stderr
    assert "walker2d EtE" in dry.stdout
    ambiguous = evofeat("train", "walker2d", "--steps", 10, "--out", tmp_path)
    assert_one_line_error(ambiguous, "'walker2d' names several presets", "presets/quick/walker2d.toml", "presets/paper/walker2d.toml")


def test_track_figure_and_its_bad_input(tmp_path):
    ok = evofeat("track", "--out", tmp_path / "track.png")
    assert ok.returncode == 0, ok.stderr
    assert (tmp_path / "track.png").stat().st_size > 10_000
    assert_one_line_error(evofeat("track", "--out", tmp_path / "track.jpg"), "track.jpg", ".png")
    assert_one_line_error(evofeat("track", "--seed", "-3"), "-3")


def test_replay_writes_an_animation_and_refuses_bad_input(tmp_path):
    ok = evofeat("train", "--env", "racecar", "--steps", 300, "--out", tmp_path, *TINY)
    assert ok.returncode == 0, ok.stderr
    run = tmp_path / "racecar-EtE-s1"
    assert_one_line_error(evofeat("replay", run, "--out", tmp_path / "car.avi"), "car.avi", ".gif")
    played = evofeat("replay", run, "--out", tmp_path / "car.gif", "--episodes", 2)
    assert played.returncode == 0, played.stderr
    assert played.stdout.count("episode ") == 2 and (tmp_path / "car.gif").stat().st_size > 0
    (run / "best.npz").unlink()
    assert_one_line_error(evofeat("replay", run), "no best agent yet")


def test_version_and_the_records_of_who_trained_a_run(tmp_path):
    import json

    from evofeat import __version__

    shown = evofeat("--version")
    assert shown.returncode == 0 and shown.stdout.strip() == f"evofeat {__version__}"
    assert evofeat("train", "--steps", 100, "--out", tmp_path, *TINY).returncode == 0
    run = tmp_path / "walker2d-EtE-s1"
    trained = len(RunStore(run).read_metrics())
    assert evofeat("resume", run, "--steps", 400, "--backend", "serial").returncode == 0
    records = [json.loads(line) for line in (run / "records.jsonl").read_text().splitlines()]
    assert [r["action"] for r in records] == ["train", "resume"]
    assert [r["from_generation"] for r in records] == [0, trained]  # each process's share of wall_time
    for r in records:
        assert r["evofeat"] == __version__ and r["torch"] and r["pybullet"] and r["numpy"] and r["host"]
        assert "--steps" in r["command"]


def test_an_environment_of_your_own_by_module_and_id_on_every_worker(tmp_path):
    """tests/reach_env.py registers Reach-v0 when imported; the driver and each spawned worker import
    it from the name alone."""
    here = Path(__file__).parents[1]  # tests/, where reach_env.py is
    result = evofeat(
        "train", "--env", "reach_env:Reach-v0", "--condition", "AE*", "--steps", 3000, "--out", tmp_path,
        "--set", "features.random_episodes=20", "--set", "features.pretrain_epochs=2", "--set", "es.sample_size=3",
        "--backend", "processes", "--workers", 2, cwd=here,
    )
    assert result.returncode == 0, result.stderr
    rows = RunStore(tmp_path / "reach_env_Reach-v0-AE-star-s1").read_metrics()
    assert rows and rows[-1]["steps"] >= 3000 and all(r["best_post_fitness"] <= 0 for r in rows)
    assert_one_line_error(evofeat("train", "--env", "no_such_module:X-v0", "--out", tmp_path), "no_such_module")


def test_help_keeps_the_literal_experiment_table_name():
    shown = evofeat("experiment", "--help")
    assert shown.returncode == 0 and "optional [experiment] grid" in " ".join(shown.stdout.split())  # lines wrap


def test_the_report_that_train_names_next_works_beside_runs_of_another_budget(tmp_path):
    """`report runs` refuses a folder that mixes budgets; the closing line must name one it takes."""
    for seed, steps in ((1, 300), (2, 600)):
        done = evofeat("train", "--env", "CartPole-v1", "--seed", seed, "--steps", steps, "--out", tmp_path, *TINY)
        assert done.returncode == 0, done.stderr
    hinted = re.search(r"`([^`]* report [^`]*)`", done.stdout.splitlines()[-1]).group(1)
    reported = subprocess.run(shlex.split(hinted), capture_output=True, text=True, env=user_env(), timeout=300)
    assert reported.returncode == 0, reported.stderr
    assert (tmp_path / "CartPole-v1-EtE-s2" / "report" / "report.md").is_file()
    assert "(figures of this run)" in done.stdout


HEAVY = ("torch", "pybullet", "mujoco")  # what takes seconds to load, after the first line


def test_train_says_what_it_will_do_at_once_before_torch_and_the_environments_load(tmp_path):
    """The first line (folder, env, condition, seed, budget) comes within seconds, fits an
    80-column terminal, and no heavy module is loaded before it (the import log, -X importtime,
    shares the pipe with stdout, so its lines come in the order they happen)."""
    args = ["train", "--env", "walker2d", "--condition", "StS*", "--seed", "3", "--steps", "5000", "--out", "runs"]
    process = subprocess.Popen(
        [sys.executable, "-X", "importtime", *COMMAND[1:], *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, cwd=tmp_path, env=user_env(COLUMNS="80", PYTHONUNBUFFERED="1"),
    )
    started = time.monotonic()
    try:
        imported = []
        while (line := process.stdout.readline()).startswith("import time:"):
            imported.append(line.rsplit("|", 1)[-1].strip())
        waited = time.monotonic() - started
        header = [line, process.stdout.readline()]
    finally:
        process.kill()
        process.wait()
    assert waited < 5, f"the first line took {waited:.1f} s"
    assert header[0].startswith("run runs/walker2d-StS-star-s3  env walker2d  condition StS*  seed 3"), header
    assert "budget 5,000 steps" in "".join(header) and all(len(line.rstrip("\n")) <= 80 for line in header), header
    assert not [name for name in imported if name.split(".")[0] in HEAVY]
