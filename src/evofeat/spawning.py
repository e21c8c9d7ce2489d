"""Starting spawned processes (rollout workers, an experiment's runs at once) that import only
what their target needs.

multiprocessing's spawn runs the parent's `__main__` again in every child, to find functions
defined there. Under the `evofeat` console script that is evofeat.cli with torch (200 MB per
worker); from `python -` or some notebooks it is a file that does not exist and the child dies.
Every target here lives in an evofeat module, so the children need no `__main__`: while one
starts, multiprocessing sees an empty one. A consequence: an environment registered only in the
user's script is not registered in the workers; name it as `module:id` (gymnasium's convention),
which every worker imports.
"""

from __future__ import annotations

import sys
import types
from multiprocessing.process import BaseProcess


def start_without_main(process: BaseProcess) -> None:
    """process.start(), with the parent's `__main__` hidden from the child's preparation."""
    main = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")  # no __file__, no __spec__: nothing to re-run
    try:
        process.start()
    finally:
        if main is not None:
            sys.modules["__main__"] = main
