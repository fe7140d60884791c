#!/usr/bin/env python3
"""The paper's 15-ball mill in LIGGGHTS and in planetmill, one after the other in one run.

    python benches/liggghts_peer.py [--seconds S] [--dt DT] [--speed RPM] [--viscous B]

Steps (issue 5, "A peer, measured in the same run"):

1. install LIGGGHTS when it is missing (Debian package ``liggghts``, binary ``liggghts``);
2. settle the charge in planetmill and export it (lab frame, at rest, bowl at its start);
3. check the LIGGGHTS bowl path: the bowl alone, its mesh dumped and compared node by node with
   ``planetmill._core.bowl_motion``;
4. mill the same charge in LIGGGHTS (meshed bowl, ``model hooke/stiffness`` with absolute
   dashpots) and in planetmill (no local damping), same dt and milled time;
5. print the wall time of each, the ratio of their speeds (milled seconds per wall second) and
   their mean power and kinetic energy (lab and relative to the bowl) with block-average errors
   over the second half, and whether the two agree within error.

``--contact-law hertz_mindlin`` runs both under Hertz-Mindlin instead (LIGGGHTS ``model hertz
tangential history`` from the config's materials, planetmill ``hertz_mindlin`` with LIGGGHTS'
damping coefficient, at planetmill's recommended Hertz step).

The contact laws differ in details neither code lets the other copy; they are listed in
docs/peer.md. The pure-Python parts (mesh, STL, input files, path check, power and energy
reductions) are tested in tests/python/test_liggghts_inputs.py without LIGGGHTS.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import string
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
TEMPLATES = HERE / "liggghts"

#: Side facets around the cylinder and fan triangles per cap: 2 * 272 + 2 * 16 = 576 triangles.
SIDE_SEGMENTS = 272
CAP_SEGMENTS = 16
#: LIGGGHTS' ``curvature`` of the bowl mesh [deg] (``--mesh-curvature``): neighbouring facets
#: bent by less count as coplanar, so a ball touching both gets one contact whose history is
#: carried from facet to facet. None keeps LIGGGHTS' own, 1 - cos = 1e-5 (0.256 deg), under
#: which the 272-gon's facets (bent 1.32 deg) are not coplanar: near a vertex a ball touches two.
MESH_CURVATURE_DEG: float | None = None
#: Verlet skin of the LIGGGHTS neighbour lists [m] (the mesh moves ~1.4 um per step at dt 2.5e-7).
LIGGGHTS_SKIN = 0.002
#: Blocks for the block-average errors over the second half (as planetmill's block_power).
BLOCKS = 8
#: Agreement: |a - b| <= AGREE_SIGMAS * sqrt(sem_a^2 + sem_b^2).
AGREE_SIGMAS = 2.0
#: MSER batch size [samples] of the steady-state truncation (MSER-5, White 1997).
MSER_BATCH = 5
#: Young's modulus [Pa] above which the Hertz input says ``hard_particles yes`` (LIGGGHTS 3.8
#: refuses larger moduli without it).
HARD_PARTICLES_ABOVE = 1e9
#: Sokal's window factor c of the integrated autocorrelation time (the window M >= c tau).
SOKAL_C = 5.0


# ----------------------------------------------------------------------------- mesh and STL


def bowl_mesh(radius: float, height: float, side_segments: int | None = None, cap_segments: int = CAP_SEGMENTS) -> np.ndarray:
    """Triangles (T, 3, 3) [m] of the closed bowl in bowl coordinates (origin at the bottom
    centre, z up): ``2 * side_segments`` side facets (one row, full height) and a fan of
    ``cap_segments`` triangles on the bottom (z = 0) and on the lid (z = height).

    The side polygon's vertices sit at ``polygon_radius(radius, side_segments)``, so that the
    facets' distance from the axis, averaged over the angle, is ``radius``: a ball then meets
    the facetted wall where it meets planetmill's exact cylinder, on average. Normals (vertex
    order) point into the bowl. The caps only need to reach radius - ball radius; they are
    inscribed in ``radius``. ``side_segments`` defaults to the module's ``SIDE_SEGMENTS``
    (``--side-segments``), read when called.
    """
    if side_segments is None:
        side_segments = SIDE_SEGMENTS
    if side_segments < 3 or cap_segments < 3:
        raise ValueError(f"bowl mesh: side_segments = {side_segments} and cap_segments = {cap_segments} must be >= 3")
    if not (radius > 0 and height > 0):
        raise ValueError(f"bowl mesh: radius = {radius} and height = {height} must be > 0")
    rv = polygon_radius(radius, side_segments)
    th = np.linspace(0.0, 2.0 * np.pi, side_segments + 1)
    ring = np.stack([rv * np.cos(th), rv * np.sin(th), np.zeros_like(th)], axis=1)
    up = np.array([0.0, 0.0, height])
    tris = []
    for i in range(side_segments):
        a, b = ring[i], ring[i + 1]
        # Counter-clockwise seen from inside the bowl: normal towards the axis.
        tris.append((a, a + up, b))
        tris.append((b, a + up, b + up))
    tc = np.linspace(0.0, 2.0 * np.pi, cap_segments + 1)
    rim = np.stack([radius * np.cos(tc), radius * np.sin(tc), np.zeros_like(tc)], axis=1)
    centre = np.zeros(3)
    for i in range(cap_segments):
        tris.append((centre, rim[i], rim[i + 1]))  # bottom, normal +z
        tris.append((centre + up, rim[i + 1] + up, rim[i] + up))  # lid, normal -z
    return np.array(tris, dtype=float)


def polygon_radius(radius: float, segments: int) -> float:
    """Vertex radius of a regular polygon whose facets lie, averaged over the angle, at
    ``radius`` from the axis: the distance to a facet along angle theta from its middle is
    a cos(pi/N) / cos(theta) (a the vertex radius); its mean over |theta| < pi/N is set to
    ``radius`` exactly (closed form of the integral of sec)."""
    h = math.pi / segments
    mean_sec = math.log(math.tan(math.pi / 4 + h / 2)) / h
    return radius / (math.cos(h) * mean_sec)


def facet_normals(tris: np.ndarray) -> np.ndarray:
    """Unit normals (T, 3) from the vertex order (right-hand rule)."""
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def write_stl(path: str | Path, tris: np.ndarray, name: str = "bowl") -> None:
    """Write triangles (T, 3, 3) [m] as an ASCII STL file."""
    normals = facet_normals(tris)
    lines = [f"solid {name}"]
    for n, t in zip(normals, tris):
        lines.append(f" facet normal {n[0]:.12e} {n[1]:.12e} {n[2]:.12e}")
        lines.append("  outer loop")
        for v in t:
            lines.append(f"   vertex {v[0]:.17g} {v[1]:.17g} {v[2]:.17g}")  # round-trips exactly
        lines.append("  endloop")
        lines.append(" endfacet")
    lines.append(f"endsolid {name}")
    Path(path).write_text("\n".join(lines) + "\n")


def read_stl(path: str | Path) -> np.ndarray:
    """Triangles (T, 3, 3) of an ASCII STL file (LIGGGHTS' ``dump mesh/stl`` writes these)."""
    verts = [line.split()[1:4] for line in Path(path).read_text().splitlines() if line.strip().startswith("vertex")]
    if not verts or len(verts) % 3:
        raise ValueError(f"{path}: not an ASCII STL file of triangles ({len(verts)} vertices)")
    return np.array(verts, dtype=float).reshape(-1, 3, 3)


# ----------------------------------------------------------------------------- contact law


@dataclass(frozen=True)
class ContactCoefficients:
    """The LIGGGHTS per type-pair coefficients (type 1 balls, type 2 the bowl) that reproduce
    planetmill's contact law: stiffness per contact (planetmill combines the per-entity values
    in series), absolute dashpots c = 2 beta sqrt(m_c k) with m_c = m/2 ball-ball and m
    ball-wall, friction the smaller of the two entities'."""

    kn_bb: float
    kn_bw: float
    kt_bb: float
    kt_bw: float
    gn_bb: float
    gn_bw: float
    gt_bb: float
    gt_bw: float
    mu_bb: float
    mu_bw: float
    mass: float


def ball_mass(cfg: dict[str, Any]) -> float:
    """Mass of one ball [kg]."""
    return cfg["ball_density"] * 4.0 / 3.0 * math.pi * cfg["ball_radius"] ** 3


def contact_coefficients(cfg: dict[str, Any]) -> ContactCoefficients:
    """LIGGGHTS coefficients for a planetmill config dict (``MillConfig.core_dict()``)."""
    series = lambda a, b: a * b / (a + b)
    m = ball_mass(cfg)
    kn_bb = series(cfg["ball_kn"], cfg["ball_kn"])
    kn_bw = series(cfg["ball_kn"], cfg["wall_kn"])
    kt_bb = series(cfg["ball_ks"], cfg["ball_ks"])
    kt_bw = series(cfg["ball_ks"], cfg["wall_ks"])
    mc_bb, mc_bw = m / 2.0, m
    # The wall's viscous ratio may be overridden by the liner setting in planetmill.
    bn_w = cfg.get("liner_viscous")
    bn_w = cfg["viscous_normal"] if bn_w is None else bn_w
    bs_w = cfg.get("liner_viscous")
    bs_w = cfg["viscous_shear"] if bs_w is None else bs_w
    mu_w = cfg.get("liner_friction")
    mu_w = cfg["wall_friction"] if mu_w is None else mu_w
    dash = lambda beta, mc, k: 2.0 * beta * math.sqrt(mc * k)
    return ContactCoefficients(
        kn_bb=kn_bb,
        kn_bw=kn_bw,
        kt_bb=kt_bb,
        kt_bw=kt_bw,
        gn_bb=dash(cfg["viscous_normal"], mc_bb, kn_bb),
        gn_bw=dash(bn_w, mc_bw, kn_bw),
        gt_bb=dash(cfg["viscous_shear"], mc_bb, kt_bb),
        gt_bw=dash(bs_w, mc_bw, kt_bw),
        mu_bb=cfg["ball_friction"],
        mu_bw=min(cfg["ball_friction"], mu_w),
        mass=m,
    )


def limit_force(dashpot_mode: int) -> str:
    """LIGGGHTS ``limitForce`` matching planetmill's dashpot mode: modes 1 and 3 forbid a
    tensile total normal force (limitForce on), modes 0 and 2 allow it (off). LIGGGHTS always
    drops the shear dashpot while a contact slides, which is planetmill's mode 2 (or 3)."""
    if dashpot_mode not in (0, 1, 2, 3):
        raise ValueError(f"dashpot_mode = {dashpot_mode}: one of 0, 1, 2, 3")
    return "on" if dashpot_mode in (1, 3) else "off"


# ----------------------------------------------------------------------------- kinematics


@dataclass(frozen=True)
class Kinematics:
    """The paper's bowl motion in LIGGGHTS terms: centre speed V [m/s], disc speed w [rad/s],
    absolute bowl spin [rad/s], start centre (cx0, cy0) [m]."""

    V: float
    w: float
    spin: float
    cx0: float
    cy0: float


def kinematics(cfg: dict[str, Any]) -> Kinematics:
    """Centre velocity V (cos wt, sin wt) with V = R w, centre starting at (0, -R), absolute
    spin -ratio w (paper reading) or (1 - ratio) w (disc-relative); planetmill's kinematics.rs.
    A speed ramp is not supported (the paper starts at full speed)."""
    if cfg.get("ramp_seconds", 0.0):
        raise ValueError("ramp_seconds must be 0 for the LIGGGHTS peer (linear/variable uses a constant w)")
    w = cfg["speed_rpm"] * 2.0 * math.pi / 60.0
    factor = -cfg["speed_ratio"] if cfg["kinematics"] == "paper" else 1.0 - cfg["speed_ratio"]
    return Kinematics(V=cfg["disc_radius"] * w, w=w, spin=factor * w, cx0=0.0, cy0=-cfg["disc_radius"])


def expected_mesh(tris_bowl: np.ndarray, centre: np.ndarray, angle: float) -> np.ndarray:
    """Bowl-frame triangles placed in the lab: x = c + Rz(angle) p."""
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return tris_bowl @ rot.T + np.array([centre[0], centre[1], 0.0])


def path_errors(tris_bowl: np.ndarray, dumped: dict[float, np.ndarray], motion: dict[str, np.ndarray], times: np.ndarray) -> np.ndarray:
    """Largest node distance [m] between each dumped mesh (``dumped[t]``, lab frame) and the
    bowl-frame mesh moved as planetmill's ``bowl_motion`` (evaluated at ``times``)."""
    out = []
    for k, t in enumerate(times):
        exp = expected_mesh(tris_bowl, np.array([motion["centre_x"][k], motion["centre_y"][k]]), motion["angle"][k])
        got = dumped[float(t)]
        if got.shape != exp.shape:
            raise ValueError(f"mesh at t = {t}: {got.shape[0]} triangles, expected {exp.shape[0]}")
        out.append(float(np.linalg.norm(got - exp, axis=2).max()))
    return np.array(out)


def path_tolerance(kin: Kinematics, radius: float, dt: float) -> float:
    """Tolerance of the path check [m]: LIGGGHTS moves the mesh by the velocity at the start
    of each step (first order), a lag of at most one step of the fastest node, plus the STL
    dump's 6 significant digits (~1e-7 m)."""
    v_max = abs(kin.V) + abs(kin.spin) * radius * 1.01
    return v_max * dt + 5e-7


# ----------------------------------------------------------------------------- input files


class _AtTemplate(string.Template):
    delimiter = "@"


def fill(template: str, values: dict[str, Any]) -> str:
    """Fill ``@{name}`` fields; a missing field raises KeyError naming it."""
    return _AtTemplate(template).substitute({k: _fmt(v) for k, v in values.items()})


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(v)


def common_values(cfg: dict[str, Any], stl: str, dt: float) -> dict[str, Any]:
    """Values of ``common.in`` for a config: box, skin, dt, mesh file and kinematics."""
    kin = kinematics(cfg)
    reach = cfg["disc_radius"] + cfg["bowl_radius"] * 1.1 + 0.005
    return {
        "box_lo": -reach,
        "box_hi": reach,
        "box_zlo": -0.005,
        "box_zhi": cfg["bowl_height"] + 0.005,
        "skin": LIGGGHTS_SKIN,
        "dt": float(dt),
        "stl": stl,
        # curvature_tolerant: LIGGGHTS checks each triangle's smallest angle against the same
        # curvature and would refuse the side facets (0.57 deg at 272 segments) otherwise.
        "mesh_options": "" if MESH_CURVATURE_DEG is None else f" curvature {MESH_CURVATURE_DEG!r} curvature_tolerant yes",
        "cx0": kin.cx0,
        "cy0": kin.cy0,
        "V": kin.V,
        "w": kin.w,
        "spin": kin.spin,
    }


def velocity_lines(velocities: np.ndarray | None, spins: np.ndarray | None, n_balls: int) -> str:
    """LIGGGHTS commands giving ball i (atom ID i + 1, the order of ``create_atoms``) its lab
    velocity [m/s]; all at rest when None. LIGGGHTS 3.8's ``set`` has no spin keyword, so a
    shared start has zero spins (``spins`` must be None or zero)."""
    if spins is not None and np.any(np.asarray(spins) != 0.0):
        raise ValueError("spins: LIGGGHTS 3.8 cannot set them (no 'set ... omega'); start both codes with zero spins")
    if velocities is None:
        return "velocity        all set 0.0 0.0 0.0"
    v = np.asarray(velocities, dtype=float)
    if v.shape != (n_balls, 3):
        raise ValueError(f"velocities {v.shape}: expected ({n_balls}, 3)")
    return "\n".join(f"set             atom {i} vx {float(x)!r} vy {float(y)!r} vz {float(z)!r}" for i, (x, y, z) in enumerate(v, start=1))


def mill_values(
    cfg: dict[str, Any], positions: np.ndarray, steps: int, every: int, mesh_every: int,
    velocities: np.ndarray | None = None, spins: np.ndarray | None = None,
) -> dict[str, Any]:
    """Values of ``mill.in``: coefficients, the charge (at rest unless ``velocities`` and
    ``spins`` are given), output intervals."""
    cc = contact_coefficients(cfg)
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) != cfg["n_balls"]:
        raise ValueError(f"positions: shape {positions.shape}, expected ({cfg['n_balls']}, 3)")
    atoms = "\n".join(f"create_atoms    1 single {float(x)!r} {float(y)!r} {float(z)!r} units box" for x, y, z in positions)
    if contact_law(cfg) == "hertz_mindlin":
        v: dict[str, Any] = hertz_values(cfg)
    else:
        v = {k: getattr(cc, k) for k in ("kn_bb", "kn_bw", "kt_bb", "kt_bw", "gn_bb", "gn_bw", "gt_bb", "gt_bw", "mu_bb", "mu_bw")}
    v.update(rolling_values(cfg))
    v.update(
        common="common.in",
        limit_force=limit_force(cfg["dashpot_mode"]),
        create_atoms=atoms,
        velocities=velocity_lines(velocities, spins, cfg["n_balls"]),
        diameter=2.0 * cfg["ball_radius"],
        density=cfg["ball_density"],
        gravity=cfg["gravity"],
        every=every,
        power_file="power.txt",
        dump_file="balls.dump",
        mesh_every=mesh_every,
        prefix="mesh_",
        thermo_every=max(every * 100, 1),
        steps=steps,
    )
    return v


