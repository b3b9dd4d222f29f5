"""CFTOC paper's PWA CFTOC: affine terms kept, guards switch the predicted subsystems, explicit == online,
the mpQP solver's degenerate / redundant / coverage cases, the explicit domain's edge, closed loop on the rig.

Explicit tables are built here for a small case (E = 6, N = 2, two starting subsystems); the
shipped E = 6 / 11, N = 3 tables are checked the same way by `python -m pam_tools.calibrate.build_cftoc`.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from pam_control.design.mpqp import MpQp, coverage_check, solve_mpqp
from pam_control.design.pwa_cftoc import (
    DEFLATION,
    INFLATION,
    Muscle,
    OnlinePwa,
    PieceTable,
    PwaSettings,
    build_subsystems,
    feasible_sequences,
    parameter_polytope,
    sample_parameter,
    subsystem_of,
    terminal_decrease_margin,
    terminal_weight,
)
from pam_control.laws.cftoc import CftocConfig, SchmittTrigger, digest, pwa_settings
from pam_interfaces.config import load_section
from pam_interfaces.rig import read_rig_file, rig_section
from pam_loop.inprocess import run_inprocess
from pam_tools.bags.metrics import step_segments
from pam_tools.calibrate.build_cftoc import slice_regions

from ..conftest import CONFIG


@pytest.fixture(scope="module")
def params() -> dict:
    return read_rig_file(CONFIG / "single_pam.yaml")


@pytest.fixture(scope="module")
def settings(params: dict) -> PwaSettings:
    """The shipped E = 6 problem with N = 2: small enough to build explicitly in a test."""
    rig = rig_section(params)
    config = load_section(CftocConfig, params["controllers"]["cftoc"], "controllers.cftoc")
    return replace(pwa_settings(config, rig.limits.pressure_max_pa, rig.limits.pressure_slew_pa_per_s), horizon=2)


KEYS = ((INFLATION, 2), (DEFLATION, 2))


@pytest.fixture(scope="module")
def small_tables(settings: PwaSettings) -> tuple[dict, dict]:
    """Explicit tables of subsystem 2 per mode (N = 2), and the problems they come from."""
    picked = {}
    for mode, j0 in KEYS:
        subs = build_subsystems(settings, mode)
        picked[(mode, j0)] = feasible_sequences(settings, subs, terminal_weight(settings, subs), j0)
    tables = {}
    for key, items in picked.items():
        regions = [(k, r) for k, (_, p) in enumerate(items) for r in solve_mpqp(p).regions]
        tables[key] = PieceTable.stack(regions)
    return tables, picked


def closed_loop_on_model(settings: PwaSettings, x_ref: float, keep_affine: bool, steps: int = 40) -> float:
    """Final |x - x_ref| (m) after 4 s of the online PWA CFTOC driving its own PWA model (guards switch it)."""
    subs = build_subsystems(settings, INFLATION)
    if not keep_affine:
        subs = [replace(s, gd=np.zeros(2), bd=s.bd) for s in subs]
    w_terminal, online = terminal_weight(settings, subs), {}
    muscle = Muscle(settings)
    s, previous = np.array([0.0, 0.0]), 0.0
    for _ in range(steps):
        j0 = subsystem_of(subs, s[0])
        if j0 not in online:  # only the subsystems the trajectory visits
            online[j0] = OnlinePwa({(INFLATION, j0): feasible_sequences(settings, subs, w_terminal, j0)})
        feedforward = muscle.feedforward_pa(x_ref, subs[j0].spring) / 1e3
        solved = online[j0].solve(INFLATION, j0, np.array([s[0], s[1], x_ref, feedforward, previous]))
        assert solved is not None
        previous = feedforward + solved[0]
        assert -1e-6 <= previous <= settings.pressure_max_kpa + 1e-6  # 0-6 bar is a constraint of the problem
        s = build_subsystems(settings, INFLATION)[j0].step(s, previous)  # the true PWA model, affine terms in
    return abs(s[0] - x_ref)


def test_affine_offsets_kept_a_far_reference_settles_at_it(settings: PwaSettings) -> None:
    """Issue 14: region 0's model without its offset settled 68 mm from x_ref = 0.08 m."""
    assert closed_loop_on_model(settings, 0.08, keep_affine=True) < 2e-4  # 3 um measured
    assert closed_loop_on_model(settings, 0.08, keep_affine=False) > 2e-3  # without them (3.2 mm measured)


