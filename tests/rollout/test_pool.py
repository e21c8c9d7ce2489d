"""The worker pool's scheduling, on a scripted pool: how many chunks a worker holds, which worker
gets the next one, and what a lost worker's chunks become."""

from collections import deque

import numpy as np
import pytest

from evofeat.rollout.batch import EpisodeBatch
from evofeat.rollout.pool import PIPELINE_DEPTH, WorkerLost, WorkerPool


class ScriptedPool(WorkerPool):
    """Workers that answer in order, one chunk per wait; `die` names submissions (by count) whose
    worker dies when it would answer them. Records what each slot held at every submission."""

    def __init__(self, size: int, die: set[int] = frozenset()) -> None:
        self.die, self.submitted, self.held_at_submit = set(die), 0, []
        self.queues: dict[int, deque] = {}
        self.tokens = 0
        super().__init__(size)

    def _start(self, slot):
        self.tokens += 1
        self.queues[slot] = deque([("ready", self.tokens, None)])
        return self.tokens

    def _submit(self, slot, chunk):
        self.submitted += 1
        self.tokens += 1
        self.held_at_submit.append((slot, self._in_flight[slot]))
        self.queues[slot].append(("chunk", self.tokens, (chunk, self.submitted in self.die)))
        return self.tokens

    def _wait(self, tokens, timeout):
        # the slot whose head of queue is oldest answers first: round robin over busy workers
        heads = [q[0] for q in self.queues.values() if q and q[0][1] in tokens]
        return min(heads, key=lambda h: h[1])[1] if heads else None

    def _outcome(self, token):
        slot = next(s for s, q in self.queues.items() if q and q[0][1] == token)
        kind, _, payload = self.queues[slot].popleft()
        if kind == "chunk":
            chunk, dies = payload
            if dies:
                self.queues[slot].clear()
                raise WorkerLost(f"slot {slot} died")
            return int(chunk.seeds[0])
        return None

    def close(self):
        pass


def chunks(n):
    return [EpisodeBatch(params=np.zeros((1, 1)), seeds=np.array([i])) for i in range(n)]


def test_each_worker_holds_at_most_the_pipeline_depth_and_the_emptiest_gets_the_next_chunk():
    pool = ScriptedPool(3)
    assert pool.run(chunks(6)) == list(range(6))  # the workers come up one by one here
    pool.held_at_submit.clear()
    assert pool.run(chunks(20)) == list(range(20))
    assert max(held for _, held in pool.held_at_submit) == PIPELINE_DEPTH - 1
    # with every worker up, each gets one chunk before any gets a second
    first = pool.held_at_submit[:3]
    assert sorted(slot for slot, _ in first) == [0, 1, 2] and all(held == 0 for _, held in first)


def test_a_lost_worker_gives_back_every_chunk_it_held_in_order_and_is_replaced():
    pool = ScriptedPool(2, die={3})  # the 3rd submission's worker dies holding it and one more
    assert pool.run(chunks(9)) == list(range(9))
    assert pool.lost == 1


def test_too_many_losses_in_one_call_end_it():
    pool = ScriptedPool(1, die=set(range(1, 100)))
    with pytest.raises(RuntimeError, match="workers lost"):
        pool.run(chunks(3))