#: LIGGGHTS contact model of each planetmill ``contact_law``, and the mill input it runs.
LIGGGHTS_MODELS = {"linear": ("hooke/stiffness", "mill.in"), "hertz_mindlin": ("hertz", "mill_hertz.in")}


def contact_law(cfg: dict[str, Any]) -> str:
    """planetmill's contact law of ``cfg`` ("linear" when the key is absent), checked to be one
    the peer knows."""
    law = str(cfg.get("contact_law", "linear"))
    if law not in LIGGGHTS_MODELS:
        raise ValueError(f"contact_law = {law!r}: one of {', '.join(LIGGGHTS_MODELS)}")
    return law


def hertz_values(cfg: dict[str, Any]) -> dict[str, Any]:
    """The ``mill_hertz.in`` fields of a ``contact_law = "hertz_mindlin"`` config: Young's
    modulus and Poisson's ratio per atom type (1 balls, 2 the bowl), restitution and friction per
    type pair. LIGGGHTS' mesh is one type, so the lid must be of the cylinder's material
    (``lid_*`` = ``wall_*``), and the lid takes the wall's friction in planetmill too. The
    liner's friction override (``liner_friction``) applies as for the linear law; a
    ``liner_viscous`` has no Hertz meaning and is refused. ``hard_particles yes`` is written when
    a modulus exceeds 1e9 Pa: LIGGGHTS 3.8 refuses such moduli in SI units without it ("ERROR:
    youngsModulus <= 1e9 required for SI units (use command 'hard_particles yes' to override)",
    global_properties.cpp)."""
    if contact_law(cfg) != "hertz_mindlin":
        raise ValueError(f"hertz_values: contact_law = {cfg.get('contact_law')!r}, not 'hertz_mindlin'")
    for key in ("young", "poisson", "restitution"):
        if cfg[f"lid_{key}"] != cfg[f"wall_{key}"]:
            raise ValueError(f"lid_{key} = {cfg[f'lid_{key}']} differs from wall_{key} = {cfg[f'wall_{key}']}: "
                             "LIGGGHTS' bowl mesh is one material")
    if cfg.get("liner_viscous") is not None:
        raise ValueError("liner_viscous: no meaning under hertz_mindlin (the dashpots follow the restitutions)")
    mu_w = cfg.get("liner_friction")
    mu_w = cfg["wall_friction"] if mu_w is None else mu_w
    hard = max(cfg["ball_young"], cfg["wall_young"]) > HARD_PARTICLES_ABOVE
    return {
        "hard_particles": "hard_particles  yes" if hard else "# (soft particles: LIGGGHTS' default)",
        "young_b": float(cfg["ball_young"]),
        "young_w": float(cfg["wall_young"]),
        "poisson_b": float(cfg["ball_poisson"]),
        "poisson_w": float(cfg["wall_poisson"]),
        "e_bb": float(cfg["ball_restitution"]),
        "e_bw": float(cfg["wall_restitution"]),
        "mu_bb": float(cfg["ball_friction"]),
        "mu_bw": float(min(cfg["ball_friction"], mu_w)),
    }


