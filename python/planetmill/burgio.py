"""The analytic baseline of Burgio, Iasonna, Magini, Martelli and Padella (1991) for a planetary
mill: one ball carried by the bowl wall, its detachment, its straight flight across the bowl,
the hit, how often it happens and the power that follows; with the filling-degree correction.

Symbols (docs/burgio.md): disc speed W (rad/s), absolute bowl spin w (rad/s; w = -ratio W in the
paper's reading, (1 - ratio) W disc-relative), disc radius R_p, radius of the ball centre's
path on the wall r = r_v - d_b/2, ball mass m.

* Detachment where the wall's normal push falls to zero: cos(phi_d) = -(w/W)^2 r / R_p, phi_d
  measured at the bowl centre from the disc radius through it. No solution when
  (w/W)^2 r / R_p > 1: the ball is then held on the wall all round (rolls with the wall).
* Speed at detachment (lab frame): v_b^2 = (W R_p)^2 + (w r)^2 (1 - 2 w / W).
* Flight: a straight line at v_b (gravity is along the bowl axis and does not enter the plane);
  the hit is where the line meets the moving wall again, found numerically here. At the hit the
  ball's velocity relative to the wall u gives the normal impact energy 0.5 m u_n^2 (what the
  DEM calls impact energy) and 0.5 m |u|^2, released when the ball ends up moving with the wall
  (Burgio's assumption of a completely inelastic hit).
* Frequency per ball: Burgio's f_b = K (W - w) / (2 pi), K ~ 1; here also 1 / cycle time of the
  computed flight plus the ride on the wall back to the detachment point.
* Filling: phi_b = 1 - n_v^eps, n_v = N_b / N_bv, N_bv the number of balls that fill the bowl
  close-packed (0.74 of the bowl volume); P = phi_b N_b f_b dE.

SI units throughout.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.optimize import brentq

from . import _core
from .config import MillConfig

#: Close-packed volume fraction used for the number of balls that fill the bowl.
CLOSE_PACKING = math.pi / (3.0 * math.sqrt(2.0))
#: Default exponent of the filling correction phi_b = 1 - n_v^eps (an assumption: docs/burgio.md).
DEFAULT_EPSILON = 1.0
#: Default Burgio frequency constant K.
DEFAULT_K = 1.0


def bowl_spin_factor(config: MillConfig) -> float:
    """Absolute bowl spin per unit disc speed, as the kernel reads the speed ratio (asked of it:
    ``_core.bowl_spin_factor``; a bad kinematics reading is a ConfigError)."""
    return _core.bowl_spin_factor(config)


@dataclass(frozen=True)
class BurgioResult:
    """One mill's figures from the Burgio model (SI units)."""

    speed_rpm: float
    disc_omega: float  # W [rad/s]
    bowl_omega: float  # w, absolute [rad/s]
    path_radius: float  # r = r_v - d_b/2 [m]
    ball_mass: float  # [kg]
    detaches: bool
    detach_cos: float  # cos(phi_d); |.| > 1 when the ball never detaches
    critical_ratio: float  # |w/W| above which no ball detaches: sqrt(R_p / r)
    v_detach: float  # v_b, lab speed at detachment [m/s]
    flight_time: float  # [s]
    flight_angle: float  # angle of the hit relative to the detachment point, bowl frame [rad]
    v_impact_normal: float  # normal speed relative to the wall at the hit [m/s]
    v_impact_tangential: float  # tangential speed relative to the wall at the hit [m/s]
    impact_energy_normal: float  # 0.5 m u_n^2 [J]
    impact_energy_relative: float  # 0.5 m |u|^2 [J], released by a completely inelastic hit
    energy_closed_form: float  # Burgio's closed form for dE_b without phi_b (see docs) [J]
    frequency_burgio: float  # K (W - w)/(2 pi) per ball [1/s]
    frequency_cycle: float  # 1 / (flight + ride back), per ball [1/s]
    n_balls: int
    balls_to_fill: float  # N_bv
    filling_degree: float  # n_v = N_b / N_bv
    hindrance: float  # phi_b = 1 - n_v^eps
    power_single_w: float  # N_b f_b dE with dE = impact_energy_relative, no hindrance [W]
    power_w: float  # phi_b N_b f_b dE [W]
    power_cycle_w: float  # phi_b N_b f_cycle dE [W]

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def detachment(disc_omega: float, bowl_omega: float, disc_radius: float, path_radius: float) -> tuple[bool, float]:
    """(whether the ball detaches, cos(phi_d) = -(w/W)^2 r / R_p)."""
    if disc_omega == 0.0:
        return False, float("nan")
    c = -((bowl_omega / disc_omega) ** 2) * path_radius / disc_radius if disc_radius > 0 else -math.inf
    return abs(c) <= 1.0, c


