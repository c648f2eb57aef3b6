"""Paper-shaped Markdown tables: rows = sequences, columns = methods, cells = a metric (lower is
better), a mean row, the best value per row in bold, "failed" cells and a mark for runs that were
lost part of the time. ``HANDHELD`` and ``ROBOT`` are the column shapes of DeepTIO's Tables IV and V."""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Literal

CellStatus = Literal["ok", "lost", "failed", "missing", "n/a"]

LOST_MARK = "†"
"""Appended to a value whose run was lost for part of the time."""
NO_NUMBER = "–"
"""Shown by ``number_text`` in place of a missing or non-finite number."""


def is_number(x: object) -> bool:
    """True for a finite real number (Python or NumPy, not a bool)."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(float(x))


def number_text(x: object, spec: str = ".4f") -> str:
    """``x`` formatted with ``spec`` (an integer keeps its type, so ``"d"`` works), or ``NO_NUMBER`` when it
    is None, not a number or not finite (the one formatter of the studies' Markdown)."""
    if not is_number(x):
        return NO_NUMBER
    return format(x if isinstance(x, numbers.Integral) else float(x), spec)


@dataclass(frozen=True)
class TableShape:
    """Column order of a paper table. ``reference`` columns (pseudo ground truth, e.g. the robot's
    inertial+wheel odometry) are shown after a separator and never compete for bold."""

    title: str
    columns: tuple[str, ...]
    reference: tuple[str, ...] = ()


HANDHELD = TableShape("ATE (m), hand-held sequences (shape of DeepTIO Table IV)",
                      ("VIO", "VINet", "Vanilla DeepTIO", "DeepTIO", "hybrid-tio graph"))
ROBOT = TableShape("ATE (m), mobile-robot sequences (shape of DeepTIO Table V)",
                   ("VINet", "DeepTIO", "hybrid-tio graph"), reference=("Inertial+Wheel",))


@dataclass
class Cell:
    """One table entry: ``value`` (e.g. ATE in m) when there is one, else why not in ``note``."""

    value: float | None = None
    status: CellStatus = "ok"
    note: str = ""

    @property
    def has_value(self) -> bool:
        return self.value is not None and math.isfinite(self.value) and self.status in ("ok", "lost")


@dataclass
class Table:
    """A filled table. ``row_marks`` adds a suffix to a row name (e.g. ``*`` for time misalignment)."""

    shape: TableShape
    rows: list[str]
    cells: dict[tuple[str, str], Cell]
    extra_columns: list[str] = field(default_factory=list)
    row_marks: dict[str, str] = field(default_factory=dict)
    footnotes: list[str] = field(default_factory=list)
    mean_row: bool = True
    best_per: Literal["row", "column"] = "row"
    """Bold the lowest value of each row (methods compete on a sequence) or of each column (rows compete on a
    metric)."""

    @property
    def columns(self) -> list[str]:
        """Shape columns, then extra methods found in the runs, then reference columns."""
        return list(self.shape.columns) + self.extra_columns + list(self.shape.reference)

    def cell(self, row: str, col: str) -> Cell:
        return self.cells.get((row, col), Cell(status="missing"))

    def column_means(self) -> dict[str, tuple[float | None, int]]:
        """Column -> (mean over the rows that have a value, how many rows that is)."""
        out: dict[str, tuple[float | None, int]] = {}
        for c in self.columns:
            vals = [self.cell(r, c).value for r in self.rows if self.cell(r, c).has_value]
            out[c] = (sum(vals) / len(vals) if vals else None, len(vals))
        return out


def build_table(shape: TableShape, cells: dict[tuple[str, str], Cell], row_marks: dict[str, str] | None = None,
                footnotes: list[str] | None = None, mean_row: bool = True, best_per: Literal["row", "column"] = "row",
                rows: list[str] | None = None) -> Table:
    """Table of ``cells`` keyed (row, column): rows sorted by name unless ``rows`` gives the order,
    columns outside the shape appended as extra columns in name order; ``mean_row=False`` for tables
    of means."""
    rows = list(rows) if rows is not None else sorted({r for r, _ in cells})
    known = set(shape.columns) | set(shape.reference)
    extra = sorted({c for _, c in cells} - known)
    return Table(shape, rows, dict(cells), extra, dict(row_marks or {}), list(footnotes or []), mean_row, best_per)


def _best(values: dict[str, float]) -> set[str]:
    if not values:
        return set()
    m = min(values.values())
    return {c for c, v in values.items() if v == m}


def _fmt(v: float, decimals: int, bold: bool) -> str:
    s = f"{v:.{decimals}f}"
    return f"**{s}**" if bold else s


def to_markdown(table: Table, decimals: int = 4) -> str:
    """Markdown for ``table``: a header, one row per sequence, a mean row and footnotes.

    Bold: the lowest value per row among non-reference columns (ties all bold), or per column with
    ``best_per="column"``; in the mean row, the lowest mean among non-reference columns that have a
    value on every row. A mean over fewer rows shows ``(k/N)`` and never competes.
    """
    cols = table.columns
    compete = [c for c in cols if c not in table.shape.reference]
    sep = ["---"] + [":---:" for _ in cols]
    header = [""] + [f"{c} (ref.)" if c in table.shape.reference else c for c in cols]
    lines = [f"**{table.shape.title}**", "", "| " + " | ".join(header) + " |", "|" + "|".join(sep) + "|"]
    any_lost = any_na = False
    col_best = {c: _best({r: table.cell(r, c).value for r in table.rows if table.cell(r, c).has_value})
                for c in compete}
    for r in table.rows:
        row_best = _best({c: table.cell(r, c).value for c in compete if table.cell(r, c).has_value})
        out = [r + table.row_marks.get(r, "")]
        for c in cols:
            cell = table.cell(r, c)
            if cell.has_value:
                bold = c in row_best if table.best_per == "row" else r in col_best.get(c, set())
                s = _fmt(cell.value, decimals, bold)
                if cell.status == "lost":
                    s += LOST_MARK
                    any_lost = True
            elif cell.status == "failed":
                s = "failed"
            elif cell.status == "n/a":
                s = "n/a"
                any_na = True
            else:
                s = "–"
            out.append(s)
        lines.append("| " + " | ".join(out) + " |")
    means = table.column_means()
    n = len(table.rows)
    notes = list(table.footnotes)
    if table.mean_row:
        full = {c: means[c][0] for c in compete if means[c][1] == n and means[c][0] is not None}
        best = _best(full)
        out = ["Mean"]
        for c in cols:
            m, k = means[c]
            out.append("–" if m is None else _fmt(m, decimals, c in best) + ("" if k == n else f" ({k}/{n})"))
        lines.append("| " + " | ".join(out) + " |")
    if table.mean_row and any(means[c][1] < n and means[c][0] is not None for c in cols):
        notes.append("(k/N): mean over the k sequences where the method gave a value; not comparable with full means.")
    if any_lost:
        notes.append(f"{LOST_MARK} the method reported itself lost for part of the run; "
                     "the value covers the poses it output.")
    if any_na:
        notes.append("n/a: no value could be computed (the reason is in the JSON record).")
    if table.shape.reference:
        notes.append(f"{', '.join(table.shape.reference)}: reference (pseudo ground truth in the paper), not ranked.")
    if notes:
        lines.append("")
        lines.extend(f"{x}  " for x in notes)
    return "\n".join(lines) + "\n"


def to_dict(table: Table) -> dict:
    """JSON-ready form: columns, rows, cells (value, status, note) and column means."""
    return {
        "title": table.shape.title,
        "columns": table.columns,
        "reference_columns": list(table.shape.reference),
        "rows": table.rows,
        "cells": {r: {c: vars(table.cell(r, c)) for c in table.columns} for r in table.rows},
        "means": {c: {"mean": m, "n": k} for c, (m, k) in table.column_means().items()},
        "footnotes": table.footnotes,
    }