def test_guards_select_the_subsystem_of_every_predicted_step(settings: PwaSettings) -> None:
    subs = build_subsystems(settings, INFLATION)
    sequences = [seq for seq, _ in feasible_sequences(settings, subs, terminal_weight(settings, subs), 2)]
    assert (2, 2) in sequences and len(sequences) >= 3  # the muscle may leave subsystem 2 within the horizon
    assert all(seq[0] == 2 for seq in sequences)


@pytest.mark.slow
def test_explicit_equals_online_on_2000_random_feasible_parameters(
    settings: PwaSettings, small_tables: tuple[dict, dict]
) -> None:
    tables, picked = small_tables
    online = OnlinePwa(picked)
    rng = np.random.default_rng(7)
    subs = {mode: build_subsystems(settings, mode) for mode in (INFLATION, DEFLATION)}
    polytopes = {(mode, j0): parameter_polytope(settings, subs[mode], j0) for mode, j0 in KEYS}
    feasible = gaps = 0
    worst = 0.0
    while feasible < 2000:
        mode, j0 = KEYS[feasible % 2]
        theta = sample_parameter(settings, subs[mode], j0, rng)
        a, b = polytopes[(mode, j0)]
        if np.any(a @ theta > b):
            continue
        solved = online.solve(mode, j0, theta)
        if solved is None:
            continue
        feasible += 1
        explicit = tables[(mode, j0)].first_move(theta)
        if explicit is None:
            gaps += 1
            continue
        worst = max(worst, abs(explicit - solved[0]))
    assert gaps == 0  # coverage of the feasible parameter set
    assert worst < 1e-6  # kPa


def test_locate_outside_the_explicit_domain_says_so(settings: PwaSettings, small_tables: tuple[dict, dict]) -> None:
    tables, _ = small_tables
    table = tables[(INFLATION, 2)]
    sub = build_subsystems(settings, INFLATION)[2]
    feedforward = Muscle(settings).feedforward_pa(0.08, sub.spring) / 1e3
    inside = np.array([sub.x_op, 0.0, 0.08, feedforward, feedforward])
    assert table.first_move(inside) is not None
    too_fast = inside.copy()
    too_fast[1] = 2.0 * settings.velocity_bound_m_s
    assert table.first_move(too_fast) is None  # no extrapolation


def test_region_counts_differ_between_inflation_and_deflation(
    settings: PwaSettings, small_tables: tuple[dict, dict]
) -> None:
    tables, _ = small_tables
    assert tables[(INFLATION, 2)].regions != tables[(DEFLATION, 2)].regions
    counts = slice_regions(replace(settings, horizon=1))
    assert counts[INFLATION] != counts[DEFLATION]


def test_terminal_weight_decreases_along_every_subsystem(settings: PwaSettings) -> None:
    for mode in (INFLATION, DEFLATION):
        assert terminal_decrease_margin(settings, build_subsystems(settings, mode)) > -1e-9


