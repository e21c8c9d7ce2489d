"""Ray nodes going away under a run (issue 17), on a ray.cluster_utils.Cluster: a head without
CPUs and worker nodes of one CPU each, the run a real `evofeat train` joining it."""

import importlib.util
import signal
import time

import numpy as np
import pytest

from evofeat.rundir.store import RunStore
from helpers import TINY_SETS, evofeat, start, wait_for
from helpers import metrics_without_time as comparable

pytestmark = pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs the ray extra")

TINY = [*TINY_SETS, "--seed", 4]
BOUND_S = 5


@pytest.fixture
def cluster():
    from ray.cluster_utils import Cluster

    made = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
    nodes = [made.add_node(num_cpus=1) for _ in range(2)]
    yield made, nodes
    made.shutdown()


def train_on(cluster, out, steps, bound=BOUND_S):
    made, _ = cluster
    return start(
        "train", "--steps", steps, "--out", out, *TINY, "--backend", "ray", "--workers", 2,
        "--ray-address", made.address, "--set", f"parallel.lost_workers_timeout_s={bound}",
    )


def generations(run):
    try:
        return len(RunStore(run).read_metrics())
    except Exception:  # noqa: BLE001 - a row being written
        return 0


def test_losing_every_worker_node_stops_within_the_bound_and_resume_finishes_on_local_ray(tmp_path, cluster):
    made, nodes = cluster
    process = train_on(cluster, tmp_path, 1_000_000)
    run = tmp_path / "walker2d-EtE-s4"
    wait_for(lambda: generations(run) >= 2, timeout=180)
    for node in nodes:
        made.remove_node(node, allow_graceful=False)
    lost = time.monotonic()
    _, err = process.communicate(timeout=120)
    took = time.monotonic() - lost
    assert process.returncode == 1, err
    assert "Ray lost all nodes able to run workers" in err and f"evofeat resume {run}" in err
    assert "Traceback" not in err
    assert took < BOUND_S + 60, took
    done = RunStore(run).read_metrics()[-1]["steps"]
    resumed = evofeat("resume", run, "--steps", int(done) + 400, "--ray-address", "local", "--workers", 2)
    assert resumed.returncode == 0, resumed.stderr
    assert RunStore(run).read_metrics()[-1]["steps"] >= done + 400


def test_losing_one_of_two_nodes_goes_on_with_the_other_and_the_same_numbers(tmp_path, cluster):
    made, nodes = cluster
    steps = 8000
    reference = evofeat("train", "--steps", steps, "--out", tmp_path / "ref", *TINY, "--backend", "processes", "--workers", 2)
    assert reference.returncode == 0, reference.stderr
    process = train_on(cluster, tmp_path / "ray", steps)
    run = tmp_path / "ray" / "walker2d-EtE-s4"
    wait_for(lambda: generations(run) >= 2, timeout=180)
    made.remove_node(nodes[0], allow_graceful=False)
    at_loss = generations(run)
    _, err = process.communicate(timeout=300)
    assert process.returncode == 0, err
    assert at_loss < len(comparable(run)), "the node must go while the run is under way"
    np.testing.assert_equal(comparable(run), comparable(tmp_path / "ref" / "walker2d-EtE-s4"))


def test_ctrl_c_stops_a_run_waiting_for_workers_that_cannot_come(tmp_path, cluster):
    made, nodes = cluster
    process = train_on(cluster, tmp_path, 1_000_000, bound=600)
    run = tmp_path / "walker2d-EtE-s4"
    wait_for(lambda: generations(run) >= 2, timeout=180)
    for node in nodes:
        made.remove_node(node, allow_graceful=False)
    time.sleep(3)  # the driver now waits for actors no node can take
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert f"evofeat resume {run}" in err


@pytest.fixture
def wide_cluster():
    """A head without CPUs and three nodes of two CPUs: room for two trainer actors and their
    workers after losing a node."""
    from ray.cluster_utils import Cluster

    made = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
    nodes = [made.add_node(num_cpus=2) for _ in range(3)]
    yield made, nodes
    made.shutdown()


def test_a_grid_on_a_cluster_trains_its_runs_in_ray_actors_and_losing_a_node_keeps_the_numbers(tmp_path, wide_cluster):
    """experiment --parallel-runs 2 --backend ray --ray-address: the run takers are Ray actors (their
    records name Ray's worker process, not the command), a node goes away mid-grid, and every run's metrics
    equal a sequential experiment's on the process pool."""
    import json

    made, nodes = wide_cluster
    grid = tmp_path / "grid.toml"
    grid.write_text(
        "[run]\nsteps = 3000\n[es]\nsample_size = 3\n[eval]\nmax_steps = 40\npost_episodes = 2\n"
        "[features]\nhidden = 8\nrandom_episodes = 20\npretrain_epochs = 2\ncontinual_epochs = 2\nreplace_fraction = 0.05\n"
        '[experiment]\nconditions = ["EtE", "StS*"]\nseeds = "1-2"\n'
    )
    sequential = evofeat("experiment", grid, "--out", tmp_path / "seq", "--backend", "processes", "--workers", 2)
    assert sequential.returncode == 0, sequential.stderr
    process = start(
        "experiment", grid, "--out", tmp_path / "ray", "--parallel-runs", 2, "--workers-per-run", 1,
        "--backend", "ray", "--ray-address", made.address,
    )
    wait_for(lambda: generations(tmp_path / "ray" / "walker2d-EtE-s1") >= 2 or generations(tmp_path / "ray" / "walker2d-EtE-s2") >= 2)
    made.remove_node(nodes[0], allow_graceful=False)
    _, err = process.communicate(timeout=300)
    assert process.returncode == 0, err
    for run in sorted((tmp_path / "seq").glob("walker2d-*")):
        np.testing.assert_equal(comparable(tmp_path / "ray" / run.name), comparable(run), err_msg=run.name)
        records = [json.loads(line) for line in (tmp_path / "ray" / run.name / "records.jsonl").read_text().splitlines()]
        assert records and all("default_worker" in " ".join(r["command"]) for r in records), records
