"""What the impacts do: collision frequency, impact and dissipated energy per collision, the
spectrum of impact energies, specific power and the split of contact dissipation between
ball-ball and ball-wall contacts.

The kernel turns every contact, when it ends, into an event (``src/impacts.rs``): kind, start
time [s], duration [s], normal approach speed at first touch v_n [m/s], impact energy
0.5 m_c v_n^2 [J] (m_c = m/2 ball-ball, m ball-wall), peak normal force [N] and the energy the
contact dissipated [J] (viscous normal + shear dashpots, friction and rolling resistance; local
damping is not a contact sink). It keeps streaming statistics (``Mill.impacts()``) and, with
``keep_impact_log``, the full event arrays (``Mill.impact_log()``). Only contacts that began
after milling started are events. See docs/impacts.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from . import _core
from .config import MillConfig
from .exceptions import PlanetmillError

#: The two contact kinds, in the kernel's order (``kind`` 0 and 1 of the log).
KINDS = ("ball_ball", "ball_wall")
#: Ledger terms that contacts dissipate (their sum is what the events account for).
CONTACT_SINKS = ("friction", "viscous_normal", "viscous_shear", "rolling")
#: Columns of a contact history row (``Mill.state()['pair_history']``, ``['wall_history']``);
#: ``shear_compliance`` is 1/k_t [m/N] at which the shear force was stored (Hertz–Mindlin; 0 for
#: the linear law). States saved before it existed have the first 8 columns only.
HISTORY_COLUMNS = (
    "shear_x", "shear_y", "shear_z", "active", "t_start", "approach_speed", "peak_force", "dissipated", "shear_compliance",
)


def ball_mass(config: MillConfig) -> float:
    """Mass of one ball [kg], the kernel's (``_core.ball_mass``)."""
    return _core.ball_mass(config)


def charge_mass(config: MillConfig) -> float:
    """Mass of all balls [kg]."""
    return config.n_balls * ball_mass(config)


def hist_edges(impacts: Mapping[str, Any], which: str = "energy") -> np.ndarray:
    """Bin edges of the kernel's log histograms: ``which`` is ``"energy"`` [J] or ``"speed"``
    [m/s]. The first and last bins also hold the under- and overflow."""
    if which not in ("energy", "speed"):
        raise ValueError(f"invalid histogram {which!r}: 'energy' or 'speed'")
    lowest = float(impacts[f"{which}_hist_min"])
    per_decade = int(impacts.get("bins_per_decade", 10))
    bins = len(impacts[KINDS[0]][f"{which}_hist"])
    return lowest * 10.0 ** (np.arange(bins + 1) / per_decade)


def _kind_figures(k: Mapping[str, Any], seconds: float) -> dict[str, float]:
    n = int(k["count"])
    mean = (lambda s: float(k[s]) / n) if n else (lambda s: float("nan"))
    return {
        "count": n,
        "frequency_hz": n / seconds if seconds > 0 else float("nan"),
        "mean_impact_energy_j": mean("impact_energy_sum"),
        "mean_dissipated_j": mean("dissipated_sum"),
        "mean_approach_speed_m_s": mean("approach_speed_sum"),
        "mean_duration_s": mean("duration_sum"),
        "impact_energy_sum_j": float(k["impact_energy_sum"]),
        "dissipated_sum_j": float(k["dissipated_sum"]),
        "dissipated_power_w": float(k["dissipated_sum"]) / seconds if seconds > 0 else float("nan"),
    }


