"""Command-line helpers shared by the tools: one-line argument errors, strict numbers."""

from __future__ import annotations

import argparse
import math
import re
import typing

# A plain decimal number: no `_` (Python's float() takes 600_000.0, ROS 2 does not), no `1:30`,
# no inf/nan.
NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


class OneLineParser(argparse.ArgumentParser):
    """argparse with one error line (`prog: error: ...`, exit 2) instead of usage + error."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def positive_number(text: str) -> float:
    """A finite number > 0 written as a plain decimal (`30`, `2.5`, `1e3`); argparse type."""
    if not NUMBER.match(text.strip()):
        raise argparse.ArgumentTypeError(f"expected a plain number like 30 or 2.5, got {text!r}")
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def percent(text: str) -> float:
    """A percentage 0-100 written as a plain decimal (`99`, `99.9`); argparse type."""
    if not NUMBER.match(text.strip()):
        raise argparse.ArgumentTypeError(f"expected a percentage 0-100 like 99 or 99.9, got {text!r}")
    value = float(text)
    if not 0.0 <= value <= 100.0:
        raise argparse.ArgumentTypeError(f"must be a percentage 0-100, got {text!r}")
    return value
