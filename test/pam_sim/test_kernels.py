"""The numba kernels of the plant models against their pure-Python reference, and the path switch.

`pam_control.compiled` picks the path (PAM_KERNEL); a model's kernel must give the bits of its
Python `advance` (the same IEEE operations in the same order), NaN included.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pam_control.compiled import kernel_override, kernel_path
from pam_interfaces.config import ConfigError
from pam_interfaces.rig import read_rig_file, rig_section
from pam_loop.inprocess import run_inprocess
from pam_sim.models import build_model
from test.conftest import CONFIG

KERNEL_RIGS = ("single_pam_horizontal", "dual_pam_arm", "cylinder_force")  # rigs whose model has a kernel
VELOCITY_ENTRY = {"single_pam_horizontal": 1, "dual_pam_arm": 2, "cylinder_force": 4}  # a velocity in the state
# Experiment 2's valve disturbance (from 0.05 s here) through the cylinder kernel's sin branch
OVERRIDES = {"cylinder_force": {"disturbance_amplitude": 0.3, "disturbance_start_s": 0.05}}


def _models(rig: str, **overrides: float) -> tuple[object, object, float, int]:
    """The rig's model on each path, and its fine step."""
    params = read_rig_file(CONFIG / f"{rig}.yaml")
    params["plant"]["params"].update(overrides)
    with kernel_override("python"):
        reference = build_model(params["plant"])
    with kernel_override("numba"):
        kernel = build_model(params["plant"])
    assert (reference.kernel, kernel.kernel) == ("python", "numba")  # type: ignore[attr-defined]
    timing = rig_section(params).timing
    substeps = round(timing.period_s / timing.integration_step_s)
    return reference, kernel, timing.period_s / substeps, substeps


@pytest.mark.parametrize("rig", KERNEL_RIGS)
def test_kernel_advance_is_the_python_advance_bit_for_bit(rig: str) -> None:
    reference, kernel, dt, substeps = _models(rig, **OVERRIDES.get(rig, {}))
    rng = np.random.default_rng(11)
    a = b = reference.initial_state()  # type: ignore[attr-defined]
    for _ in range(400):  # random pressures over the whole range, the disturbance on from 0.05 s
        command = rng.uniform(0.0, 6.0e5, len(reference.chambers))  # type: ignore[attr-defined]
        a = reference.advance(a, command, dt, substeps)  # type: ignore[attr-defined]
        b = kernel.advance(b, command, dt, substeps)  # type: ignore[attr-defined]
        assert np.array_equal(a, b), (a, b)
    assert np.all(np.isfinite(a)) and np.any(a != reference.initial_state())  # type: ignore[attr-defined]


@pytest.mark.parametrize("rig", KERNEL_RIGS)
def test_nan_in_the_state_propagates_alike(rig: str) -> None:
    """A NaN in one state entry (a velocity) spreads to the same entries on both paths."""
    reference, kernel, dt, substeps = _models(rig)
    state = reference.initial_state().copy()  # type: ignore[attr-defined]
    state[VELOCITY_ENTRY[rig]] = math.nan
    command = np.full(len(reference.chambers), 2.0e5)  # type: ignore[attr-defined]
    a = reference.advance(state, command, dt, substeps)  # type: ignore[attr-defined]
    b = kernel.advance(state, command, dt, substeps)  # type: ignore[attr-defined]
    assert np.array_equal(np.isnan(a), np.isnan(b)) and np.isnan(a).any() and not np.isnan(a).all()
    assert np.array_equal(a[~np.isnan(a)], b[~np.isnan(b)])
    command = np.full(len(reference.chambers), math.nan)  # a NaN command (the regulator never sends one) too
    a = reference.advance(reference.initial_state(), command, dt, substeps)  # type: ignore[attr-defined]
    b = kernel.advance(kernel.initial_state(), command, dt, substeps)  # type: ignore[attr-defined]
    assert np.array_equal(a, b, equal_nan=True) and np.isnan(a).any()


