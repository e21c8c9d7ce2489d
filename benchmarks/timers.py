"""Timers wrapped around functions in a benchmark's child trainings, so that evofeat itself carries
no timer code (physics_share.py, condition_cost.py).

A `Timers` sums the time spent in each wrapped function by part. A child training is a process of
its own (`run_child`); spawned workers install their timers from a `sitecustomize` that
`worker_hook` puts on their path, and every timed process writes its sums as JSON into a folder
whose path the child's environment carries.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent


class Timers:
    """Seconds spent in wrapped functions, and their calls, by part.

    `less` parts timed inside a wrapped call are subtracted from its own part (the env's step less
    the physics within it). With `nested=True` every wrapped call inside another counts for its own
    part only: the outer call's part gets its time less that of the timed calls it made, unless the
    outer one was wrapped `whole`: then the calls inside it are its own."""

    def __init__(self, parts: Iterable[str], nested: bool = False) -> None:
        self.clock = time.perf_counter
        self.sums = dict.fromkeys(parts, 0.0)
        self.calls = dict.fromkeys(self.sums, 0)
        self.started = self.clock()
        self._nested = nested
        self._inner = [0.0]  # per open call: seconds of the timed calls inside it (nested)
        self._whole = 0  # open `whole` calls

    def wrap(self, function: Callable, part: str, less: Iterable[str] = (), whole: bool = False) -> Callable:
        less = tuple(less)
        sums, calls, clock = self.sums, self.calls, self.clock

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            if self._whole:
                return function(*args, **kwargs)
            begin = clock()
            before = sum(sums[p] for p in less)
            if self._nested:
                self._inner.append(0.0)
            self._whole += whole
            try:
                return function(*args, **kwargs)
            finally:
                self._whole -= whole
                elapsed = clock() - begin
                own = elapsed - (sum(sums[p] for p in less) - before)
                if self._nested:
                    own -= self._inner.pop()
                    self._inner[-1] += elapsed
                sums[part] += own
                calls[part] += 1

        return wrapper

    def patch(self, owner: Any, name: str, part: str, less: Iterable[str] = (), whole: bool = False) -> None:
        """`owner.name` (a function of a module or class) wrapped in place."""
        setattr(owner, name, self.wrap(getattr(owner, name), part, less, whole))

    def dump(self, out_dir: str | os.PathLike[str], **extra: float) -> None:
        """The sums, the time since the timers started, the process's CPU time and the calls (as
        `calls`, by part), to out_dir/<pid>.json."""
        record = dict(self.sums, total=self.clock() - self.started, cpu=time.process_time(), calls=self.calls, **extra)
        Path(out_dir, f"{os.getpid()}.json").write_text(json.dumps(record))


def worker_hook(folder: Path, variable: str, module: str, function: str) -> Path:
    """A folder holding a `sitecustomize` that, in a spawned worker whose environment has
    `variable`, imports benchmarks/`module` and calls `function(os.environ[variable])`: workers
    import it at start-up, and so install their timers themselves."""
    folder.mkdir(parents=True, exist_ok=True)
    folder.joinpath("sitecustomize.py").write_text(
        "import os, sys\n"
        f"if os.environ.get({variable!r}) and '--multiprocessing-fork' in sys.argv:\n"
        f"    sys.path.insert(0, {str(HERE)!r})\n"
        f"    import {module}\n"
        f"    {module}.{function}(os.environ[{variable!r}])\n"
    )
    return folder


def start_child(command: list[str], path: Iterable[str | os.PathLike[str]], variables: dict[str, str]) -> subprocess.Popen:
    """`command` in a process of its own with `path` as its PYTHONPATH (the hook first, then the
    tree) and `variables` added to its environment; its stdout is piped."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(os.path.abspath(p) for p in path), **variables)
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def child_result(process: subprocess.Popen) -> dict[str, Any]:
    """The JSON line a child printed last, once it has ended (its stderr raised if it failed)."""
    out, err = process.communicate()
    if process.returncode:
        raise RuntimeError(f"{' '.join(process.args)} failed ({process.returncode}):\n{err}")
    return json.loads(out.strip().splitlines()[-1])


def run_child(command: list[str], path: Iterable[str | os.PathLike[str]], variables: dict[str, str]) -> dict[str, Any]:
    return child_result(start_child(command, path, variables))


def records(folder: Path) -> list[dict[str, float]]:
    """What the timed processes wrote into `folder`."""
    return [json.loads(p.read_text()) for p in folder.glob("*.json")]


def python(script: str, *args: str) -> list[str]:
    """The command that runs benchmarks/`script` with this interpreter."""
    return [sys.executable, str(HERE / script), *args]
