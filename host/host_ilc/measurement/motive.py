"""Motion-capture CSV exports as exporters write them: the tables, column addresses and ``x=`` expressions.

OptiTrack Motive's CSV export (format 1.2x) is, line by line::

    Format Version,1.23,Take Name,trial001,...,Rotation Type,Quaternion,Length Units,Millimeters,...
    (blank)
    ,Type,Rigid Body,Rigid Body,...,Rigid Body,Marker,Marker,Marker,...           the asset type
    ,Name,robot,robot,...,robot,robot:EA1,robot:EA1,robot:EA1,...                  the asset name
    ,ID,1,1,...,1,...                                                              its ID
    ,,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Mean Marker Error,Position,...
    Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,,X,Y,Z,...
    0,0.000000,...

so ``X`` names a quaternion component as well as every position's X.  A
column is addressed by its header rows, ``NAME/KIND/AXIS`` (``robot:EA3/Position/X``,
``robot/Position/X``), with the type in front where the same name has two
types (``Marker/robot:EA1/Position/X``, next to ``Rigid Body Marker/...``);
any tail of that path, or the column-name cell of a plain CSV, is an address
too, and one that fits several columns is an error listing them.  Without
column names (Motive's header option off: frame, time and the data columns
only) a column is addressed by its number, ``#1`` being the first.  The
metadata line, where there is one, gives the take name and the length units.

A displacement (``x=``) is a column, ``diff(A,B)`` (column B minus column A),
``diff(A,B,AXIS)`` (point B minus point A along X, Y or Z) or
``distance(A,B)`` (the Euclidean distance of two points), a point being a
marker or rigid body name (its ``Position`` X, Y and Z) or ``#N`` (columns N
to N+2).  Empty cells (lost markers) are NaN.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host_ilc.measurement.base import MeasurementError, MeasurementSettingError

#: Motive's time column.
MOTIVE_TIME = "Time (Seconds)"
#: cm per length unit of Motive's ``Length Units``.
UNITS_CM = {"Millimeters": 0.1, "Centimeters": 1.0, "Meters": 100.0, "Inches": 2.54}
#: Lines searched for the column names.
HEADER_LINES = 50
AXES = ("X", "Y", "Z")


@dataclass(frozen=True)
class Column:
    """One column: its cell in the column-name line and, in a Motive export, ``(type, name, kind[, axis])``."""

    label: str
    path: tuple[str, ...] = ()


def _number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


class Table:
    """A CSV export: metadata, columns and data lines, read lazily column by column."""

    def __init__(self, path: Path, meta: dict[str, str], columns: list[Column], data: list[tuple[int, list[str]]]):
        self.path = path
        self.meta = meta
        self.columns = columns
        self.data = data

    @classmethod
    def read(cls, path: Path, time_refs: tuple[str, ...], wanted: list[str], option: str = "x") -> Table:
        """Parse ``path``, locating the column names by the time column; ``wanted[1:]`` (of ``option``) must be
        among them."""
        try:
            text = Path(path).read_text(encoding="utf-8-sig")
        except (OSError, UnicodeDecodeError) as exc:
            raise MeasurementError(f"{path}: cannot read the export: {exc}") from None
        try:
            rows = [[c.strip() for c in row] for row in csv.reader(io.StringIO(text))]
        except csv.Error as exc:
            raise MeasurementError(f"{path}: not a readable CSV export ({exc})") from None
        meta = {}
        if rows and rows[0][:1] == ["Format Version"]:
            meta = {k: v for k, v in zip(rows[0][::2], rows[0][1::2], strict=False) if k}
        first = 1 if meta else 0
        if all(_is_ref_number(r) for r in time_refs):
            n = _ref_number(time_refs[0])
            start = next((i for i in range(first, len(rows)) if len(rows[i]) > n and _number(rows[i][n])), len(rows))
            named = [i for i in range(first, start) if any(rows[i])]
            header_at = named[-1] if named else None
        else:
            heads = [i for i in range(first, min(len(rows), HEADER_LINES)) if any(r in rows[i] for r in time_refs)]
            # the first with every wanted column (a preamble line may name the time column too)
            fits = [i for i in heads if all(cls(path, meta, _columns(rows, i), []).has(r) for r in wanted[1:])]
            header_at = (fits or heads or [None])[0]
            if header_at is None:
                data_first = next((row for row in rows[first:] if any(row)), [])
                hint = ""
                if data_first and all(_number(c) for c in data_first if c):
                    hint = (
                        " The file has no column names (Motive exported with its header off?): address the "
                        "columns by number, e.g. time=#2&x=#9 (#1 is the first column)."
                    )
                shown = ",".join(rows[0]) if rows else "(empty file)"
                raise MeasurementError(
                    f"{path}: no header line with the columns {', '.join(map(repr, wanted))} in the first "
                    f"{HEADER_LINES} lines (first line: {shown[:80]!r}); map the columns with time=, x= and sync=."
                    + hint
                )
            start = header_at + 1
        columns = [] if header_at is None else _columns(rows, header_at)
        data = [(i + 1, row) for i, row in enumerate(rows[start:], start=start) if any(row)]
        table = cls(Path(path), meta, columns, data)
        missing = [r for r in wanted[1:] if not table.has(r)]
        if header_at is not None and missing:
            raise MeasurementError(
                f"{path}: no header line with the columns {', '.join(map(repr, wanted))} in the first "
                f"{HEADER_LINES} lines: line {header_at + 1} has the time column but no {missing[0]!r} (option {option}=); "
                f"{table.listing()}. Map the columns with time=, x= and sync="
            )
        return table

    # ---------------------------------------------------------------- addressing
    def address(self, i: int) -> str:
        """The shortest unambiguous address of column ``i`` (``NAME/KIND/AXIS``, ``TYPE/NAME/...`` or ``#N``)."""
        if i >= len(self.columns):
            return f"#{i + 1}"
        col = self.columns[i]
        forms = ["/".join(col.path[1:]), "/".join(col.path)] if col.path else [col.label]
        for form in forms:
            if form and len(self.matches(form)) == 1:
                return form
        return f"#{i + 1}"

    def matches(self, ref: str) -> list[int]:
        """The columns ``ref`` fits."""
        if _is_ref_number(ref):
            return [_ref_number(ref)]
        segs = tuple(s.strip() for s in ref.split("/"))
        found = []
        for i, col in enumerate(self.columns):
            if col.path:
                hit = len(segs) <= len(col.path) and col.path[len(col.path) - len(segs) :] == segs
            else:
                hit = col.label == ref
            if hit:
                found.append(i)
        return found

    def resolve(self, ref: str, option: str) -> int:
        """The one column ``ref`` addresses (errors list the candidates)."""
        found = self.matches(ref)
        if len(found) == 1:
            width = max([len(self.columns)] + [len(row) for _n, row in self.data[:1]])
            if found[0] >= width:
                raise MeasurementSettingError(
                    f"{self.path}: {option}={ref} is beyond the {width} columns of the export"
                )
            return found[0]
        if not found:
            raise MeasurementSettingError(f"{self.path}: no column {ref!r} (option {option}=); {self.listing()}")
        cands = ", ".join(self.address(i) for i in found)
        raise MeasurementSettingError(
            f"{self.path}: {option}={ref} is ambiguous: {len(found)} columns fit ({cands}); give one of them "
            f"in full (e.g. {option}={self.address(found[-1])})"
        )

    def listing(self, most: int = 24) -> str:
        """The columns' addresses, for an error message."""
        names = [self.address(i) for i, c in enumerate(self.columns) if c.label or c.path]
        if not names:
            return "the file has no column names: address the columns by number (#1 is the first)"
        return "the columns: " + ", ".join(names[:most]) + (f", ... ({len(names)} in all)" if len(names) > most else "")

    def has(self, ref: str) -> bool:
        return bool(self.matches(ref))

    def kind(self, i: int) -> str:
        col = self.columns[i] if i < len(self.columns) else None
        return col.path[2] if col is not None and len(col.path) > 2 else ""

    def values(self, i: int) -> np.ndarray:
        """Column ``i`` as floats, NaN for empty cells (errors name the line and column)."""
        out = np.empty(len(self.data))
        for k, (lineno, row) in enumerate(self.data):
            cell = row[i] if i < len(row) else ""
            try:
                out[k] = float(cell) if cell else math.nan
            except ValueError:
                raise MeasurementError(
                    f"{self.path}, line {lineno}, column {self.address(i)!r}: {cell!r} is not a number"
                ) from None
        return out

    def length_unit_cm(self) -> tuple[str, float | None] | None:
        """The metadata's ``Length Units`` and cm per unit (None for a unit not known here), if declared."""
        unit = self.meta.get("Length Units")
        return None if not unit else (unit, UNITS_CM.get(unit))


def _columns(rows: list[list[str]], h: int) -> list[Column]:
    labels = rows[h]
    motive = h >= 4 and any(c in ("Position", "Rotation") for c in rows[h - 1])
    if not motive:
        return [Column(label) for label in labels]
    types, names, kinds = rows[h - 4], rows[h - 3], rows[h - 1]

    def cell(row: list[str], i: int) -> str:
        return row[i] if i < len(row) else ""

    out = []
    for i, label in enumerate(labels):
        kind = cell(kinds, i)
        path = (cell(types, i), cell(names, i), kind) + ((label,) if label else ()) if kind else ()
        out.append(Column(label, path))
    return out


def _is_ref_number(ref: str) -> bool:
    return bool(re.fullmatch(r"#[1-9][0-9]*", ref.strip()))


def _ref_number(ref: str) -> int:
    return int(ref.strip()[1:]) - 1


# ---------------------------------------------------------------- x= expressions
@dataclass(frozen=True)
class XSpec:
    """A displacement: ``op`` ``column`` (one column), ``diff`` or ``distance``; ``axis`` for a point difference."""

    op: str
    args: tuple[str, ...]
    axis: str | None = None

    @classmethod
    def parse(cls, text: str) -> XSpec:
        """Raises ValueError with the reason for a malformed expression."""
        m = re.fullmatch(r"\s*(distance|diff)\s*\((.*)\)\s*", text)
        if not m:
            if not text.strip():
                raise ValueError("x= is empty")
            return cls("column", (text.strip(),))
        op, args = m.group(1), tuple(a.strip() for a in m.group(2).split(","))
        if any(not a for a in args):
            raise ValueError(f"x={text}: an empty argument")
        if op == "distance":
            if len(args) != 2:
                raise ValueError(f"x={text}: distance(A,B) takes two points (markers or rigid bodies)")
            return cls(op, args)
        if len(args) == 3:
            if args[2] not in AXES:
                raise ValueError(f"x={text}: the axis of diff(A,B,AXIS) is X, Y or Z, not {args[2]!r}")
            return cls(op, args[:2], args[2])
        if len(args) != 2:
            raise ValueError(f"x={text}: diff(A,B) takes two columns, diff(A,B,AXIS) two points and an axis")
        return cls(op, args)

    @property
    def columns(self) -> list[str]:
        """The columns named directly (not the points of distance and diff along an axis)."""
        return list(self.args) if self.op == "column" or self.axis is None and self.op == "diff" else []

    def evaluate(self, table: Table) -> np.ndarray:
        """The displacement in the file's length unit (NaN where a cell is empty)."""
        if self.op == "column":
            return table.values(self._column(table, self.args[0]))
        if self.op == "diff" and self.axis is None:
            a, b = (table.values(self._column(table, r)) for r in self.args)
            return b - a
        a, b = (np.column_stack([table.values(i) for i in self._point(table, r)]) for r in self.args)
        if self.op == "diff":
            k = AXES.index(self.axis)
            return b[:, k] - a[:, k]
        return np.sqrt(np.sum((b - a) ** 2, axis=1))

    def _column(self, table: Table, ref: str) -> int:
        i = table.resolve(ref, "x")
        if table.kind(i) == "Rotation":
            raise MeasurementSettingError(
                f"{table.path}: x= names {table.address(i)}, a rotation component (Motive's rotation comes "
                "before the position): name a Position column, e.g. robot/Position/X"
            )
        return i

    def _point(self, table: Table, ref: str) -> list[int]:
        if _is_ref_number(ref):
            n = _ref_number(ref)
            return [table.resolve(f"#{n + 1 + k}", "x") for k in range(3)]
        if not any(c.path for c in table.columns):
            raise MeasurementSettingError(
                f"{table.path}: x={self.op}(...) takes points by their Motive names (the header rows with "
                "Position X/Y/Z), which this export lacks: give the first of each point's X,Y,Z columns as #N"
            )
        return [table.resolve(f"{ref}/Position/{axis}", "x") for axis in AXES]


__all__ = ["MOTIVE_TIME", "UNITS_CM", "Column", "Table", "XSpec"]