def test_default_cylinder_run_same_on_both_paths() -> None:
    """The rig's default run (fuzzy_eso_blf, experiment_1), 3 simulated s, both kernels vs pure Python.

    The law's kernel is not bit identical (numpy's SIMD `exp`/`**` of arrays vs libm, see
    `pam_control.laws.fuzzy_eso_kernel`): positions within 1e-12 N or m, pressures within 1e-12
    bar (1e-7 Pa; one ulp of 2 bar in Pa is 2.9e-11 Pa, so 1e-12 Pa could only be met bit for bit)."""
    params = read_rig_file(CONFIG / "cylinder_force.yaml")
    defaults = params["rig"]["defaults"]
    a = run_inprocess(params, defaults["controller"], defaults["scenario"], 3.0, kernel="python")
    b = run_inprocess(params, defaults["controller"], defaults["scenario"], 3.0, kernel="numba")
    assert np.max(np.abs(a.position - b.position)) <= 1e-12
    for name in ("pressure_pa", "applied_pa", "setpoint_pa"):
        assert np.max(np.abs(getattr(a, name) - getattr(b, name))) <= 1e-7, name
    assert np.ptp(a.applied_pa) > 1.0e5 and np.ptp(a.position[:, 0]) > 10.0  # the run moved
    assert a.reports == b.reports


def test_the_switch_reads_pam_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PAM_KERNEL", "python")
    assert kernel_path() == "python"
    assert kernel_path("numba") == "numba"
    with kernel_override("numba"):
        assert kernel_path() == "numba"
    monkeypatch.setenv("PAM_KERNEL", "cython")
    with pytest.raises(ConfigError, match=r"PAM_KERNEL.*'cython'"):
        kernel_path()
    monkeypatch.delenv("PAM_KERNEL")
    assert kernel_path() == "numba"