def detach_speed(disc_omega: float, bowl_omega: float, disc_radius: float, path_radius: float) -> float:
    """Burgio's v_b [m/s]: the lab speed of a ball carried by the wall at the detachment point."""
    v2 = (disc_omega * disc_radius) ** 2 + (bowl_omega * path_radius) ** 2 * (1.0 - 2.0 * bowl_omega / disc_omega)
    return math.sqrt(max(v2, 0.0))


def normal_push(disc_omega: float, bowl_omega: float, disc_radius: float, path_radius: float, phi: float) -> float:
    """Inward push of the wall per unit ball mass [m/s^2] on a ball carried at angle ``phi``
    (from the disc radius, at the bowl centre): R_p W^2 cos(phi) + r w^2. Detachment is its zero."""
    return disc_radius * disc_omega**2 * math.cos(phi) + path_radius * bowl_omega**2


def flight(disc_omega: float, bowl_omega: float, disc_radius: float, path_radius: float) -> dict[str, float]:
    """The straight flight from the detachment point to the hit, solved in the lab frame.

    At t = 0 the bowl centre is at (R_p, 0) and the ball leaves the wall at angle phi_d (taken
    on the side where the wall carries the ball towards the point, so that the flight starts
    with zero velocity relative to the wall). Returns the flight time [s], the relative
    velocity at the hit (normal ``u_n`` > 0 towards the wall, tangential ``u_t``) [m/s], the hit
    angle relative to the disc radius at the hit time ``phi_hit`` and the detachment angle [rad].
    """
    W, w, Rp, r = disc_omega, bowl_omega, disc_radius, path_radius
    ok, c = detachment(W, w, Rp, r)
    if not ok:
        raise ValueError("the ball does not detach from the wall at these speeds")
    # In the frame turning with the disc the wall moves at (w - W); the ball, carried to phi_d
    # while the push falls, leaves where the push is decreasing along that motion.
    rel = w - W
    phi_d = math.acos(c)
    if normal_push(W, w, Rp, r, phi_d + 1e-6 * math.copysign(1.0, rel)) > 0.0:
        phi_d = -phi_d
    centre = lambda t: np.array([Rp * math.cos(W * t), Rp * math.sin(W * t)])
    centre_v = lambda t: np.array([-Rp * W * math.sin(W * t), Rp * W * math.cos(W * t)])
    p0 = centre(0.0) + r * np.array([math.cos(phi_d), math.sin(phi_d)])
    v0 = centre_v(0.0) + w * r * np.array([-math.sin(phi_d), math.cos(phi_d)])

    def gap(t: float) -> float:
        d = p0 + v0 * t - centre(t)
        return float(np.hypot(d[0], d[1]) - r)

    # The ball starts on the wall with zero relative velocity, moves inward, and meets the wall
    # again within one relative turn; bracket the first return.
    period = 2.0 * math.pi / max(abs(rel), abs(W))
    ts = np.linspace(0.0, 2.0 * period, 4001)[1:]
    g = np.array([gap(t) for t in ts])
    inside = np.nonzero(g < 0)[0]
    if len(inside) == 0:
        raise ValueError("no flight found: the ball stays on the wall")
    first_in = inside[0]
    after = np.nonzero(g[first_in:] >= 0)[0]
    if len(after) == 0:
        raise ValueError("no hit found within two turns of the bowl")
    j = first_in + after[0]
    t_hit = brentq(gap, ts[j - 1], ts[j], xtol=1e-14 * period, rtol=1e-12)
    c_hit = centre(t_hit)
    p_hit = p0 + v0 * t_hit
    n = (p_hit - c_hit) / np.linalg.norm(p_hit - c_hit)
    v_wall = centre_v(t_hit) + w * r * np.array([-n[1], n[0]])
    u = v0 - v_wall
    u_n = float(u @ n)
    u_t = float(np.linalg.norm(u - u_n * n))
    e_c = c_hit / np.linalg.norm(c_hit)
    phi_hit = math.atan2(e_c[0] * n[1] - e_c[1] * n[0], e_c @ n)
    return {"time": t_hit, "u_n": u_n, "u_t": u_t, "phi_hit": phi_hit, "phi_detach": phi_d, "speed": float(np.linalg.norm(v0))}


