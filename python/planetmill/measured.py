"""Measured data for the loop: a CSV with a row per condition.

Columns: ``speed_rpm`` and ``power_w`` (required); ``power_sd_w``, ``kinetic_per_ball_j``,
``friction_power_w``, ``kinetic_rel_per_ball_j`` (optional). Lines starting with ``#`` are
comments. Every problem is reported as a DataError naming the file, the line (counted in the
file, comments and blank lines included, from 1) and the column.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .exceptions import DataError

REQUIRED = ("speed_rpm", "power_w")
OPTIONAL = ("power_sd_w", "kinetic_per_ball_j", "friction_power_w", "kinetic_rel_per_ball_j")
#: Observables the loop can compare with the model, by column name.
OBSERVABLES = ("power_w", "kinetic_per_ball_j", "friction_power_w", "kinetic_rel_per_ball_j")
UNITS = {
    "speed_rpm": "r/min",
    "power_w": "W",
    "power_sd_w": "W",
    "kinetic_per_ball_j": "J",
    "friction_power_w": "W",
    "kinetic_rel_per_ball_j": "J",
}
# Headers that carry a quantity we know in another unit: refuse rather than misread them.
OTHER_UNITS = {
    "power_kw": "power_w (W)",
    "power_mw": "power_w (W)",
    "power": "power_w (W)",
    "speed": "speed_rpm (r/min)",
    "speed_rps": "speed_rpm (r/min)",
    "speed_rad_s": "speed_rpm (r/min)",
    "speed_hz": "speed_rpm (r/min)",
    "kinetic_per_ball_mj": "kinetic_per_ball_j (J)",
}


@dataclass(frozen=True)
class Measured:
    """Measured data: ``speeds`` [r/min] and a column array per present observable, in the
    file's row order; ``power_sd`` [W] or None."""

    source: str
    speeds: np.ndarray
    columns: dict[str, np.ndarray]
    power_sd: np.ndarray | None

    @property
    def observables(self) -> list[str]:
        """The observables present, power first."""
        return [c for c in OBSERVABLES if c in self.columns]

    def without(self, index: int) -> Measured:
        """The same data without row ``index`` (leave-one-out)."""
        keep = np.arange(len(self.speeds)) != index
        return Measured(
            source=self.source,
            speeds=self.speeds[keep],
            columns={k: v[keep] for k, v in self.columns.items()},
            power_sd=None if self.power_sd is None else self.power_sd[keep],
        )

    def to_csv(self) -> str:
        """The data as CSV text, in the format ``load_measured`` reads."""
        names = ["speed_rpm", *self.observables] + (["power_sd_w"] if self.power_sd is not None else [])
        lines = [",".join(names)]
        for i, s in enumerate(self.speeds):
            row = [repr(float(s))] + [repr(float(self.columns[c][i])) for c in self.observables]
            if self.power_sd is not None:
                row.append(repr(float(self.power_sd[i])))
            lines.append(",".join(row))
        return "\n".join(lines) + "\n"


def paper_power_csv() -> str:
    """The seed paper's measured power (Guzman et al. 2015, Table 2 'Test'), shipped with the
    package."""
    return resources.files("planetmill").joinpath("data/guzman2015_power.csv").read_text()


def load_measured(path: str | Path | None = None) -> Measured:
    """Read a measured-data CSV (default: the paper's power data)."""
    if path is None:
        return parse_measured(paper_power_csv(), "guzman2015_power.csv (shipped)")
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(f"measured data file not found: {p}") from None
    except UnicodeDecodeError:
        raise DataError(f"{p}: not a text CSV file (it is not UTF-8)") from None
    except OSError as e:
        raise DataError(f"{p}: cannot be read: {e.strerror}") from None
    return parse_measured(text, str(p))


def parse_measured(text: str, source: str) -> Measured:
    """Parse measured-data CSV text; ``source`` names it in error messages."""
    lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1) if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise DataError(f"{source}: empty: expected a header with {', '.join(REQUIRED)} and at least two rows")
    reader = csv.reader(io.StringIO("\n".join(line for _, line in lines)))
    rows = list(reader)
    header = [h.strip() for h in rows[0]]
    for h in header:
        if h in OTHER_UNITS:
            raise DataError(f"{source}: column {h!r} is in another unit: give {OTHER_UNITS[h]}")
    allowed = set(REQUIRED) | set(OPTIONAL)
    unknown = [h for h in header if h not in allowed]
    if unknown:
        raise DataError(f"{source}: unknown column {unknown[0]!r}; allowed: {', '.join(REQUIRED + OPTIONAL)}")
    dupes = {h for h in header if header.count(h) > 1}
    if dupes:
        raise DataError(f"{source}: column {min(dupes)!r} appears twice")
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise DataError(f"{source}: missing column {missing[0]!r} (required: {', '.join(REQUIRED)})")
    values: dict[str, list[float]] = {h: [] for h in header}
    line_of: list[int] = []  # the file line of each data row
    for (line_no, _), row in zip(lines[1:], rows[1:]):
        if len(row) != len(header):
            raise DataError(f"{source}, line {line_no}: {len(row)} fields, the header has {len(header)}")
        for h, cell in zip(header, row):
            try:
                v = float(cell)
            except ValueError:
                raise DataError(f"{source}, line {line_no}, column {h}: {cell.strip()!r} is not a number") from None
            if not math.isfinite(v):
                raise DataError(f"{source}, line {line_no}, column {h}: {cell.strip()!r} must be finite")
            if h == "speed_rpm" and v <= 0:
                raise DataError(f"{source}, line {line_no}, column speed_rpm: {v:g} must be > 0 r/min")
            if h == "power_sd_w" and v <= 0:
                raise DataError(f"{source}, line {line_no}, column power_sd_w: {v:g} must be > 0 W")
            if h != "speed_rpm" and v < 0:
                raise DataError(f"{source}, line {line_no}, column {h}: {v:g} must be >= 0 {UNITS[h]}")
            values[h].append(v)
        if "friction_power_w" in header and values["friction_power_w"][-1] > values["power_w"][-1]:
            raise DataError(
                f"{source}, line {line_no}, column friction_power_w: {values['friction_power_w'][-1]:g} W exceeds "
                f"power_w {values['power_w'][-1]:g} W: friction is a part of the input power"
            )
        line_of.append(line_no)
    speeds = np.array(values["speed_rpm"])
    if len(speeds) < 2:
        raise DataError(f"{source}: {len(speeds)} data row(s); the loop needs at least two speeds")
    seen: dict[float, int] = {}
    for i, s in enumerate(speeds):
        if s in seen:
            raise DataError(
                f"{source}, lines {line_of[seen[s]]} and {line_of[i]}: speed {s:g} r/min appears twice; give one row per speed"
            )
        seen[s] = i
    columns = {c: np.array(values[c]) for c in OBSERVABLES if c in values}
    sd = np.array(values["power_sd_w"]) if "power_sd_w" in values else None
    return Measured(source=source, speeds=speeds, columns=columns, power_sd=sd)
