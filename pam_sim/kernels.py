"""numba kernels of the plant models' fine-step loops (`pam_control.compiled` chooses the path).

Each kernel is the model's pure-Python `advance` written over float64 scalars and arrays, the
same IEEE operations in the same order (comparisons spelled as Python's `max`/`min` evaluate
them, so NaN takes the same branch), so the kernel and the reference give the same bits
(`test/pam_sim/test_kernels.py`). The model object builds the constants once and calls the kernel.
"""

from __future__ import annotations

import math

import numpy as np

from pam_interfaces.units import PA_PER_BAR

# cylinder_force: order of the constants array built by CylinderForceModel
CYLINDER_CONSTANTS = (
    "disturbed",  # 1.0 if disturbance_amplitude != 0
    "amplitude",
    "start",
    "omega",  # 2 pi f_d
    "a",
    "c",
    "offset",
    "presliding",
    "area",
    "mass",
    "weight",  # M g cos(theta)
    "seal",
    "seal_per_pa",
    "retraction",
    "contact_k",
    "contact_c",
    "end_stop",
    "end_stop_k",
    "end_stop_damping",
)


def cylinder_advance(
    state: np.ndarray, constants: np.ndarray, u_command: float, dt: float, valve_denominator: float, steps: int
) -> np.ndarray:
    """`CylinderForceModel.advance` over `steps` fine steps (fuzzy-ESO paper Eq. 1-3 valve, Eq. 2 load)."""
    t, pressure, rate, chi, chi_dot, zeta = state[0], state[1], state[2], state[3], state[4], state[5]
    disturbed = constants[0] != 0.0
    amplitude, start, omega = constants[1], constants[2], constants[3]
    a, c, offset = constants[4], constants[5], constants[6]
    presliding, area, mass, weight = constants[7], constants[8], constants[9], constants[10]
    seal, seal_per_pa, retraction = constants[11], constants[12], constants[13]
    contact_k, contact_c = constants[14], constants[15]
    end_stop, end_stop_k, end_stop_damping = constants[16], constants[17], constants[18]
    for _ in range(steps):
        u = u_command + (amplitude * math.sin(omega * t) if disturbed and not t < start else 0.0)
        p_bar, rate_bar = pressure / PA_PER_BAR, rate / PA_PER_BAR
        rate_bar = (rate_bar + dt * (a * u - c * p_bar - offset)) / valve_denominator
        p_bar += dt * rate_bar
        if p_bar < 0.0:
            p_bar = 0.0
            rate_bar = 0.0 if rate_bar < 0.0 else rate_bar  # max(rate_bar, 0.0)
        pressure, rate = p_bar * PA_PER_BAR, rate_bar * PA_PER_BAR
        zeta = (zeta + dt * chi_dot / presliding) / (1.0 + dt * abs(chi_dot) / presliding)
        friction = seal + seal_per_pa * (0.0 if pressure < 0.0 else pressure)  # max(pressure, 0.0)
        if not zeta >= 0.0:
            friction = friction * retraction
        force = area * pressure - weight - friction * zeta
        damping = 0.0
        if chi > 0.0:
            force -= contact_k * chi
            damping = contact_c
        if chi < end_stop:
            force += end_stop_k * (end_stop - chi)
            damping += end_stop_damping
        chi_dot = (chi_dot + dt * force / mass) / (1.0 + dt * damping / mass)
        chi += dt * chi_dot
        t = t + dt
    out = np.empty(6)
    out[0], out[1], out[2], out[3], out[4], out[5] = t, pressure, rate, chi, chi_dot, zeta
    return out
