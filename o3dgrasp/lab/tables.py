"""Table 1 as text: rows of :meth:`Evaluation.row() <o3dgrasp.lab.evaluate.Evaluation.row>`
with the paper's "Average" row, as a console table, Markdown, CSV or JSON."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence

from .. import _checks
from .evaluate import mean_ignoring_nan

__all__ = ["CSV_COLUMNS", "TABLE_FORMATS", "average_row", "format_table"]

#: The formats :func:`format_table` writes.
TABLE_FORMATS = ("text", "md", "csv", "json")

_TABLE = (
    # key, markdown/console header, format
    ("part", "part", "{}"),
    ("gripper", "gripper", "{}"),
    ("n", "n", "{}"),
    ("pearson_r", "Pearson r", "{:.3f}"),
    ("p_value", "p-value", "{:.2g}"),
    ("spearman_rho", "Spearman ρ", "{:.3f}"),
    ("max_pressure", "max pressure", "{:.1f}"),
    ("max_overlap", "max overlap (x255)", "{:.2f}"),
    ("mean_spread", "repeat spread", "{:.1f}"),
)
#: The columns of the CSV table, in order (docs/lab.md).
CSV_COLUMNS = (
    "part",
    "gripper",
    "n",
    "pearson_r",
    "p_value",
    "spearman_rho",
    "max_pressure",
    "max_overlap",
    "max_overlap_measured",
    "mean_spread",
    "repeats",
    "view",
    "heatmap",
    "measurements",
)


def average_row(rows: Sequence[dict]) -> dict:
    """Table 1's "Average" row: the plain mean of the correlations (NaN rows left out)."""
    return {
        "part": "average",
        "gripper": "",
        "n": int(sum(r["n"] for r in rows)),
        "pearson_r": mean_ignoring_nan([r["pearson_r"] for r in rows]),
        "spearman_rho": mean_ignoring_nan([r["spearman_rho"] for r in rows]),
        "mean_spread": mean_ignoring_nan([r["mean_spread"] for r in rows]),
    }


def _fmt(row: dict, key: str, pattern: str) -> str:
    if key not in row:
        return ""  # the average row has no p-value or maxima
    value = row[key]
    if isinstance(value, float) and math.isnan(value):
        return "n/a"
    return pattern.format(value)


def _json_value(value):
    if isinstance(value, float):
        return round(value, 9) + 0.0 if math.isfinite(value) else None
    return value


def _csv_value(row: dict, key: str):
    value = row.get(key)
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return f"{value:.9g}" if isinstance(value, float) else value


def _json_table(rows: Sequence[dict], average: dict) -> str:
    doc = {
        "rows": [{k: _json_value(v) for k, v in r.items()} for r in rows],
        "average": {k: _json_value(v) for k, v in average.items() if k != "part"},
    }
    return json.dumps(doc, indent=1) + "\n"


def _csv_table(rows: Sequence[dict], average: dict) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for r in [*rows, average]:
        writer.writerow([_csv_value(r, k) for k in CSV_COLUMNS])
    return buffer.getvalue()


def _markdown_table(headers: list[str], cells: list[list[str]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(c) + " |" for c in cells]
    return "\n".join(lines) + "\n"


def _text_table(headers: list[str], cells: list[list[str]]) -> str:
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(headers)]
    left = {0, 1}  # part and gripper read left-aligned, the numbers right-aligned

    def line(values):
        return "  ".join(
            v.ljust(wd) if i in left else v.rjust(wd)
            for i, (v, wd) in enumerate(zip(values, widths, strict=True))
        ).rstrip()

    return "\n".join([line(headers)] + [line(c) for c in cells]) + "\n"


def format_table(rows: Sequence[dict], fmt: str = "text") -> str:
    """Rows (``Evaluation.row()``) with the average row, as ``text``, ``md``, ``csv`` or ``json``."""
    _checks.choice("fmt", fmt, TABLE_FORMATS)
    average = average_row(rows)
    if fmt == "json":
        return _json_table(rows, average)
    if fmt == "csv":
        return _csv_table(rows, average)
    cells = [[_fmt(r, k, f) for k, _, f in _TABLE] for r in [*rows, average]]
    headers = [h for _, h, _ in _TABLE]
    if fmt == "md":
        return _markdown_table(headers, cells)
    return _text_table(headers, cells)
