"""metrics.csv across versions of its columns."""

import math

from evofeat.rundir.store import COUNT_COLUMNS, METRICS_COLUMNS, RunStore

OLD_COLUMNS = [c for c in METRICS_COLUMNS if c != "feature_drift"]  # the table before feature_drift


def test_a_table_from_before_a_column_reads_it_as_nan_and_is_rewritten_whole_on_append(tmp_path):
    store = RunStore(tmp_path)
    store.path.mkdir(exist_ok=True)
    old_row = {c: i + 0.5 if c not in COUNT_COLUMNS else 10 * i for i, c in enumerate(OLD_COLUMNS)} | {"generation": 1}
    store.metrics_path.write_text(",".join(OLD_COLUMNS) + "\n" + ",".join(str(old_row[c]) for c in OLD_COLUMNS) + "\n")
    (first,) = store.read_metrics()
    assert math.isnan(first["feature_drift"]) and first["center_norm"] == old_row["center_norm"]

    store.append_metrics({c: 2.0 for c in METRICS_COLUMNS} | {"generation": 2, "feature_drift": 0.25})
    assert store.metrics_path.read_text().splitlines()[0] == ",".join(METRICS_COLUMNS)
    rows = store.read_metrics()
    assert [r["generation"] for r in rows] == [1, 2]
    assert math.isnan(rows[0]["feature_drift"]) and rows[1]["feature_drift"] == 0.25
    assert {c: rows[0][c] for c in OLD_COLUMNS} == {c: float(old_row[c]) for c in OLD_COLUMNS}


def test_a_table_rewritten_on_resume_is_the_same_text_as_the_one_appended(tmp_path):
    """Truncating to a checkpoint rewrites metrics.csv; each value must come back as it was appended,
    a frozen extractor's 0.0 drift as 0.0 and a count as an integer, so that a resumed run's file
    equals a straight run's (it once wrote 0.0 as 0)."""
    store = RunStore(tmp_path)
    store.path.mkdir(exist_ok=True)
    for generation in (1, 2, 3):
        row = {c: 0.1 * generation for c in METRICS_COLUMNS}
        row |= {"generation": generation, "steps": 1650 * generation, "steps_es": 1500 * generation}
        row |= {"steps_post": 150 * generation, "steps_features": 15002, "feature_train_time": 0.0, "feature_drift": 0.0}
        store.append_metrics(row | {"best_post_fitness": 7.0, "feature_mse_buffer": math.nan})
    appended = store.metrics_path.read_text()
    assert ",0.0,0.0," in appended.splitlines()[1] and ",7.0," in appended.splitlines()[1]
    store.truncate_metrics(3)
    assert store.metrics_path.read_text() == appended
    store.truncate_metrics(2)
    assert store.metrics_path.read_text() == "".join(appended.splitlines(keepends=True)[:3])