def test_law_falls_back_online_outside_the_domain_and_counts_it(
    params: dict, settings: PwaSettings, small_tables: tuple[dict, dict], tmp_path
) -> None:
    from pam_control.laws import build_law
    from pam_control.laws.cftoc import cache_path, save_tables
    from pam_interfaces.signals import Measurement, Reference

    tables, _ = small_tables
    empty = PieceTable.stack([])  # only subsystem 2 is explicit here: the rest is outside the domain
    save_tables(
        {(m, j): tables.get((m, j), empty) for m in (INFLATION, DEFLATION) for j in range(6)},
        cache_path(settings, str(tmp_path)),
    )
    local = copy.deepcopy(params)
    local["controllers"]["cftoc"].update(horizon=2, cache_dir=str(tmp_path))
    law = build_law(rig_section(local), local, "cftoc")
    assert not law.built_now  # found under the problem's hash
    law.reset(None, np.array([0.0]))
    one = np.zeros(1)
    sub = build_subsystems(settings, INFLATION)[2]
    reference = Reference(np.array([sub.x_op + 0.002]), one, one)
    first = law.compute(0.0, Measurement(np.array([sub.x_op]), np.array([0.01]), one, one), reference)
    assert law.counts["explicit"] == 1 and law.counts["outside_domain"] == 0
    assert 0.0 <= first[0] <= 300e3 + 1e-6  # the slew limit from 0 Pa is a constraint of the problem
    for _ in range(law.decimation - 1):
        law.compute(0.0, Measurement(np.array([sub.x_op]), one, one, one), reference)
    law.compute(0.1, Measurement(np.array([sub.x_op]), np.array([1.0]), one, one), reference)
    assert law.counts["outside_domain"] == 1 and law.counts["online"] == 1


def test_mpqp_weakly_active_and_redundant_rows() -> None:
    """min 1/2 (u - theta)^2, u <= 0, u <= theta (weakly active for theta < 0), 2u <= 0 (duplicate), u <= 5."""
    h, f, c = np.eye(1), -np.eye(1), np.zeros(1)
    g = np.array([[1.0], [1.0], [2.0], [1.0]])
    w = np.array([0.0, 0.0, 0.0, 5.0])
    s = np.array([[0.0], [1.0], [0.0], [0.0]])
    problem = MpQp(h, f, c, np.eye(1), np.zeros(1), 0.0, g, w, s, np.array([[1.0], [-1.0]]), np.array([1.0, 1.0]))
    solution = solve_mpqp(problem)
    assert solution.removed_rows == 2  # the duplicate and u <= 5
    assert len(solution.regions) == 2 and solution.degenerate >= 1 and not solution.gaps
    for theta in np.linspace(-1.0, 1.0, 41):
        region = next(r for r in solution.regions if r.contains(np.array([theta])))
        assert region.gain[0] @ [theta] + region.offset[0] == pytest.approx(min(theta, 0.0), abs=1e-12)
    feasible, gaps, _ = coverage_check(problem, solution, 200, np.random.default_rng(0))
    assert feasible == 200 and gaps == 0


def test_mpqp_matches_a_brute_force_qp_on_a_random_problem() -> None:
    rng = np.random.default_rng(3)
    m = rng.normal(size=(3, 3))
    h = m @ m.T + np.eye(3)
    f = rng.normal(size=(3, 2))
    g = rng.normal(size=(8, 3))
    w = np.abs(rng.normal(size=8)) + 0.5
    s = rng.normal(size=(8, 2)) * 0.5
    problem = MpQp(
        h, f, np.zeros(3), np.zeros((2, 2)), np.zeros(2), 0.0, g, w, s, np.vstack([np.eye(2), -np.eye(2)]), np.ones(4)
    )
    solution = solve_mpqp(problem)
    feasible, gaps, _ = coverage_check(problem, solution, 500, np.random.default_rng(1))
    assert feasible > 100 and gaps == 0
    from scipy.optimize import minimize

    for theta in rng.uniform(-1, 1, size=(30, 2)):
        region = next((r for r in solution.regions if r.contains(theta)), None)
        if region is None:
            continue
        u = region.gain @ theta + region.offset
        best = minimize(
            lambda z, th=theta: problem.objective(z, th),
            u,
            method="SLSQP",
            options={"ftol": 1e-14},
            constraints={"type": "ineq", "fun": lambda z, th=theta: w + s @ th - g @ z},
        )
        assert problem.objective(u, theta) <= best.fun + 1e-8


