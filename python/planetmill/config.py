"""Settings of one simulation: the paper's mill by default, loadable from TOML.

Field names are the Rust core's (``src/config.rs``); the core validates every value, so this
module only carries the settings and resolves ``dt = None`` to the recommended step.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import _core
from .exceptions import ConfigError, read_input

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass(frozen=True)
class MillConfig:
    """One simulation's settings, SI units. Defaults: the seed paper's Fritsch Pulverisette 6
    with 15 agate balls (Table 1), L_d = 0.4 and V_dn = V_ds = 0.6 (Table 2 at 400 r/min).

    ``dt = None`` picks the recommended step, ``_core.recommended_dt``: 0.3 of the stability
    limit of the stiffest contact mode, at most 2.5e-7 s (see docs/model.md).
    """

    # The bowl and its motion (paper §2.1-2.2, SPEC §1-2).
    bowl_radius: float = 0.03725
    bowl_height: float = 0.0867
    disc_radius: float = 0.0625
    speed_ratio: float = 1.82
    kinematics: str = "paper"
    speed_rpm: float = 400.0
    ramp_seconds: float = 0.0
    # The balls (Table 1).
    n_balls: int = 15
    ball_radius: float = 0.01
    ball_density: float = 2650.0
    # Contact law, per-entity values (Eq. 5; combined in series at each contact).
    ball_kn: float = 2.8e9
    ball_ks: float = 2.8e9
    wall_kn: float = 2.8e9
    wall_ks: float = 2.8e9
    ball_friction: float = 0.3
    wall_friction: float = 0.3
    # Damping (paper §2.2.4, SPEC §5).
    local_damping: float = 0.4
    viscous_normal: float = 0.6
    viscous_shear: float = 0.6
    dashpot_mode: int = 0
    gravity: float = 9.81
    # Time stepping.
    dt: float | None = None
    settle_seconds: float = 0.3
    seed: int = 1
    neighbor_skin: float = 1e-3
    max_overlap_fraction: float = 0.5
    # Candidate missing effects (all off by default; SPEC §8).
    liner_friction: float | None = None
    liner_viscous: float | None = None
    rolling_friction: float = 0.0
    air_drag_cd: float = 0.0
    air_density: float = 1.204
    charge_damping: float = 0.0
    # Anything the core does not know is refused; `extra` is never sent to it.
    extra: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def with_(self, **changes: Any) -> MillConfig:
        """A copy with some settings changed; unknown names raise ConfigError."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ConfigError(f"invalid config: unknown setting {unknown[0]!r}; allowed: {', '.join(sorted(names))}")
        return dataclasses.replace(self, **changes)

    def core_dict(self) -> dict[str, Any]:
        """The settings as the core takes them, with ``dt`` resolved."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "extra"}
        if d["dt"] is None:
            d.pop("dt")
            d["dt"] = _core.recommended_dt(d)
        return d

    def resolved(self) -> MillConfig:
        """This config with ``dt`` filled in and every value checked by the core."""
        checked = _core.validate_config(self.core_dict())
        return dataclasses.replace(self, **{k: checked[k] for k in checked})

    def to_toml(self) -> str:
        """The settings as TOML (unset optional values are left out)."""
        lines = []
        for f in dataclasses.fields(self):
            if f.name == "extra":
                continue
            v = getattr(self, f.name)
            if v is None:
                continue
            lines.append(f"{f.name} = {_toml_value(v)}")
        return "\n".join(lines) + "\n"

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> MillConfig:
        """Settings from a flat dict; unknown keys raise ConfigError naming ``source``."""
        names = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(
                f"invalid config ({source}): unknown setting {unknown[0]!r}; allowed: {', '.join(sorted(names))}"
            )
        cfg = cls(**data)
        # Let the core name the first bad value now rather than at the first run.
        try:
            cfg.resolved()
        except ConfigError as e:
            raise ConfigError(f"{e} ({source})") from None
        return cfg

    @classmethod
    def from_toml(cls, path: str | Path) -> MillConfig:
        """Settings from a TOML file of flat ``name = value`` lines (a ``[mill]`` table is also
        accepted); a ``[run]`` table, if any, is ignored here (see ``run_settings``)."""
        data = _read_toml(path)
        data.pop("run", None)
        if "mill" in data and isinstance(data["mill"], dict):
            table = data.pop("mill")
            data = {**data, **table}
        return cls.from_dict(data, source=str(path))


RUN_KEYS = {"seconds", "sample_interval"}


def run_settings(path: str | Path) -> dict[str, float]:
    """The ``[run]`` table of a config file (``seconds``, ``sample_interval``), if present."""
    data = _read_toml(path)
    run = data.get("run", {})
    if not isinstance(run, dict):
        raise ConfigError(f"invalid config ({path}): 'run' must be a table")
    unknown = sorted(set(run) - RUN_KEYS)
    if unknown:
        raise ConfigError(f"invalid config ({path}): unknown [run] setting {unknown[0]!r}; allowed: seconds, sample_interval")
    out = {}
    for k, v in run.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0:
            raise ConfigError(f"invalid config ({path}): [run] {k} = {v!r}: a number >= 0")
        out[k] = float(v)
    return out


def _read_toml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    text = read_input(p, "config file", ConfigError)
    try:
        return tomllib.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise ConfigError(f"config file {p} is not valid TOML: {e}") from None


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)
