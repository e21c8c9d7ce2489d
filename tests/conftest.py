"""The fixtures every test folder shares, and which tests are slow (`make test-fast` leaves them out)."""

from pathlib import Path

import pytest

from helpers import tiny

HERE = Path(__file__).parent
# CLI subprocesses, Ray clusters, fault injection and re-computed results: whole folders and files,
# marked here once; single slow tests elsewhere carry @pytest.mark.slow
SLOW = ("cli/", "faults/", "results/", "rundir/test_run_safety.py", "determinism/test_ray_backend.py",
        "determinism/test_episode_history.py")


# tests that start a Ray: one pytest-xdist worker runs them all (`-n 2 --dist loadgroup`), since
# two Rays started at once on one machine contend for its ports and session folder
RAY = ("determinism/test_ray_backend.py", "faults/", "envs/test_mujoco.py::test_a_ray_run")


def pytest_collection_modifyitems(items):
    for item in items:
        where = item.nodeid.removeprefix("tests/")
        if where.startswith(SLOW):
            item.add_marker(pytest.mark.slow)
        if where.startswith(RAY):
            item.add_marker(pytest.mark.xdist_group("ray"))


@pytest.fixture
def tiny_config():
    """tiny(**changes) as a fixture: a walker2d run of a few generations with short episodes."""
    return tiny