def impact_summary(
    impacts: Mapping[str, Any], seconds: float, config: MillConfig, power_w: float | None = None
) -> dict[str, Any]:
    """The impact figures of a run from the kernel's streaming statistics.

    ``seconds`` is the milled time [s]; ``power_w`` the mill's power [W] (wall work / time), for
    the specific power. Returns per kind (``ball_ball``, ``ball_wall``) the count, frequency
    [1/s], mean impact energy, dissipated energy [J], approach speed [m/s] and duration [s], and
    over both kinds: ``collision_frequency_hz``, ``collision_frequency_per_ball_hz``,
    ``mean_impact_energy_j``, ``mean_dissipated_j``, ``contact_dissipated_w``,
    ``specific_power_w_per_kg`` (power / ball mass), ``specific_contact_power_w_per_kg``
    (contact dissipation / ball mass), ``dissipation_share_ball_ball`` and ``_ball_wall``.
    """
    if not seconds > 0:
        raise ValueError(f"invalid milled time {seconds!r}: a number > 0")
    out: dict[str, Any] = {kind: _kind_figures(impacts[kind], seconds) for kind in KINDS}
    count = sum(out[k]["count"] for k in KINDS)
    energy = sum(out[k]["impact_energy_sum_j"] for k in KINDS)
    dissipated = sum(out[k]["dissipated_sum_j"] for k in KINDS)
    mass = charge_mass(config)
    out.update(
        {
            "seconds": seconds,
            "count": count,
            "collision_frequency_hz": count / seconds,
            "collision_frequency_per_ball_hz": count / seconds / config.n_balls,
            "mean_impact_energy_j": energy / count if count else float("nan"),
            "mean_dissipated_j": dissipated / count if count else float("nan"),
            "contact_dissipated_w": dissipated / seconds,
            "charge_mass_kg": mass,
            "specific_power_w_per_kg": power_w / mass if power_w is not None else float("nan"),
            "specific_contact_power_w_per_kg": dissipated / seconds / mass,
        }
    )
    for kind in KINDS:
        share = out[kind]["dissipated_sum_j"] / dissipated if dissipated > 0 else float("nan")
        out[f"dissipation_share_{kind}"] = share
    return out


def summary_of(result: Any) -> dict[str, Any]:
    """``impact_summary`` of a ``SimulationResult``."""
    if not result.impacts:
        raise PlanetmillError("the result carries no impact statistics")
    return impact_summary(result.impacts, result.summary["seconds"], result.config, result.summary["power_w"])


def log_histogram(
    log: Mapping[str, np.ndarray], column: str, kind: str | None = None, lowest: float = 1e-9, bins: int = 60
) -> tuple[np.ndarray, np.ndarray]:
    """Counts of one column of the event log (``impact_energy``, ``dissipated`` [J], ...) in
    log bins of 10 per decade from ``lowest``, like the kernel's (values below the first edge
    count in the first bin, above the last in the last). ``kind``: ``ball_ball``,
    ``ball_wall`` or None for both. Returns (edges, counts)."""
    if column not in log:
        raise ValueError(f"invalid log column {column!r}: one of {', '.join(sorted(log))}")
    values = np.asarray(log[column], dtype=float)
    if kind is not None:
        if kind not in KINDS:
            raise ValueError(f"invalid contact kind {kind!r}: one of {', '.join(KINDS)}")
        values = values[np.asarray(log["kind"]) == KINDS.index(kind)]
    edges = lowest * 10.0 ** (np.arange(bins + 1) / 10.0)
    with np.errstate(divide="ignore"):
        index = np.floor(10.0 * np.log10(np.maximum(values, 0.0) / lowest))
    index = np.clip(np.nan_to_num(index, nan=0.0, neginf=0.0), 0, bins - 1).astype(int)
    return edges, np.bincount(index, minlength=bins)


