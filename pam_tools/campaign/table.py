"""The results table: one CSV row per run, appended as runs finish, sorted at the end.

CSV (not Parquet) so that a killed campaign keeps every row already written (one line
per finished run, flushed) and `--resume` reads it back; floats are written with
`repr`, so they read back bit for bit.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

from pam_tools.campaign.run import COLUMNS, COUNT_COLUMNS

INTEGER = {"sample", *COUNT_COLUMNS}
FLOAT = {"duration_s", "rmse", "max_abs_error", "mean_abs_error", "iae", "overshoot_pct_max", "settling_5pct_s_max"}
BOOL = {"unstable"}


def format_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def parse_row(raw: dict[str, str]) -> dict[str, Any]:
    """Typed values of a CSV row (the inverse of `format_value`)."""
    row: dict[str, Any] = {}
    for key in COLUMNS:
        text = raw.get(key, "")
        if key in FLOAT:
            row[key] = float(text) if text else math.nan
        elif key in INTEGER:
            row[key] = int(text) if text else 0
        elif key in BOOL:
            row[key] = text == "true"
        elif key == "noise_seed":
            row[key] = int(text) if text else None
        else:
            row[key] = text
    return row


def read_table(path: Path) -> list[dict[str, Any]]:
    """Rows of a results table (empty if there is none); a torn last line is dropped."""
    if not path.exists():
        return []
    with path.open(newline="") as stream:
        rows = list(csv.DictReader(stream))
    return [parse_row(r) for r in rows if r.get("status") and r.get("reports") is not None]


class TableWriter:
    """Appends rows to results.csv, one flushed line per finished run."""

    def __init__(self, path: Path, existing: Iterable[dict[str, Any]] = ()) -> None:
        self.path = path
        self._stream: IO[str] = path.open("w", newline="")
        self._writer = csv.DictWriter(self._stream, fieldnames=COLUMNS)
        self._writer.writeheader()
        for row in existing:
            self.append(row)

    def append(self, row: dict[str, Any]) -> None:
        self._writer.writerow({k: format_value(row[k]) for k in COLUMNS})
        self._stream.flush()

    def close(self) -> None:
        self._stream.close()


def write_sorted(path: Path, rows: list[dict[str, Any]], order: list[str]) -> None:
    """The final table: rows in expansion order, so engines and worker counts give the same file."""
    position = {run_id: i for i, run_id in enumerate(order)}
    writer = TableWriter(path.with_suffix(".tmp"))
    for row in sorted(rows, key=lambda r: position.get(r["run_id"], len(position))):
        writer.append(row)
    writer.close()
    path.with_suffix(".tmp").replace(path)
