"""Results: the CSV on the time grid, written once."""

import numpy as np
import pytest

from cosim import Results
from plant_fmu.errors import OutputError


def test_csv_times_are_on_the_grid(tmp_path):
    K = 5
    res = Results(time=0.0 + np.arange(K) * 0.1, sigma=np.ones(K, dtype=int), e=np.zeros((K, 1)),
                  y=np.zeros((K, 1)), r=np.zeros((K, 1)), u=np.zeros((K, 1)))
    assert res.time[3] == 0.30000000000000004
    path = res.to_csv(tmp_path / "r.csv")
    assert [line.split(",")[0] for line in path.read_text().splitlines()[1:]] == ["0.0", "0.1", "0.2", "0.3", "0.4"]
    with pytest.raises(OutputError, match="exists already"):
        res.to_csv(path)
