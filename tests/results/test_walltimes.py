"""results/reproduction/walltimes.py: a run resumed on another day counts on each day for what its
process trained then, read from the generation each records.jsonl line went on from."""

import json
from datetime import datetime, timezone
from pathlib import Path

from evofeat.rundir.records import RECORDS_FILE
from helpers import fake_run, load_script

walltimes = load_script(Path(__file__).resolve().parents[2] / "results" / "reproduction" / "walltimes.py")


def run_with_records(folder: Path, walls: list[float], records: list[dict]) -> Path:
    store = fake_run(folder, "StS", 1, final=1.0, generations=len(walls), wall_times=walls)
    lines = [{"git_commit": "abcdef0123", "torch_cpu_capability": "AVX2", **r} for r in records]
    (store.path / RECORDS_FILE).write_text("".join(json.dumps(line) + "\n" for line in lines))
    return store.path


def test_a_resumed_run_counts_each_process_for_the_generations_it_trained(tmp_path):
    run = run_with_records(tmp_path / "grid", [60.0, 120.0, 180.0, 300.0], [
        {"time": "2026-12-20T10:00:00+0000", "from_generation": 0},
        {"time": "2026-12-21T09:00:00+0000", "from_generation": 2},  # went on after generation 2
    ])
    stretches, total, made = walltimes.run_record(run)
    utc = timezone.utc
    assert stretches == [(datetime(2026, 12, 20, 10, tzinfo=utc), 120.0), (datetime(2026, 12, 21, 9, tzinfo=utc), 180.0)]
    assert (total, made) == (300.0, "abcdef0 AVX2")
    assert walltimes.folder_line(tmp_path / "grid") == (
        "| grid | 1 | abcdef0 AVX2 (1) | 5.0 run-min | 2026-12-20 10:00–10:02 (2.0 min); 2026-12-21 09:00–09:03 (3.0 min) |"
    )


def test_records_without_the_generation_count_as_one_stretch_from_the_first(tmp_path):
    run = run_with_records(tmp_path / "grid", [60.0, 90.0], [
        {"time": "2026-12-20T10:00:00+0000"}, {"time": "2026-12-21T09:00:00+0000"},
    ])
    assert walltimes.run_record(run)[0] == [(datetime(2026, 12, 20, 10, tzinfo=timezone.utc), 90.0)]


def test_a_day_counts_the_spans_runs_were_training_not_the_pauses_between_sessions(tmp_path):
    at = lambda hour, minute: datetime(2026, 12, 21, hour, minute, tzinfo=timezone.utc)  # noqa: E731
    stretches = [
        (at(13, 0), 3600.0), (at(13, 2), 3000.0),  # two side by side
        (at(14, 2), 600.0),  # the next seed, started as the first of those ended
        (at(19, 0), 900.0),  # the next session
        (datetime(2026, 12, 22, 9, 0, tzinfo=timezone.utc), 60.0),
    ]
    assert walltimes.spans(stretches) == "2026-12-21 13:00–14:12, 19:00–19:15 (87.0 min); 2026-12-22 09:00–09:01 (1.0 min)"
