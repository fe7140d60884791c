"""ParaView output: the balls (positions, velocities, spins, radius) as one VTK unstructured
grid (.vtu) per frame and the bowl surface (a triangulated cylinder with its bottom), tied
together by a ``.pvd`` time-series index. Written with meshio (the ``vtk`` optional extra).

Frames: ``"bowl"`` (default) writes everything in bowl coordinates (origin at the centre of the
bowl bottom, axes turning with the bowl): the bowl stands still, written once, and the ball
vectors are expressed in bowl axes, with ``velocity`` the lab velocity and ``velocity_bowl``
the velocity relative to the bowl's rigid motion. ``"lab"`` writes lab coordinates, with the
bowl moved to its place at every frame. Spins are absolute angular velocities [rad/s].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from . import _core
from .config import MillConfig
from .exceptions import PlanetmillError

FRAMES = ("bowl", "lab")


def _meshio() -> Any:
    try:
        import meshio
    except ImportError:  # pragma: no cover
        raise PlanetmillError("VTK output needs meshio: pip install 'planetmill[vtk]'") from None
    return meshio


def bowl_surface(config: MillConfig, segments: int = 64, lid: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The bowl's inner surface in bowl coordinates [m]: (points (P, 3), triangles (T, 3)).
    A cylinder of ``segments`` facets, its bottom as a fan about the centre, and the lid the
    same way when ``lid``."""
    if not (isinstance(segments, int) and segments >= 3):
        raise ValueError(f"invalid segments {segments!r}: a whole number >= 3")
    a = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    ring = np.stack([config.bowl_radius * np.cos(a), config.bowl_radius * np.sin(a)], axis=1)
    bottom = np.column_stack([ring, np.zeros(segments)])
    top = np.column_stack([ring, np.full(segments, config.bowl_height)])
    centres = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, config.bowl_height]])
    points = np.vstack([bottom, top, centres])
    i = np.arange(segments)
    j = (i + 1) % segments
    tris = [np.stack([i, j, segments + j], 1), np.stack([i, segments + j, segments + i], 1)]
    tris.append(np.stack([np.full(segments, 2 * segments), j, i], 1))
    if lid:
        tris.append(np.stack([np.full(segments, 2 * segments + 1), segments + i, segments + j], 1))
    return points, np.vstack(tris).astype(np.int64)


def _rotate(vectors: np.ndarray, angle: float) -> np.ndarray:
    """Rotate (N, 3) vectors by ``angle`` about z."""
    c, s = math.cos(angle), math.sin(angle)
    out = vectors.copy()
    out[:, 0] = c * vectors[:, 0] - s * vectors[:, 1]
    out[:, 1] = s * vectors[:, 0] + c * vectors[:, 1]
    return out


