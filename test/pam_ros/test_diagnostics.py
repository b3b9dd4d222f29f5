"""The 1 Hz reports' percentiles: `np.percentile`'s numbers, without its first-call import of numpy.ma."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from pam_ros.diagnostics import percentiles


@pytest.mark.parametrize("n", [1, 2, 3, 10, 501, 1000])
def test_percentiles_equal_numpys_linear_method(n: int) -> None:
    samples = np.random.default_rng(n).exponential(0.5, n)
    for q in (0.0, 1.0, 50.0, 99.0, 100.0):
        assert percentiles(samples, q)[0] == pytest.approx(float(np.percentile(samples, q)), rel=1e-12, abs=1e-15)


def test_several_percentiles_in_one_call_are_each_their_own() -> None:
    samples = np.random.default_rng(7).exponential(0.5, 500)
    assert percentiles(samples, 50, 99) == pytest.approx(
        [float(np.percentile(samples, 50)), float(np.percentile(samples, 99))], rel=1e-12
    )


def test_no_samples_and_percents_outside_0_100_are_errors_not_numbers() -> None:
    with pytest.raises(ValueError, match="no samples"):
        percentiles(np.array([]), 50)
    for percent in (-1.0, 100.5):
        with pytest.raises(ValueError, match="outside 0-100"):
            percentiles(np.arange(10.0), percent)


def test_the_first_report_imports_nothing() -> None:
    """In a fresh process (as a node's first report is): no module is imported by the call."""
    code = (
        "import sys, numpy as np; from pam_ros.diagnostics import percentiles; before = set(sys.modules); "
        "percentiles(np.arange(500.0), 50, 99); print(sorted(set(sys.modules) - before))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"