def closed_form_energy(disc_omega: float, bowl_omega: float, disc_radius: float, path_radius: float, mass: float) -> float:
    """The closed form for the energy released per hit as it is quoted from Burgio et al. (1991)
    in the later literature, without the filling factor:
    dE_b = -0.5 m [w^3 r / W + W w R_p] r. Quoted, not derived here (docs/burgio.md): it is
    shown beside the flight result, which is what ``model`` uses."""
    W, w = disc_omega, bowl_omega
    return -0.5 * mass * (w**3 * path_radius / W + W * w * disc_radius) * path_radius


def balls_to_fill(config: MillConfig) -> float:
    """N_bv: balls that fill the bowl at close packing (0.74 of its volume)."""
    bowl = math.pi * config.bowl_radius**2 * config.bowl_height
    ball = 4.0 / 3.0 * math.pi * config.ball_radius**3
    return CLOSE_PACKING * bowl / ball


def model(config: MillConfig | None = None, epsilon: float = DEFAULT_EPSILON, k: float = DEFAULT_K) -> BurgioResult:
    """The Burgio model of ``config``'s mill (geometry, speed, kinematics reading, balls)."""
    cfg = config or MillConfig()
    if not epsilon > 0:
        raise ValueError(f"invalid epsilon {epsilon!r}: a number > 0")
    if not k > 0:
        raise ValueError(f"invalid k {k!r}: a number > 0")
    W = cfg.speed_rpm * 2.0 * math.pi / 60.0
    w = bowl_spin_factor(cfg) * W
    Rp = cfg.disc_radius
    r = cfg.bowl_radius - cfg.ball_radius
    mass = cfg.ball_density * 4.0 / 3.0 * math.pi * cfg.ball_radius**3
    ok, c = detachment(W, w, Rp, r)
    nbv = balls_to_fill(cfg)
    nv = cfg.n_balls / nbv
    phi_b = max(0.0, 1.0 - nv**epsilon)
    f_b = k * abs(W - w) / (2.0 * math.pi)
    nan = float("nan")
    if ok:
        fl = flight(W, w, Rp, r)
        e_n = 0.5 * mass * fl["u_n"] ** 2
        e_rel = 0.5 * mass * (fl["u_n"] ** 2 + fl["u_t"] ** 2)
        # Ride on the wall from the hit back to the detachment angle, in the disc-turning frame.
        rel = w - W
        dphi = (fl["phi_detach"] - fl["phi_hit"]) * math.copysign(1.0, rel) % (2.0 * math.pi)
        cycle = fl["time"] + dphi / abs(rel)
        f_cycle = 1.0 / cycle
        flight_angle = (fl["phi_hit"] - fl["phi_detach"] + math.pi) % (2.0 * math.pi) - math.pi
        values = (fl["time"], flight_angle, fl["u_n"], fl["u_t"], e_n, e_rel, f_cycle)
    else:
        values = (nan, nan, 0.0, 0.0, 0.0, 0.0, 0.0)
    t_f, ang, u_n, u_t, e_n, e_rel, f_cycle = values
    return BurgioResult(
        speed_rpm=cfg.speed_rpm,
        disc_omega=W,
        bowl_omega=w,
        path_radius=r,
        ball_mass=mass,
        detaches=ok,
        detach_cos=c,
        critical_ratio=math.sqrt(Rp / r) if r > 0 else nan,
        v_detach=detach_speed(W, w, Rp, r) if W else 0.0,
        flight_time=t_f,
        flight_angle=ang,
        v_impact_normal=u_n,
        v_impact_tangential=u_t,
        impact_energy_normal=e_n,
        impact_energy_relative=e_rel,
        energy_closed_form=closed_form_energy(W, w, Rp, r, mass) if W else 0.0,
        frequency_burgio=f_b,
        frequency_cycle=f_cycle,
        n_balls=cfg.n_balls,
        balls_to_fill=nbv,
        filling_degree=nv,
        hindrance=phi_b,
        power_single_w=cfg.n_balls * f_b * e_rel,
        power_w=phi_b * cfg.n_balls * f_b * e_rel,
        power_cycle_w=phi_b * cfg.n_balls * f_cycle * e_rel,
    )


