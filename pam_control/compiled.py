"""The one switch between the pure-Python reference path and the numba kernels of the hot loops.

`PAM_KERNEL=python` runs the pure-Python code everywhere (the reference: the models' Python loops,
and the regulator's and laws' kernel functions as plain Python); `PAM_KERNEL=numba` (or unset) runs
a compiled kernel where a model or a law has one and Python elsewhere. If numba cannot be imported
the Python path runs and one line on stderr says so. The graph's nodes and `pam_loop.inprocess`
read the same variable, so a lockstep graph run and the in-process loop take the same path
(test/test_graph.py, bit for bit).

numba is imported only when a kernel is first asked for (about 0.3 s of import in every process
that builds a model or law with a kernel, none in the others); `cache=True` keeps the machine
code in ~/.cache/pam_rigs/numba/<hash of the sources kernels read> (`source_fingerprint`; or
NUMBA_CACHE_DIR if set), so only the first process compiles and an edited source compiles anew;
with no writable cache directory at all the kernels compile in every process, said once on stderr.
A PAM_KERNEL other than exactly `python`, `numba` or empty is a ConfigError on every rig
(`pam_sim.models.build_model` checks it).
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import hashlib
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from pam_interfaces.config import ConfigError

KERNEL_ENV = "PAM_KERNEL"
KERNELS = ("python", "numba")

# The errors Python's math and float ** raise where IEEE arithmetic gives inf or NaN; a kernel raises
# them at the same operation, so a run that blows up fails alike on both paths.
DOMAIN_ERROR = "math domain error"  # math.sin / math.cos of +-inf: ValueError
RANGE_ERROR = "(34, 'Numerical result out of range')"  # a float ** past 1e308: OverflowError


# the innermost `kernel_override` of this thread (a context variable: threads do not see each other's)
_override: contextvars.ContextVar[str | None] = contextvars.ContextVar("pam_kernel_override", default=None)


def kernel_path(kernel: str | None = None) -> str:
    """`python` or `numba`: the path a model or law built now takes.

    `kernel` if given, else the innermost `kernel_override`, else PAM_KERNEL (default numba)."""
    choice = kernel_choice(kernel)
    if choice == "numba" and _numba() is None:
        return "python"
    return choice


def kernel_choice(kernel: str | None = None) -> str:
    """The path asked for (`kernel_path`'s choice) without importing numba: `build_model` checks
    PAM_KERNEL with it on every rig, so a misspelt value fails also where no model has a kernel."""
    if kernel is not None:
        choice = kernel
    elif (overridden := _override.get()) is not None:
        choice = overridden
    else:
        choice = os.environ.get(KERNEL_ENV, "numba") or "numba"  # empty: unset
    if choice not in KERNELS:  # exact, lower case: "Numba" is refused, not guessed
        # a ConfigError: the CLIs print it as one line and exit 2, like a bad rig file
        raise ConfigError(KERNEL_ENV, f"unknown kernel path {choice!r} (known: {', '.join(KERNELS)})")
    return choice


@contextlib.contextmanager
def kernel_override(kernel: str | None) -> Iterator[None]:
    """Models and laws built inside take `kernel` (None: no override), e.g. `run_inprocess(kernel=)`."""
    if kernel is None:
        yield
        return
    kernel_path(kernel)  # fails here on an unknown name
    token = _override.set(kernel)
    try:
        yield
    finally:
        _override.reset(token)


def source_fingerprint() -> str:
    """A hash of every source a kernel may read at compile time: the models, laws, regulator, units and
    this module (pam_sim, pam_control, pam_interfaces), and the compiled loop with the array layout it
    reads (pam_loop/fastloop*.py).

    numba keys its cache on the kernel's own file only and freezes the module globals a kernel reads
    (PA_PER_BAR, TIME_SLACK_S, DOMAIN_ERROR ...) into the cached machine code: an edit of one of those
    in another file would keep the old value without a word (PA_PER_BAR = 1.01e5 in units.py gives
    300-500 Pa between the paths). With the cache directory named by this hash, any such edit compiles
    anew."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    sources = [p for package in ("pam_control", "pam_interfaces", "pam_sim") for p in (root / package).rglob("*.py")]
    for path in sorted([*sources, *(root / "pam_loop").glob("fastloop*.py")]):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _use_fingerprinted_cache() -> None:
    """NUMBA_CACHE_DIR = ~/.cache/pam_rigs/numba/<source_fingerprint()> unless the user set one (then
    theirs, as numba's own rules: keyed on each kernel's file only). Before numba is imported."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    os.environ["NUMBA_CACHE_DIR"] = str(home / "pam_rigs" / "numba" / source_fingerprint())


@functools.cache
def _numba() -> Any:
    """The numba module, or None (said once on stderr) when it cannot be imported."""
    try:
        _use_fingerprinted_cache()
        import numba
    except Exception as error:  # ImportError, or a broken llvmlite binding
        print(f"pam-rigs: numba unavailable ({error}); running the pure-Python path", file=sys.stderr)
        return None
    return numba


def compiled(function: Callable[..., Any]) -> Callable[..., Any]:
    """`function` compiled by `numba.njit(cache=True)` (IEEE semantics: no fastmath), once per process."""
    return _compile(function)


Step = TypeVar("Step", bound=Callable[..., Any])


def kernel_step(function: Step) -> Step:
    """Mark `function` as a named step of kernels: it stays the plain Python function (the object API
    calls it so), and a compiled kernel may call it (numba's `register_jitable` when the first kernel
    compiles, with the kernels' options). So a kernel is split into steps without a numba import here."""
    _steps.append(function)
    return function


def _register_steps() -> None:
    """Every marked step made callable from compiled code (once each), before a kernel compiles.

    Inlined into its caller by numba (`inline="always"`): called instead, the steps of a split kernel
    cost the compiled loop 7-20 % of its speed (cylinder: 502x against 634x real time per CPU s)."""
    from numba.extending import register_jitable

    for function in _steps[len(_registered) :]:
        register_jitable(inline="always", fastmath=False, error_model="numpy")(function)
        _registered.append(function)


_steps: list[Callable[..., Any]] = []  # every `kernel_step`, in definition order
_registered: list[Callable[..., Any]] = []  # those numba knows (a prefix of _steps)


@functools.cache
def _compile(function: Callable[..., Any]) -> Callable[..., Any]:
    numba = _numba()
    if numba is None:  # kernel_path() said python already; a caller asking anyway gets the plain function
        return function
    _register_steps()
    try:
        return numba.njit(cache=True, fastmath=False, error_model="numpy")(function)
    except RuntimeError as error:  # "cannot cache function ...: no locator available" (no writable directory)
        if not _uncached:  # said once per process, not once per kernel
            _uncached.append(function.__name__)
            print(
                f"pam-rigs: numba cache unavailable ({error}); kernels compile in every process"
                " (set NUMBA_CACHE_DIR to a writable directory to keep them)",
                file=sys.stderr,
            )
        return numba.njit(cache=False, fastmath=False, error_model="numpy")(function)


# Set when neither the source tree's `__pycache__` nor ~/.cache (nor NUMBA_CACHE_DIR) is writable:
# every process then compiles the kernels it uses (~1-3 s each) instead of loading them.
_uncached: list[str] = []
