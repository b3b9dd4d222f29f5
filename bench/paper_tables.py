"""What `bench/paper_figures.py` and `bench/paper_zn.py` share: the side-by-side table's head, captured output."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable
from typing import Any

SIDE_BY_SIDE = "| figure | paper | simulated rig (this project) |\n|---|---|---|"


def captured(fn: Callable[..., Any], *args: Any) -> tuple[Any, str]:
    """fn's result and what it printed: the detail tables are printed after the side-by-side one."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        result = fn(*args)
    return result, out.getvalue()


def seconds(value: float | None) -> str:
    """A settling time in s, or 'not settled'."""
    return "not settled" if value is None else f"{value:.2f}"