@pytest.mark.parametrize("scenario", ["step_0p06", "step_0p08", "step_0p086"])
@pytest.mark.slow
def test_inflation_steps_have_no_overshoot(params: dict, scenario: str) -> None:
    """The online solve of the same problem (explicit == online above); E = 6, N = 3 on the simulated rig."""
    run = run_inprocess(params, "cftoc_online", scenario, 6.0)
    final = run.position[-100:, 0].mean()
    assert run.position[:, 0].max() - final < 1e-4  # no transient overshoot (0.1 mm; noise 10 um rms)
    step = step_segments(run.t_s, run.position[:, 0], run.reference[:, 0], initial=0.0)[-1]
    assert step.settling_time_2pct_s is not None and step.settling_time_2pct_s < 3.0
    assert abs(step.steady_state_error_pct) < 0.5
    assert run.setpoint_pa.min() >= 0.0 and run.setpoint_pa.max() <= 6e5


def test_schmitt_trigger_eq19() -> None:
    trigger = SchmittTrigger(0.03)
    assert [trigger(v) for v in (0.0, -0.02, -0.031, 0.01, 0.029, 0.03, -0.01)] == [1, 1, -1, -1, -1, 1, 1]


def test_cache_key_changes_with_the_problem(settings: PwaSettings, monkeypatch: pytest.MonkeyPatch) -> None:
    assert digest(replace(settings, horizon=3)) != digest(settings)
    assert digest(replace(settings, slew_kpa_per_s=1000.0)) != digest(settings)  # the rig's slew is in the problem
    before = digest(settings)
    monkeypatch.setattr("pam_control.laws.cftoc.CACHE_VERSION", 999)
    assert digest(settings) != before  # a new table format never loads an old file


def test_bad_block_is_refused(params: dict) -> None:
    from pam_control.laws import build_law
    from pam_interfaces.config import ConfigError

    broken = copy.deepcopy(params)
    broken["controllers"]["cftoc"]["operating_points"] = 7
    with pytest.raises(ConfigError, match="operating_points"):
        build_law(rig_section(broken), broken, "cftoc")


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("mass_kg", 0.0),
        ("mass_kg", -0.84),
        ("load_force_n", -4.12),
        ("spring_inflation_n_per_m", [0.0] * 12),
        ("damping_deflation_n_s_per_m", [-1.0] * 12),
        ("load_force_n", 1e12),  # more than the muscle pulls at 6 bar (6.2 kN): Eq. 5 has no root
    ],
)
def test_an_unphysical_model_in_the_block_is_one_line_naming_the_key(params: dict, key: str, value: object) -> None:
    """The law's own model is refused where the plant's would be (a zero mass divided by in Eq. 13 was a
    ZeroDivisionError out of the design, not a one-line error)."""
    from pam_control.laws import build_law
    from pam_interfaces.config import ConfigError

    broken = copy.deepcopy(params)
    broken["controllers"]["cftoc_online"][key] = value
    with pytest.raises(ConfigError, match=f"controllers.cftoc_online.{key}"):
        build_law(rig_section(broken), broken, "cftoc_online")


def test_build_tool_refuses_bad_input_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    from pam_tools.calibrate.build_cftoc import main

    with pytest.raises(SystemExit) as stop:
        main([str(CONFIG / "single_pam.yaml"), "--block", "nope", "--check", "0"])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0]


