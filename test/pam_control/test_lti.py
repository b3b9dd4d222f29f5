"""The shared ZOH discretisation and discrete LQR: exact on a double integrator, equal to the block matrix
exponential, and equal to the recorded gain and PWA subsystems of the shipped rigs (a change there changes a law)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm, solve_discrete_are

from pam_control.design.lti import dlqr, zero_order_hold
from pam_control.design.pwa_cftoc import DEFLATION, INFLATION, build_subsystems
from pam_control.laws import build_law
from pam_control.laws.cftoc import CftocConfig, pwa_settings
from pam_interfaces.config import load_section
from pam_interfaces.rig import read_rig_file, rig_section

from ..conftest import CONFIG


def test_zero_order_hold_of_a_double_integrator_is_exact() -> None:
    period = 0.01
    ad, bd = zero_order_hold(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), period)
    np.testing.assert_allclose(ad, [[1.0, period], [0.0, 1.0]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(bd, [[period**2 / 2], [period]], rtol=1e-12, atol=0)


def test_zero_order_hold_equals_the_block_matrix_exponential_bit_for_bit() -> None:
    """ZOH is the block matrix exponential expm([[A, B], [0, 0]] T), bit for bit."""
    rng = np.random.default_rng(3)
    for n, m, period in ((2, 2, 0.1), (4, 2, 0.01), (3, 1, 0.002)):
        a, b = rng.normal(size=(n, n)), rng.normal(size=(n, m))
        block = np.zeros((n + m, n + m))
        block[:n, :n], block[:n, n:] = a, b
        phi = expm(block * period)
        ad, bd = zero_order_hold(a, b, period)
        assert np.array_equal(ad, phi[:n, :n]) and np.array_equal(bd, phi[:n, n:])


def test_dlqr_gain_is_the_riccati_gain_and_stabilises() -> None:
    ad, bd = zero_order_hold(np.array([[0.0, 1.0], [2.0, -0.5]]), np.array([[0.0], [1.0]]), 0.05)
    q, r = np.diag([10.0, 1.0]), np.array([[0.1]])
    k = dlqr(ad, bd, q, r)
    p = solve_discrete_are(ad, bd, q, r)
    # the optimal gain makes the Riccati equation's right-hand side P again
    closed = ad - bd @ k
    np.testing.assert_allclose(q + k.T @ r @ k + closed.T @ p @ closed, p, rtol=1e-9)
    assert max(abs(np.linalg.eigvals(closed))) < 0.99  # open loop has a pole at e^(1.19 * 0.05) > 1


def test_lqr_gain_of_the_arm_is_unchanged() -> None:
    """K of `controllers.lqr` on config/dual_pam_arm.yaml, as recorded: the shared helpers must not move it."""
    params = read_rig_file(CONFIG / "dual_pam_arm.yaml")
    law = build_law(rig_section(params), params, "lqr")
    recorded = [
        [585814.2955310956, 219609.12210346136, 118275.32915740574, 42769.95474341605],
        [214483.8866171414, 249534.0510727711, 40330.99597535745, 41783.18966588413],
    ]
    # rtol 1e-9, not 1e-12: on a CPU with AVX-512 (the 2-core AMD EPYC) OpenBLAS's other kernels moved two
    # entries by 1.1e-12 of their value (2.5e-7 in 2.2e5), the same law; a changed weight or model moves K by far more
    np.testing.assert_allclose(law.k, recorded, rtol=1e-9, atol=0)


@pytest.mark.parametrize(
    ("mode", "j", "ad", "bd", "gd"),
    [
        (
            INFLATION,
            0,
            [[0.9212427866476078, 4.5375535648442436e-05], [-0.7560832149547858, -3.724065074985837e-05]],
            [3.6491493843048533e-05, 0.0003503248122796741],
            [0.000984367951216229, 0.009450106899080666],
        ),
        (
            DEFLATION,
            5,
            [[0.7243013951018967, 3.7370004880242535e-05], [-2.3374234415481663, -0.00012059831170911894]],
            [7.678392890578392e-06, 6.509882609847743e-05],
            [0.02099201743224574, 0.17797418180499402],
        ),
    ],
)
def test_pwa_subsystems_are_unchanged(mode: int, j: int, ad: list, bd: list, gd: list) -> None:
    """Eq. 15 of `controllers.cftoc` (E = 6, Ts = 0.1 s), recorded before the helpers were merged: the
    cached explicit tables (CACHE_VERSION 2) were built from these."""
    params = read_rig_file(CONFIG / "single_pam.yaml")
    rig = rig_section(params)
    config = load_section(CftocConfig, params["controllers"]["cftoc"], "controllers.cftoc")
    sub = build_subsystems(pwa_settings(config, rig.limits.pressure_max_pa, rig.limits.pressure_slew_pa_per_s), mode)[j]
    for got, want in ((sub.ad, ad), (sub.bd, bd), (sub.gd, gd)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
