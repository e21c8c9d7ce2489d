"""RUN/records.jsonl: one line for every process that trains a run, so a number can be traced to
the code, libraries and machine that made it (a run may be resumed elsewhere)."""

from __future__ import annotations

import importlib.metadata
import json
import platform
import socket
import subprocess
import sys
import time
from pathlib import Path

from evofeat._version import __version__
from evofeat.rundir.kernels import cpu_kernels
from evofeat.rundir.store import RunStore, writing

LIBRARIES = ("numpy", "torch", "pybullet", "gymnasium", "ray", "numba")  # numba: eval.kernels = "numba"
RECORDS_FILE = "records.jsonl"


def git_commit() -> str | None:
    """The commit of the checkout evofeat runs from, with '-dirty' if it has changes; None when
    evofeat is installed from a wheel."""
    source = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(
            ["git", "-C", str(source), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(source), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("-dirty" if dirty else "")


def _version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def record(run_dir: str | Path, action: str) -> None:
    """Append this process's record: what it did (train, resume, experiment), when, where, with
    what, and the checkpoint's generation it goes on from (0: from the start), so that each
    process's share of the run's wall_time is known."""
    store = RunStore(run_dir)
    entry = {
        "action": action,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "from_generation": store.checkpoint_generation() if store.has_checkpoint() else 0,
        "host": socket.gethostname(),
        "command": sys.argv,
        "evofeat": __version__,
        "git_commit": git_commit(),
        "python": platform.python_version(),
        **{name: _version(name) for name in LIBRARIES},
        "eval_kernels": store.load_config().eval.kernels,  # numba's steps have other bits than numpy's
        **cpu_kernels(),
    }
    path = Path(run_dir) / RECORDS_FILE
    with writing(path), open(path, "a") as fh:
        fh.write(json.dumps(entry) + "\n")
