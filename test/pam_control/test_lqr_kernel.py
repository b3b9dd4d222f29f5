"""`lqr_kernel`'s steps where Python and IEEE arithmetic part: divisions by zero, poses the muscles
cannot hold, a zero moment arm; the law (plain Python) and the compiled tick give the same bits."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from pam_control.compiled import compiled
from pam_control.laws import build_law, lqr_kernel
from pam_interfaces.rig import read_rig_file, rig_section
from pam_interfaces.signals import Measurement, Reference
from test.conftest import CONFIG


def _bits(value: float) -> int:
    return int(np.array(value).view(np.uint64))


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        (1.0, 0.0, math.inf),
        (-2.0, 0.0, -math.inf),
        (1.0, -0.0, -math.inf),
        (math.inf, -0.0, -math.inf),
        (6.0, 3.0, 2.0),
    ],
)
def test_ieee_divide_gives_numpys_quotients(a: float, b: float, expected: float) -> None:
    with np.errstate(divide="ignore"):
        numpy_quotient = float(np.float64(a) / np.float64(b))
    assert lqr_kernel.ieee_divide(a, b) == expected == numpy_quotient
    assert compiled(lqr_kernel.ieee_divide)(a, b) == expected


def test_ieee_divide_of_zero_and_nan_by_zero_is_the_cpus_nan() -> None:
    with np.errstate(invalid="ignore"):
        default_nan = float(np.float64(0.0) / np.float64(0.0))
    divide = compiled(lqr_kernel.ieee_divide)
    assert _bits(lqr_kernel.ieee_divide(0.0, 0.0)) == _bits(default_nan) == _bits(divide(0.0, 0.0))
    assert _bits(lqr_kernel.ieee_divide(math.nan, 0.0)) == _bits(math.nan) == _bits(divide(math.nan, 0.0))


def test_poses_at_the_edges_give_the_same_bits_on_both_paths() -> None:
    """A zero moment arm (theta = alpha: the force is +-inf), poses the muscles cannot hold (the target's
    pressures), NaN and infinite angles: the law's tick as plain Python and compiled agree."""
    params = read_rig_file(CONFIG / "dual_pam_arm.yaml")
    law: Any = build_law(rig_section(params), params, "lqr")
    tick = compiled(lqr_kernel.lqr_tick)
    a1, a2 = law.model.alpha
    poses = [(a1, 0.3, 0.0, 0.0), (0.2, a2, 0.1, 0.0), (2.4, -1.4, 0.0, 0.0), (math.nan, 0.5, 0.0, 0.0)]
    poses += [(math.inf, 0.5, 0.0, 0.0), (0.5, -math.inf, 0.0, 0.1), (0.3, 0.2, 0.5, -0.5)]
    zero = Reference(np.zeros(4), np.zeros(4), np.zeros(4))
    held = 0
    for th1, th2, w1, w2 in poses:
        measurement = Measurement(
            np.array([th1, th2, 0.0, 0.0]), np.array([w1, w2, 0.0, 0.0]), np.zeros(4), np.zeros(2)
        )
        with np.errstate(all="ignore"):
            expected = law.compute(0.0, measurement, zero)
            got = tick(np.array(law._law), np.array(law._design), np.array(law._muscles), th1, th2, w1, w2)
        assert np.array_equal(got.view(np.uint64), expected.view(np.uint64)), (th1, th2)
        held += lqr_kernel.feedforward(law._law, law._design, law._muscles, th1, th2) == tuple(law.u_target)
    assert held >= 3  # the infinite angles and the pose out of reach hold the target's pressures
