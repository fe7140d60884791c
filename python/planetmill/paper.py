"""The seed paper's data (Guzman, Chen, Potter, Khan 2015), shipped in ``planetmill/data/``.

* ``load_measured_power()``: measured power draw of the whole mill per disc speed (Fig. 6,
  Table 2 'Test') [W].
* ``load_power_by_duration()``: the power at 400 r/min after 3, 5 and 8 min, mean and SD [W]
  (the paper's only scale for the measurement error).
* ``load_model_table()``: the paper's PFC3D calibration (Table 2) and friction fractions (§3.2.3).
* ``read_csv(path, columns)``: the small CSV reader behind them, also for a user's own measured
  powers; a malformed file raises ``DataError`` naming the file, the row and the column.

Figures the paper gives in its text only are constants here (``KINETIC_RANGE_J``, ...).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from .exceptions import DataError

#: The paper's assumed share of the measured power lost in the drive train (§2.3).
MECHANICAL_LOSS = 0.10
#: Kinetic energy per ball the paper reports over 200-500 r/min [J] (§3.2.2, Fig. 11).
KINETIC_RANGE_J = (0.01, 0.07)
#: R^2 of the paper's power-law fit of kinetic energy per ball against speed (Fig. 11).
KINETIC_POWER_LAW_R2 = 0.98
#: R^2 of the paper's linear fit of measured power against speed (Fig. 6).
POWER_LINEAR_R2 = 0.99

PathLike = str | Path


@dataclass(frozen=True)
class MeasuredPower:
    """One measured power draw: disc speed [r/min], power [W], and its SD [W] when known."""

    speed_rpm: float
    power_w: float
    power_sd_w: float | None = None


@dataclass(frozen=True)
class PowerByDuration:
    """Measured power at one speed after a grinding duration [min]: mean and SD [W]."""

    speed_rpm: float
    duration_min: float
    power_w: float
    power_sd_w: float


@dataclass(frozen=True)
class ModelRow:
    """One row of the paper's Table 2 with its friction fraction (share of total power, 0-1)."""

    speed_rpm: float
    local_damping: float
    viscous_normal: float
    viscous_shear: float
    model_power_w: float
    test_power_w: float
    relative_error_pct: float
    friction_fraction: float

    @property
    def friction_power_w(self) -> float:
        """The friction power the paper's model implies [W]: fraction x model power."""
        return self.friction_fraction * self.model_power_w


