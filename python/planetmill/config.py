"""Settings of one simulation: the paper's mill by default, loadable from TOML.

Names, defaults, units and ranges are the Rust core's (the settings table in ``src/config.rs``,
``config_schema()``); the core validates every value and resolves ``dt = None`` to the
recommended step, so this module only carries the settings and reads files.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import _core
from .exceptions import ConfigError, RunSettingError, read_input

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


#: The core's defaults (``_core.default_config()``): the one place they are written is the
#: settings table in src/config.rs.
_DEFAULTS: dict[str, Any] = _core.default_config()
#: The largest recommended time step [s] (the energy-residual study in docs/validation.md).
ACCURATE_DT: float = _core.ACCURATE_DT


def default(name: str) -> Any:
    """The core's default of one setting (None: unset; for ``dt`` the recommended step)."""
    return _DEFAULTS[name]


def config_schema() -> list[dict[str, Any]]:
    """Every setting of the model, in order: dicts with ``name``, ``type``, ``default`` (None:
    unset; for ``dt`` the recommended step), ``unit`` (SI, '' for dimensionless), ``range`` (the
    allowed values in words) and ``doc`` (one line), from the core (``_core.config_schema``).

    A config file holds these names at its top level or in a ``[mill]`` table (the same names
    either way); its ``[run]`` table holds ``seconds`` and ``sample_interval`` [s] (``RUN_KEYS``).
    """
    return [dict(entry) for entry in _core.config_schema()]


@dataclass(frozen=True)
class MillConfig:
    """One simulation's settings, SI units. Defaults: the seed paper's Fritsch Pulverisette 6
    with 15 agate balls (Table 1), L_d = 0.4 and V_dn = V_ds = 0.6 (Table 2 at 400 r/min).

    Names, defaults, units and ranges are the core's (``config_schema()``); the fields are
    written out here only so that type checkers see them, and are checked against the core's
    list on import. ``dt = None`` runs the recommended step (``_core.recommended_dt``): 0.3 of
    the stability limit of the stiffest contact mode, at most 2.5e-7 s (see docs/model.md).
    """

    # The bowl and its motion (paper §2.1-2.2, SPEC §1-2).
    bowl_radius: float = _DEFAULTS["bowl_radius"]
    bowl_height: float = _DEFAULTS["bowl_height"]
    disc_radius: float = _DEFAULTS["disc_radius"]
    speed_ratio: float = _DEFAULTS["speed_ratio"]
    kinematics: str = _DEFAULTS["kinematics"]
    speed_rpm: float = _DEFAULTS["speed_rpm"]
    ramp_seconds: float = _DEFAULTS["ramp_seconds"]
    # The balls (Table 1).
    n_balls: int = _DEFAULTS["n_balls"]
    ball_radius: float = _DEFAULTS["ball_radius"]
    ball_density: float = _DEFAULTS["ball_density"]
    # Contact law, per-entity values (Eq. 5; combined in series at each contact).
    ball_kn: float = _DEFAULTS["ball_kn"]
    ball_ks: float = _DEFAULTS["ball_ks"]
    wall_kn: float = _DEFAULTS["wall_kn"]
    wall_ks: float = _DEFAULTS["wall_ks"]
    ball_friction: float = _DEFAULTS["ball_friction"]
    wall_friction: float = _DEFAULTS["wall_friction"]
    # Damping (paper §2.2.4, SPEC §5).
    local_damping: float = _DEFAULTS["local_damping"]
    viscous_normal: float = _DEFAULTS["viscous_normal"]
    viscous_shear: float = _DEFAULTS["viscous_shear"]
    dashpot_mode: int = _DEFAULTS["dashpot_mode"]
    # LIGGGHTS' variants of the contact law (docs/peer.md); the defaults are PFC's, the paper's.
    coulomb_normal: str = _DEFAULTS["coulomb_normal"]
    shear_history: str = _DEFAULTS["shear_history"]
    tangential_spring: str = _DEFAULTS["tangential_spring"]
    # The contact law; Hertz-Mindlin reads the materials below (docs/model.md).
    contact_law: str = _DEFAULTS["contact_law"]
    ball_young: float = _DEFAULTS["ball_young"]
    ball_poisson: float = _DEFAULTS["ball_poisson"]
    ball_restitution: float = _DEFAULTS["ball_restitution"]
    wall_young: float = _DEFAULTS["wall_young"]
    wall_poisson: float = _DEFAULTS["wall_poisson"]
    wall_restitution: float = _DEFAULTS["wall_restitution"]
    lid_young: float = _DEFAULTS["lid_young"]
    lid_poisson: float = _DEFAULTS["lid_poisson"]
    lid_restitution: float = _DEFAULTS["lid_restitution"]
    hertz_damping: str = _DEFAULTS["hertz_damping"]
    hertz_impact_speed: float = _DEFAULTS["hertz_impact_speed"]
    gravity: float = _DEFAULTS["gravity"]
    # Time stepping.
    dt: float | None = _DEFAULTS["dt"]
    settle_seconds: float = _DEFAULTS["settle_seconds"]
    settle_rest_speed: float = _DEFAULTS["settle_rest_speed"]
    settle_rest_seconds: float = _DEFAULTS["settle_rest_seconds"]
    seed: int = _DEFAULTS["seed"]
    neighbor_skin: float = _DEFAULTS["neighbor_skin"]
    max_overlap_fraction: float = _DEFAULTS["max_overlap_fraction"]
    # Candidate missing effects (all off by default; SPEC §8).
    liner_friction: float | None = _DEFAULTS["liner_friction"]
    liner_viscous: float | None = _DEFAULTS["liner_viscous"]
    rolling_friction: float = _DEFAULTS["rolling_friction"]
    air_drag_cd: float = _DEFAULTS["air_drag_cd"]
    air_density: float = _DEFAULTS["air_density"]
    charge_damping: float = _DEFAULTS["charge_damping"]
    # Anything the core does not know is refused; `extra` is never sent to it.
    extra: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        # Refuse a bad value where it is written (``MillConfig(ball_radius=20)``), not at the
        # first run; a copy (``with_``, ``dataclasses.replace``) is checked the same way.
        _check(self.core_dict())

    def with_(self, **changes: Any) -> MillConfig:
        """A copy with some settings changed; unknown names raise ConfigError."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ConfigError(f"invalid config: {_unknown(unknown[0], names - {'extra'})}")
        return dataclasses.replace(self, **changes)

    def core_dict(self) -> dict[str, Any]:
        """The settings as the core takes them (``dt = None``: the core runs the recommended step)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "extra"}

    def resolved(self) -> MillConfig:
        """This config as it runs, ``dt`` filled in, every value checked by the core (the one
        validation on the Python side; a resolved config is returned as it is)."""
        if getattr(self, "_checked", False):
            return self
        checked = _core.validate_config(self.core_dict())
        out = dataclasses.replace(self, **{k: checked[k] for k in checked})
        # Not a field: a copy with changes (``with_``, ``dataclasses.replace``) is checked anew.
        object.__setattr__(out, "_checked", True)
        return out

    @property
    def step_s(self) -> float:
        """The time step this config runs [s]: ``dt``, or the core's recommended step if unset."""
        return self.dt if self.dt is not None else self.resolved().dt  # type: ignore[return-value]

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
            raise ConfigError(f"invalid config ({source}): {_unknown(unknown[0], names)}")
        # The core names the first bad value now rather than at the first run.
        try:
            return cls(**data)
        except ConfigError as e:
            raise ConfigError(f"{e} ({source})") from None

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


