import numpy as np
import pytest

from reproduction.figures import mean_confidence_interval
from torchrl_cmdp.io import Table


def test_csv_round_trip_is_exact(tmp_path):
    table = Table({"algorithm": np.array(["gda", "cbp"], dtype=object), "seed": [1, 2], "og": [0.1 + 0.2, 1 / 3]})
    table.write_csv(tmp_path / "m.csv")
    back = Table.read_csv(tmp_path / "m.csv")
    assert back.names == ["algorithm", "seed", "og"]
    assert back["og"].tolist() == [0.1 + 0.2, 1 / 3] and back["seed"].dtype == np.int64
    assert list(tmp_path.iterdir()) == [tmp_path / "m.csv"]  # no temporary file left


def test_failed_write_leaves_the_previous_file(tmp_path):
    Table({"a": [1]}).write_csv(tmp_path / "m.csv")
    bad = Table({"a": [1, 2]})
    bad.columns["a"] = object()  # not writable
    with pytest.raises(AttributeError):
        bad.write_csv(tmp_path / "m.csv")
    assert Table.read_csv(tmp_path / "m.csv")["a"].tolist() == [1]
    assert len(list(tmp_path.iterdir())) == 1


def test_concat_fills_missing_columns():
    t = Table.concat([Table({"a": [1], "b": [2.0]}), Table({"a": [3], "c": ["x"]})])
    assert t.names == ["a", "b", "c"] and len(t) == 2 and t["c"].tolist() == ["", "x"]


def test_confidence_interval_uses_student_t():
    mean, half = mean_confidence_interval(np.array([[1.0], [2.0], [3.0]]))
    assert mean[0] == 2.0 and half[0] == pytest.approx(4.302653 * 1.0 / np.sqrt(3), rel=1e-6)
    assert mean_confidence_interval(np.array([[5.0]]))[1][0] == 0.0