def _number(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError("not finite")
    return value


def read_csv(
    path: PathLike, columns: Mapping[str, Callable[[str], float]], optional: tuple[str, ...] = ()
) -> list[dict[str, float | None]]:
    """Rows of a CSV file with a header line; lines starting with ``#`` are comments.

    ``columns`` maps each required column to its parser (``float`` by default semantics:
    finite numbers); ``optional`` columns may be absent or empty (then ``None``). Raises
    ``DataError`` naming the file, the 1-based line and the column of the first bad value.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(f"data file not found: {p}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"data file {p} cannot be read: {e}") from None
    lines = [(i + 1, line) for i, line in enumerate(text.splitlines()) if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise DataError(f"data file {p}: no header line")
    header_no, header_line = lines[0]
    header = [h.strip() for h in next(csv.reader([header_line]))]
    missing = [c for c in columns if c not in header]
    if missing:
        raise DataError(f"data file {p}, line {header_no}: missing column {missing[0]!r} (header: {', '.join(header)})")
    rows: list[dict[str, float | None]] = []
    for line_no, line in lines[1:]:
        cells = [c.strip() for c in next(csv.reader([line]))]
        if len(cells) != len(header):
            raise DataError(f"data file {p}, line {line_no}: {len(cells)} values, the header has {len(header)}")
        row: dict[str, float | None] = {}
        for name in list(columns) + [c for c in optional if c in header]:
            cell = cells[header.index(name)]
            if name in optional and cell == "":
                row[name] = None
                continue
            parse = columns.get(name, _number)
            try:
                row[name] = parse(cell)
            except ValueError:
                raise DataError(f"data file {p}, line {line_no}, column {name!r}: {cell!r} is not a finite number") from None
        for name in optional:
            row.setdefault(name, None)
        rows.append(row)
    if not rows:
        raise DataError(f"data file {p}: no data rows")
    return rows


def _shipped(name: str) -> Path:
    return Path(str(resources.files("planetmill") / "data" / name))


def _positive(path: PathLike, rows: list[dict[str, float | None]], names: tuple[str, ...]) -> None:
    for i, row in enumerate(rows):
        for name in names:
            v = row.get(name)
            if v is not None and not v > 0:
                raise DataError(f"data file {path}, data row {i + 1}, column {name!r}: {v} must be > 0")


def load_measured_power(path: PathLike | None = None) -> list[MeasuredPower]:
    """Measured power per speed, sorted by speed: the shipped ``guzman2015_power.csv`` or a
    user's CSV with columns ``speed_rpm``, ``power_w`` and optionally ``power_sd_w``.
    Speeds must be distinct and > 0, powers > 0."""
    p = Path(path) if path is not None else _shipped("guzman2015_power.csv")
    rows = read_csv(p, {"speed_rpm": _number, "power_w": _number}, optional=("power_sd_w",))
    _positive(p, rows, ("speed_rpm", "power_w"))
    speeds = [r["speed_rpm"] for r in rows]
    if len(set(speeds)) != len(speeds):
        dup = next(s for s in speeds if speeds.count(s) > 1)
        raise DataError(f"data file {p}, column 'speed_rpm': speed {dup:g} appears more than once")
    out = [MeasuredPower(float(r["speed_rpm"]), float(r["power_w"]), r["power_sd_w"]) for r in rows]  # type: ignore[arg-type]
    return sorted(out, key=lambda m: m.speed_rpm)


def load_power_by_duration(path: PathLike | None = None) -> list[PowerByDuration]:
    """The shipped measured power by grinding duration (400 r/min, 3/5/8 min)."""
    p = Path(path) if path is not None else _shipped("guzman2015_power_by_duration.csv")
    cols = {c: _number for c in ("speed_rpm", "duration_min", "power_w", "power_sd_w")}
    rows = read_csv(p, cols)
    _positive(p, rows, ("speed_rpm", "duration_min", "power_w"))
    return [PowerByDuration(**{k: float(v) for k, v in r.items() if v is not None}) for r in rows]


def load_model_table(path: PathLike | None = None) -> list[ModelRow]:
    """The paper's Table 2 (per-speed calibration) with friction fractions, sorted by speed."""
    p = Path(path) if path is not None else _shipped("guzman2015_model.csv")
    names = (
        "speed_rpm", "local_damping", "viscous_normal", "viscous_shear",
        "model_power_w", "test_power_w", "relative_error_pct", "friction_fraction",
    )
    rows = read_csv(p, {c: _number for c in names})
    _positive(p, rows, ("speed_rpm", "model_power_w", "test_power_w"))
    return sorted((ModelRow(**{k: float(v) for k, v in r.items() if v is not None}) for r in rows), key=lambda m: m.speed_rpm)


def measurement_sd_w(speed_rpm: float) -> float | None:
    """The paper's scale of the measurement error at a speed [W]: the largest SD of the
    by-duration tests when they were made at that speed, else None."""
    sds = [r.power_sd_w for r in load_power_by_duration() if r.speed_rpm == speed_rpm]
    return max(sds) if sds else None


__all__ = [
    "KINETIC_POWER_LAW_R2",
    "KINETIC_RANGE_J",
    "MECHANICAL_LOSS",
    "POWER_LINEAR_R2",
    "MeasuredPower",
    "ModelRow",
    "PowerByDuration",
    "load_measured_power",
    "load_model_table",
    "load_power_by_duration",
    "measurement_sd_w",
    "read_csv",
]
