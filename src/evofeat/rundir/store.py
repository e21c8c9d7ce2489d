"""The run directory (DESIGN §7): config.toml, metrics.csv, checkpoint/, best.npz.

Checkpoints and agents are flat npz archives of arrays, loaded with allow_pickle=False, written to
a temporary file and renamed into place, so an interrupted write never leaves a broken file.
"""

from __future__ import annotations

import csv
import io
import math
import os
import shutil
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from evofeat import messages
from evofeat.config import Config, build_config, read_toml
from evofeat.errors import EvofeatError, WriteFailed
from evofeat.rundir.arrays import flatten, nest
from evofeat.rundir.runlock import RunHeld, RunLock, holder

# NaN without an extractor; feature_drift is 0 for a frozen one
FEATURE_COLUMNS = ("feature_mse_policy", "feature_mse_buffer", "feature_train_time", "feature_drift")
COUNT_COLUMNS = ("generation", "steps", "steps_es", "steps_post", "steps_features")
METRICS_COLUMNS = (
    *COUNT_COLUMNS,
    "best_post_fitness",
    "gen_post_fitness",
    "gen_best_fitness",
    "gen_mean_fitness",
    "center_norm",
    *FEATURE_COLUMNS,
    "wall_time",
)
MISSING_COLUMNS = {"feature_drift": math.nan}  # what a table written before a column existed reads as


class RunExists(EvofeatError):
    """The run directory to create is already there; `held_by` names the process training it, if
    one does (then `resume` would be refused too, so the message says who holds it instead)."""

    def __init__(self, path: Path, held_by: str | None = None) -> None:
        self.path, self.held_by = path, held_by
        if held_by is not None:
            message = f"{path} is being trained by another process ({held_by}): wait for it, or stop that process first"
        else:
            message = (
                f"run directory {path} already exists: continue it with {messages.resume(path)}"
                f"{messages.rerun_resumes()}, or choose {messages.new_run()}"
            )
        super().__init__(message)


@contextmanager
def writing(path: Path, tmp: Path | None = None) -> Iterator[None]:
    """An OSError while `path` is written (through `tmp`, then removed) becomes WriteFailed."""
    try:
        yield
    except OSError as err:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise WriteFailed(path, err) from None


def run_name(config: Config) -> str:
    env = config.run.env.replace("/", "_").replace(":", "_")  # module:id envs too
    condition = config.condition.slug
    return f"{env}-{condition}-s{config.run.seed}"


def save_npz_atomic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Written beside `path` under a name of this process's own (two experiment processes may
    save the same pre-training at once) and renamed into place."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    with writing(path, tmp):
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)


def load_npz(path: Path) -> dict[str, np.ndarray]:
    """The arrays of an npz file evofeat wrote. What numpy says of a file that is not one would
    mislead: it reads anything that is not a zip archive as pickled data and suggests loading it
    unsafely, and evofeat never writes pickles."""
    if not path.is_file():
        raise EvofeatError(f"{path} does not exist")
    if not zipfile.is_zipfile(path):
        raise EvofeatError(f"{path} is not a valid npz file (not a zip archive): it is corrupted or not an evofeat file")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except ValueError as err:
        if "allow_pickle" in str(err):
            raise EvofeatError(f"{path} holds pickled objects, which evofeat never writes: it is not an evofeat file") from None
        raise EvofeatError(f"{path} is corrupted ({err})") from None
    except (OSError, zipfile.BadZipFile, EOFError) as err:
        raise EvofeatError(f"{path} is corrupted ({err})") from None