def rolling_values(cfg: dict[str, Any]) -> dict[str, str]:
    """The ``mill.in`` fields of rolling resistance: planetmill's ``rolling_friction`` mu_r as
    LIGGGHTS' ``rolling_friction cdt`` with ``coefficientRollingFriction`` mu_r for every type
    pair (ball-ball and ball-wall alike, as planetmill applies one mu_r to both); empty fields
    (no rolling model, no property) when mu_r = 0."""
    mu_r = float(cfg.get("rolling_friction", 0.0) or 0.0)
    if not (math.isfinite(mu_r) and mu_r >= 0):
        raise ValueError(f"rolling_friction = {mu_r}: a finite number >= 0")
    if mu_r == 0.0:
        return {"rolling_model": "", "rolling_coefficient": "# (rolling resistance off)"}
    return {
        "rolling_model": "rolling_friction cdt ",
        "rolling_coefficient": f"fix             mur all property/global coefficientRollingFriction peratomtypepair 2 {mu_r!r} {mu_r!r} {mu_r!r} {mu_r!r}",
    }


def write_inputs(run_dir: Path, cfg: dict[str, Any], dt: float, which: str, **kw: Any) -> Path:
    """Write ``common.in``, the bowl STL and ``path.in`` or ``mill.in`` into ``run_dir``;
    returns the input file to run."""
    run_dir.mkdir(parents=True, exist_ok=True)
    tris = bowl_mesh(cfg["bowl_radius"], cfg["bowl_height"])
    kin = kinematics(cfg)
    write_stl(run_dir / "bowl.stl", tris + np.array([kin.cx0, kin.cy0, 0.0]))
    (run_dir / "common.in").write_text(fill((TEMPLATES / "common.in").read_text(), common_values(cfg, "bowl.stl", dt)))
    if which == "path":
        values = {"common": "common.in", "every": kw["every"], "prefix": "path_", "steps": kw["steps"]}
    else:
        values = mill_values(cfg, kw["positions"], kw["steps"], kw["every"], kw["mesh_every"], kw.get("velocities"), kw.get("spins"))
    path = run_dir / f"{which}.in"
    template = LIGGGHTS_MODELS[contact_law(cfg)][1] if which == "mill" else f"{which}.in"
    path.write_text(fill((TEMPLATES / template).read_text(), values))
    return path


# ----------------------------------------------------------------------------- LIGGGHTS outputs


