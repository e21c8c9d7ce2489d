"""Training throughput against the raw environment (not a test: prints numbers, asserts nothing).

(a) random actions in the raw environment, W processes in parallel, resets included;
(b) a training run per condition with W workers of the chosen backend for the same number of steps;
(r) the like-for-like baseline: every episode of (b)'s generations replayed in the raw environment
    with the actions it took (same seeds, so the same physics: a standing walker's contacts cost
    more than a random one's falls), W processes in parallel; training / replay is what evofeat
    costs on top of the physics;
(g) the same replay with the training's barriers: each backend call's episodes replayed together,
    shares balanced with their lengths known, the next call only when all are done; training / (g)
    is what evofeat's per-step work costs, (g) / (r) what a synchronous generation on W workers
    costs even with no evofeat work at all;
(c) with W = 1 and 2: the scaling efficiency, throughput(2) / (2 x throughput(1)).
`busy` is the workers' CPU time over W x the generations' wall time: what a generation's barrier
(its last episodes, then the driver's work) and the driver's own CPU time leave of the cores.
All run in this invocation on the same cores, so their ratios are meaningful on a noisy machine.

    python benchmarks/throughput.py --env walker2d --steps 200000 --workers 1,2 --backend ray --conditions EtE,StS
    python benchmarks/throughput.py --steps 100000 --workers 2 --conditions EtE,StS --repeats 3
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import tempfile
import time

import numpy as np


def random_steps(env_id: str, steps: int, seed: int) -> tuple[float, int]:
    """Seconds for `steps` random-action steps (resets on episode end) and the number of episodes."""
    os.environ.update({k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")})
    import evofeat  # noqa: F401
    from evofeat.envs.make import make_env

    env = make_env(env_id)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    limit = env.spec.max_episode_steps or 1000
    actions = rng.uniform(env.action_space.low, env.action_space.high, (steps,) + env.action_space.shape)
    episodes, length = 1, 0
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        length += 1
        if terminated or truncated or length >= limit:
            env.reset(seed=seed + episodes)
            episodes, length = episodes + 1, 0
    return time.perf_counter() - start, episodes


def raw_throughput(env_id: str, steps: int, workers: int) -> tuple[float, float]:
    per_worker = steps // workers
    with mp.get_context("spawn").Pool(workers) as pool:
        pool.starmap(random_steps, [(env_id, 2000, 100 + i) for i in range(workers)])  # warm-up
        start = time.perf_counter()
        results = pool.starmap(random_steps, [(env_id, per_worker, i * 7919) for i in range(workers)])
        wall = time.perf_counter() - start
    episodes = sum(r[1] for r in results)
    return per_worker * workers / wall, per_worker * workers / episodes


def replay_episodes(env_id: str, episodes: list[tuple[int, np.ndarray]], env=None) -> float:
    """Seconds to replay `episodes` (seed, actions) in the raw environment (`env`, or a new one):
    reset with the seed, then step the recorded actions."""
    os.environ.update({k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")})
    import evofeat  # noqa: F401
    from evofeat.envs.make import make_env

    env = env if env is not None else make_env(env_id)
    start = time.perf_counter()
    for seed, actions in episodes:
        env.reset(seed=seed)
        for a in actions:
            env.step(a)
    return time.perf_counter() - start


def balanced(lengths: list[int], workers: int) -> list[list[int]]:
    """Indices of `lengths` in `workers` shares of nearly equal sums: longest first, each to the
    lightest share (the lengths are known here, as no scheduler knows them beforehand)."""
    shares: list[list[int]] = [[] for _ in range(workers)]
    loads = [0] * workers
    for i in sorted(range(len(lengths)), key=lambda i: -lengths[i]):
        lightest = loads.index(min(loads))
        shares[lightest].append(i)
        loads[lightest] += lengths[i]
    return shares


def replay_throughput(env_id: str, episodes: list[tuple[int, np.ndarray]], workers: int) -> float:
    """Steps/s of replaying `episodes` on `workers` processes, shares balanced by steps."""
    shares = balanced([len(a) for _, a in episodes], workers)
    with mp.get_context("spawn").Pool(workers) as pool:
        pool.starmap(replay_episodes, [(env_id, [episodes[i] for i in share[:3]]) for share in shares])  # warm-up
        start = time.perf_counter()
        pool.starmap(replay_episodes, [(env_id, [episodes[i] for i in share]) for share in shares])
        wall = time.perf_counter() - start
    return sum(len(a) for _, a in episodes) / wall


def _replay_server(conn, env_id: str) -> None:
    """A replay process: receive every episode once, then replay the shares it is sent, each
    answered with its seconds, until the driver hangs up."""
    from evofeat.envs.make import make_env

    episodes = conn.recv()
    env = make_env(env_id)
    replay_episodes(env_id, episodes[:3], env)  # warm-up
    conn.send(0.0)
    try:
        while True:
            conn.send(replay_episodes(env_id, [episodes[i] for i in conn.recv()], env))
    except EOFError:
        pass


def replay_calls_throughput(env_id: str, episodes: list[tuple[int, np.ndarray]], calls: list[int], workers: int) -> float:
    """Steps/s of replaying `episodes` call by call (`calls[k]`: the call of episode k), each
    call's shares balanced by steps and waited for: the training's barriers without its work.
    Each process holds every episode beforehand and a call sends it indices over a pipe, so a
    barrier costs little more than the wait for its last share."""
    by_call: dict[int, list[int]] = {}
    for k, call in enumerate(calls):
        by_call.setdefault(call, []).append(k)
    context = mp.get_context("spawn")
    pipes, processes = [], []
    for _ in range(workers):
        parent, child = context.Pipe()
        process = context.Process(target=_replay_server, args=(child, env_id), daemon=True)
        process.start()
        parent.send(episodes)
        pipes.append(parent)
        processes.append(process)
    for conn in pipes:
        conn.recv()
    start = time.perf_counter()
    for members in by_call.values():
        shares = balanced([len(episodes[k][1]) for k in members], workers)
        for conn, share in zip(pipes, shares):
            conn.send([members[i] for i in share])
        for conn in pipes:
            conn.recv()
    wall = time.perf_counter() - start
    for conn, process in zip(pipes, processes):
        conn.close()
        process.join()
    return sum(len(a) for _, a in episodes) / wall


class Recording:
    """A backend that keeps every policy-driven batch it runs, to replay them afterwards."""

    def __init__(self, inner) -> None:
        self.inner, self.workers, self.batches = inner, inner.workers, []
        self.calls: list[int] = []  # per kept batch, the number of the call it came in
        self._count = 0

    def evaluate(self, batch):
        return self.evaluate_many([batch])[0]

    def evaluate_many(self, batches):
        kept = [b for b in batches if not b.random_actions]
        self.batches.extend(kept)
        self.calls.extend([self._count] * len(kept))
        self._count += 1
        return self.inner.evaluate_many(batches)

    def close(self) -> None:
        self.inner.close()

    def episodes(self) -> tuple[list[tuple[int, np.ndarray]], list[int]]:
        """(seed, actions) of every kept episode, by running its batch again with recording on
        (each episode depends on its parameters, seed and normalisation alone), and the number of
        the call each came in."""
        from dataclasses import replace

        out, calls = [], []
        for batch, call in zip(self.batches, self.calls):
            recorded = self.inner.evaluate(replace(batch, record=True)).trajectories
            out += [(int(seed), actions) for seed, (_, actions) in zip(batch.seeds, recorded)]
            calls += [call] * len(batch)
        return out, calls


def training_throughput(
    env: str, condition: str, steps: int, workers: int, backend: str, rows: int = 1, replay: bool = True,
    random_episodes: int = 1000, max_steps: int | None = None,
) -> dict[str, float]:
    """Steps/s of the generations alone (the initial dataset and pre-training are timed apart),
    and (`replay`) of replaying their episodes in the raw environment."""
    from evofeat.config import load_config
    from evofeat.rollout import make_backend
    from evofeat.rundir.store import RunStore
    from evofeat.training.preflight import evaluator_spec
    from evofeat.training.trainer import Trainer

    overrides = {
        ("run", "env"): env,
        ("run", "condition"): condition,
        ("run", "steps"): steps,
        ("parallel", "workers"): workers,
        ("parallel", "backend"): backend,
        ("parallel", "rows"): rows,
        ("features", "random_episodes"): random_episodes,
        ("features", "pretrain_epochs"): 1,
        ("eval", "max_steps"): max_steps,
    }
    config = load_config(None, overrides)
    with tempfile.TemporaryDirectory() as tmp:
        store = RunStore.create(os.path.join(tmp, "run"), config.resolved())
        pool = make_backend(backend, evaluator_spec(config.resolved()), workers)
        try:
            recording = Recording(pool)  # keeps no random-action batch: the dataset is not replayed
            trainer = Trainer(config, store, backend=recording)
            start = time.perf_counter()
            if not trainer.features_ready:
                trainer.pretrain(recording, lambda *args: None)
            pids = worker_pids(pool) if os.path.isdir("/proc") else []
            cpu_before = [cpu_seconds(pid) for pid in pids]
            pretrained = time.perf_counter()
            steps_before = trainer.steps
            trainer.run()
            done = time.perf_counter()
            cpu = sum(cpu_seconds(pid) - before for pid, before in zip(pids, cpu_before))
            episodes, calls = recording.episodes()
        finally:
            pool.close()
        rows = store.read_metrics()
    generation_time = (done - pretrained) / len(rows)
    feature_time = float(np.nansum([r["feature_train_time"] for r in rows])) / len(rows)
    # The last generation may have evaluated the next one's samples ahead (they share a call with
    # its post-evaluation) before the budget turned out spent: steps run but not counted.
    ran = sum(len(a) for _, a in episodes)
    nan = float("nan")
    return {
        "steps_per_s": (trainer.steps - steps_before) / (done - pretrained),
        "ran_steps_per_s": ran / (done - pretrained),
        "unused_steps": ran - (trainer.steps - steps_before),
        "replay_steps_per_s": replay_throughput(config.env_id, episodes, workers) if replay else nan,
        "replay_calls_steps_per_s": replay_calls_throughput(config.env_id, episodes, calls, workers) if replay else nan,
        "generations": len(rows),
        "pretrain_s": pretrained - start,
        "generation_s": generation_time,
        "feature_train_s": feature_time,
        # workers' CPU time over workers x wall time of the generations: what the barrier and the
        # driver leave of the cores (NaN on Ray, whose workers are not this machine's processes)
        "busy": cpu / (len(pids) * (done - pretrained)) if pids else float("nan"),
    }


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc)."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def worker_pids(pool) -> list[int]:
    """The process pool's worker pids; this process for the serial backend; none for Ray's."""
    inner = getattr(pool, "pool", None)
    if inner is None:
        return [os.getpid()]
    return [inner.pid(slot) for slot in range(inner.size)] if hasattr(inner, "pid") else []


def scaling_efficiency(one: float, two: float) -> float:
    """Throughput with 2 workers over twice that with 1: 1.0 is perfect scaling."""
    return two / (2 * one)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="walker2d")
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts; 1 and 2 give the scaling efficiency")
    parser.add_argument("--backend", default="processes", choices=["serial", "processes", "ray"])
    parser.add_argument("--conditions", default="EtE", help="comma-separated, e.g. EtE,StS,StS*")
    parser.add_argument("--rows", type=int, default=1, help="parallel.rows: episodes each worker steps together")
    parser.add_argument("--repeats", type=int, default=1, help="trainings (each with its replay) per condition and worker count")
    args = parser.parse_args()

    from evofeat.envs import resolve_env_id

    env_id = resolve_env_id(args.env)
    counts = [int(w) for w in args.workers.split(",")]
    conditions = args.conditions.split(",")
    print(f"env {env_id}, {args.steps:,} steps per run, workers {args.workers}, backend {args.backend}, rows {args.rows}")
    raw = {w: raw_throughput(env_id, args.steps, w) for w in counts}
    for w, (steps_per_s, length) in raw.items():
        print(f"(a) raw random actions, {w} processes: {steps_per_s:,.0f} steps/s (mean episode {length:.1f} steps)")
    print("(b) training, generations only (pre-training timed apart); /random: over (a) with as many processes;")
    print("    replay: (r), its episodes replayed in the raw environment; /replay: the training's steps/s counting")
    print("    every step it ran (also a last prefetched generation the budget did not need) over the replay's;")
    print("    /calls: over (g), the replay with the training's barriers; calls/replay: (g) over (r)")
    print(
        f"  {'condition':<10} {'workers':>7} {'steps/s':>9} {'/random':>7} {'replay':>9} {'/replay':>7} {'/calls':>6} "
        f"{'calls/replay':>12} {'gens':>5} {'s/gen':>7} {'feat s/gen':>10} {'pretrain s':>10} {'busy':>5}"
    )
    trained: dict[tuple[str, int], float] = {}
    for condition in conditions:
        for w in counts:
            ratios, by_calls, barriers, speeds = [], [], [], []
            for _ in range(args.repeats):  # each training next to its own replay: the machine's speed drifts
                r = training_throughput(args.env, condition, args.steps, w, args.backend, args.rows)
                ratios.append(r["ran_steps_per_s"] / r["replay_steps_per_s"])
                by_calls.append(r["ran_steps_per_s"] / r["replay_calls_steps_per_s"])
                barriers.append(r["replay_calls_steps_per_s"] / r["replay_steps_per_s"])
                speeds.append(r["steps_per_s"])
                print(
                    f"  {condition:<10} {w:7d} {r['steps_per_s']:9,.0f} {r['steps_per_s'] / raw[w][0]:7.3f} "
                    f"{r['replay_steps_per_s']:9,.0f} {ratios[-1]:7.3f} {by_calls[-1]:6.3f} {barriers[-1]:12.3f} "
                    f"{r['generations']:5d} "
                    f"{r['generation_s']:7.3f} {r['feature_train_s']:10.3f} {r['pretrain_s']:10.1f} {r['busy']:5.2f}"
                    + (f"  ({r['unused_steps']:,} steps ran unused)" if r["unused_steps"] else "")
                )
            trained[condition, w] = float(np.median(speeds))
            if args.repeats > 1:
                for name, values in (("/replay", ratios), ("/calls", by_calls), ("calls/replay", barriers)):
                    print(f"  {condition:<10} {w:7d} {name} median of {args.repeats}: {np.median(values):.3f} "
                          f"(min {min(values):.3f}, max {max(values):.3f})")
    if {1, 2} <= set(counts):
        print("(c) scaling efficiency, throughput(2) / (2 x throughput(1)):")
        print(f"  raw environment: {scaling_efficiency(raw[1][0], raw[2][0]):.3f}")
        for condition in conditions:
            print(f"  {condition:<10} {scaling_efficiency(trained[condition, 1], trained[condition, 2]):.3f}")


if __name__ == "__main__":
    main()