class RunStore:
    """One run's directory; knows nothing about how training works."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    config_path = property(lambda self: self.path / "config.toml")
    metrics_path = property(lambda self: self.path / "metrics.csv")
    checkpoint_path = property(lambda self: self.path / "checkpoint" / "state.npz")
    best_path = property(lambda self: self.path / "best.npz")
    early_stop_path = property(lambda self: self.path / "early_stop.toml")

    @classmethod
    def create(cls, path: str | os.PathLike[str], config: Config) -> RunStore:
        """A new run directory. config.toml appears whole and only once: of two processes creating
        the same run, one gets RunExists."""
        store = cls(path)
        if store.config_path.exists():  # a folder another process is creating has no config.toml yet
            raise RunExists(store.path, holder(store.path))
        tmp = store.path / f"config.toml.{os.getpid()}.tmp"
        with writing(store.config_path, tmp):
            (store.path / "checkpoint").mkdir(parents=True, exist_ok=True)
            tmp.write_text(tomli_w.dumps(config.to_toml_dict()))
            try:
                os.link(tmp, store.config_path)  # fails if it exists: exclusive and atomic
            except FileExistsError:
                raise RunExists(store.path, holder(store.path)) from None
            finally:
                tmp.unlink(missing_ok=True)
        return store

    def lock(self) -> RunLock:
        """Hold the run for writing; EvofeatError naming the holder if another process does."""
        try:
            return RunLock(self.path).acquire()
        except RunHeld as err:
            raise EvofeatError(str(err)) from None

    def save_config(self, config: Config) -> None:
        """Replace config.toml atomically (resume --steps records the new budget)."""
        tmp = self.config_path.with_name("config.toml.tmp")
        with writing(self.config_path, tmp):
            tmp.write_text(tomli_w.dumps(config.to_toml_dict()))
            os.replace(tmp, self.config_path)

    def raise_budget(self, steps: int) -> None:
        """Record a larger budget in config.toml: the run goes on from where it ended, with the
        numbers of a run given that budget from the start (the budget decides only where it stops)."""
        made = self.load_config()
        self.save_config(made.model_copy(update={"run": made.run.model_copy(update={"steps": steps})}))

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> RunStore:
        store = cls(path)
        if not store.path.exists():  # a typo in the path, not a folder that lost its config.toml
            raise EvofeatError(f"run directory {store.path} does not exist")
        if not store.config_path.is_file():
            raise EvofeatError(f"{store.path} is not an evofeat run directory (no config.toml)")
        return store

    def load_config(self) -> Config:
        return build_config(read_toml(self.config_path), unversioned=1)

    def append_metrics(self, row: dict[str, Any]) -> None:
        """One row, appended whole or not at all: a write that fails half-way (a full disk) is cut
        off again, so metrics.csv stays one whole row per generation. A table written before a
        column existed is first rewritten with today's columns, the new ones NaN."""
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=METRICS_COLUMNS)
        if not self.metrics_path.exists():
            writer.writeheader()
        elif self._header() != list(METRICS_COLUMNS):
            self._write_metrics(self.read_metrics())
        writer.writerow({k: row[k] for k in METRICS_COLUMNS})
        data = text.getvalue().encode()
        with writing(self.metrics_path):
            fd = os.open(self.metrics_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                end = os.lseek(fd, 0, os.SEEK_END)
                try:
                    written = 0
                    while written < len(data):
                        written += os.write(fd, data[written:])
                except OSError:
                    os.ftruncate(fd, end)
                    raise
            finally:
                os.close(fd)

    def read_metrics(self) -> list[dict[str, float]]:
        """The rows of metrics.csv, refused unless they are generations 1..G in order (two
        writers or a hand edit would otherwise feed figures and tests silently)."""
        if not self.metrics_path.exists():
            return []
        text = self.metrics_path.read_text()
        if not text.endswith("\n"):  # a row cut short by a killed process: it was never finished
            text = text[: text.rfind("\n") + 1]
        try:
            rows = [
                {**MISSING_COLUMNS, **{k: float(v) for k, v in row.items()}}
                for row in csv.DictReader(io.StringIO(text, newline=""))
            ]
        except (ValueError, TypeError) as err:
            raise EvofeatError(f"{self.metrics_path} is not a metrics table ({err})") from None
        generations = [row.get("generation") for row in rows]
        if generations != list(range(1, len(rows) + 1)):
            at = next(i for i, g in enumerate(generations) if g != i + 1)
            raise EvofeatError(
                f"{self.metrics_path} is not one row per generation 1..{len(rows)} "
                f"(row {at + 1} is generation {generations[at]}); it was written by two processes or edited"
            )
        return rows

    def truncate_metrics(self, generation: int) -> None:
        """Drop rows past the checkpoint (written before a crash prevented the checkpoint)."""
        if not self.metrics_path.exists():
            return
        self._write_metrics([r for r in self.read_metrics() if r["generation"] <= generation])

    def _header(self) -> list[str]:
        with open(self.metrics_path, newline="") as fh:
            return next(csv.reader(fh), [])

    def _write_metrics(self, rows: list[dict[str, float]]) -> None:
        tmp = self.metrics_path.with_name("metrics.csv.tmp")
        with writing(self.metrics_path, tmp):
            with open(tmp, "w", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=METRICS_COLUMNS)
                writer.writeheader()
                for row in rows:
                    writer.writerow({k: int(row[k]) if k in COUNT_COLUMNS else row[k] for k in METRICS_COLUMNS})
            os.replace(tmp, self.metrics_path)

    def clear(self) -> None:
        """Forget everything the run recorded (a restart from zero): metrics, checkpoint, best
        agent, traces and TensorBoard events; config.toml and records.jsonl stay."""
        for path in (self.metrics_path, self.checkpoint_path, self.best_path):
            path.unlink(missing_ok=True)
        for folder in ("trace", "tb"):
            shutil.rmtree(self.path / folder, ignore_errors=True)

    def has_checkpoint(self) -> bool:
        return self.checkpoint_path.is_file()

    def save_checkpoint(self, state: dict[str, dict[str, np.ndarray]]) -> None:
        save_npz_atomic(self.checkpoint_path, flatten(state))

    def load_checkpoint(self) -> dict[str, dict[str, np.ndarray]]:
        return nest(load_npz(self.checkpoint_path))

    def checkpoint_generation(self) -> int:
        """The generation the checkpoint holds (0 during pre-training), read alone: a stop names
        it, and it can be behind the trainer's, whose generation under way was abandoned."""
        with np.load(self.checkpoint_path, allow_pickle=False) as data:
            return int(data["es/generation"])

    def save_early_stop(self, record: dict[str, Any]) -> None:
        """Why and where an early-stop rule ended the run, and under which budget: `status` and a
        resume read it as finished."""
        tmp = self.early_stop_path.with_name(f"early_stop.toml.{os.getpid()}.tmp")
        tmp.write_text(tomli_w.dumps(record))
        os.replace(tmp, self.early_stop_path)

    def load_early_stop(self) -> dict[str, Any] | None:
        return read_toml(self.early_stop_path) if self.early_stop_path.is_file() else None

    def save_best(self, agent: dict[str, np.ndarray]) -> None:
        save_npz_atomic(self.best_path, agent)

    def trace_path(self, generation: int) -> Path:
        return self.path / "trace" / f"gen-{generation:06d}.npz"

    def save_trace(self, generation: int, arrays: dict[str, np.ndarray]) -> None:
        """Per-episode seeds and results of one generation ([run] trace): when two runs that should
        agree do not, the first differing episode says where to look."""
        path = self.trace_path(generation)
        path.parent.mkdir(exist_ok=True)
        save_npz_atomic(path, arrays)

    def load_best(self) -> dict[str, np.ndarray]:
        if not self.best_path.is_file():
            raise EvofeatError(f"{self.path} has no best agent yet (best.npz is written after the first generation)")
        return load_npz(self.best_path)