def write_pvd(path: str | Path, entries: Sequence[tuple[float, int, str]]) -> Path:
    """A ParaView collection file: ``entries`` of (time [s], part, file relative to the .pvd)."""
    path = Path(path)
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">', "  <Collection>"]
    for t, part, name in entries:
        t = float(t)
        lines.append(f'    <DataSet timestep="{t!r}" group="" part="{part}" file={quoteattr(name)}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    path.write_text("\n".join(lines))
    return path


def read_pvd(path: str | Path) -> list[tuple[float, int, Path]]:
    """The entries of a .pvd file: (time, part, absolute file path)."""
    import xml.etree.ElementTree as ET

    path = Path(path)
    root = ET.parse(path).getroot()
    return [
        (float(d.get("timestep", "nan")), int(d.get("part", 0)), path.parent / d.get("file", ""))
        for d in root.iter("DataSet")
    ]


def write_series(
    out_dir: str | Path,
    config: MillConfig,
    times: np.ndarray,
    positions_lab: np.ndarray,
    velocities: np.ndarray,
    spins: np.ndarray | None = None,
    frame: str = "bowl",
    name: str = "planetmill",
    segments: int = 64,
) -> Path:
    """Write frames of a run as VTK files in ``out_dir`` and return the ``.pvd`` index.

    ``times`` (F,) [s] milling time; ``positions_lab``, ``velocities`` and ``spins`` (F, N, 3)
    in the lab frame [m, m/s, rad/s]. Each frame gives ``{name}_balls_{k:05d}.vtu`` (one vertex
    per ball; point data ``velocity``, ``velocity_bowl``, ``speed``, ``spin``, ``radius``,
    ``ball_id``); the bowl is ``{name}_bowl.vtu`` (bowl frame) or one file per frame (lab)."""
    meshio = _meshio()
    if frame not in FRAMES:
        raise ValueError(f"invalid frame {frame!r}: one of {', '.join(FRAMES)}")
    times = np.asarray(times, float)
    positions_lab = np.asarray(positions_lab, float)
    velocities = np.asarray(velocities, float)
    if positions_lab.ndim != 3 or positions_lab.shape[-1] != 3 or positions_lab.shape != velocities.shape:
        raise ValueError("positions and velocities must both have shape (frames, balls, 3)")
    if len(times) != len(positions_lab):
        raise ValueError(f"{len(times)} times for {len(positions_lab)} frames")
    if spins is not None and np.shape(spins) != positions_lab.shape:
        raise ValueError("spins must have the shape of the positions")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    motion = _core.bowl_motion(config.core_dict(), np.maximum(times, 0.0))
    n = positions_lab.shape[1]
    pts_bowl, tris = bowl_surface(config, segments)
    entries: list[tuple[float, int, str]] = []
    if frame == "bowl":
        bowl_name = f"{name}_bowl.vtu"
        meshio.write(out / bowl_name, meshio.Mesh(pts_bowl, [("triangle", tris)]))
    for k, t in enumerate(times):
        angle, spin = float(motion["angle"][k]), float(motion["spin"][k])
        centre = np.array([motion["centre_x"][k], motion["centre_y"][k], 0.0])
        vc = np.array([motion["velocity_x"][k], motion["velocity_y"][k], 0.0])
        rel = positions_lab[k] - centre
        v_wall = vc + np.column_stack([-spin * rel[:, 1], spin * rel[:, 0], np.zeros(n)])
        v_rel = velocities[k] - v_wall
        w = spins[k] if spins is not None else None
        if frame == "bowl":
            pts = _rotate(rel, -angle)
            vel, vrel = _rotate(velocities[k], -angle), _rotate(v_rel, -angle)
            w = _rotate(w, -angle) if w is not None else None
        else:
            pts, vel, vrel = positions_lab[k], velocities[k], v_rel
            bowl_name = f"{name}_bowl_{k:05d}.vtu"
            meshio.write(out / bowl_name, meshio.Mesh(_rotate(pts_bowl, angle) + centre, [("triangle", tris)]))
        data = {
            "velocity": vel,
            "velocity_bowl": vrel,
            "speed": np.linalg.norm(velocities[k], axis=1),
            "radius": np.full(n, config.ball_radius),
            "ball_id": np.arange(n, dtype=np.int32),
        }
        if w is not None:
            data["spin"] = w
        balls_name = f"{name}_balls_{k:05d}.vtu"
        cells = [("vertex", np.arange(n, dtype=np.int64).reshape(-1, 1))]
        meshio.write(out / balls_name, meshio.Mesh(pts, cells, point_data=data))
        entries.append((float(t), 0, balls_name))
        entries.append((float(t), 1, bowl_name))
    return write_pvd(out / f"{name}.pvd", entries)


def record(
    config: MillConfig | None,
    seconds: float,
    frame_interval: float,
    out_dir: str | Path,
    frame: str = "bowl",
    name: str = "planetmill",
) -> Path:
    """Settle and mill ``config`` for ``seconds`` [s], writing a VTK frame every
    ``frame_interval`` [s] (the kernel steps between frames without Python). Returns the .pvd."""
    if not (seconds > 0 and frame_interval > 0):
        raise ValueError(f"invalid seconds {seconds!r} / frame_interval {frame_interval!r}: numbers > 0")
    cfg = (config or MillConfig()).resolved()
    mill = _core.Mill(cfg.core_dict())
    mill.settle()
    dt = cfg.step_s
    steps = max(1, round(frame_interval / dt))
    frames = round(seconds / (steps * dt))
    t, x, v, w = [mill.time], [mill.positions()], [mill.velocities()], [mill.spins()]
    for _ in range(frames):
        mill.run_steps(steps, 0)
        t.append(mill.time)
        x.append(mill.positions())
        v.append(mill.velocities())
        w.append(mill.spins())
    return write_series(out_dir, cfg, np.array(t), np.array(x), np.array(v), np.array(w), frame=frame, name=name)


def write_result(result: Any, out_dir: str | Path, frame: str = "bowl", name: str = "planetmill") -> Path:
    """VTK frames of a run recorded with ``simulate(..., record_balls=True)``, spins included
    (a series from before planetmill 0.2 has none: then the frames lack ``spin``)."""
    s = result.series
    if "positions_bowl" not in s:
        raise PlanetmillError("the run has no ball paths: simulate with record_balls=True")
    cfg = result.config
    t = np.asarray(s["time"], float)
    m = _core.bowl_motion(cfg.core_dict(), t)
    pos = np.asarray(s["positions_bowl"], float)
    lab = np.empty_like(pos)
    for k in range(len(t)):
        lab[k] = _rotate(pos[k], float(m["angle"][k])) + np.array([m["centre_x"][k], m["centre_y"][k], 0.0])
    spins = np.asarray(s["spins"], float) if "spins" in s else None
    return write_series(out_dir, cfg, t, lab, np.asarray(s["velocities"], float), spins, frame=frame, name=name)


__all__ = ["FRAMES", "bowl_surface", "read_pvd", "record", "write_pvd", "write_result", "write_series"]
