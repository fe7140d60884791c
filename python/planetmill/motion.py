"""The balls' motion seen from the bowl: the motion regime (cascading, cataracting, rolling
with the wall) from the ball paths, the velocity distribution of the balls (paper Fig. 9) and
a GIF animation in the bowl frame.

All of it reads a run recorded with ``simulate(..., record_balls=True)``: ``series['time']``
[s], ``series['positions_bowl']`` (samples, N, 3) [m] in bowl coordinates (origin at the centre
of the bowl bottom, axes turning with the bowl) and ``series['velocities']`` (samples, N, 3)
[m/s] in the lab frame. The regime criteria are in docs/studies.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from . import _core
from .config import MillConfig
from .exceptions import PlanetmillError

#: Tolerance for "touching" (wall or ball), as a fraction of the ball radius.
TOUCH_TOLERANCE = 0.05
#: Share of ball-time in free flight across the bowl above which the charge is cataracting.
CATARACT_FLIGHT_SHARE = 0.02
#: Share of the wall's turn that the charge follows above which it rolls with the wall.
WALL_CARRY_SHARE = 0.5

REGIMES = ("cascading", "cataracting", "rolling with the wall", "at rest")


@dataclass(frozen=True)
class Regime:
    """The motion regime of a run and the figures it was decided from."""

    regime: str
    flight_share: float  # share of ball-samples in free flight away from the wall
    wall_share: float  # share of ball-samples touching the cylinder wall
    carry: float  # 1: balls turn with the wall; 0: they stay put while the wall slides past
    field_rate: float  # turning rate of the disc-radius direction in the bowl frame, W - w [rad/s]
    ball_rate: float  # mean turning rate of the balls about the bowl axis, bowl frame [rad/s]

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _recorded(series: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if "positions_bowl" not in series:
        raise PlanetmillError("the run has no ball paths: simulate with record_balls=True")
    return np.asarray(series["time"]), np.asarray(series["positions_bowl"]), np.asarray(series["velocities"])


def spin_factor(config: MillConfig) -> float:
    """Absolute bowl spin per unit disc speed, as the kernel reads the speed ratio (asked of it:
    ``_core.bowl_spin_factor``; a bad kinematics reading is a ConfigError)."""
    return _core.bowl_spin_factor(config)


def free_flight(positions: np.ndarray, config: MillConfig, tolerance: float = TOUCH_TOLERANCE) -> np.ndarray:
    """(samples, N) booleans: the ball touches neither a wall nor another ball (within
    ``tolerance`` ball radii) and its centre is more than one radius away from its place on the
    cylinder wall, i.e. it is in flight across the bowl."""
    r = config.ball_radius
    tol = tolerance * r
    rho = np.hypot(positions[..., 0], positions[..., 1])
    gap_cyl = config.bowl_radius - r - rho
    z = positions[..., 2]
    off_walls = (gap_cyl > tol) & (z - r > tol) & (config.bowl_height - r - z > tol)
    n = positions.shape[1]
    apart = np.ones(positions.shape[:2], bool)
    if n > 1:
        chunk = max(1, 2_000_000 // (n * n))
        for a in range(0, len(positions), chunk):
            p = positions[a : a + chunk]
            dist = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=-1)
            dist[:, np.arange(n), np.arange(n)] = np.inf
            apart[a : a + chunk] = dist.min(axis=2) > 2.0 * r + tol
    return off_walls & apart & (gap_cyl > r)


def classify(result: Any) -> Regime:
    """The motion regime of a recorded run (criteria: docs/studies.md).

    * cataracting: balls fly across the bowl; the share of ball-samples in free flight
      (``free_flight``) is at least ``CATARACT_FLIGHT_SHARE``;
    * rolling with the wall: otherwise, if the balls turn with the wall: ``carry`` =
      1 - (mean turning rate of the balls about the bowl axis, bowl frame) / (W - w) is at least
      ``WALL_CARRY_SHARE``. W - w is the rate at which the disc radius (the direction of the
      centrifugal pull) turns in the bowl frame: a charge held by that pull while the wall
      slides under it turns at W - w, one carried by the wall does not turn;
    * cascading: the rest; the charge stays near the direction of the pull and tumbles there.
    """
    cfg = result.config
    t, pos, _ = _recorded(result.series)
    if len(t) < 3:
        raise PlanetmillError("the run has fewer than 3 samples of the ball paths")
    W = cfg.speed_rpm * 2 * math.pi / 60
    field_rate = W * (1.0 - spin_factor(cfg))
    flight = free_flight(pos, cfg)
    rho = np.hypot(pos[..., 0], pos[..., 1])
    wall = (cfg.bowl_radius - cfg.ball_radius - rho) < TOUCH_TOLERANCE * cfg.ball_radius
    theta = np.unwrap(np.arctan2(pos[..., 1], pos[..., 0]), axis=0)
    ball_rate = float(np.mean((theta[-1] - theta[0]) / (t[-1] - t[0])))
    if field_rate == 0.0:
        return Regime("at rest", float(flight.mean()), float(wall.mean()), float("nan"), 0.0, ball_rate)
    carry = 1.0 - ball_rate / field_rate
    if flight.mean() >= CATARACT_FLIGHT_SHARE:
        regime = "cataracting"
    elif carry >= WALL_CARRY_SHARE:
        regime = "rolling with the wall"
    else:
        regime = "cascading"
    return Regime(regime, float(flight.mean()), float(wall.mean()), float(carry), float(field_rate), ball_rate)


def bowl_velocities(result: Any) -> np.ndarray:
    """Ball velocities relative to the bowl's rigid motion, in bowl axes, (samples, N, 3) [m/s]:
    R(-angle) (v - V_c - Omega x (x - c))."""
    t, pos, vel = _recorded(result.series)
    m = _core.bowl_motion(result.config.core_dict(), np.asarray(t, float))
    ang, spin = m["angle"], m["spin"]
    c, s = np.cos(ang)[:, None], np.sin(ang)[:, None]
    # Position relative to the bowl centre in lab axes: R(angle) p.
    rx = c * pos[..., 0] - s * pos[..., 1]
    ry = s * pos[..., 0] + c * pos[..., 1]
    ux = vel[..., 0] - m["velocity_x"][:, None] + spin[:, None] * ry
    uy = vel[..., 1] - m["velocity_y"][:, None] - spin[:, None] * rx
    return np.stack([c * ux + s * uy, -s * ux + c * uy, vel[..., 2]], axis=-1)


def plot_velocity_distribution(results: Sequence[Any], path: str, frame: str = "lab") -> None:
    """The balls' translational velocity distribution at each run's speed (paper Fig. 9) as a
    PNG: top row, the balls at the last sample seen from above in the bowl, coloured by speed
    (``frame`` "lab" or "bowl": speed in the lab or relative to the bowl); bottom row, speed
    against distance from the bowl axis over all samples, which shows the balls at the wall
    moving differently from those nearer the centre."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    if frame not in ("lab", "bowl"):
        raise ValueError(f"invalid frame {frame!r}: 'lab' or 'bowl'")
    if not results:
        raise ValueError("no runs to draw")
    k = len(results)
    fig, axes = plt.subplots(2, k, figsize=(3.6 * k + 1.0, 7), squeeze=False, layout="constrained")
    speeds = []
    for res in results:
        _, pos, vel = _recorded(res.series)
        v = bowl_velocities(res) if frame == "bowl" else vel
        speeds.append(np.linalg.norm(v, axis=-1))
    vmax = max(float(s.max()) for s in speeds)
    for j, (res, speed) in enumerate(zip(results, speeds)):
        cfg = res.config
        _, pos, _ = _recorded(res.series)
        ax = axes[0, j]
        ax.add_patch(Circle((0, 0), cfg.bowl_radius * 1e3, fill=False, color="k"))
        for p, s in zip(pos[-1], speed[-1]):
            ax.add_patch(Circle((p[0] * 1e3, p[1] * 1e3), cfg.ball_radius * 1e3, color=plt.cm.viridis(s / vmax), alpha=0.8))
        lim = cfg.bowl_radius * 1e3 * 1.05
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        t_last = float(np.asarray(res.series["time"])[-1])
        ax.set_title(f"{cfg.speed_rpm:.0f} r/min, t = {t_last:.3g} s", fontsize=10)
        ax.set_xlabel("x bowl [mm]")
        rho = np.hypot(pos[..., 0], pos[..., 1]) * 1e3
        axes[1, j].scatter(rho.ravel(), speed.ravel(), s=2, alpha=0.3, c=speed.ravel() / vmax, cmap="viridis")
        axes[1, j].set_xlabel("distance from bowl axis [mm]")
        axes[1, j].set_ylim(0, vmax * 1.05)
    axes[0, 0].set_ylabel("y bowl [mm]")
    axes[1, 0].set_ylabel(f"ball speed, {frame} frame [m/s]")
    sm = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(0, vmax))
    fig.colorbar(sm, ax=axes[0, :].tolist(), label=f"speed, {frame} frame [m/s]")
    fig.suptitle(f"Ball speeds, {frame} frame (cf. paper Fig. 9)\ntop: the balls at the last sample, seen from above; "
                 "bottom: every sample, against the distance from the bowl axis", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def animate(result: Any, path: str, fps: int = 20, max_frames: int = 200, frame: str = "bowl") -> int:
    """A GIF of the balls seen from above in the bowl frame (the bowl stands still; each ball
    is drawn at its centre, coloured by its height), one frame per sample, at most
    ``max_frames`` (evenly thinned). Returns the number of frames written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.patches import Circle

    if frame != "bowl":
        raise ValueError(f"invalid frame {frame!r}: only 'bowl' is drawn")
    if not (isinstance(fps, int) and fps > 0):
        raise ValueError(f"invalid fps {fps!r}: a whole number > 0")
    t, pos, _ = _recorded(result.series)
    cfg = result.config
    idx = np.unique(np.linspace(0, len(t) - 1, min(max_frames, len(t))).round().astype(int))
    fig, ax = plt.subplots(figsize=(4, 4))
    lim = cfg.bowl_radius * 1e3 * 1.05
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.add_patch(Circle((0, 0), cfg.bowl_radius * 1e3, fill=False, color="k"))
    balls = [Circle((0, 0), cfg.ball_radius * 1e3, alpha=0.8) for _ in range(pos.shape[1])]
    for b in balls:
        ax.add_patch(b)
    label = ax.set_title("")

    def draw(k: int) -> list:
        i = idx[k]
        for b, p in zip(balls, pos[i]):
            b.center = (p[0] * 1e3, p[1] * 1e3)
            b.set_color(plt.cm.plasma(min(p[2] / cfg.bowl_height, 1.0)))
        label.set_text(f"bowl frame, {cfg.speed_rpm:.0f} r/min, t = {t[i]:.3f} s")
        return balls

    anim = FuncAnimation(fig, draw, frames=len(idx), blit=False)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return len(idx)


__all__ = ["REGIMES", "Regime", "animate", "bowl_velocities", "classify", "free_flight", "plot_velocity_distribution"]