# ---------------------------------------------------------------------------------------------
# Beside the DEM


def dem_rows(
    configs: Sequence[MillConfig], seconds: float, threads: int = 0, epsilon: float = DEFAULT_EPSILON,
    results: Sequence[Any] | None = None,
) -> list[dict[str, Any]]:
    """Run the DEM for each config (``simulate_many``, all cores) and put each beside its
    Burgio figures: one dict per config. ``results``: the runs of ``configs`` made already
    (SimulationResults in that order), so the caller can keep them."""
    from .impacts import hist_edges, impact_summary
    from .simulate import simulate_many

    if results is None:
        results = simulate_many(list(configs), seconds=seconds, threads=threads)
    rows = []
    for res in results:
        b = model(res.config, epsilon=epsilon)
        s = impact_summary(res.impacts, res.summary["seconds"], res.config, res.summary["power_w"])
        sm = res.summary
        # Hits comparable with the model's: ball-wall contacts of impact energy above a tenth of
        # the model's energy per hit (in the disc-relative reading, where the model has hits).
        scale = model(res.config.with_(kinematics="disc-relative"), epsilon=epsilon).impact_energy_relative
        threshold = 0.1 * scale
        edges = hist_edges(res.impacts, "energy")
        big = int(np.asarray(res.impacts["ball_wall"]["energy_hist"])[edges[:-1] >= threshold].sum()) if scale > 0 else 0
        rows.append(
            {
                "speed_rpm": res.config.speed_rpm,
                "kinematics": res.config.kinematics,
                "n_balls": res.config.n_balls,
                "dem_power_w": sm["power_w"],
                "dem_contact_w": sm["friction_power_w"] + sm["viscous_power_w"] + sm["rolling_power_w"],
                "dem_local_damping_w": sm["local_damping_power_w"],
                "dem_event_dissipation_w": s["contact_dissipated_w"],
                "dem_big_hit_threshold_j": threshold,
                "dem_big_wall_hits_per_ball_hz": big / sm["seconds"] / res.config.n_balls,
                "dem_wall_hits_per_ball_hz": s["ball_wall"]["frequency_hz"] / res.config.n_balls,
                "dem_mean_wall_impact_j": s["ball_wall"]["mean_impact_energy_j"],
                "dem_ball_share": s["dissipation_share_ball_ball"],
                "burgio": b.as_dict(),
            }
        )
    return rows


def _fmt(x: Any, spec: str = ".3g") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return format(x, spec)


def report_configs(
    base: MillConfig, speeds: Sequence[float] = (200, 300, 400, 500), n_balls: Sequence[int] = (1, 5, 15, 30)
) -> tuple[list[MillConfig], list[MillConfig]]:
    """The DEM runs of ``report_section``: every speed [r/min] in both kinematics readings, and
    every filling at 400 r/min disc-relative."""
    speed_cfgs = [base.with_(speed_rpm=float(s), kinematics=k) for k in ("paper", "disc-relative") for s in speeds]
    fill_cfgs = [base.with_(speed_rpm=400.0, kinematics="disc-relative", n_balls=int(n)) for n in n_balls]
    return speed_cfgs, fill_cfgs


