"""TensorBoard scalars of a run (`[log] tensorboard = true`): every metrics.csv column, each
generation, against environment steps, in RUN/tb/.

A resumed run starts again after its last checkpoint, so generations whose events were written
after it come again. The writer opens with a purge step just past the checkpoint's steps (1 for a
run that starts from nothing): TensorBoard then drops the earlier files' events from there on,
and every generation appears once.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from evofeat.errors import EvofeatError

TB_DIR = "tb"
NOT_SCALARS = ("generation", "steps")  # the x-axis and the row's index


def check_tensorboard() -> None:
    """Fail before a run starts, not after its first generation, when the package is missing."""
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        raise EvofeatError(
            "log.tensorboard = true needs the tensorboard package: pip install 'evofeat[tb]'"
        ) from None


class TensorBoardLog:
    """Writes metrics rows as scalars; open it with the steps the run has done so far."""

    def __init__(self, run_dir: str | Path, steps_done: int) -> None:
        check_tensorboard()
        from torch.utils.tensorboard import SummaryWriter

        self._writer = SummaryWriter(str(Path(run_dir) / TB_DIR), purge_step=steps_done + 1)

    def write(self, row: dict[str, Any]) -> None:
        step = int(row["steps"])
        for name, value in row.items():
            if name not in NOT_SCALARS and not math.isnan(float(value)):
                self._writer.add_scalar(name, float(value), global_step=step)
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()
