"""metrics.csv across versions of its columns; npz files that are not what evofeat writes."""

import math
import pickle

import numpy as np
import pytest

from evofeat.errors import EvofeatError
from evofeat.rundir.store import COUNT_COLUMNS, METRICS_COLUMNS, RunStore, load_npz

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


@pytest.mark.parametrize(
    "write, said",
    [
        (lambda path: path.write_bytes(b"garbage" * 100), "is not a valid npz file (not a zip archive)"),
        (lambda path: path.write_bytes(pickle.dumps({"es/generation": 3})), "is not a valid npz file (not a zip archive)"),
        (lambda path: np.savez(path, a=np.array([{"x": 1}], dtype=object)), "holds pickled objects, which evofeat never writes"),
    ],
    ids=["garbage", "a pickle", "an object array"],
)
def test_a_file_that_is_not_an_evofeat_npz_is_named_without_numpys_advice_to_unpickle_it(tmp_path, write, said):
    path = tmp_path / "state.npz"
    write(path)
    with pytest.raises(EvofeatError) as refused:
        load_npz(path)
    assert said in str(refused.value) and str(path) in str(refused.value)
    assert "allow_pickle" not in str(refused.value) and "trust" not in str(refused.value)


def test_a_cut_npz_is_called_corrupted(tmp_path):
    path = tmp_path / "best.npz"
    np.savez(path, a=np.arange(1000.0))
    whole = path.read_bytes()
    path.write_bytes(whole[:200] + whole[-100:])  # the directory at the end stays: a zip whose entry is cut
    with pytest.raises(EvofeatError, match="is corrupted"):
        load_npz(path)
