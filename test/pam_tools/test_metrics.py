"""Metrics on analytic signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_tools.bags.metrics import step_response, step_segments, tracking


def test_first_order_step_has_known_settling_and_rise() -> None:
    tau = 0.5
    t = np.arange(0.0, 10.0, 1e-4)
    y = 2.0 * (1.0 - np.exp(-t / tau))
    m = step_response(t, y, 0.0, 2.0)
    assert m.settling_time_2pct_s == pytest.approx(-tau * math.log(0.02), abs=2e-4)
    assert m.settling_time_5pct_s == pytest.approx(-tau * math.log(0.05), abs=2e-4)
    assert m.rise_time_s == pytest.approx(tau * math.log(9.0), abs=2e-4)
    assert m.overshoot_pct == 0.0


def test_second_order_overshoot() -> None:
    zeta, wn = 0.3, 5.0
    t = np.arange(0.0, 20.0, 1e-4)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    m = step_response(t, y, 0.0, 1.0)
    assert m.overshoot_pct == pytest.approx(100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), abs=0.01)


def test_tracking_of_a_sine_offset() -> None:
    t = np.linspace(0.0, 1.0, 10001)
    r = np.sin(2 * np.pi * t)
    y = r - 0.1
    m = tracking(t, y, r)
    assert m.rmse == pytest.approx(0.1)
    assert m.iae == pytest.approx(0.1)


def test_segments_of_a_staircase() -> None:
    t = np.arange(0.0, 3.0, 0.01)
    r = np.where(t < 1.0, 1.0, np.where(t < 2.0, 3.0, 2.0))
    segments = step_segments(t, r.copy(), r, initial=0.0)
    assert [(s.initial, s.target) for s in segments] == [(0.0, 1.0), (1.0, 3.0), (3.0, 2.0)]
    assert all(s.settling_time_2pct_s == 0.0 for s in segments)


def test_metrics_md_is_in_the_plots_units_with_every_column_labelled(tmp_path) -> None:
    """A step 60 -> 80 mm of a length channel: metrics.md in mm like plot.png's axes, metrics.json in m."""
    import json

    from pam_tools.bags.runs import RecordedRun, run_figure, run_metrics, write_report

    t = np.arange(0.0, 4.0, 0.01)
    reference = np.where(t < 1.0, 0.06, 0.08)
    output = np.where(t < 1.0, 0.06, 0.08 - 0.02 * np.exp(-(t - 1.0) / 0.2)) - 1e-4
    pressure = np.full((len(t), 1), 2e5)
    run = RecordedRun(t, output, np.zeros_like(t), reference, pressure, pressure, pressure, "contraction", ["muscle"])
    metrics = run_metrics(run)
    write_report(run, metrics, tmp_path, "step")
    text = (tmp_path / "metrics.md").read_text()
    tables = [line for line in text.splitlines() if line.startswith("| ") and not line.startswith("|---")]
    tracking_head, tracking_row, steps_head, *step_rows = tables
    assert tracking_head == "| RMSE (mm) | max abs error (mm) | mean abs error (mm) | IAE (mm s) |"
    rmse_mm = float(tracking_row.split("|")[1])
    assert rmse_mm == pytest.approx(metrics["tracking"]["rmse"] * 1e3, rel=1e-5)
    assert json.loads((tmp_path / "metrics.json").read_text())["tracking"]["rmse"] == metrics["tracking"]["rmse"]
    heads = [cell.strip() for cell in steps_head.strip("|").split("|")]
    assert all("(" in head for head in heads), heads  # every column has its unit
    assert "from (mm)" in heads and "to (mm)" in heads and "steady-state error (mm)" in heads
    second = [cell.strip() for cell in step_rows[1].strip("|").split("|")]
    assert (second[0], second[1], second[2]) == ("1", "60", "80")  # s, mm, mm
    figure = run_figure(run, "step")
    assert figure.axes[0].get_ylabel() == "contraction (mm)"  # the plot's unit
    import matplotlib.pyplot as plt

    plt.close(figure)


def test_metrics_md_of_an_angle_is_in_degrees() -> None:
    from pam_tools.bags.runs import metrics_markdown

    metrics = {
        "tracking": {"rmse": math.pi / 180, "max_abs_error": 0.0, "mean_abs_error": 0.0, "iae": 0.0},
        "steps": [],
    }
    text = metrics_markdown(metrics, "ankle", "ankle")
    assert "| RMSE (deg) |" in text and "| 1 |" in text
