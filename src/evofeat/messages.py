"""The words of messages: counts ('1 worker', '3 workers'), and how a message names the next step.

A command is written as it can be typed in this shell: `make run` starts .venv/bin/evofeat, which
is not on PATH, so a stop message saying `evofeat resume ...` would name a command the shell cannot
find. And it is a command only when evofeat runs as the console command; from Python it is a call
(a notebook user told to run `evofeat resume` or to pass `--out` has to translate; both are the
same operation, evofeat.api under the CLI).
"""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import sys
from pathlib import Path

from evofeat.processes import Stopped


def count(n: int, singular: str, plural: str | None = None) -> str:
    """'1 episode', '2 episodes', '1,000 episodes' (plural: singular + s unless given)."""
    return f"{n:,} {singular if n == 1 else plural or singular + 's'}"


def program() -> str:
    """`evofeat` when that is what the shell finds; else the console script as it was started
    (.venv/bin/evofeat), or `python -m evofeat` with this interpreter."""
    started = sys.argv[0] if sys.argv else ""
    found = shutil.which("evofeat")
    if Path(started).name == "evofeat" and os.path.isfile(started):
        if found is not None and os.path.samefile(found, started):
            return "evofeat"
        return shlex.quote(started)
    if found is not None:
        return "evofeat"
    return f"{shlex.quote(sys.executable)} -m evofeat"


def command(*args: object) -> str:
    """'evofeat resume runs/x', each argument quoted for the shell where it needs to be."""
    return " ".join([program(), *(shlex.quote(str(a)) for a in args)])

_command_line = False


def from_command_line() -> None:
    """Called by the CLI before any command: from then on, messages name commands."""
    global _command_line
    _command_line = True


def resume(path: str | os.PathLike[str], restart: bool = False) -> str:
    if _command_line:  # as the shell can run it (command above)
        return f"`{command('resume', path, *(['--restart'] if restart else []))}`"
    return f"evofeat.resume({str(path)!r}{', restart=True' if restart else ''})"


def new_run() -> str:
    """How to train into another folder instead."""
    return "another --out or --seed" if _command_line else "another out= or seed="


def rerun_resumes() -> str:
    """How a repeated train call continues its run (only the API can: a shell has resume)."""
    return "" if _command_line else ", or pass exist_ok='resume' to train"


def stopped(stop: KeyboardInterrupt, going_on: str) -> str:
    """The one line every stop prints, a run's or an experiment's: why it stopped (Ctrl-C, a
    signal, a closed standard output), then `going_on`, where it stands and how to continue
    ("after generation 7; continue with ...")."""
    if isinstance(stop, Stopped) and stop.signum == signal.SIGPIPE:
        reason = "stopped: standard output was closed (broken pipe)"
    else:
        reason = f"stopped by {stop.args[0]}" if isinstance(stop, Stopped) else "interrupted"
    return f"{reason} {going_on}"