def report_section(
    config: MillConfig | None = None,
    speeds: Sequence[float] = (200, 300, 400, 500),
    n_balls: Sequence[int] = (1, 5, 15, 30),
    seconds: float = 0.5,
    threads: int = 0,
    epsilon: float = DEFAULT_EPSILON,
    rows: Sequence[dict[str, Any]] | None = None,
) -> str:
    """A markdown section comparing the Burgio model with the DEM at the paper's mill.

    Runs the DEM (``simulate_many``) over ``speeds`` [r/min] in both kinematics readings and
    over ``n_balls`` at 400 r/min disc-relative, for ``seconds`` milled each (after the
    config's settle), unless ``rows`` from an earlier ``dem_rows`` call are given (the speed
    rows first, then the filling rows, as this function builds them)."""
    base = config or MillConfig()
    speed_cfgs, fill_cfgs = report_configs(base, speeds, n_balls)
    if rows is None:
        rows = dem_rows(speed_cfgs + fill_cfgs, seconds, threads=threads, epsilon=epsilon)
    rows = list(rows)
    speed_rows, fill_rows = rows[: len(speed_cfgs)], rows[len(speed_cfgs):]
    b0 = model(base.with_(kinematics="paper"), epsilon=epsilon)
    lines = [
        "## The Burgio et al. (1991) single-ball model beside the DEM",
        "",
        "Burgio's model follows one ball: carried by the bowl wall until the wall's push falls to",
        "zero, then a straight flight across the bowl, a completely inelastic hit, and again.",
        "Formulas and references: docs/burgio.md. Energy per hit here is 0.5 m |u|^2 with u the",
        "ball's velocity relative to the wall at the hit, from the flight solved exactly;",
        f"filling correction phi_b = 1 - n_v^eps with eps = {epsilon:g}, K = 1.",
        "",
        f"At the paper's geometry the ball leaves the wall only if |w/W| < sqrt(R_p / r) = {b0.critical_ratio:.3f}.",
        "The paper's reading of the speed ratio (absolute bowl spin -1.82 W) is above that: in the model no",
        "ball ever detaches, there are no flights and no impact power; the balls roll with the wall.",
        "The disc-relative reading (-0.82 W) is below it.",
        "",
        f"DEM: {seconds:g} s milled per run after a {base.settle_seconds:g} s settle, L_d = {base.local_damping:g},",
        f"V_dn = {base.viscous_normal:g}, V_ds = {base.viscous_shear:g}. 'DEM mean power W' is the wall work over the milled time, start-up included (short runs: mostly start-up). 'contact W' is the ledger's dissipation in",
        "contacts (dashpots + friction + rolling), 'local damping W' PFC's local damping, which is not a contact",
        "sink; 'wall contacts/ball' counts every ball-wall contact that ended (rattles included), 'big hits/ball'",
        "only those with an impact energy 0.5 m v_n^2 above a tenth of the model's energy per hit in the",
        "disc-relative reading at that speed.",
        "",
        "| reading | r/min | Burgio detaches | Burgio v_b m/s | Burgio E_hit J | Burgio hits/ball 1/s | Burgio P W | DEM mean power W | DEM contact W | DEM local damping W | DEM wall contacts/ball 1/s | DEM big hits/ball 1/s | DEM mean wall impact J |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in speed_rows:
        b = r["burgio"]
        lines.append(
            f"| {r['kinematics']} | {r['speed_rpm']:.0f} | {'yes' if b['detaches'] else 'no'} | {_fmt(b['v_detach'])} | "
            f"{_fmt(b['impact_energy_relative'])} | {_fmt(b['frequency_burgio'])} | {_fmt(b['power_w'])} | "
            f"{_fmt(r['dem_power_w'])} | {_fmt(r['dem_contact_w'])} | {_fmt(r['dem_local_damping_w'])} | "
            f"{_fmt(r['dem_wall_hits_per_ball_hz'])} | {_fmt(r['dem_big_wall_hits_per_ball_hz'])} | "
            f"{_fmt(r['dem_mean_wall_impact_j'])} |"
        )
    lines += [
        "",
        "Filling, 400 r/min, disc-relative reading:",
        "",
        "| balls | n_v | phi_b | Burgio P W | Burgio P without phi_b W | DEM mean power W | DEM contact W | DEM ball-ball share |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in fill_rows:
        b = r["burgio"]
        lines.append(
            f"| {r['n_balls']} | {_fmt(b['filling_degree'])} | {_fmt(b['hindrance'])} | {_fmt(b['power_w'])} | "
            f"{_fmt(b['power_single_w'])} | {_fmt(r['dem_power_w'])} | {_fmt(r['dem_contact_w'])} | {_fmt(r['dem_ball_share'])} |"
        )
    lines += ["", *_verdict(speed_rows, fill_rows)]
    return "\n".join(lines) + "\n"


def _verdict(speed_rows: Sequence[dict[str, Any]], fill_rows: Sequence[dict[str, Any]]) -> list[str]:
    """Sentences drawn from the numbers (no fixed claims)."""
    out = []
    rel = [r for r in speed_rows if r["kinematics"] == "disc-relative" and r["burgio"]["power_w"] > 0]
    if len(rel) >= 2:
        ratio = [r["dem_contact_w"] / r["burgio"]["power_w"] for r in rel]
        sp = np.log([r["speed_rpm"] for r in rel])
        slope_dem = np.polyfit(sp, np.log([max(r["dem_contact_w"], 1e-12) for r in rel]), 1)[0]
        out.append(
            f"Disc-relative reading: DEM contact dissipation / Burgio power = {min(ratio):.2f} to {max(ratio):.2f} over "
            f"{rel[0]['speed_rpm']:.0f}-{rel[-1]['speed_rpm']:.0f} r/min; the model scales as speed^3, the DEM's contact "
            f"dissipation as speed^{slope_dem:.2f}. Big wall hits per ball: DEM "
            f"{min(r['dem_big_wall_hits_per_ball_hz'] for r in rel):.3g}-{max(r['dem_big_wall_hits_per_ball_hz'] for r in rel):.3g} 1/s, "
            f"model {rel[0]['burgio']['frequency_burgio']:.3g}-{rel[-1]['burgio']['frequency_burgio']:.3g} 1/s."
        )
    pap = [r for r in speed_rows if r["kinematics"] == "paper"]
    if pap:
        out.append(
            "Paper reading: the model gives no impact power at any speed, while the DEM draws "
            f"{min(r['dem_power_w'] for r in pap):.3g}-{max(r['dem_power_w'] for r in pap):.3g} W: with the bowl spinning "
            "faster than the critical ratio the DEM's power goes into balls sliding and rolling on the wall and on one "
            "another, which a flight-and-hit model cannot see."
        )
    if len(fill_rows) >= 2:
        first, last = fill_rows[0], fill_rows[-1]
        per_ball = lambda r: r["dem_contact_w"] / r["n_balls"]
        out.append(
            f"Filling: DEM contact dissipation per ball goes from {per_ball(first):.3g} W ({first['n_balls']} ball) to "
            f"{per_ball(last):.3g} W ({last['n_balls']} balls), ball-ball contacts taking {_fmt(last['dem_ball_share'], '.0%')} "
            "of it; the model's correction phi_b goes from "
            f"{first['burgio']['hindrance']:.2f} to {last['burgio']['hindrance']:.2f}. A single ball's flight stops "
            "describing the charge once balls hit one another in flight and ride on other balls rather than on the wall."
        )
    return out


__all__ = ["BurgioResult", "balls_to_fill", "closed_form_energy", "dem_rows", "detach_speed", "detachment", "flight", "model", "report_section"]