@pytest.mark.slow
def test_without_numba_the_python_path_runs_and_says_so_once() -> None:
    code = (
        "import sys; sys.modules['numba'] = None\n"  # import numba -> ImportError
        "from pam_control.compiled import kernel_path\n"
        "from pam_interfaces.rig import read_rig_file\n"
        "from pam_loop.inprocess import run_inprocess\n"
        "print(kernel_path(), kernel_path('numba'))\n"
        f"params = read_rig_file({str(CONFIG / 'cylinder_force.yaml')!r})\n"
        "print(run_inprocess(params, 'fuzzy_eso_blf', 'experiment_1', 0.05).applied_pa[-1, 0])\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.split()
    assert lines[:2] == ["python", "python"] and float(lines[2]) >= 0.0
    assert result.stderr.count("numba unavailable") == 1 and "pure-Python path" in result.stderr


def test_an_unknown_pam_kernel_is_refused_on_every_rig(monkeypatch: pytest.MonkeyPatch) -> None:
    """A misspelt PAM_KERNEL is one error naming it, also on a rig whose model has no kernel
    (it was silently ignored there), before numba is imported."""
    monkeypatch.setenv("PAM_KERNEL", "Python")
    for rig in ("single_pam", "ankle", "cylinder_force"):
        with pytest.raises(ConfigError, match=r"PAM_KERNEL.*'Python'"):
            build_model(read_rig_file(CONFIG / f"{rig}.yaml")["plant"])


@pytest.mark.slow
def test_without_a_writable_numba_cache_the_kernels_compile_uncached() -> None:
    """A read-only source tree and no writable ~/.cache (numba: "no locator available") is one line
    on stderr, not a traceback: the kernels compile in each process and give the same bits."""
    code = (
        "import numpy as np, numba.core.caching as caching\n"
        "caching.CacheImpl._locator_classes = []  # what numba finds with no writable cache directory\n"
        "from pam_control.compiled import kernel_override\n"
        "from pam_interfaces.rig import read_rig_file\n"
        "from pam_sim.models import build_model\n"
        f"plant = read_rig_file({str(CONFIG / 'single_pam_horizontal.yaml')!r})['plant']\n"
        "from pam_control.compiled import compiled\n"
        "from pam_sim import kernels\n"
        "compiled(kernels.arm_advance)  # a second kernel: still one line\n"
        "models = []\n"
        "for kernel in ('python', 'numba', 'numba'):\n"
        "    with kernel_override(kernel):\n"
        "        models.append(build_model(plant))\n"
        "a, b, c = (m.advance(m.initial_state(), np.array([3.0e5]), 1e-4, 500) for m in models)\n"
        "print(models[1].kernel, np.array_equal(a, b), np.array_equal(a, c), a[0] != 0.0)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["numba", "True", "True", "True"]
    assert result.stderr.count("numba cache unavailable") == 1 and "Traceback" not in result.stderr


def test_a_rig_with_more_chambers_than_its_model_is_refused() -> None:
    """cylinder_force's model (and kernel) has one chamber; a rig file listing two is one error naming
    rig.chambers (else the second chamber's command would be dropped without a word, on both paths)."""
    from pam_tools.run.plan import validate

    params = read_rig_file(CONFIG / "cylinder_force.yaml")
    params["rig"]["chambers"] = [*params["rig"]["chambers"], "extra"]
    defaults = params["rig"]["defaults"]
    for kernel in ("python", "numba"):
        with pytest.raises(ConfigError, match=r"rig\.chambers.*2 entries.*cylinder_force.*1"):
            run_inprocess(params, defaults["controller"], defaults["scenario"], 0.01, kernel=kernel)
    with pytest.raises(ConfigError, match=r"rig\.chambers"):
        validate(params, [defaults["controller"]], defaults["scenario"])  # pam-run, before any process


def test_kernel_override_is_per_thread() -> None:
    """`run_inprocess(kernel=)` in two threads at once (a threaded Dask worker, a test runner): each
    thread's models take its own path; the override was one process-wide stack, the last one won."""
    import threading

    plant = read_rig_file(CONFIG / "single_pam_horizontal.yaml")["plant"]
    entered, built = threading.Barrier(2), threading.Barrier(2)
    taken: dict[str, str] = {}

    def build(kernel: str) -> None:
        with kernel_override(kernel):
            entered.wait(timeout=10)  # both overrides active now
            taken[kernel] = build_model(plant).kernel  # type: ignore[attr-defined]
            built.wait(timeout=10)

    threads = [threading.Thread(target=build, args=(kernel,)) for kernel in ("python", "numba")]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=20)
    assert taken == {"python": "python", "numba": "numba"}


def _outcome(advance: object, *args: object) -> object:
    """The advanced state, or the exception (type and message) the call raised."""
    try:
        return advance(*args)  # type: ignore[operator]
    except (ValueError, OverflowError) as error:
        return f"{type(error).__name__}: {error}"


@pytest.mark.parametrize("rig", KERNEL_RIGS)
def test_a_blown_up_state_raises_alike(rig: str) -> None:
    """Where Python's math raises (cos of an infinite angle: ValueError; a float ** 2 past 1e308:
    OverflowError) the kernel raises the same error; elsewhere inf and NaN propagate alike."""
    reference, kernel, dt, substeps = _models(rig)
    command = np.full(len(reference.chambers), 2.0e5)  # type: ignore[attr-defined]
    raised = 0
    for value in (math.inf, -math.inf, 1e200, -1e200):
        for entry in range(len(reference.initial_state())):  # type: ignore[attr-defined]
            state = reference.initial_state().copy()  # type: ignore[attr-defined]
            state[entry] = value
            with np.errstate(all="ignore"):
                a = _outcome(reference.advance, state, command, dt, substeps)  # type: ignore[attr-defined]
                b = _outcome(kernel.advance, state, command, dt, substeps)  # type: ignore[attr-defined]
            if isinstance(a, str) or isinstance(b, str):
                assert a == b, (value, entry)
                raised += 1
            else:
                assert np.array_equal(a, b, equal_nan=True), (value, entry)
    assert raised > 0 or rig == "cylinder_force"  # the cylinder raises only with its disturbance on


@pytest.mark.slow
def test_kernels_are_loaded_when_built_not_on_the_first_tick() -> None:
    """numba loads a kernel's machine code at a signature's first call (30-100 ms); a model or law built
    on the numba path makes that call itself (`pam_sim.kernels` WARM_UP), so a realtime loop's first
    ticks do not pay it (cylinder at 1 kHz: latency p99 120-138 ms before). A fresh process: the kernels
    of this one are loaded already."""
    script = """
from pam_control.compiled import kernel_override
from pam_control.laws import build_law
from pam_interfaces.rig import read_rig_file, rig_section
from pam_sim.models import build_model
from test.conftest import CONFIG
loaded = {}
with kernel_override("numba"):
    for rig in ("single_pam_horizontal", "dual_pam_arm", "cylinder_force"):
        params = read_rig_file(CONFIG / f"{rig}.yaml")
        loaded[rig] = len(build_model(params["plant"])._steps.run.signatures)
        if rig == "cylinder_force":
            law = build_law(rig_section(params), params, "fuzzy_eso_blf")
            loaded["fuzzy_eso_blf"] = len(law._tick.signatures)
print(loaded)
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == str(
        {k: 1 for k in ("single_pam_horizontal", "dual_pam_arm", "cylinder_force", "fuzzy_eso_blf")}
    ), done.stdout


@pytest.mark.parametrize("rig", KERNEL_RIGS)
def test_measure_kernels_read_the_models_measured_floats_bit_for_bit(rig: str) -> None:
    """`kernels.*_measure` (the compiled in-process loop's plant read) against `measured_floats`: off and
    on the cylinder's contact (chi <= 0, > 0, a negative contact force), NaN and inf states; where the
    model raises (the arm at an infinite angle) the kernel raises the same error type."""
    from pam_control.compiled import compiled
    from pam_sim import kernels

    _, model, dt, _ = _models(rig)
    measure = compiled(
        {
            "single_pam_horizontal": kernels.horizontal_measure,
            "cylinder_force": kernels.cylinder_measure,
            "dual_pam_arm": kernels.arm_measure,
        }[rig]
    )
    m: Any = model
    constants = m._kernel_constants() if rig == "cylinder_force" else m._kernel_constants(dt)
    n_out, n_ch, size = len(m.outputs), len(m.chambers), len(m.initial_state())
    scale = {"single_pam_horizontal": [1e-3, 0.1, 1e-6, 2e5], "dual_pam_arm": [0.5, 0.5, 1.0, 1.0, 2e5, 2e5]}
    scale["cylinder_force"] = [1.0, 2e5, 1e6, 1e-3, 0.1, 0.5]
    rng = np.random.default_rng(4)
    states = [rng.normal(0.0, 1.0, size) * scale[rig] for _ in range(200)]
    for entry in range(size):
        for value in (0.0, -0.0, math.nan, math.inf, -math.inf):
            state = states[entry].copy()
            state[entry] = value
            states.append(state)
    if rig == "cylinder_force":
        states.append(np.array([0.0, 1e5, 0.0, 1e-3, -1.0, 0.0]))  # on the contact, pulling away fast: force < 0 -> 0
    raised = 0
    for state in states:
        position, velocity, pressure = np.empty(n_out), np.empty(n_out), np.empty(n_ch)
        try:
            expected = m.measured_floats(state)
        except (ArithmeticError, ValueError) as error:
            with pytest.raises(type(error)):
                measure(state, constants, position, velocity, pressure)
            raised += 1
            continue
        measure(state, constants, position, velocity, pressure)
        for got, want in zip((position, velocity, pressure), (expected[0], expected[1], expected[3]), strict=True):
            assert np.array_equal(got.view(np.uint64), np.array(want, dtype=float).view(np.uint64)), (state, got, want)
    assert raised == (4 if rig == "dual_pam_arm" else 0)  # +-inf in either angle


@pytest.mark.slow
def test_the_numba_cache_is_named_by_the_sources_kernels_read(tmp_path: Path) -> None:
    """numba keys its cache on a kernel's own file and freezes the globals it reads (PA_PER_BAR, ...):
    the cache directory is named by a hash of every source a kernel may read, so an edit anywhere there
    compiles anew (else PA_PER_BAR edited in units.py would keep the cached 1e5: 300-500 Pa off)."""
    import shutil

    from pam_control.compiled import source_fingerprint

    code = "import os, pam_control.compiled as c; c._numba(); print(os.environ['NUMBA_CACHE_DIR'])"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"} | {"XDG_CACHE_HOME": str(tmp_path)}
    shown = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert shown.stdout.strip() == str(tmp_path / "pam_rigs" / "numba" / source_fingerprint())
    users = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env | {"NUMBA_CACHE_DIR": "/x"}, check=True
    )
    assert users.stdout.strip() == "/x"  # the user's own choice wins
    # an edited units.py (in a copy of the packages) gives another directory
    root = Path(__file__).resolve().parents[2]
    copy = tmp_path / "tree"
    for package in ("pam_control", "pam_interfaces", "pam_sim", "pam_loop"):
        shutil.copytree(root / package, copy / package, ignore=shutil.ignore_patterns("__pycache__"))
    units = copy / "pam_interfaces" / "units.py"
    units.write_text(units.read_text().replace("PA_PER_BAR = 1e5", "PA_PER_BAR = 1.01e5"))
    fingerprint = "from pam_control.compiled import source_fingerprint; print(source_fingerprint())"
    edited = subprocess.run(
        [sys.executable, "-c", fingerprint],
        capture_output=True,
        text=True,
        cwd=copy,
        env=env | {"PYTHONPATH": str(copy)},
        check=True,
    )
    assert edited.stdout.strip() != source_fingerprint()
