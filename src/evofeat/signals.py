"""SIGTERM and SIGHUP stop evofeat as Ctrl-C does: batch schedulers send SIGTERM before they kill,
and a closed terminal sends SIGHUP. The signal becomes a KeyboardInterrupt in the main thread, so
every `finally` runs, workers are stopped and the last checkpoint stays."""

from __future__ import annotations

import signal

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


def stop_reason(stop: KeyboardInterrupt) -> str:
    return f"stopped by {stop.args[0]}" if isinstance(stop, Stopped) else "interrupted"


def exit_status(stop: KeyboardInterrupt) -> int:
    """128 + the signal's number, as a shell reports a process killed by it (130 for Ctrl-C)."""
    return 128 + (stop.signum if isinstance(stop, Stopped) else signal.SIGINT)
