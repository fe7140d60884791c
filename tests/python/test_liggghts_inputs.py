"""The LIGGGHTS peer benchmark's pure-Python parts (benches/liggghts_peer.py): the bowl mesh,
the STL writer, the input files, the bowl-path check and the power and energy reductions.
None of these tests needs LIGGGHTS."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from planetmill import MillConfig, _core

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("liggghts_peer", ROOT / "benches" / "liggghts_peer.py")
lp = importlib.util.module_from_spec(_spec)
sys.modules["liggghts_peer"] = lp
_spec.loader.exec_module(lp)

R_BOWL, H_BOWL = 0.03725, 0.0867


def paper_cfg(**kw):
    base = {"speed_rpm": 400.0, "local_damping": 0.0, "viscous_normal": 0.3, "viscous_shear": 0.3, "dashpot_mode": 2, "dt": 2.5e-7}
    base.update(kw)
    return MillConfig(**base).core_dict()


# ----------------------------------------------------------------------------- mesh


def test_polygon_facets_sit_at_the_bowl_radius_on_average():
    n = 272
    a = lp.polygon_radius(R_BOWL, n)
    h = math.pi / n
    theta = np.linspace(-h, h, 200001)
    dist = a * math.cos(h) / np.cos(theta)  # distance from the axis to the facet along theta
    assert np.trapezoid(dist, theta) / (2 * h) == pytest.approx(R_BOWL, rel=1e-10)
    # The facet middle is inside the cylinder and the vertices outside it.
    assert a * math.cos(h) < R_BOWL < a


def test_bowl_mesh_has_576_inward_triangles_on_the_bowl():
    tris = lp.bowl_mesh(R_BOWL, H_BOWL)
    assert tris.shape == (576, 3, 3)
    normals = lp.facet_normals(tris)
    side = tris[: 2 * lp.SIDE_SEGMENTS]
    r = np.hypot(side[..., 0], side[..., 1])
    assert np.allclose(r, lp.polygon_radius(R_BOWL, lp.SIDE_SEGMENTS), rtol=1e-14)
    assert set(np.unique(side[..., 2]).round(12)) == {0.0, round(H_BOWL, 12)}
    centroid = side.mean(axis=1)
    # Side normals horizontal, towards the axis.
    ns = normals[: 2 * lp.SIDE_SEGMENTS]
    assert np.allclose(ns[:, 2], 0.0, atol=1e-14)
    assert np.all(np.einsum("ij,ij->i", ns[:, :2], centroid[:, :2]) < 0)
    caps = tris[2 * lp.SIDE_SEGMENTS :]
    nc = normals[2 * lp.SIDE_SEGMENTS :]
    bottom = np.all(caps[..., 2] == 0.0, axis=1)
    lid = np.all(caps[..., 2] == H_BOWL, axis=1)
    assert bottom.sum() == lid.sum() == lp.CAP_SEGMENTS
    assert np.allclose(nc[bottom], [0, 0, 1]) and np.allclose(nc[lid], [0, 0, -1])
    # Each cap covers every point a ball can touch (within radius - ball radius).
    assert R_BOWL * math.cos(math.pi / lp.CAP_SEGMENTS) > R_BOWL - 0.01 + 1e-3
    # Areas: the caps' fans cover the inscribed 16-gon, the side the polygon's perimeter x H.
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    a = lp.polygon_radius(R_BOWL, lp.SIDE_SEGMENTS)
    assert area[: 2 * lp.SIDE_SEGMENTS].sum() == pytest.approx(2 * lp.SIDE_SEGMENTS * a * math.sin(math.pi / lp.SIDE_SEGMENTS) * H_BOWL, rel=1e-12)
    assert area[2 * lp.SIDE_SEGMENTS :][bottom].sum() == pytest.approx(0.5 * lp.CAP_SEGMENTS * R_BOWL**2 * math.sin(2 * math.pi / lp.CAP_SEGMENTS), rel=1e-12)


def test_bowl_mesh_refuses_degenerate_input():
    with pytest.raises(ValueError, match="side_segments"):
        lp.bowl_mesh(R_BOWL, H_BOWL, side_segments=2)
    with pytest.raises(ValueError, match="radius"):
        lp.bowl_mesh(-1.0, H_BOWL)


def test_stl_round_trip(tmp_path):
    tris = lp.bowl_mesh(R_BOWL, H_BOWL, side_segments=8, cap_segments=4) + np.array([0.0, -0.0625, 0.0])
    p = tmp_path / "b.stl"
    lp.write_stl(p, tris)
    back = lp.read_stl(p)
    assert np.array_equal(back, tris)
    text = p.read_text().splitlines()
    assert text[0] == "solid bowl" and text[-1] == "endsolid bowl"
    normals = np.array([line.split()[2:5] for line in text if "facet normal" in line], dtype=float)
    assert np.allclose(normals, lp.facet_normals(tris), atol=1e-11)


def test_read_stl_refuses_a_file_without_triangles(tmp_path):
    p = tmp_path / "x.stl"
    p.write_text("solid x\nendsolid x\n")
    with pytest.raises(ValueError, match="not an ASCII STL"):
        lp.read_stl(p)


# ----------------------------------------------------------------------------- contact law


def test_contact_coefficients_by_hand():
    cc = lp.contact_coefficients(paper_cfg())
    m = 2650.0 * 4.0 / 3.0 * math.pi * 0.01**3  # 0.01110 kg
    assert cc.mass == pytest.approx(m, rel=1e-15)
    # 2.8e9 per entity in series: 1.4e9 N/m at every contact, normal and shear.
    for k in (cc.kn_bb, cc.kn_bw, cc.kt_bb, cc.kt_bw):
        assert k == pytest.approx(1.4e9, rel=1e-15)
    # c = 2 beta sqrt(m_c k): m/2 ball-ball, m ball-wall; beta = 0.3.
    assert cc.gn_bb == pytest.approx(0.6 * math.sqrt(m / 2 * 1.4e9), rel=1e-14)
    assert cc.gn_bw == pytest.approx(0.6 * math.sqrt(m * 1.4e9), rel=1e-14)
    assert cc.gn_bb == pytest.approx(1672.6, rel=1e-4) and cc.gn_bw == pytest.approx(2365.4, rel=1e-4)
    assert cc.gt_bb == cc.gn_bb and cc.gt_bw == cc.gn_bw
    assert cc.mu_bb == cc.mu_bw == 0.3


def test_contact_coefficients_follow_the_liner_overrides():
    cc = lp.contact_coefficients(paper_cfg(liner_friction=0.1, liner_viscous=0.6, wall_kn=1.4e9))
    m = lp.ball_mass(paper_cfg())
    assert cc.mu_bw == 0.1 and cc.mu_bb == 0.3
    k_bw = 2.8e9 * 1.4e9 / (4.2e9)
    assert cc.kn_bw == pytest.approx(k_bw, rel=1e-15)
    assert cc.gn_bw == pytest.approx(1.2 * math.sqrt(m * k_bw), rel=1e-14)
    assert cc.gn_bb == pytest.approx(0.6 * math.sqrt(m / 2 * 1.4e9), rel=1e-14)


def test_limit_force_matches_the_dashpot_mode():
    assert [lp.limit_force(m) for m in (0, 1, 2, 3)] == ["off", "on", "off", "on"]
    with pytest.raises(ValueError, match="dashpot_mode"):
        lp.limit_force(4)


# ----------------------------------------------------------------------------- input files


def _fix_values(text, fix_id):
    line = next(l for l in text.splitlines() if l.split()[:2] == ["fix", fix_id])
    return [float(x) for x in line.split()[7:]]  # fix ID all property/global NAME peratomtypepair 2 ...


@pytest.mark.parametrize("mode", [0, 1, 2, 3])
def test_mill_input_carries_planetmill_values(tmp_path, mode):
    cfg = paper_cfg(dashpot_mode=mode)
    rng = np.random.default_rng(3)
    pos = rng.uniform(-0.05, 0.05, size=(15, 3))
    inp = lp.write_inputs(tmp_path, cfg, 2.5e-7, "mill", positions=pos, steps=4000, every=400, mesh_every=2000)
    text = inp.read_text()
    common = (tmp_path / "common.in").read_text()
    assert "@{" not in text and "@{" not in common
    cc = lp.contact_coefficients(cfg)
    assert _fix_values(text, "kn") == [cc.kn_bb, cc.kn_bw, cc.kn_bw, cc.kn_bw]
    assert _fix_values(text, "gn") == [cc.gn_bb, cc.gn_bw, cc.gn_bw, cc.gn_bw]
    assert _fix_values(text, "gt") == [cc.gt_bb, cc.gt_bw, cc.gt_bw, cc.gt_bw]
    assert _fix_values(text, "mu") == [0.3] * 4
    want = "on" if mode in (1, 3) else "off"
    assert text.count(f"limitForce {want}") == 2  # pair style and wall
    # The charge, exactly.
    atoms = [l.split() for l in text.splitlines() if l.startswith("create_atoms")]
    assert np.array_equal(np.array([a[3:6] for a in atoms], dtype=float), pos)
    assert "run             4000" in text
    # Kinematics: V = R w, w = 2 pi 400/60, spin -1.82 w, start centre (0, -R).
    w = 400 * 2 * math.pi / 60
    assert f"variable        vx equal {0.0625 * w!r}*cos({w!r}*time)" in common
    assert f"variable        om equal {-1.82 * w!r}" in common
    assert "rotate/variable origin 0.0 -0.0625 0.0 axis 0 0 1" in common
    assert "timestep        2.5e-07" in common
    # The bowl file is the mesh at its start position.
    stl = lp.read_stl(tmp_path / "bowl.stl")
    assert np.allclose(stl, lp.bowl_mesh(R_BOWL, H_BOWL) + [0.0, -0.0625, 0.0], atol=1e-15)


def test_mill_input_refuses_the_wrong_charge(tmp_path):
    with pytest.raises(ValueError, match="positions"):
        lp.write_inputs(tmp_path, paper_cfg(), 2.5e-7, "mill", positions=np.zeros((14, 3)), steps=10, every=1, mesh_every=5)


def test_fill_names_a_missing_field():
    with pytest.raises(KeyError, match="speed"):
        lp.fill("run @{steps} at @{speed}", {"steps": 3})
    assert lp.fill("a @@{x} @{y}", {"y": 0.5}) == "a @{x} 0.5"


def test_kinematics_refuses_a_ramp():
    with pytest.raises(ValueError, match="ramp_seconds"):
        lp.kinematics(paper_cfg(ramp_seconds=0.1))


# ----------------------------------------------------------------------------- path check


def _moved(tris, t, spin_factor=-1.82, carried=True, w=400 * 2 * math.pi / 60, R=0.0625):
    """Meshes moved by hand (closed form, independent of planetmill): the centre on the disc
    circle c = R (sin wt, -cos wt), the bowl turned by spin_factor w t about its own axis
    (carried = True) or about the fixed start centre (0, -R) (carried = False)."""
    c = np.array([R * math.sin(w * t), -R * math.cos(w * t), 0.0])
    a = spin_factor * w * t
    rot = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    if carried:
        return tris @ rot.T + c
    c0 = np.array([0.0, -R, 0.0])
    return (tris + c - c0) @ rot.T + c0


def test_path_check_accepts_the_paper_motion_and_rejects_wrong_ones():
    cfg = paper_cfg()
    tris = lp.bowl_mesh(R_BOWL, H_BOWL, side_segments=24, cap_segments=6)
    times = np.linspace(0.0, 0.15, 7)
    motion = _core.bowl_motion(cfg, times)
    tol = lp.path_tolerance(lp.kinematics(cfg), R_BOWL, 2.5e-7)
    good = {float(t): _moved(tris, t) for t in times}
    assert lp.path_errors(tris, good, motion, times).max() < 1e-12
    # Disc-relative spin, (1 - 1.82) w: wrong for the paper's reading.
    rel = {float(t): _moved(tris, t, spin_factor=-0.82) for t in times}
    assert lp.path_errors(tris, rel, motion, times).max() > 100 * tol
    # Spin about the start centre, the origin not carried by the first mover.
    fixed = {float(t): _moved(tris, t, carried=False) for t in times}
    assert lp.path_errors(tris, fixed, motion, times).max() > 100 * tol
    # A lag of one step at dt stays within the tolerance, ten steps do not.
    dt = 2.5e-7
    lag1 = {float(t): _moved(tris, max(t - dt, 0.0)) for t in times}
    lag10 = {float(t): _moved(tris, max(t - 10 * dt, 0.0)) for t in times}
    assert lp.path_errors(tris, lag1, motion, times).max() < tol
    assert lp.path_errors(tris, lag10, motion, times).max() > tol


def test_path_tolerance_is_one_step_of_the_fastest_node_plus_dump_rounding():
    kin = lp.kinematics(paper_cfg())
    w = 400 * 2 * math.pi / 60
    v_max = 0.0625 * w + 1.82 * w * R_BOWL * 1.01
    assert lp.path_tolerance(kin, R_BOWL, 1e-6) == pytest.approx(v_max * 1e-6 + 5e-7, rel=1e-12)


# ----------------------------------------------------------------------------- power and energy


def test_mesh_power_is_the_work_rate_of_the_wall_on_the_balls():
    # Random contact forces on balls at random points of a bowl with centre c, velocity V and
    # spin s: the power the wall puts in is sum f_i . (V + s z x (x_i - c)). The mesh feels
    # -f_i; its torque is taken about the (moving) centre.
    rng = np.random.default_rng(7)
    c = np.array([0.03, -0.05, 0.0])
    V = np.array([1.3, -2.1, 0.0])
    s = -76.2
    x = c + rng.normal(scale=0.03, size=(20, 3))
    f = rng.normal(scale=50.0, size=(20, 3))
    r = x - c
    v_wall = V + s * np.stack([-r[:, 1], r[:, 0], np.zeros(20)], axis=1)
    expected = np.einsum("ij,ij->", f, v_wall)
    F_mesh = -f.sum(axis=0)
    T_mesh = np.cross(r, -f).sum(axis=0)
    got = lp.mesh_power(F_mesh[None, :], np.array([T_mesh[2]]), V[None, :], s)
    assert got[0] == pytest.approx(expected, rel=1e-12)
    # Hand values: force alone, torque alone.
    assert lp.mesh_power(np.array([[1.0, 2.0, 9.0]]), np.array([0.0]), np.array([[3.0, 4.0, 0.0]]), 5.0)[0] == -11.0
    assert lp.mesh_power(np.zeros((1, 3)), np.array([-5.0]), np.zeros((1, 3)), 2.0)[0] == 10.0


def test_kinetic_energy_of_balls_carried_by_the_bowl_and_at_rest():
    cfg = paper_cfg()
    kin = lp.kinematics(cfg)
    m = lp.ball_mass(cfg)
    inertia = 0.4 * m * 0.01**2
    t = np.array([0.0123, 0.2])
    rng = np.random.default_rng(1)
    frames = np.zeros((2, 15, 9))
    for k, tk in enumerate(t):
        phi = kin.w * tk
        c = np.array([0.0625 * math.sin(phi), -0.0625 * math.cos(phi), 0.0])
        x = c + rng.uniform(-0.02, 0.02, size=(15, 3))
        r = x - c
        v = np.array([kin.V * math.cos(phi), kin.V * math.sin(phi), 0.0]) + kin.spin * np.stack([-r[:, 1], r[:, 0], np.zeros(15)], 1)
        frames[k, :, 0:3] = x
        frames[k, :, 3:6] = v
        frames[k, :, 8] = kin.spin
    lab, rel = lp.kinetic_energies(frames, t, cfg)
    assert np.allclose(rel, 0.0, atol=1e-12)
    expected = 0.5 * m * (frames[..., 3:6] ** 2).sum(axis=(1, 2)) + 15 * 0.5 * inertia * kin.spin**2
    assert np.allclose(lab, expected, rtol=1e-13)
    # At rest in the lab: the relative energy is the bowl's rigid motion seen by the balls.
    rest = frames.copy()
    rest[..., 3:9] = 0.0
    lab0, rel0 = lp.kinetic_energies(rest, t, cfg)
    assert np.all(lab0 == 0.0)
    assert np.allclose(rel0, expected, rtol=1e-13)


def test_kinetic_energies_match_planetmill_on_a_running_mill():
    cfg = paper_cfg(settle_seconds=0.005)
    mill = _core.Mill(cfg)
    mill.run(0.003, 0.0)
    frames = np.concatenate([np.array(mill.positions()), np.array(mill.velocities()), np.array(mill.spins())], axis=1)[None]
    lab, rel = lp.kinetic_energies(frames, np.array([mill.time]), cfg)
    assert lab[0] == pytest.approx(mill.kinetic_lab(), rel=1e-12)
    assert rel[0] == pytest.approx(mill.kinetic_bowl(), rel=1e-12)


def test_settled_state_is_at_rest_with_no_history():
    cfg = paper_cfg(settle_seconds=0.01)
    mill, pos = lp.settled_state(cfg)
    assert pos.shape == (15, 3) and np.isfinite(pos).all()
    assert mill.kinetic_lab() == 0.0
    state = dict(mill.state())
    assert len(state["pair_index"]) == 0 and not state["wall_history"].any()
    assert mill.time == 0.0 and mill.is_milling
    # Balls sit inside the bowl (bowl frame): above the bottom, within the cylinder.
    pb = np.array(mill.positions_bowl())
    assert np.all(np.hypot(pb[:, 0], pb[:, 1]) <= R_BOWL - 0.01 + 1e-5)
    assert np.all(pb[:, 2] >= 0.01 - 1e-5)


# ----------------------------------------------------------------------------- outputs


def test_read_dump_sorts_by_id_and_picks_columns(tmp_path):
    header = "ITEM: ATOMS vx id x y z vy vz omegax omegay omegaz"
    frames = []
    for step in (0, 400):
        frames += ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS", "2", "ITEM: BOX BOUNDS ff ff ff", "0 1", "0 1", "0 1", header]
        frames += [f"{step + 5} 2 0.2 0.3 0.4 6 7 8 9 10", f"{step + 1} 1 0.1 0.2 0.3 2 3 4 5 6"]
    p = tmp_path / "d.dump"
    p.write_text("\n".join(frames) + "\n")
    steps, data = lp.read_dump(p)
    assert steps.tolist() == [0, 400]
    assert data.shape == (2, 2, 9)
    assert data[1, 0].tolist() == [0.1, 0.2, 0.3, 401, 2, 3, 4, 5, 6]
    assert data[0, 1].tolist() == [0.2, 0.3, 0.4, 5, 6, 7, 8, 9, 10]


def test_read_ave_time_and_loop_time(tmp_path):
    p = tmp_path / "power.txt"
    p.write_text("# Time-averaged data for fix power\n# TimeStep v_power\n4000 890.1\n8000 -5.2\n")
    steps, values = lp.read_ave_time(p)
    assert steps.tolist() == [4000, 8000] and values.tolist() == [890.1, -5.2]
    log = "Setting up run\nLoop time of 1.5 on 1 procs for 10 steps\n...\nLoop time of 12.25 on 1 procs for 20 steps"
    assert lp.loop_time(log) == 12.25
    with pytest.raises(ValueError, match="did not finish"):
        lp.loop_time("ERROR: something")


def test_block_stats_on_synthetic_blocks():
    # First half: junk the statistics must ignore; second half: 8 blocks of 5 equal values.
    means = np.array([1.0, 3.0, 2.0, 4.0, 2.0, 3.0, 1.0, 0.0])
    series = np.concatenate([np.full(40, 1e6), np.repeat(means, 5)])
    mean, sem = lp.block_stats(series)
    assert mean == pytest.approx(2.0, rel=1e-15)
    assert sem == pytest.approx(np.std(means, ddof=1) / math.sqrt(8), rel=1e-14)
    assert math.isnan(lp.block_stats(np.ones(10))[0])
    assert lp.agree((1.0, 0.1), (1.25, 0.1)) and not lp.agree((1.0, 0.1), (1.3, 0.1))


def test_power_per_interval():
    t = np.array([0.0, 0.001, 0.002, 0.004])
    w = np.array([0.0, 0.05, 0.08, 0.18])
    assert lp.power_per_interval(t, w) == pytest.approx([50.0, 30.0, 50.0])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--seconds", "-1"], "--seconds"),
        (["--dt", "nan"], "--dt"),
        (["--viscous", "-0.1"], "--viscous"),
        (["--sample", "1.1e-7"], "--sample"),
        (["--rolling-friction", "-0.01"], "--rolling-friction"),
        (["--speeds", "200,abc"], "--speeds"),
        (["--planetmill-seconds", "0"], "--planetmill-seconds"),
        (["--reduce"], "--reduce needs --workdir"),
        (["--side-segments", "2"], "--side-segments"),
        (["--mesh-curvature", "60"], "--mesh-curvature"),
        (["--mesh-curvature", "0"], "--mesh-curvature"),
    ],
)
def test_bad_options_exit_2_before_anything_runs(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        lp.main(argv)
    assert e.value.code == 2
    assert message in capsys.readouterr().err


# ----------------------------------------------------------------------------- rolling resistance


def test_rolling_resistance_is_off_unless_asked_for(tmp_path):
    off = lp.rolling_values(paper_cfg())
    assert off["rolling_model"] == "" and off["rolling_coefficient"].startswith("#")
    pos = np.random.default_rng(3).uniform(-0.05, 0.05, size=(15, 3))
    text = lp.write_inputs(tmp_path, paper_cfg(), 2.5e-7, "mill", positions=pos, steps=10, every=1, mesh_every=5).read_text()
    assert "rolling_friction" not in text and "coefficientRollingFriction" not in text


def test_rolling_resistance_reaches_both_contact_kinds(tmp_path):
    pos = np.random.default_rng(3).uniform(-0.05, 0.05, size=(15, 3))
    text = lp.write_inputs(tmp_path, paper_cfg(rolling_friction=0.05), 2.5e-7, "mill", positions=pos, steps=10, every=1, mesh_every=5).read_text()
    # LIGGGHTS' constant directional torque in the pair style and in the wall, one coefficient.
    assert text.count("tangential history rolling_friction cdt ") == 2
    assert _fix_values(text, "mur") == [0.05] * 4
    line = next(l for l in text.splitlines() if l.startswith("fix             mur"))
    assert "property/global coefficientRollingFriction peratomtypepair 2" in line
    with pytest.raises(ValueError, match="rolling_friction"):
        lp.rolling_values({"rolling_friction": -0.1})


# ----------------------------------------------------------------------------- steady statistics


def _ar1(phi, n, seed, sigma=1.0):
    """AR(1) x_t = phi x_{t-1} + e_t: integrated autocorrelation time (1 + phi) / (1 - phi)."""
    rng = np.random.default_rng(seed)
    e = rng.normal(scale=sigma, size=n)
    x = np.empty(n)
    x[0] = e[0] / math.sqrt(1 - phi * phi)
    for i in range(1, n):
        x[i] = phi * x[i - 1] + e[i]
    return x


def test_mser_by_hand():
    # Batches of one: dropping the first value leaves a constant, whose MSER statistic is 0.
    assert lp.mser_truncation(np.array([5.0, 0, 0, 0, 0, 0, 0, 0]), batch=1) == 1
    # Batches of five: the first two batches (10 samples) are the start-up.
    v = np.concatenate([np.full(10, 9.0), np.tile([1.0, -1.0], 20)])
    assert lp.mser_truncation(v, batch=5) == 10
    with pytest.raises(ValueError, match="MSER"):
        lp.mser_truncation(np.ones(10), batch=5)


def test_mser_finds_a_decaying_start_up():
    # A start-up decaying over ~100 samples on top of correlated noise: dropped, within a few tau.
    n = 4000
    t = np.arange(n)
    v = 20.0 * np.exp(-t / 100.0) + _ar1(0.5, n, seed=11)
    d = lp.mser_truncation(v)
    assert 250 <= d <= 800  # where the start-up falls below the noise (e^-3 ... e^-8 of 20)
    assert abs(v[d:].mean()) < 0.15


def test_autocorrelation_time_of_ar1_series():
    for phi in (0.0, 0.5, 0.8):
        tau = lp.integrated_autocorrelation_time(_ar1(phi, 200_000, seed=5))
        assert tau == pytest.approx((1 + phi) / (1 - phi), rel=0.06)
    assert lp.integrated_autocorrelation_time(np.ones(100)) == 1.0


def test_steady_standard_error_matches_the_spread_of_replica_means():
    # 200 replicas of a correlated series: the quoted standard error is the spread of their means.
    phi, n = 0.8, 2000
    means, sems = [], []
    for seed in range(200):
        s = lp.steady(_ar1(phi, n, seed=100 + seed) + 3.0, truncated=0)
        means.append(s.mean)
        sems.append(s.sem)
    true_sem = math.sqrt(1 / (1 - phi**2) * (1 + phi) / (1 - phi) / n)  # var(x) tau / n
    assert np.std(means, ddof=1) == pytest.approx(true_sem, rel=0.15)
    assert np.median(sems) == pytest.approx(true_sem, rel=0.1)
    s = lp.steady(np.arange(100.0), truncated=40)
    assert s.truncated == 40 and s.kept == 60 and s.mean == pytest.approx(69.5)


def test_a_fixed_start_up_cut_drops_that_much_milled_time():
    # --cut-seconds 0.45 (docs/peer.md's long runs at 400 r/min): power samples of 1 ms whose
    # intervals start before 0.45 s are dropped (450 of them), the kinetic samples before 0.45 s
    # likewise, whatever MSER would choose; the means are those of what is left.
    n = 1000
    t = np.arange(n + 1) * 1e-3
    power = np.where(np.arange(n) < 450, 100.0, np.tile([4.0, 6.0], n // 2))
    kinetic = np.where(t < 0.45, 50.0, 15.0)
    out = lp.steady_observables(t[1:], power, t, kinetic, kinetic / 3.0, 15, cut_seconds=0.45)
    assert out["window_s"] == [pytest.approx(0.45), pytest.approx(1.0)]
    assert out["power_w"][0] == pytest.approx(5.0) and out["kinetic_per_ball_j"][0] == pytest.approx(1.0)
    assert lp.steady(power, 450).mean == out["power_w"][0]


# ----------------------------------------------------------------------------- several speeds, CSV


def test_parse_speeds():
    assert lp.parse_speeds("200,300, 400,500") == [200.0, 300.0, 400.0, 500.0]
    for bad, msg in (("200,x", "'x'"), ("200,-1", "-1"), ("300,300", "twice"), ("inf", "finite")):
        with pytest.raises(ValueError, match=msg):
            lp.parse_speeds(bad)


def _fake_run(run_dir, speed, rng):
    """A saved run (series.npz, run.json) with a start-up and known steady levels."""
    run_dir.mkdir(parents=True)
    t = np.arange(1, 1001) * 1e-3
    power = {"planetmill": 30.0, "liggghts": 33.0}
    kin = {"planetmill": 0.7, "liggghts": 0.72}
    arrays = {}
    for code in ("planetmill", "liggghts"):
        arrays[f"{code}_power_time"] = t
        arrays[f"{code}_power"] = power[code] + 500.0 * np.exp(-t / 0.01) + rng.normal(scale=3.0, size=t.size)
        tk = np.arange(0, 1001) * 1e-3
        arrays[f"{code}_kinetic_time"] = tk
        arrays[f"{code}_kinetic"] = 15 * (kin[code] + 0.5 * np.exp(-tk / 0.02) + rng.normal(scale=0.01, size=tk.size))
        arrays[f"{code}_kinetic_rel"] = 15 * (0.5 * kin[code] + rng.normal(scale=0.01, size=tk.size))
    np.savez(run_dir / "series.npz", **arrays)
    facts = {"speed_rpm": speed, "seconds": 1.0, "liggghts_version": "Version LIGGGHTS-PUBLIC 3.8.0, test", "planetmill_cpu_s": 1.0,
             "liggghts_cpu_s": 100.0, "planetmill_energy_residual": 1e-4}
    (run_dir / "run.json").write_text(__import__("json").dumps(facts))


def test_reduced_runs_make_a_csv_the_loop_reads(tmp_path):
    from planetmill.measured import load_measured

    rng = np.random.default_rng(2)
    rows = []
    for speed in (200.0, 400.0):
        _fake_run(tmp_path / f"speed_{speed:g}", speed, rng)
        rows.append(lp.reduce_run(tmp_path / f"speed_{speed:g}", 15))
    for r in rows:
        lg, pm = r["liggghts"], r["planetmill"]
        # The start-up (time constants 10 and 20 ms) is dropped: levels within a few errors.
        assert 0.03 < lg["truncation_s"] < 0.3
        assert lg["power_w"][0] == pytest.approx(33.0, abs=4 * lg["power_w"][1])
        assert pm["power_w"][0] == pytest.approx(30.0, abs=4 * pm["power_w"][1])
        assert lg["power_w"][1] == pytest.approx(3.0 / math.sqrt(1000 * (1 - lg["truncation_s"])), rel=0.3)
        assert lg["kinetic_per_ball_j"][0] == pytest.approx(0.72, abs=4 * lg["kinetic_per_ball_j"][1])
        assert r["power_gap_pct"][0] == pytest.approx(10.0, abs=4 * r["power_gap_pct"][1])
    text = lp.measured_csv(rows, ["made by a test", "second line"])
    assert text.startswith("# made by a test\n# second line\n")
    path = tmp_path / "peer.csv"
    path.write_text(text)
    m = load_measured(path)
    assert m.speeds.tolist() == [200.0, 400.0]
    assert m.observables == ["power_w", "kinetic_per_ball_j", "kinetic_rel_per_ball_j"]
    assert m.power_sd is not None and np.allclose(m.power_sd, [r["liggghts"]["power_w"][1] for r in rows], rtol=1e-2)
    assert np.allclose(m.columns["power_w"], [r["liggghts"]["power_w"][0] for r in rows], rtol=1e-4)


def test_combine_replicas_by_hand():
    # Equal errors: the plain mean; error the larger of 1/sqrt(sum w) and the spread / sqrt(k).
    m, e = lp.combine_replicas([(1.0, 0.1), (3.0, 0.1)])
    assert m == pytest.approx(2.0) and e == pytest.approx(math.sqrt(2.0) / math.sqrt(2))
    m, e = lp.combine_replicas([(1.0, 1.0), (1.2, 1.0), (0.8, 1.0)])
    assert m == pytest.approx(1.0) and e == pytest.approx(1 / math.sqrt(3))
    m, e = lp.combine_replicas([(2.0, 0.5)])
    assert (m, e) == (2.0, 0.5)


def test_compare_table_gap_by_hand():
    rows = [{"speed_rpm": 400.0, "liggghts": {"power_w": [33.0, 1.0], "kinetic_per_ball_j": [0.07, 0.001]}}]
    pm = {"seconds": 4.0, "rows": [{"speed_rpm": 400.0, "power_w": [30.0, 0.3], "kinetic_per_ball_j": [0.072, 0.0005]}]}
    line = lp.compare_table(rows, pm, "x.json").splitlines()[-1]
    # (33 - 30) / 30 = +10 %; error 100 * hypot(1/30, 33 * 0.3 / 900) = 3.5 %.
    assert "| 400 | 33.00 +- 1.00 | 30.00 +- 0.30 | +10.0 +- 3.5 |" in line


# ----------------------------------------------------------------------------- Hertz-Mindlin


def hertz_cfg(**kw):
    """A Hertz-Mindlin config with materials unlike the defaults, so that every number in the
    input can be traced to one setting."""
    base = {"contact_law": "hertz_mindlin", "hertz_damping": "liggghts", "ball_young": 6.5e10, "ball_poisson": 0.2,
            "ball_restitution": 0.7, "wall_young": 2.1e11, "wall_poisson": 0.3, "wall_restitution": 0.6,
            "lid_young": 2.1e11, "lid_poisson": 0.3, "lid_restitution": 0.6, "wall_friction": 0.2, "dt": 7.8e-7}
    base.update(kw)
    return paper_cfg(**base)


def _hertz_fix(text, fix_id, name, kind):
    """The values of ``fix ID all property/global NAME KIND [2] ...``, checking NAME and KIND."""
    words = next(l for l in text.splitlines() if l.split()[:2] == ["fix", fix_id]).split()
    assert words[2:6] == ["all", "property/global", name, kind]
    start = 7 if kind == "peratomtypepair" else 6
    if kind == "peratomtypepair":
        assert words[6] == "2"
    return [float(x) for x in words[start:]]


@pytest.mark.parametrize("mode", [2, 3])
def test_hertz_input_carries_the_models_and_the_materials(tmp_path, mode):
    pos = np.random.default_rng(3).uniform(-0.05, 0.05, size=(15, 3))
    inp = lp.write_inputs(tmp_path, hertz_cfg(dashpot_mode=mode), 7.8e-7, "mill", positions=pos, steps=4000, every=400, mesh_every=2000)
    text = inp.read_text()
    assert inp.name == "mill.in" and "@{" not in text
    lines = text.splitlines()
    limit = "on" if mode == 3 else "off"
    # LIGGGHTS' Hertz-Mindlin law between balls and at the mesh, no linear-law coefficients.
    assert f"pair_style      gran model hertz tangential history limitForce {limit}" in lines
    assert f"fix             walls all wall/gran model hertz tangential history mesh n_meshes 1 meshes bowl limitForce {limit}" in lines
    assert "pair_coeff      * *" in lines
    for word in ("hooke", "absolute_damping", "gamman_abs", " kn ", "property/global kt"):
        assert word not in text
    # Per type (1 balls, 2 the bowl): the config's moduli and ratios.
    assert _hertz_fix(text, "m1", "youngsModulus", "peratomtype") == [6.5e10, 2.1e11]
    assert _hertz_fix(text, "m2", "poissonsRatio", "peratomtype") == [0.2, 0.3]
    # Per type pair (11, 12, 21, 22): ball-ball 0.7, ball-wall 0.6; friction 0.3 between balls,
    # min(0.3, 0.2) = 0.2 at the wall.
    assert _hertz_fix(text, "m3", "coefficientRestitution", "peratomtypepair") == [0.7, 0.6, 0.6, 0.6]
    assert _hertz_fix(text, "m4", "coefficientFriction", "peratomtypepair") == [0.3, 0.2, 0.2, 0.2]
    # 2.1e11 Pa > 1e9 Pa: LIGGGHTS needs hard_particles, before the materials are read.
    assert lines.index("hard_particles  yes") < next(i for i, l in enumerate(lines) if "youngsModulus" in l)
    # The rest of the run as the linear input: the charge, the dt, the run length.
    atoms = [l.split() for l in lines if l.startswith("create_atoms")]
    assert np.array_equal(np.array([a[3:6] for a in atoms], dtype=float), pos)
    assert "run             4000" in lines
    assert "timestep        7.8e-07" in (tmp_path / "common.in").read_text()


def test_hertz_input_of_soft_materials_has_no_hard_particles(tmp_path):
    pos = np.random.default_rng(3).uniform(-0.05, 0.05, size=(15, 3))
    soft = hertz_cfg(ball_young=5e8, wall_young=1e9, lid_young=1e9)
    text = lp.write_inputs(tmp_path, soft, 7.8e-7, "mill", positions=pos, steps=10, every=1, mesh_every=5).read_text()
    assert "hard_particles  yes" not in text
    assert _hertz_fix(text, "m1", "youngsModulus", "peratomtype") == [5e8, 1e9]


def test_hertz_input_follows_the_liner_friction_and_rolling_resistance(tmp_path):
    pos = np.random.default_rng(3).uniform(-0.05, 0.05, size=(15, 3))
    cfg = hertz_cfg(liner_friction=0.1, rolling_friction=0.05)
    text = lp.write_inputs(tmp_path, cfg, 7.8e-7, "mill", positions=pos, steps=10, every=1, mesh_every=5).read_text()
    assert _hertz_fix(text, "m4", "coefficientFriction", "peratomtypepair") == [0.3, 0.1, 0.1, 0.1]
    assert text.count("model hertz tangential history rolling_friction cdt ") == 2
    assert _fix_values(text, "mur") == [0.05] * 4


def test_hertz_input_refuses_what_one_mesh_type_cannot_carry():
    with pytest.raises(ValueError, match="lid_young"):
        lp.hertz_values(hertz_cfg(lid_young=7e10))
    with pytest.raises(ValueError, match="lid_restitution"):
        lp.hertz_values(hertz_cfg(lid_restitution=0.5))
    with pytest.raises(ValueError, match="liner_viscous"):
        lp.hertz_values(hertz_cfg(liner_viscous=0.5))
    with pytest.raises(ValueError, match="hertz_mindlin"):
        lp.hertz_values(paper_cfg())


def test_neighbouring_side_facets_are_not_coplanar_for_liggghts_unless_told(tmp_path, monkeypatch):
    # LIGGGHTS (surface_mesh_I.h) takes two facets as coplanar when the cosine of the angle
    # between their normals is at least 1 - 1e-5 (its default 'curvature'), or at least
    # cos(curvature) when one is given; only then does a ball touching both get one contact.
    # Neighbouring side facets of the N-gon are bent by 2 pi / N: 1.32 deg at 272 segments.
    tris = lp.bowl_mesh(R_BOWL, H_BOWL)
    n = lp.facet_normals(tris[: 2 * lp.SIDE_SEGMENTS : 2])  # one triangle of each side facet
    cos_neigh = np.einsum("ij,ij->i", n, np.roll(n, -1, axis=0))
    assert np.allclose(cos_neigh, math.cos(2 * math.pi / 272), rtol=0, atol=1e-12)
    assert 1 - cos_neigh.max() > 1e-5  # two contacts near every vertex by default
    assert cos_neigh.min() >= math.cos(math.radians(2.0))  # one with --mesh-curvature 2
    # The options reach the files: the curvature on the mesh line, the segments in the STL.
    pos = np.random.default_rng(3).uniform(-0.05, 0.05, size=(15, 3))
    default = lp.write_inputs(tmp_path / "a", paper_cfg(), 2.5e-7, "mill", positions=pos, steps=10, every=1, mesh_every=5)
    assert "curvature" not in (default.parent / "common.in").read_text()
    monkeypatch.setattr(lp, "MESH_CURVATURE_DEG", 2.0)
    monkeypatch.setattr(lp, "SIDE_SEGMENTS", 544)
    inp = lp.write_inputs(tmp_path / "b", paper_cfg(), 2.5e-7, "mill", positions=pos, steps=10, every=1, mesh_every=5)
    assert "type 2 curvature 2.0 curvature_tolerant yes reference_point" in (inp.parent / "common.in").read_text()
    assert lp.read_stl(inp.parent / "bowl.stl").shape == (2 * 544 + 2 * lp.CAP_SEGMENTS, 3, 3)


def test_linear_input_is_byte_identical_to_the_one_before_hertz(tmp_path):
    # sha256 of mill.in + common.in as written by the script before the Hertz path existed
    # (commit 82e8956) for this config and charge: the linear peer's inputs did not change.
    pos = np.random.default_rng(3).uniform(-0.05, 0.05, size=(15, 3))
    vel = np.random.default_rng(4).normal(size=(15, 3))
    import hashlib

    for kw, digest in (({}, "c69ce5e43995c6b2b94f239a8e594e5f1189c7ebb613e5a1d24629a9ab4b5cbe"),
                       ({"rolling_friction": 0.05}, "3f02990955d8aa78c96a9a930507073f96e4e59890415183ae8bbca0dfb55fb4")):
        d = tmp_path / str(len(kw))
        inp = lp.write_inputs(d, paper_cfg(**kw), 2.5e-7, "mill", positions=pos, steps=4000, every=400, mesh_every=2000, velocities=vel)
        assert hashlib.sha256(inp.read_bytes() + (d / "common.in").read_bytes()).hexdigest() == digest
        assert "hertz" not in inp.read_text() and "youngsModulus" not in inp.read_text()


def test_hertz_dt_is_the_recommended_step_in_whole_steps_per_sample():
    # The shortest contact, ball-ball at 10 m/s (Hertz; Johnson §11.1), of agate (E 70 GPa,
    # nu 0.17, 2650 kg/m^3, r 10 mm): t_c = 2.868 (m*^2 / (R* Y*^2 v))^(1/5), 50 steps in it.
    m = 2650.0 * 4.0 / 3.0 * math.pi * 0.01**3
    y = 70e9 / (2.0 * (1.0 - 0.17**2))
    t_c = 2.868 * ((m / 2) ** 2 / (0.005 * y * y * 10.0)) ** 0.2
    assert t_c == pytest.approx(3.9e-5, rel=0.01)  # docs/validation.md
    dt = lp.hertz_dt(1e-3)
    n = round(1e-3 / dt)
    assert 1e-3 / n == pytest.approx(dt, rel=1e-12)
    assert dt <= t_c / 50 * (1 + 1e-9) and dt > 1e-3 / (math.ceil(1e-3 / (t_c / 50)) + 1)


def test_contact_law_option(capsys):
    with pytest.raises(SystemExit) as e:
        lp.main(["--contact-law", "jkr"])
    assert e.value.code == 2 and "--contact-law" in capsys.readouterr().err
    with pytest.raises(ValueError, match="contact_law"):
        lp.contact_law({"contact_law": "jkr"})
    assert lp.contact_law({}) == "linear"