def read_dump(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A ``dump custom`` file of ``id x y z vx vy vz omegax omegay omegaz``: timesteps (K,) and
    data (K, N, 9) sorted by id."""
    steps, frames = [], []
    lines = Path(path).read_text().splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("ITEM: TIMESTEP"):
            steps.append(int(lines[i + 1]))
            n = int(lines[i + 3])
            header = lines[i + 8].split()[2:]
            rows = np.array([r.split() for r in lines[i + 9 : i + 9 + n]], dtype=float)
            cols = [header.index(c) for c in ("id", "x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz")]
            rows = rows[:, cols]
            rows = rows[np.argsort(rows[:, 0])]
            frames.append(rows[:, 1:])
            i += 9 + n
        else:
            i += 1
    if not frames:
        raise ValueError(f"{path}: no snapshots")
    return np.array(steps), np.array(frames)


def read_ave_time(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A ``fix ave/time`` file of one value: timesteps and values."""
    rows = [line.split() for line in Path(path).read_text().splitlines() if line.strip() and not line.startswith("#")]
    a = np.array(rows, dtype=float)
    return a[:, 0].astype(np.int64), a[:, 1]


def loop_time(log: str) -> float:
    """Wall seconds of the last ``run`` in a LIGGGHTS log ("Loop time of X on P procs")."""
    found = re.findall(r"Loop time of ([0-9.eE+-]+) on", log)
    if not found:
        raise ValueError("LIGGGHTS log has no 'Loop time of' line: the run did not finish")
    return float(found[-1])


def mesh_power(force: np.ndarray, torque_z: np.ndarray, velocity: np.ndarray, spin: float) -> np.ndarray:
    """Power [W] that the bowl puts into the charge, from the force (K, 3) and the torque about
    the bowl axis that the balls exert on the mesh: P = -(F . V_c + spin T_z)."""
    return -(np.einsum("ij,ij->i", force[:, :2], velocity[:, :2]) + spin * torque_z)


def kinetic_energies(frames: np.ndarray, times: np.ndarray, cfg: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Total kinetic energy [J] (translation + rotation) of each frame (K, N, 9: x, v, omega),
    in the lab and relative to the bowl (ball velocity minus the bowl's rigid velocity at the
    ball centre, spin minus the bowl spin), as planetmill's kinetic_lab / kinetic_bowl."""
    m = ball_mass(cfg)
    inertia = 0.4 * m * cfg["ball_radius"] ** 2
    kin = kinematics(cfg)
    x, v, om = frames[..., 0:3], frames[..., 3:6], frames[..., 6:9]
    lab = 0.5 * m * (v**2).sum(axis=(1, 2)) + 0.5 * inertia * (om**2).sum(axis=(1, 2))
    phi = kin.w * times
    cx = kin.cx0 * np.cos(phi) - kin.cy0 * np.sin(phi)
    cy = kin.cx0 * np.sin(phi) + kin.cy0 * np.cos(phi)
    vcx, vcy = kin.V * np.cos(phi), kin.V * np.sin(phi)
    rx = x[..., 0] - cx[:, None]
    ry = x[..., 1] - cy[:, None]
    vwx = vcx[:, None] - kin.spin * ry
    vwy = vcy[:, None] + kin.spin * rx
    dv2 = (v[..., 0] - vwx) ** 2 + (v[..., 1] - vwy) ** 2 + v[..., 2] ** 2
    dw2 = om[..., 0] ** 2 + om[..., 1] ** 2 + (om[..., 2] - kin.spin) ** 2
    rel = 0.5 * m * dv2.sum(axis=1) + 0.5 * inertia * dw2.sum(axis=1)
    return lab, rel


# ----------------------------------------------------------------------------- statistics


def block_stats(values: np.ndarray, blocks: int = BLOCKS) -> tuple[float, float]:
    """Mean of the second half of a sampled series and its standard error from ``blocks``
    block means (successive blocks taken as independent: with runs of a few disc turns this
    is a lower bound of the error)."""
    values = np.asarray(values, dtype=float)
    half = values[len(values) // 2 :]
    if len(half) < blocks:
        return float("nan"), float("nan")
    means = np.array([b.mean() for b in np.array_split(half, blocks)])
    return float(means.mean()), float(means.std(ddof=1) / math.sqrt(blocks))


def mser_truncation(values: np.ndarray, batch: int = MSER_BATCH, max_fraction: float = 0.5) -> int:
    """Start-up to drop, by MSER-m (White 1997, "An effective truncation heuristic for bias
    reduction in simulation output"; m = ``batch``): the series is cut into batch means
    y_1..y_k and the truncation d (in batches) minimises sum_{i>d} (y_i - mean_{>d})^2 / (k - d)^2,
    the squared standard error of the kept mean up to a constant, over d <= max_fraction k (a
    minimum later than that means the series is not long enough to tell). Returns the number of
    samples to drop."""
    values = np.asarray(values, dtype=float)
    k = len(values) // batch
    if k < 4:
        raise ValueError(f"MSER: {len(values)} samples, need at least {4 * batch}")
    y = values[: k * batch].reshape(k, batch).mean(axis=1)
    # Suffix sums of y and y^2: kept count, sum and sum of squares for every d at once.
    s1 = np.cumsum(y[::-1])[::-1]
    s2 = np.cumsum((y * y)[::-1])[::-1]
    d_max = int(max_fraction * k)
    d = np.arange(d_max + 1)
    n = k - d
    ss = s2[d] - s1[d] ** 2 / n
    return int(np.argmin(ss / n**2)) * batch


def integrated_autocorrelation_time(values: np.ndarray, window_factor: float = SOKAL_C) -> float:
    """Integrated autocorrelation time tau = 1 + 2 sum_t rho(t) [samples] (the statistical
    inefficiency: n samples carry n / tau independent ones), summed up to Sokal's automatic
    window, the smallest M with M >= window_factor tau(M) (Sokal 1997, "Monte Carlo methods in
    statistical mechanics", §3). rho from the FFT of the mean-free series. At least 1."""
    x = np.asarray(values, dtype=float)
    n = len(x)
    if n < 8:
        raise ValueError(f"autocorrelation: {n} samples, need at least 8")
    x = x - x.mean()
    size = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(x, size)
    acf = np.fft.irfft(f * np.conj(f), size)[:n]
    if acf[0] == 0.0:
        return 1.0
    rho = acf / acf[0]
    taus = 2.0 * np.cumsum(rho) - 1.0  # tau(M) = 1 + 2 sum_{t=1..M} rho(t)
    m = np.arange(n)
    ok = m >= window_factor * taus
    stop = int(np.argmax(ok)) if ok.any() else n - 1
    return float(max(taus[stop], 1.0))


def blocking_standard_error(values: np.ndarray, confidence: float = 0.99) -> tuple[float, int]:
    """Standard error of the mean of a correlated series by automated blocking (Flyvbjerg and
    Petersen 1989 reblocking; the level chosen by Jonsson 2018, Phys. Rev. E 98, 043304): the
    series is halved by pair averages level after level (an odd first sample dropped); the first
    level k at which the summed test statistic sum_{j>=k} n_j (gamma_j / s2_j)^2 of the remaining
    levels (gamma_j the lag-1 autocovariance, s2_j the variance at level j) falls below the
    chi-square quantile ``confidence`` with as many degrees of freedom as levels left gives the
    error sqrt(s2_k / n_k). Unlike a truncated autocorrelation sum it sees slow components as
    long as the series holds a few of them. Returns (error, block length in samples)."""
    x = np.asarray(values, dtype=float)
    if len(x) < 16:
        raise ValueError(f"blocking: {len(x)} samples, need at least 16")
    from scipy.stats import chi2

    s2, gamma, sizes = [], [], []
    while len(x) >= 4:
        if len(x) % 2:
            x = x[1:]
        mu = x.mean()
        n_j = len(x)
        s2.append(float(((x - mu) ** 2).sum() / n_j))
        gamma.append(float(((x[:-1] - mu) * (x[1:] - mu)).sum() / n_j))
        sizes.append(n_j)
        x = 0.5 * (x[0::2] + x[1::2])
    levels = len(s2)
    stat = np.array([n * (g / v) ** 2 if v > 0 else 0.0 for n, g, v in zip(sizes, gamma, s2)])
    tail = np.cumsum(stat[::-1])[::-1]
    k = next((j for j in range(levels) if tail[j] < chi2.ppf(confidence, levels - j)), levels - 1)
    return math.sqrt(s2[k] / sizes[k]), 2**k


@dataclass(frozen=True)
class Steady:
    """A steady-state mean of a sampled series: ``mean``; its standard error ``sem``, the larger
    of the automated-blocking error and the autocorrelation error sd sqrt(tau_acf / kept) (the
    two agree on a series with short memory; blocking sees slow components the truncated
    autocorrelation sum misses, the autocorrelation sum is steadier on short series); the
    samples dropped as start-up (``truncated``) and kept; ``tau`` = kept (sem / sd)^2, the
    statistical inefficiency [samples] the error implies, and ``tau_acf`` the integrated
    autocorrelation time alone."""

    mean: float
    sem: float
    truncated: int
    kept: int
    tau: float
    tau_acf: float
    sem_blocking: float
    sem_acf: float

    @property
    def effective_samples(self) -> float:
        return self.kept / self.tau


def steady(values: np.ndarray, truncated: int | None = None) -> Steady:
    """Steady mean of ``values`` after dropping ``truncated`` samples (default: MSER-5's
    choice), with its standard error (see ``Steady``)."""
    values = np.asarray(values, dtype=float)
    d = mser_truncation(values) if truncated is None else int(truncated)
    kept = values[d:]
    sd = float(kept.std(ddof=1))
    tau_acf = integrated_autocorrelation_time(kept)
    sem_acf = sd * math.sqrt(tau_acf / len(kept))
    sem_blocking, _ = blocking_standard_error(kept)
    sem = max(sem_acf, sem_blocking)
    tau = len(kept) * (sem / sd) ** 2 if sd > 0 else 1.0
    return Steady(mean=float(kept.mean()), sem=sem, truncated=d, kept=len(kept), tau=tau, tau_acf=tau_acf,
                  sem_blocking=sem_blocking, sem_acf=sem_acf)


def agree(a: tuple[float, float], b: tuple[float, float], sigmas: float = AGREE_SIGMAS) -> bool:
    """Whether two (mean, sem) agree within ``sigmas`` combined standard errors."""
    return abs(a[0] - b[0]) <= sigmas * math.hypot(a[1], b[1])


# ----------------------------------------------------------------------------- running


def ensure_liggghts() -> str:
    """Path of the LIGGGHTS binary; installs the Debian package when it is missing (root)."""
    for name in ("liggghts", "lmp_auto"):
        found = shutil.which(name)
        if found:
            return found
    print("LIGGGHTS not found: installing the Debian package 'liggghts' (apt-get)", flush=True)
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    subprocess.run(["apt-get", "update", "-q"], check=True, env=env, stdout=subprocess.DEVNULL)
    subprocess.run(["apt-get", "install", "-y", "-q", "liggghts"], check=True, env=env, stdout=subprocess.DEVNULL)
    for name in ("liggghts", "lmp_auto"):
        found = shutil.which(name)
        if found:
            return found
    listing = subprocess.run(["dpkg", "-L", "liggghts"], capture_output=True, text=True).stdout
    raise SystemExit(f"installed 'liggghts' but found no binary; the package provides:\n{listing}")


def run_liggghts(binary: str, run_dir: Path, input_file: Path) -> tuple[float, float, float, str]:
    """Run LIGGGHTS in ``run_dir``; returns (process wall seconds, loop wall seconds, process
    CPU seconds, log text). The CPU time is the fairer figure on a shared machine."""
    cpu0 = _children_cpu()
    start = time.perf_counter()
    proc = subprocess.run(
        [binary, "-in", input_file.name, "-log", "log.liggghts", "-echo", "none", "-nocite"],
        cwd=run_dir,
        capture_output=True,
        text=True,
        errors="replace",
    )
    wall = time.perf_counter() - start
    logfile = run_dir / "log.liggghts"
    log = logfile.read_text(errors="replace") if logfile.exists() else ""
    if proc.returncode != 0 or "ERROR" in log:
        tail = "\n".join((log or proc.stdout + proc.stderr).splitlines()[-15:])
        raise SystemExit(f"LIGGGHTS failed in {run_dir} (exit {proc.returncode}):\n{tail}")
    return wall, loop_time(log), _children_cpu() - cpu0, log


def _children_cpu() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def check_path(binary: str, cfg: dict[str, Any], run_dir: Path, dt: float, seconds: float, dumps: int = 8) -> dict[str, Any]:
    """Run the bowl alone for ``seconds`` at ``dt``, dumping its mesh ``dumps`` times, and
    compare with planetmill's bowl_motion. Returns the errors and the tolerance."""

    steps = max(round(seconds / dt), dumps)
    every = max(steps // dumps, 1)
    steps = every * dumps
    inp = write_inputs(run_dir, cfg, dt, "path", every=every, steps=steps)
    run_liggghts(binary, run_dir, inp)
    return compare_dumped_path(cfg, run_dir, "path_", every, steps, dt)


def compare_dumped_path(cfg: dict[str, Any], run_dir: Path, prefix: str, every: int, steps: int, dt: float) -> dict[str, Any]:
    """Compare the STL dumps ``prefix<step>.stl`` in ``run_dir`` with planetmill's path."""
    from planetmill import _core

    step_list = list(range(0, steps + 1, every))
    times = np.array([s * dt for s in step_list])
    dumped = {float(t): read_stl(run_dir / f"{prefix}{s}.stl") for s, t in zip(step_list, times)}
    motion = _core.bowl_motion(cfg, times)
    tris = bowl_mesh(cfg["bowl_radius"], cfg["bowl_height"])
    err = path_errors(tris, dumped, motion, times)
    tol = path_tolerance(kinematics(cfg), polygon_radius(cfg["bowl_radius"], SIDE_SEGMENTS), dt)
    return {"times": times.tolist(), "max_error_m": float(err.max()), "tolerance_m": tol, "ok": bool(err.max() <= tol)}


def settled_state(cfg: dict[str, Any]) -> tuple[Any, np.ndarray]:
    """A planetmill Mill settled and then put at rest with no contact history (the state both
    codes start from), and its ball centres (lab frame, bowl at its start position)."""
    from planetmill import _core

    mill = _core.Mill(cfg)
    mill.settle()
    state = dict(mill.state())
    state["velocities"] = np.zeros_like(state["velocities"])
    state["spins"] = np.zeros_like(state["spins"])
    state["pair_index"] = np.zeros((0, 2), dtype=np.int64)
    state["pair_history"] = np.zeros((0, state["pair_history"].shape[1]))
    state["wall_history"] = np.zeros_like(state["wall_history"])
    mill.restore(state)
    mill.reset_ledger()
    return mill, np.array(mill.positions())


def start_turns(cfg: dict[str, Any], start_seconds: float) -> int:
    """Whole disc turns of at least ``start_seconds`` (0 for 0): after them the bowl centre is
    back at its start (0, -R) with velocity (V, 0), so LIGGGHTS' bowl can start there."""
    if start_seconds <= 0:
        return 0
    turn = 2 * math.pi / kinematics(cfg).w
    return math.ceil(start_seconds / turn - 1e-9)


def milled_state(cfg: dict[str, Any], turns: int, sample_interval: float) -> tuple[Any, np.ndarray, np.ndarray | None, np.ndarray | None, float]:
    """The shared start: planetmill's settled charge at rest (``turns`` = 0), or that charge
    after ``turns`` whole disc turns of planetmill milling, past the start-up (the bowl centre
    back at its start; the bowl's angle does not matter to an exact cylinder, so LIGGGHTS' mesh
    starts at angle 0), with its spins and contact history cleared. Returns the mill, the lab
    positions, velocities (None at rest), spins (None: zero) and the time t0 [s] at which the
    shared part starts."""
    mill, positions = settled_state(cfg)
    if turns == 0:
        return mill, positions, None, None, 0.0
    t0 = turns * 2 * math.pi / kinematics(cfg).w
    mill.run(t0, sample_interval)
    # LIGGGHTS 3.8 cannot set spins: both codes go on with the balls' positions and velocities,
    # zero spins and no contact history (the spins come back within milliseconds of sliding).
    state = dict(mill.state())
    state["spins"] = np.zeros_like(state["spins"])
    state["pair_index"] = np.zeros((0, 2), dtype=np.int64)
    state["pair_history"] = np.zeros((0, state["pair_history"].shape[1]))
    state["wall_history"] = np.zeros_like(state["wall_history"])
    mill.restore(state)
    mill.sample()  # the shared start, as restored, is the first sample of the shared part
    return mill, np.array(mill.positions()), np.array(mill.velocities()), None, float(mill.time)


def run_planetmill(mill: Any, seconds: float, sample_interval: float) -> dict[str, Any]:
    """Mill ``seconds`` from the prepared state; the series and the wall time of the run."""
    cpu0 = time.process_time()
    start = time.perf_counter()
    mill.run(seconds, sample_interval)
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu0
    s = {k: np.asarray(v) for k, v in dict(mill.series()).items()}
    return {"wall": wall, "cpu": cpu, "series": s}


def power_per_interval(time_s: np.ndarray, work: np.ndarray) -> np.ndarray:
    """Mean power [W] over each sampling interval from cumulative work samples."""
    return np.diff(work) / np.diff(time_s)


def hertz_dt(sample: float) -> float:
    """The step of a Hertz-Mindlin peer run [s]: planetmill's recommended dt for the default
    materials (``MillConfig(contact_law="hertz_mindlin", dt=None)``, docs/validation.md "The
    Hertz-Mindlin time step"), shortened to the next whole number of steps per ``sample``
    interval so that both codes sample at the same steps."""
    from planetmill import MillConfig

    recommended = MillConfig(contact_law="hertz_mindlin", dt=None).resolved().dt
    return sample / math.ceil(sample / recommended - 1e-9)


def parse_speeds(text: str) -> list[float]:
    """Disc speeds [r/min] from a comma-separated list ("200,300,400,500"); each finite and > 0,
    no repeats."""
    out: list[float] = []
    for part in text.split(","):
        try:
            v = float(part)
        except ValueError:
            raise ValueError(f"--speeds: {part.strip()!r} is not a number") from None
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"--speeds: {part.strip()} must be a finite number > 0 (r/min)")
        if v in out:
            raise ValueError(f"--speeds: {v:g} appears twice")
        out.append(v)
    return out


def liggghts_version(log: str) -> str:
    """The version line LIGGGHTS prints first ("LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, ...)")."""
    m = re.search(r"^LIGGGHTS \((.*)\)\s*$", log, flags=re.MULTILINE)
    return m.group(1) if m else "unknown"


def run_one_speed(binary: str, cfg: dict[str, Any], args: argparse.Namespace, run_dir: Path, every: int, argv: list[str] | None = None) -> dict[str, Any]:
    """Path check, shared settled start, LIGGGHTS run and planetmill run at one speed. The
    series are saved as ``series.npz`` and the run's facts as ``run.json`` in ``run_dir``, so
    that ``--reduce`` can redo the statistics without running again."""
    kin = kinematics(cfg)
    turn = 2 * math.pi / kin.w
    path = check_path(binary, cfg, run_dir / "path", args.path_dt, args.path_seconds or turn)
    print(f"[{cfg['speed_rpm']:g} r/min] path check (bowl alone, {args.path_seconds or turn:.3g} s at dt {args.path_dt:g}): "
          f"max node error {path['max_error_m']:.2e} m, tolerance {path['tolerance_m']:.2e} m: {'ok' if path['ok'] else 'FAILED'}", flush=True)
    if not path["ok"]:
        raise SystemExit("the LIGGGHTS bowl does not follow planetmill's path: no comparison")
    turns = start_turns(cfg, args.start_seconds)
    mill, positions, velocities, spins, t0 = milled_state(cfg, turns, args.sample)
    if turns:
        print(f"[{cfg['speed_rpm']:g} r/min] shared start: planetmill's charge after {turns} disc turns ({t0:.3f} s)", flush=True)
    steps = round(args.seconds / args.dt)
    steps -= steps % every
    seconds = steps * args.dt
    mesh_every = every * max(1, (steps // every) // 4)
    mill_dir = run_dir / "mill"
    inp = write_inputs(mill_dir, cfg, args.dt, "mill", positions=positions, steps=steps, every=every, mesh_every=mesh_every,
                       velocities=velocities, spins=spins)
    print(f"[{cfg['speed_rpm']:g} r/min] LIGGGHTS: {steps} steps ...", flush=True)
    l_wall, l_loop, l_cpu, log = run_liggghts(binary, mill_dir, inp)
    mesh_path = compare_dumped_path(cfg, mill_dir, "mesh_", mesh_every, steps, args.dt)
    p_steps, p_vals = read_ave_time(mill_dir / "power.txt")
    d_steps, frames = read_dump(mill_dir / "balls.dump")
    l_kin, l_rel = kinetic_energies(frames, d_steps * args.dt, cfg)
    pm_seconds = args.planetmill_seconds or seconds
    print(f"[{cfg['speed_rpm']:g} r/min] planetmill: {pm_seconds:g} s ...", flush=True)
    pm = run_planetmill(mill, pm_seconds, args.sample)
    s = pm["series"]
    if t0 > 0:  # the shared part only, on LIGGGHTS' clock (0 at the shared start)
        first = int(np.nonzero(s["time"] <= t0 + 0.5 * args.sample)[0][-1])  # the sample taken after the restore
        keep = np.arange(len(s["time"])) >= first
        s = {k: (v[keep] if getattr(v, "ndim", 0) == 1 and len(v) == len(keep) else v) for k, v in s.items()}
        s["time"] = s["time"] - t0
    np.savez(
        run_dir / "series.npz",
        liggghts_power_time=p_steps * args.dt,
        liggghts_power=p_vals,
        liggghts_kinetic_time=d_steps * args.dt,
        liggghts_kinetic=l_kin,
        liggghts_kinetic_rel=l_rel,
        planetmill_power_time=s["time"][1:],
        planetmill_power=power_per_interval(s["time"], s["wall_work"]),
        planetmill_kinetic_time=s["time"],
        planetmill_kinetic=s["kinetic"],
        planetmill_kinetic_rel=s["kinetic_rel"],
    )
    facts = {
        "command": "nice -n 10 python benches/liggghts_peer.py " + " ".join(argv or []),
        "speed_rpm": cfg["speed_rpm"],
        "contact_law": contact_law(cfg),
        "hertz_damping": cfg.get("hertz_damping") if contact_law(cfg) == "hertz_mindlin" else None,
        "dt": args.dt,
        "seconds": seconds,
        "planetmill_seconds": pm_seconds,
        "start_turns": turns,
        "start_time_s": t0,
        "steps": steps,
        "path_check": path,
        "path_check_during_run": mesh_path,
        "liggghts_version": liggghts_version(log),
        "side_segments": SIDE_SEGMENTS,
        "mesh_curvature_deg": MESH_CURVATURE_DEG,
        "planetmill_wall_s": pm["wall"],
        "planetmill_cpu_s": pm["cpu"],
        "liggghts_loop_s": l_loop,
        "liggghts_process_s": l_wall,
        "liggghts_cpu_s": l_cpu,
        # Of the shared part alone (a restore that clears the spins is not in the ledger).
        "planetmill_energy_residual": float(abs(s["residual"][-1] - s["residual"][0]) / abs(s["wall_work"][-1] - s["wall_work"][0])),
    }
    (run_dir / "run.json").write_text(json.dumps(facts, indent=2) + "\n")
    return facts


def steady_observables(
    power_time: np.ndarray, power: np.ndarray, kinetic_time: np.ndarray, kinetic: np.ndarray, kinetic_rel: np.ndarray, n_balls: int,
    cut_seconds: float | None = None,
) -> dict[str, Any]:
    """Steady power [W] (``power`` per sampling interval ending at ``power_time``) and kinetic
    energies per ball [J] (total ``kinetic``, ``kinetic_rel`` sampled at ``kinetic_time``): the
    start-up is dropped at the later of the MSER-5 truncations of power and of lab kinetic
    energy (or at ``cut_seconds`` of the series' time, if given), and every observable's mean
    over the rest carries its autocorrelation error. The old second-half block estimate is kept
    beside it."""
    tp, tk = np.asarray(power_time), np.asarray(kinetic_time)
    kin, rel = np.asarray(kinetic) / n_balls, np.asarray(kinetic_rel) / n_balls
    interval = float(tp[1] - tp[0])
    # A common start time for all observables: the later of the two MSER cuts, or the one asked for.
    if cut_seconds is None:
        t_cut = float(max(tp[mser_truncation(power)] - interval, tk[mser_truncation(kin)]))
    else:
        t_cut = float(tk[0] + cut_seconds)
    # Power intervals end at tp: keep those that start at or after t_cut.
    cut_p = int(np.searchsorted(tp - interval, t_cut - 1e-12, side="left"))
    cut_k = int(np.searchsorted(tk, t_cut - 1e-12, side="left"))
    sp, sk, sr = steady(power, cut_p), steady(kin, cut_k), steady(rel, cut_k)
    return {
        "window_s": [t_cut, float(tp[-1])],
        "truncation_s": t_cut,
        "power_w": [sp.mean, sp.sem],
        "power_tau_s": sp.tau * interval,
        "power_effective_samples": sp.effective_samples,
        "kinetic_per_ball_j": [sk.mean, sk.sem],
        "kinetic_rel_per_ball_j": [sr.mean, sr.sem],
        "second_half_blocks": {"power_w": list(block_stats(power)), "kinetic_per_ball_j": list(block_stats(kin))},
    }


def planetmill_steady(cfg: dict[str, Any], seconds: float, sample: float, cut_seconds: float | None = None) -> dict[str, Any]:
    """planetmill alone: settle (the config's seed places the balls), mill ``seconds`` from rest
    and reduce as the peer runs (the start-up cut by MSER-5, or the first ``cut_seconds`` of
    milling dropped). For long runs, other seeds and switched contact-law settings."""
    mill, _ = settled_state(cfg)
    pm = run_planetmill(mill, seconds, sample)
    s = pm["series"]
    out = steady_observables(s["time"][1:], power_per_interval(s["time"], s["wall_work"]), s["time"], s["kinetic"], s["kinetic_rel"], cfg["n_balls"],
                             cut_seconds)
    out.update(seed=cfg.get("seed"), seconds=seconds, cpu_s=pm["cpu"],
               energy_residual=float(abs(s["residual"][-1]) / abs(s["wall_work"][-1])))
    return out


def combine_replicas(values: list[tuple[float, float]]) -> tuple[float, float]:
    """Mean of independent replica estimates (mean, sem), inverse-variance weighted, and its
    error: the larger of the weighted error and the spread of the replica means over sqrt(k)
    (the charge can keep a state longer than one run shows, and then only the replicas'
    spread reveals it)."""
    w = np.array([1.0 / s**2 for _, s in values])
    m = np.array([v for v, _ in values])
    mean = float((w * m).sum() / w.sum())
    err = 1.0 / math.sqrt(w.sum())
    if len(m) > 1:
        err = max(err, float(m.std(ddof=1) / math.sqrt(len(m))))
    return mean, float(err)


def reduce_run(run_dir: Path, n_balls: int) -> dict[str, Any]:
    """Steady statistics of one speed's saved series (``series.npz``, ``run.json``): per code,
    the start-up is dropped at the later of the MSER-5 truncations of power and of lab kinetic
    energy, and every observable's mean over the rest carries its autocorrelation error.
    The old second-half block estimate is kept beside it."""
    facts = json.loads((run_dir / "run.json").read_text())
    z = np.load(run_dir / "series.npz")
    out: dict[str, Any] = dict(facts)
    for code in ("planetmill", "liggghts"):
        out[code] = steady_observables(
            z[f"{code}_power_time"], z[f"{code}_power"], z[f"{code}_kinetic_time"], z[f"{code}_kinetic"], z[f"{code}_kinetic_rel"], n_balls
        )
    a, b = out["planetmill"]["power_w"], out["liggghts"]["power_w"]
    out["power_gap_pct"] = [100.0 * (b[0] - a[0]) / a[0], 100.0 * math.hypot(b[1] / a[0], b[0] * a[1] / a[0] ** 2)]
    out["power_agree"] = agree(tuple(a), tuple(b))
    return out


def measured_csv(rows: list[dict[str, Any]], comments: list[str]) -> str:
    """The LIGGGHTS steady values as a measured-data CSV (python/planetmill/measured.py):
    ``speed_rpm, power_w, power_sd_w, kinetic_per_ball_j, kinetic_rel_per_ball_j``, with
    ``comments`` as leading ``#`` lines; power_sd_w is the standard error of the steady mean."""
    lines = [f"# {c}" for c in comments]
    lines.append("speed_rpm,power_w,power_sd_w,kinetic_per_ball_j,kinetic_rel_per_ball_j")
    for r in rows:
        lg = r["liggghts"]
        lines.append(
            f"{r['speed_rpm']:g},{lg['power_w'][0]:.5g},{lg['power_w'][1]:.3g},{lg['kinetic_per_ball_j'][0]:.5g},{lg['kinetic_rel_per_ball_j'][0]:.5g}"
        )
    return "\n".join(lines) + "\n"


def csv_comments(rows: list[dict[str, Any]], cfg: dict[str, Any], args: argparse.Namespace, argv: list[str]) -> list[str]:
    """How the CSV was made, for its ``#`` lines."""
    keys = ("n_balls", "ball_radius", "ball_density", "ball_kn", "ball_ks", "wall_kn", "wall_ks", "ball_friction", "wall_friction",
            "viscous_normal", "viscous_shear", "dashpot_mode", "local_damping", "rolling_friction", "speed_ratio", "kinematics",
            "disc_radius", "bowl_radius", "bowl_height", "gravity", "seed")
    if contact_law(cfg) == "hertz_mindlin":
        keys += ("contact_law", "ball_young", "ball_poisson", "ball_restitution", "wall_young", "wall_poisson", "wall_restitution",
                 "hertz_damping")
    config = ", ".join(f"{k}={cfg[k]}" for k in keys if k in cfg)
    out = [
        "Made by an independent DEM code: LIGGGHTS, the paper's 15-ball mill, no effect of planetmill's loop"
        if not cfg.get("rolling_friction") else
        f"Made by an independent DEM code: LIGGGHTS with its own rolling resistance (rolling_friction cdt, coefficientRollingFriction {cfg['rolling_friction']:g})",
        f"LIGGGHTS: {rows[0]['liggghts_version']} (Debian package liggghts, one MPI process)",
        *sorted({f"run: {r['command']}" for r in rows if r.get("command")}),
        "reduced by: python benches/liggghts_peer.py " + " ".join(argv),
        f"mill: {config}",
        (f"LIGGGHTS contact: model hooke/stiffness, tangential history, absolute_damping on, limitForce {limit_force(cfg['dashpot_mode'])}"
         if contact_law(cfg) == "linear" else
         f"LIGGGHTS contact: model hertz, tangential history, limitForce {limit_force(cfg['dashpot_mode'])} (planetmill: hertz_mindlin, "
         f"hertz_damping {cfg['hertz_damping']}; E, nu, e per type as ball_young, ball_poisson, ball_restitution, wall_*)")
        + (", rolling_friction cdt" if cfg.get("rolling_friction") else "") + "; bowl: STL mesh of 576 triangles moved by move/mesh",
        f"dt = {args.dt:g} s; LIGGGHTS milled {rows[0]['seconds']:g} s per speed from "
        + (f"planetmill's charge (seed {cfg.get('seed')}) after whole disc turns of milling (positions and velocities; spins and contact"
           " history zero: LIGGGHTS 3.8 cannot set spins), past the start-up: " + ", ".join(f"{r['speed_rpm']:g} r/min {r['start_turns']} turns = {r['start_time_s']:.3f} s" for r in rows)
           if rows[0].get("start_turns") else f"planetmill's settled charge at rest (seed {cfg.get('seed')})"),
        (
            "power: wall work rate from fix mesh/surface/stress, averaged over every step of each 1 ms; kinetic energy per ball (lab,"
            " and relative to the bowl) from 1 ms dumps, planetmill's definitions"
        ),
        (
            "steady values: start-up dropped at the later of the MSER-5 truncations (White 1997) of the 1 ms power and lab kinetic"
            " series; power_sd_w = standard error of the steady mean, the larger of automated blocking (Flyvbjerg-Petersen levels,"
            " Jonsson 2018 choice) and sd * sqrt(tau / n) with tau the integrated autocorrelation time (Sokal window, c = 5); it is the"
            " error of this window's mean, not the spread between charges (see tests/data/README.md)"
        ),
    ]
    for r in rows:
        lg = r["liggghts"]
        out.append(
            f"{r['speed_rpm']:g} r/min: window {lg['window_s'][0]:.3f}-{lg['window_s'][1]:.3f} s (truncation {lg['truncation_s']:.3f} s), "
            f"tau {1e3 * lg['power_tau_s']:.1f} ms, {lg['power_effective_samples']:.0f} effective samples"
        )
    return out


def planetmill_only(cfgs: list[dict[str, Any]], args: argparse.Namespace) -> int:
    """Steady planetmill runs at each speed and seed; prints them and their combined value."""
    seconds = args.planetmill_seconds or args.seconds
    rows = []
    for cfg in cfgs:
        reps = [planetmill_steady(dict(cfg, seed=cfg["seed"] + r), seconds, args.sample, args.cut_seconds) for r in range(args.replicas)]
        power = combine_replicas([tuple(r["power_w"]) for r in reps])
        kin = combine_replicas([tuple(r["kinetic_per_ball_j"]) for r in reps])
        rel = combine_replicas([tuple(r["kinetic_rel_per_ball_j"]) for r in reps])
        rows.append({"speed_rpm": cfg["speed_rpm"], "replicas": reps, "power_w": power, "kinetic_per_ball_j": kin, "kinetic_rel_per_ball_j": rel})
        for r in reps:
            print(f"{cfg['speed_rpm']:6g} seed {r['seed']:3d} window {r['window_s'][0]:.3f}-{r['window_s'][1]:.3f} s: power "
                  f"{r['power_w'][0]:.3f} +- {r['power_w'][1]:.3f} W (tau {1e3 * r['power_tau_s']:.1f} ms), KE/ball "
                  f"{r['kinetic_per_ball_j'][0]:.5f} +- {r['kinetic_per_ball_j'][1]:.5f} J, rel {r['kinetic_rel_per_ball_j'][0]:.5f} "
                  f"+- {r['kinetic_rel_per_ball_j'][1]:.5f} J, residual {r['energy_residual']:.1e}", flush=True)
        print(f"{cfg['speed_rpm']:6g} combined: power {power[0]:.3f} +- {power[1]:.3f} W, KE/ball {kin[0]:.5f} +- {kin[1]:.5f} J, "
              f"rel {rel[0]:.5f} +- {rel[1]:.5f} J", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"settings": args.set, "seconds": seconds, "cut_seconds": args.cut_seconds, "rows": rows}, indent=2) + "\n")
    return 0


def compare_table(rows: list[dict[str, Any]], planetmill: dict[str, Any], label: str) -> str:
    """A markdown table: per speed, LIGGGHTS' steady power and kinetic energy per ball against
    planetmill's long steady runs (``--planetmill-only`` JSON), and the power gap
    (LIGGGHTS - planetmill) / planetmill in % with its error."""
    by_speed = {float(r["speed_rpm"]): r for r in planetmill["rows"]}
    out = [f"planetmill: {label} ({planetmill['seconds']:g} s runs, settings {planetmill.get('settings') or 'default'})",
           "| speed [r/min] | LIGGGHTS power [W] | planetmill power [W] | gap [%] | LIGGGHTS KE/ball [J] | planetmill KE/ball [J] |",
           "|---|---|---|---|---|---|"]
    for r in rows:
        pm = by_speed.get(float(r["speed_rpm"]))
        if pm is None:
            continue
        reps = pm.get("replicas")
        # Combined again from the replicas, so that every table uses combine_replicas' rule.
        power = combine_replicas([tuple(x["power_w"]) for x in reps]) if reps else pm["power_w"]
        kb = combine_replicas([tuple(x["kinetic_per_ball_j"]) for x in reps]) if reps else pm["kinetic_per_ball_j"]
        (a, sa), (b, sb) = r["liggghts"]["power_w"], power
        gap, gap_err = 100 * (a - b) / b, 100 * math.hypot(sa / b, a * sb / b**2)
        ka = r["liggghts"]["kinetic_per_ball_j"]
        out.append(f"| {r['speed_rpm']:g} | {a:.2f} +- {sa:.2f} | {b:.2f} +- {sb:.2f} | {gap:+.1f} +- {gap_err:.1f} | "
                   f"{ka[0]:.4f} +- {ka[1]:.4f} | {kb[0]:.4f} +- {kb[1]:.4f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    global SIDE_SEGMENTS, MESH_CURVATURE_DEG  # the mesh options hold for every function of this run
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=0.6, help="milled time [s] (default 0.6)")
    p.add_argument("--dt", type=float, default=None,
                   help="time step of both codes [s] (default 2.5e-7 for the linear law; for hertz_mindlin planetmill's recommended dt "
                        "rounded down to a whole number of steps per --sample)")
    p.add_argument("--contact-law", choices=sorted(LIGGGHTS_MODELS), default="linear",
                   help="'linear' (LIGGGHTS hooke/stiffness, absolute dashpots; the default) or 'hertz_mindlin' (LIGGGHTS hertz, "
                        "planetmill's materials)")
    p.add_argument("--hertz-damping", choices=["liggghts", "exact"], default="liggghts",
                   help="planetmill's hertz_damping under --contact-law hertz_mindlin (default liggghts: LIGGGHTS' own coefficient)")
    p.add_argument("--speed", type=float, default=400.0, help="disc speed [r/min] (default 400)")
    p.add_argument("--speeds", type=str, default=None, help="several disc speeds [r/min], comma-separated (overrides --speed)")
    p.add_argument("--viscous", type=float, default=0.3, help="V_dn = V_ds, critical-damping ratio (default 0.3)")
    p.add_argument("--dashpot-mode", type=int, default=2, choices=[0, 1, 2, 3], help="planetmill dp_mode; LIGGGHTS limitForce on for 1, 3 (default 2)")
    p.add_argument("--rolling-friction", type=float, default=0.0,
                   help="rolling resistance mu_r: LIGGGHTS rolling_friction cdt, planetmill rolling_friction (default 0: off)")
    p.add_argument("--sample", type=float, default=1e-3, help="sampling interval of power and energy [s] (default 1e-3)")
    p.add_argument("--seed", type=int, default=1, help="planetmill's placement seed of the shared charge (default 1)")
    p.add_argument("--settle", type=float, default=0.3, help="planetmill settle time before milling [s] (default 0.3)")
    p.add_argument("--start-seconds", type=float, default=0.0,
                   help="start both codes from planetmill's charge after this many seconds of milling, rounded up to whole disc turns (default 0: at rest after settling)")
    p.add_argument("--planetmill-seconds", type=float, default=None, help="milled time of the planetmill run [s] (default: --seconds)")
    p.add_argument("--path-seconds", type=float, default=None, help="simulated time of the bowl-alone path check [s] (default: one disc turn)")
    p.add_argument("--path-dt", type=float, default=1e-5, help="time step of the path check [s] (default 1e-5)")
    p.add_argument("--workdir", type=Path, default=None, help="keep LIGGGHTS files here (default: a temporary directory)")
    p.add_argument("--reduce", action="store_true", help="do not run: redo the statistics of the runs saved in --workdir")
    p.add_argument("--planetmill-only", action="store_true", help="no LIGGGHTS: steady planetmill runs (--planetmill-seconds, --replicas, --set)")
    p.add_argument("--replicas", type=int, default=1, help="planetmill-only: seeds seed, seed+1, ... (default 1)")
    p.add_argument("--cut-seconds", type=float, default=None,
                   help="planetmill-only: drop this much milled time as start-up instead of the MSER-5 cut (docs/peer.md: 0.45 s at 400 r/min)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="planetmill-only: an extra planetmill config setting (repeatable)")
    p.add_argument("--side-segments", type=int, default=SIDE_SEGMENTS,
                   help=f"side polygon of LIGGGHTS' bowl mesh: segments around (default {SIDE_SEGMENTS}; the facets' corrugation falls as 1/N^2)")
    p.add_argument("--mesh-curvature", type=float, default=None, metavar="DEG",
                   help="LIGGGHTS' 'curvature' of the bowl mesh [deg]: facets bent by less are coplanar, one contact between them "
                        "(default LIGGGHTS' own, 0.256 deg)")
    p.add_argument("--json", type=Path, default=None, help="also write the results to this JSON file")
    p.add_argument("--compare", type=Path, action="append", default=[], metavar="JSON",
                   help="with --reduce: also compare LIGGGHTS with these --planetmill-only results (long steady runs), one table row per speed")
    p.add_argument("--csv", type=Path, default=None, help="write LIGGGHTS' steady values as a measured-data CSV (planetmill loop format)")
    args = p.parse_args(argv)
    if args.dt is None:
        args.dt = 2.5e-7 if args.contact_law == "linear" else hertz_dt(args.sample)
    for name in ("seconds", "dt", "speed", "sample", "path_dt"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            p.error(f"--{name.replace('_', '-')} = {v}: a finite number > 0")
    if args.planetmill_seconds is not None and not (math.isfinite(args.planetmill_seconds) and args.planetmill_seconds > 0):
        p.error(f"--planetmill-seconds = {args.planetmill_seconds}: a finite number > 0")
    if not (math.isfinite(args.start_seconds) and args.start_seconds >= 0):
        p.error(f"--start-seconds = {args.start_seconds}: a finite number >= 0")
    if not (math.isfinite(args.viscous) and args.viscous >= 0):
        p.error(f"--viscous = {args.viscous}: a finite number >= 0")
    if not (math.isfinite(args.rolling_friction) and args.rolling_friction >= 0):
        p.error(f"--rolling-friction = {args.rolling_friction}: a finite number >= 0")
    if args.side_segments < 3:
        p.error(f"--side-segments = {args.side_segments}: at least 3")
    SIDE_SEGMENTS = args.side_segments
    if args.mesh_curvature is not None and not (0 < args.mesh_curvature < 60):
        p.error(f"--mesh-curvature = {args.mesh_curvature}: LIGGGHTS allows 0 < curvature < 60 [deg]")
    MESH_CURVATURE_DEG = args.mesh_curvature
    if args.reduce and args.workdir is None:
        p.error("--reduce needs --workdir (the directory of the saved runs)")
    every = round(args.sample / args.dt)
    if every < 1 or abs(every * args.dt - args.sample) > 1e-9 * args.sample:
        p.error(f"--sample = {args.sample} must be a whole number of steps of --dt = {args.dt}")
    try:
        speeds = parse_speeds(args.speeds) if args.speeds is not None else [args.speed]
    except ValueError as e:
        p.error(str(e))

    if args.cut_seconds is not None and not (math.isfinite(args.cut_seconds) and args.cut_seconds >= 0):
        p.error(f"--cut-seconds = {args.cut_seconds}: a finite number >= 0")
    if args.replicas < 1:
        p.error(f"--replicas = {args.replicas}: at least 1")
    extra: dict[str, Any] = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            p.error(f"--set {item!r}: KEY=VALUE")
        try:
            extra[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            extra[key.strip()] = value
    if extra and not args.planetmill_only:
        p.error("--set is for --planetmill-only runs (LIGGGHTS' contact law is fixed by its input files)")

    from planetmill import MillConfig
    from planetmill.exceptions import PlanetmillError

    law_settings: dict[str, Any] = {}
    if args.contact_law == "hertz_mindlin":
        law_settings = {"contact_law": "hertz_mindlin", "hertz_damping": args.hertz_damping}
    cfgs = []
    for speed in speeds:
        try:
            cfg_obj = MillConfig(
                speed_rpm=speed,
                local_damping=0.0,
                viscous_normal=args.viscous,
                viscous_shear=args.viscous,
                dashpot_mode=args.dashpot_mode,
                rolling_friction=args.rolling_friction,
                dt=args.dt,
                settle_seconds=args.settle,
                seed=args.seed,
                **law_settings,
                **extra,
            ).resolved()
        except (PlanetmillError, TypeError) as e:
            p.error(str(e))
        cfgs.append(cfg_obj.core_dict())
    if args.planetmill_only:
        return planetmill_only(cfgs, args)
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="liggghts_peer_"))
    workdir.mkdir(parents=True, exist_ok=True)
    run_dirs = [workdir / f"speed_{speed:g}" for speed in speeds]
    if not args.reduce:
        binary = ensure_liggghts()
        law = ("linear" if args.contact_law == "linear" else f"hertz_mindlin, hertz_damping {args.hertz_damping}")
        print(f"planetmill vs LIGGGHTS: {', '.join(f'{s:g}' for s in speeds)} r/min, {law}, V = {args.viscous:g}, dt = {args.dt:g} s, "
              f"{args.seconds:g} s milled, dashpot mode {args.dashpot_mode} (limitForce {limit_force(args.dashpot_mode)}), "
              f"rolling friction {args.rolling_friction:g}; files in {workdir}", flush=True)
        for cfg, run_dir in zip(cfgs, run_dirs):
            run_one_speed(binary, cfg, args, run_dir, every, argv)
    rows = [reduce_run(run_dir, cfgs[0]["n_balls"]) for run_dir in run_dirs]

    print()
    print(f"{'speed':>6s} {'code':>10s} {'window [s]':>13s} {'power [W]':>16s} {'tau [ms]':>8s} {'KE/ball lab [J]':>20s} {'KE/ball rel [J]':>20s}")
    for r in rows:
        for code in ("planetmill", "liggghts"):
            c = r[code]
            print(f"{r['speed_rpm']:6g} {code:>10s} {c['window_s'][0]:6.3f}-{c['window_s'][1]:6.3f} "
                  f"{c['power_w'][0]:8.3f} +- {c['power_w'][1]:5.2f} {1e3 * c['power_tau_s']:8.1f} "
                  f"{c['kinetic_per_ball_j'][0]:10.5f} +- {c['kinetic_per_ball_j'][1]:7.5f} "
                  f"{c['kinetic_rel_per_ball_j'][0]:10.5f} +- {c['kinetic_rel_per_ball_j'][1]:7.5f}")
        g = r["power_gap_pct"]
        print(f"{'':6s} LIGGGHTS - planetmill: {g[0]:+.1f} +- {g[1]:.1f} % of planetmill's power "
              f"({'agree' if r['power_agree'] else 'DIFFER'} within {AGREE_SIGMAS:g} sigma); LIGGGHTS {r['liggghts_cpu_s']:.0f} s CPU, "
              f"planetmill {r['planetmill_cpu_s']:.1f} s CPU, energy residual {r['planetmill_energy_residual']:.1e}")
    print("steady values: MSER-5 truncation; standard errors: the larger of automated blocking and the autocorrelation sum")
    for path in args.compare:
        print()
        print(compare_table(rows, json.loads(path.read_text()), str(path)))
    if args.json:
        args.json.write_text(json.dumps({"rows": rows}, indent=2) + "\n")
    if args.csv:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        args.csv.write_text(measured_csv(rows, csv_comments(rows, cfgs[0], args, argv)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
