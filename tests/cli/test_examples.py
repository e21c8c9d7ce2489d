"""Every example a user copies runs: each command of each `--help` example and of README.md's code
blocks, and README.md's Python blocks as one notebook, in a fresh folder, in order (a later
command may use an earlier one's run), with tiny budgets (issue 31).

The blocks are read from README.md as it is, so the test follows its rewrites. What is changed to
make them fast and runnable here: budgets (--steps, run.steps, steps= in Python) shrink in
proportion, so a resume to a larger budget stays larger; tiny episodes, populations and
pre-training are appended as --set; every run uses the serial backend (the backends have their own
tests) and one seed of a grid; a module:id env that cannot be imported becomes tests/reach_env.py's;
features.device=cuda becomes cpu on a machine without CUDA; `train` gets --restart, since two
examples may name the same run (they are alternatives, not a script). Shell lines that are not evofeat
commands (make, pip) are not run: they install, and `make test` is what runs this."""

import importlib.util
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

from helpers import COMMAND

ROOT = Path(__file__).parents[2]
TINY_SETS = [
    "es.sample_size=3", "eval.max_steps=40", "eval.post_episodes=2", "features.random_episodes=10",
    "features.pretrain_epochs=1", "features.continual_epochs=1", "features.hidden=8",
]
WITH_SETS = ("train", "plan", "experiment")  # the commands that take --set
WITH_BACKEND = ("train", "resume", "experiment", "eval")
SHELL_INFOS = ("", "sh", "bash", "shell", "console")
STAND_IN_ENV = "reach_env:Reach-v0"


def tiny_steps(steps: int) -> int:
    return max(200, steps // 2500)


def fenced_blocks(text: str) -> list[tuple[str, str]]:
    """(info string, body) of each ``` block."""
    return [(m.group(1).strip().lower(), m.group(2)) for m in re.finditer(r"^```([^\n]*)\n(.*?)^```", text, re.M | re.S)]


def command_of(line: str) -> list[str] | None:
    """The arguments of an evofeat command line (comments dropped, a leading $ too), or None."""
    line = line.strip().removeprefix("$ ")
    if not line.startswith(("evofeat ", "python -m evofeat")):
        return None
    words = shlex.split(line, comments=True)
    if words[:3] == ["python", "-m", "evofeat"]:
        words = ["evofeat", *words[3:]]
    return words[1:] if words and words[0] == "evofeat" else None


def readme_commands() -> list[list[str]]:
    text = (ROOT / "README.md").read_text()
    lines = [line for info, body in fenced_blocks(text) if info in SHELL_INFOS for line in body.replace("\\\n", " ").splitlines()]
    return [args for args in map(command_of, lines) if args is not None]


def help_commands() -> list[list[str]]:
    import typer

    from evofeat.cli import app

    group = typer.main.get_command(app)
    found = []
    for name, command in group.commands.items():
        for line in (command.help or "").splitlines():
            line = line.strip().removeprefix("Examples:").removeprefix("Example:").strip()
            args = command_of(line) if line.startswith("evofeat ") else None
            if args is not None:
                assert args[0] == name, f"`evofeat {name} --help` shows an example of another command: {line}"
                found.append(args)
    return found


def tiny(args: list[str]) -> list[str]:
    """The command with tiny budgets, runnable here (see the module docstring)."""
    command, out, i = args[0], [], 0
    while i < len(args):
        flag, value = args[i], args[i + 1] if i + 1 < len(args) else None
        if flag == "--steps":
            out += [flag, str(tiny_steps(int(value)))]
        elif flag == "--seeds":
            out += [flag, re.split(r"[,-]", value)[0]]
        elif flag == "--backend":
            out += [flag, "serial"]
        elif flag == "--ray-address":
            pass
        elif flag in ("--parallel-runs", "--workers-per-run"):
            out += [flag, str(min(int(value), 2 if flag == "--parallel-runs" else 1))]
        elif flag == "--episodes":
            out += [flag, str(min(int(value), 3))]
        elif flag == "--env" and ":" in value and importlib.util.find_spec(value.split(":")[0].split(".")[0]) is None:
            out += [flag, STAND_IN_ENV]
        elif flag == "--set":
            key, _, setting = value.partition("=")
            if key == "run.steps":
                setting = str(tiny_steps(int(setting)))
            if key == "features.device" and setting.startswith("cuda") and not _cuda():
                setting = "cpu"
            out += [flag, f"{key}={setting}"]
        else:
            out.append(flag)
            i += 1
            continue
        i += 2
    given = set(out)
    if command in ("train", "plan") and "--steps" not in given:
        out += ["--steps", "400"]
    if command == "train":  # the examples are alternatives, not a script: two may train the same run
        out.append("--restart")
    if command == "experiment":
        if not any(a.startswith("run.steps=") for a in out):
            out += ["--set", "run.steps=400"]
        if "--seeds" not in given:
            out += ["--seeds", "1"]
    if command in WITH_SETS:
        out += [word for setting in TINY_SETS for word in ("--set", setting)]
    if command in WITH_BACKEND and "--backend" not in given:
        out += ["--backend", "serial"]
    return out


def _cuda() -> bool:
    import torch

    return torch.cuda.is_available()


def run_all(commands: list[list[str]], cwd: Path) -> None:
    env = dict(os.environ, COLUMNS="200", PYTHONPATH=os.pathsep.join([str(ROOT / "src"), str(ROOT / "tests")]))
    for args in commands:
        done = subprocess.run([*COMMAND, *tiny(args)], cwd=cwd, capture_output=True, text=True, env=env, timeout=600)
        shown = shlex.join(["evofeat", *args])
        assert done.returncode == 0, f"`{shown}` (run as `{shlex.join(tiny(args))}`) failed:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"


def test_every_help_example_runs(tmp_path):
    commands = help_commands()
    assert {args[0] for args in commands} >= {"train", "resume", "eval", "plan", "experiment", "report"}
    run_all(commands, tmp_path)


def test_every_readme_command_runs(tmp_path):
    """From a copy of the repository's results/, as a clone's root has them: the README reports them."""
    commands = readme_commands()
    assert commands, "README.md shows no evofeat command"
    shutil.copytree(ROOT / "results", tmp_path / "results")
    run_all(commands, tmp_path)


def test_the_readme_python_blocks_run_as_one_notebook(tmp_path):
    blocks = [body for info, body in fenced_blocks((ROOT / "README.md").read_text()) if info in ("python", "py")]
    assert blocks, "README.md shows no Python"
    script = "\n".join(blocks)
    script = re.sub(r"(\bsteps\s*=\s*|\"run\.steps\":\s*)([\d_]+)", lambda m: m.group(1) + str(tiny_steps(int(m.group(2)))), script)
    (tmp_path / "notebook.py").write_text(script)
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    for _ in range(2):  # as a user runs it again: the example must not refuse its own run
        done = subprocess.run([sys.executable, "notebook.py"], cwd=tmp_path, capture_output=True, text=True, env=env, timeout=600)
        assert done.returncode == 0, done.stderr[-3000:]
