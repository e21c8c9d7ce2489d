"""Two chunks in flight per worker process: large chunks and large results at once must not leave
the driver and a worker each waiting for the other to read."""

import threading

import numpy as np

from evofeat.nets.mlp_policy import MLPPolicy
from evofeat.rollout import ProcessBackend
from evofeat.rollout.batch import EpisodeBatch, EvaluatorSpec
from evofeat.rollout.lockstep import LockstepEvaluator


def test_chunks_and_results_larger_than_the_pipe_buffers_do_not_deadlock():
    # a wide policy makes every chunk megabytes; recorded trajectories make every result hundreds of KB
    spec = EvaluatorSpec("evofeat/Walker2DBullet-v0", hidden=1024, max_steps=60, action_noise=0.0)
    reference = LockstepEvaluator(spec)
    policy = MLPPolicy(reference.obs_dim, reference.act_dim, spec.hidden)
    episodes = 320  # 8 chunks of 40 for one worker
    batch = EpisodeBatch(np.zeros((episodes, policy.n_params)), np.arange(episodes), record=True)
    backend = ProcessBackend(spec, 1)
    results = []
    call = threading.Thread(target=lambda: results.append(backend.evaluate(batch)), daemon=True)
    try:
        call.start()
        call.join(timeout=60)
        assert not call.is_alive(), "the driver and its worker wait for each other"
    finally:
        backend.close()
    recorded = results[0].trajectories
    assert sum(o.nbytes + a.nbytes for o, a in recorded[:40]) > 1 << 18  # one chunk's result: > 256 KB
    first = reference.run(EpisodeBatch(batch.params[:1], batch.seeds[:1], record=True))
    np.testing.assert_array_equal(recorded[0][0], first.trajectories[0][0])