def _unknown(name: str, names: set[str]) -> str:
    """The words for an unknown setting: the nearest names if it looks like a typo of one."""
    near = difflib.get_close_matches(name, sorted(names), n=2, cutoff=0.7)
    if near:
        return f"unknown setting {name!r}: did you mean {' or '.join(near)}?"
    return f"unknown setting {name!r}; allowed: {', '.join(sorted(names))}"


#: The SI unit of each setting (``config_schema``).
_UNITS: dict[str, str] = {entry["name"]: entry["unit"] for entry in _core.config_schema()}
_REFUSED = re.compile(r"^invalid config: (\w+) = ")


def _check(settings: dict[str, Any]) -> None:
    """ConfigError naming the first bad setting (the core's check), with a hint that settings
    are SI when a refused length is a metre or more (``ball_radius = 20`` meant in mm)."""
    try:
        _core.validate_config(settings)
    except ConfigError as e:
        m = _REFUSED.match(str(e))
        name = m.group(1) if m else ""
        value = settings.get(name)
        if _UNITS.get(name) == "m" and isinstance(value, numbers.Real) and not isinstance(value, bool) and float(value) >= 1:
            raise ConfigError(f"{e}; settings are SI units: {name} is in m ({value:g} mm would be {float(value) * 1e-3:g})") from None
        raise


_CORE_NAMES = [entry["name"] for entry in _core.config_schema()]
if [f.name for f in dataclasses.fields(MillConfig) if f.name != "extra"] != _CORE_NAMES:  # pragma: no cover
    raise ImportError("planetmill.MillConfig's fields differ from the core's settings (src/config.rs): rebuild the core")

RUN_KEYS = {"seconds", "sample_interval"}


def check_run_time(value: Any, name: str = "seconds", where: str = "invalid option") -> float:
    """A run's milled time or sampling interval [s] as a float: a finite number > 0 (a run of
    no time has no power), else RunSettingError naming ``name``. The one check of both on the
    Python side; the core's own (``_core.check_duration``, >= 0) guards its API."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not (math.isfinite(float(value)) and float(value) > 0):
        raise RunSettingError(f"{where}: {name} = {value!r}: a finite number > 0")
    return float(value)


def run_settings(path: str | Path) -> dict[str, float]:
    """The ``[run]`` table of a config file (``seconds``, ``sample_interval``), if present."""
    data = _read_toml(path)
    run = data.get("run", {})
    if not isinstance(run, dict):
        raise ConfigError(f"invalid config ({path}): 'run' must be a table")
    unknown = sorted(set(run) - RUN_KEYS)
    if unknown:
        raise ConfigError(f"invalid config ({path}): unknown [run] setting {unknown[0]!r}; allowed: seconds, sample_interval")
    return {k: check_run_time(v, f"[run] {k}", f"invalid config ({path})") for k, v in run.items()}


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