def test_the_optimal_prediction_stays_in_the_guards_of_its_sequence(settings: PwaSettings) -> None:
    """The guard rows of Eq. 16 bind every predicted step, not only x_0, and
    the input constraints hold along the whole prediction.

    The chosen sequence's inputs, run on the PWA model, keep x_k in subsystem j_k's interval;
    without the guard rows every sequence would be feasible (6 ** (N - 1) of them per j0)."""
    subs = build_subsystems(settings, DEFLATION)
    items = feasible_sequences(settings, subs, terminal_weight(settings, subs), 2)
    assert len(items) < len(subs) ** (settings.horizon - 1)
    online = OnlinePwa({(DEFLATION, 2): items})
    rng = np.random.default_rng(11)
    _, b = parameter_polytope(settings, subs, 2)  # the box [hi, -lo]
    checked, switched, bound_active, worst, excess = 0, 0, 0, 0.0, -np.inf
    while checked < 200:
        theta = rng.uniform(-b[5:], b[:5])
        solved = online.solve(DEFLATION, 2, theta)
        if solved is None:
            continue
        index = [seq for seq, _ in items].index(solved[1])
        p, solver = items[index][1], online.solvers[(DEFLATION, 2)][index]
        u = np.asarray(solver(h=p.h, g=p.f @ theta + p.c, a=p.g, lba=-np.inf, uba=p.w + p.s @ theta)["x"]).ravel()
        s, previous = theta[:2].copy(), theta[4]
        for k, j in enumerate(solved[1]):
            worst = max(worst, subs[j].x_low - s[0], s[0] - subs[j].x_high)
            pressure = theta[3] + u[k]
            excess = max(
                excess,
                abs(u[k]) - settings.input_bound_kpa,
                -pressure,
                pressure - settings.pressure_max_kpa,
                abs(pressure - previous) - settings.slew_kpa_per_s * settings.sample_time_s,
            )
            s, previous = subs[j].step(s, pressure), pressure
        checked += 1
        bound_active += int(np.max(np.abs(u)) > settings.input_bound_kpa - 1e-6)
        switched += int(len(set(solved[1])) > 1)
    assert switched > 10  # the optimum does leave subsystem 2 within the horizon
    assert worst < 1e-6  # m: the guards hold to the QP tolerance
    assert bound_active > 10 and excess < 1e-6  # kPa: |dP| <= 100, 0-6 bar and the slew hold, and do bind


def test_mpqp_more_active_rows_than_inputs_at_a_vertex() -> None:
    """Four rows through one point of the 2-D input space at theta = 0 (LICQ fails there): no gap,
    the law equals an independent QP (SLSQP from zero) everywhere."""
    from scipy.optimize import minimize

    g = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [2.0, 1.0]])
    s = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.5, 0.5]])
    box = (np.vstack([np.eye(2), -np.eye(2)]), np.ones(4))
    problem = MpQp(np.eye(2), np.eye(2), -np.ones(2), np.zeros((2, 2)), np.zeros(2), 0.0, g, np.zeros(4), s, *box)
    solution = solve_mpqp(problem)
    assert solution.degenerate >= 1 and not solution.gaps
    rng = np.random.default_rng(2)
    for theta in [np.zeros(2), *rng.uniform(-1.0, 1.0, size=(60, 2))]:
        region = next(r for r in solution.regions if r.contains(theta))
        u = region.gain @ theta + region.offset
        best = minimize(
            lambda z, th=theta: problem.objective(z, th),
            np.zeros(2),
            method="SLSQP",
            options={"ftol": 1e-15, "maxiter": 500},
            constraints={"type": "ineq", "fun": lambda z, th=theta: s @ th - g @ z},
        )
        assert np.max(np.abs(best.x - u)) < 1e-6


@pytest.mark.parametrize("content", [b"", b"garbage" * 10, b"PK\x03\x04" + b"\0" * 50])
def test_a_corrupt_cached_table_is_one_error_naming_the_file(tmp_path, content: bytes) -> None:
    from pam_control.laws.cftoc import load_tables
    from pam_interfaces.config import ConfigError

    path = tmp_path / "cftoc_x.npz"
    path.write_bytes(content)
    with pytest.raises(ConfigError, match=f"cached CFTOC table {path} is unreadable"):
        load_tables(path, 6)
