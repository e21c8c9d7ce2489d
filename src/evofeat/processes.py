"""How evofeat's processes start and stop.

Stopping: SIGTERM and SIGHUP stop evofeat as Ctrl-C does (batch schedulers send SIGTERM before
they kill, and a closed terminal sends SIGHUP). The signal becomes a KeyboardInterrupt in the main thread, so
every `finally` runs, workers are stopped and the last checkpoint stays.

Starting: spawned processes (rollout workers, an experiment's runs at once) import only what their
target needs.

multiprocessing's spawn runs the parent's `__main__` again in every child, to find functions
defined there. Under the `evofeat` console script that is evofeat.cli with torch (200 MB per
worker); from `python -` or some notebooks it is a file that does not exist and the child dies.
Every target here lives in an evofeat module, so the children need no `__main__`: while one
starts, multiprocessing sees an empty one. A consequence: an environment registered only in the
user's script is not registered in the workers; name it as `module:id` (gymnasium's convention),
which every worker imports.
"""

from __future__ import annotations

import os
import signal
import sys
import types
from multiprocessing.process import BaseProcess
from typing import Any, NoReturn

STOPPING_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


class Stopped(KeyboardInterrupt):
    """A stopping signal other than SIGINT arrived."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_stopped(signum: int, frame: object) -> None:
    for sig in STOPPING_SIGNALS:  # one stop: a second signal must not break the clean-up
        signal.signal(sig, signal.SIG_IGN)
    raise Stopped(signum)


def stop_on_signals() -> None:
    """Handle SIGTERM and SIGHUP, except one this process was started ignoring: under `nohup`
    SIGHUP must keep not stopping the run."""
    for sig in STOPPING_SIGNALS:
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, _raise_stopped)


class StdoutGuard:
    """sys.stdout for the consoles of progress and results, on which a reader that went away
    (`evofeat train … | head`) stops the run as SIGPIPE stops other Unix programs: the write that
    failed raises Stopped(SIGPIPE), so the last checkpoint stays and the line that says how to go on
    reaches stderr. Standard output then leads to /dev/null, so no later write (nor the
    interpreter's last flush) fails again. It looks sys.stdout up on each write, as print does."""

    def write(self, text: str) -> int:
        try:
            return sys.stdout.write(text)
        except BrokenPipeError:
            self._reader_gone()

    def flush(self) -> None:
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            self._reader_gone()

    def __getattr__(self, name: str) -> Any:  # isatty, fileno, encoding, ... of the real stream
        return getattr(sys.stdout, name)

    @staticmethod
    def _reader_gone() -> NoReturn:
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):  # a stream without a descriptor
            pass
        raise Stopped(signal.SIGPIPE)


def exit_status(stop: KeyboardInterrupt) -> int:
    """128 + the signal's number, as a shell reports a process killed by it (130 for Ctrl-C)."""
    return 128 + (stop.signum if isinstance(stop, Stopped) else signal.SIGINT)


def start_without_main(process: BaseProcess) -> None:
    """process.start(), with the parent's `__main__` hidden from the child's preparation."""
    main = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")  # no __file__, no __spec__: nothing to re-run
    try:
        process.start()
    finally:
        if main is not None:
            sys.modules["__main__"] = main