def open_contacts(state: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """Contacts still open in a ``Mill.state()``: per kind the number open, the number that
    began before milling (``t_start < 0``, never events), and the energy they have dissipated
    so far [J] (split the same way)."""
    out = {}
    for kind, key in zip(KINDS, ("pair_history", "wall_history")):
        h = np.asarray(state[key], dtype=float)
        h = h.reshape(-1, h.shape[-1] if h.ndim == 2 else len(HISTORY_COLUMNS))
        active = h[:, 3] != 0.0
        early = active & (h[:, 4] < 0.0)
        late = active & ~early
        out[kind] = {
            "open": int(active.sum()),
            "open_from_settle": int(early.sum()),
            "dissipated_j": float(h[late, 7].sum()),
            "dissipated_from_settle_j": float(h[early, 7].sum()),
        }
    return out


def contact_balance(ledger: Mapping[str, float], impacts: Mapping[str, Any], state: Mapping[str, Any]) -> dict[str, float]:
    """Compare the kernel's contact dissipation (friction + dashpots + rolling in the ledger)
    with what the events and the contacts still open account for [J].

    ``accounted = events + open contacts begun during milling``; it equals the ledger exactly
    when no contact from before milling took part (e.g. ``settle_seconds = 0`` with the balls
    apart, or a restored state with ``reset_ledger``). Contacts carried over from the settle
    phase are not events; what they dissipated while milling is in ``unaccounted_j``."""
    ledger_sum = float(sum(ledger[k] for k in CONTACT_SINKS))
    events = float(sum(impacts[k]["dissipated_sum"] for k in KINDS))
    still_open = open_contacts(state)
    open_sum = sum(v["dissipated_j"] for v in still_open.values())
    accounted = events + open_sum
    return {
        "ledger_j": ledger_sum,
        "events_j": events,
        "open_j": open_sum,
        "accounted_j": accounted,
        "unaccounted_j": ledger_sum - accounted,
        "relative_gap": (ledger_sum - accounted) / ledger_sum if ledger_sum else float("nan"),
    }


def restitution_from_damping(beta: float) -> float:
    """Normal restitution of a binary contact with a full linear dashpot (dp_mode 0) of
    critical-damping ratio ``beta`` < 1: e = exp(-pi beta / sqrt(1 - beta^2))."""
    if not 0.0 <= beta < 1.0:
        raise ValueError(f"invalid damping ratio {beta!r}: 0 <= beta < 1")
    return math.exp(-math.pi * beta / math.sqrt(1.0 - beta * beta))


def damping_from_restitution(e: float) -> float:
    """The inverse of ``restitution_from_damping``: beta = -ln e / sqrt(pi^2 + ln^2 e), for
    0 < e <= 1."""
    if not 0.0 < e <= 1.0:
        raise ValueError(f"invalid restitution {e!r}: 0 < e <= 1")
    ln = math.log(e)
    return -ln / math.sqrt(math.pi**2 + ln * ln)


def with_restitution(cfg: MillConfig, e: float) -> MillConfig:
    """``cfg`` with the restitution of every impact set to ``e`` (0 < e <= 1): under the linear
    law as the dashpots' V_dn = V_ds = beta(e) (the binary restitution of a full dashpot, dashpot
    mode 0), under Hertz–Mindlin as every material pair's own restitution."""
    if cfg.contact_law == "hertz_mindlin":
        return cfg.with_(ball_restitution=e, wall_restitution=e, lid_restitution=e)
    beta = damping_from_restitution(e)
    return cfg.with_(viscous_normal=beta, viscous_shear=beta)


def format_impacts(s: Mapping[str, Any]) -> str:
    """A readable table of ``impact_summary``."""
    rows = [
        ("collisions per second (all balls)", s["collision_frequency_hz"], "1/s"),
        ("  per ball", s["collision_frequency_per_ball_hz"], "1/s"),
        ("  ball-ball", s["ball_ball"]["frequency_hz"], "1/s"),
        ("  ball-wall", s["ball_wall"]["frequency_hz"], "1/s"),
        ("mean impact energy", s["mean_impact_energy_j"], "J"),
        ("  ball-ball", s["ball_ball"]["mean_impact_energy_j"], "J"),
        ("  ball-wall", s["ball_wall"]["mean_impact_energy_j"], "J"),
        ("mean dissipated per collision", s["mean_dissipated_j"], "J"),
        ("contact dissipation", s["contact_dissipated_w"], "W"),
        ("specific power (power / ball mass)", s["specific_power_w_per_kg"], "W/kg"),
        ("share of dissipation, ball-ball", s["dissipation_share_ball_ball"], ""),
        ("share of dissipation, ball-wall", s["dissipation_share_ball_wall"], ""),
    ]
    out = []
    for label, value, unit in rows:
        text = "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.4g}"
        out.append(f"  {label:<38} {text:>12} {unit}")
    return "\n".join(out)


def plot_spectrum(impacts: Mapping[str, Any], path: str, title: str = "") -> None:
    """Impact energy spectrum (counts per log bin, both kinds) as a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = hist_edges(impacts, "energy")
    centres = np.sqrt(edges[:-1] * edges[1:])
    fig, ax = plt.subplots(figsize=(6, 4))
    for kind, label in zip(KINDS, ("ball-ball", "ball-wall")):
        ax.step(centres, impacts[kind]["energy_hist"], where="mid", label=label)
    ax.set_xscale("log")
    ax.set_xlabel("impact energy 0.5 m_c v_n^2 [J]")
    ax.set_ylabel("contacts per bin (10 per decade)")
    ax.set_title(title or "impact energy spectrum")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


__all__ = [
    "KINDS",
    "ball_mass",
    "charge_mass",
    "contact_balance",
    "damping_from_restitution",
    "format_impacts",
    "hist_edges",
    "impact_summary",
    "log_histogram",
    "open_contacts",
    "plot_spectrum",
    "restitution_from_damping",
    "summary_of",
]
