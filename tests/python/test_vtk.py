"""VTK/.pvd output read back with meshio."""

from __future__ import annotations

import math

import numpy as np
import pytest

meshio = pytest.importorskip("meshio")

from planetmill import _core, vtk
from planetmill.config import MillConfig

CFG = MillConfig(settle_seconds=0.02).resolved()
STEPS = round(0.005 / CFG.dt)


@pytest.fixture(scope="module")
def reference():
    """The same run stepped independently: state at the end of 2 frames."""
    m = _core.Mill(CFG.core_dict())
    m.settle()
    m.run_steps(2 * STEPS, 0)
    return m


@pytest.mark.parametrize("frame", ["bowl", "lab"])
def test_series_reads_back_as_the_kernel_state(tmp_path, reference, frame):
    pvd = vtk.record(CFG, 0.01, 0.005, tmp_path, frame=frame)
    entries = vtk.read_pvd(pvd)
    balls = [e for e in entries if e[1] == 0]
    bowls = [e for e in entries if e[1] == 1]
    assert [t for t, _, _ in balls] == pytest.approx([0.0, STEPS * CFG.dt, 2 * STEPS * CFG.dt], abs=1e-15)
    assert len(bowls) == 3 and all(p.exists() for _, _, p in entries)
    last = meshio.read(balls[-1][2])
    expected = reference.positions_bowl() if frame == "bowl" else reference.positions()
    assert np.allclose(last.points, expected, atol=1e-12)
    assert np.allclose(last.point_data["radius"], CFG.ball_radius)
    assert last.cells[0].type == "vertex" and len(last.cells[0].data) == CFG.n_balls
    # Velocity relative to the bowl and spin give back the kernel's kinetic energy in the bowl.
    mass = CFG.ball_density * 4 / 3 * math.pi * CFG.ball_radius**3
    inertia = 0.4 * mass * CFG.ball_radius**2
    spin_bowl = _core.bowl_motion(CFG.core_dict(), np.array([reference.time]))["spin"][0]
    w = last.point_data["spin"] - np.array([0, 0, spin_bowl])
    ek = 0.5 * mass * (last.point_data["velocity_bowl"] ** 2).sum() + 0.5 * inertia * (w**2).sum()
    assert ek == pytest.approx(reference.kinetic_bowl(), rel=1e-9)
    assert np.allclose(np.linalg.norm(last.point_data["velocity"], axis=1), np.linalg.norm(reference.velocities(), axis=1))


def test_bowl_surface_is_a_closed_bottom_cylinder():
    pts, tris = vtk.bowl_surface(CFG, segments=32)
    assert tris.shape == (3 * 32, 3)
    rho = np.hypot(pts[:, 0], pts[:, 1])
    ring = rho > 0
    assert np.allclose(rho[ring], CFG.bowl_radius)
    assert set(np.round(pts[:, 2], 12)) == {0.0, round(CFG.bowl_height, 12)}
    # The facets' area adds up to the side of the 32-gon prism plus its bottom.
    a, b, c = pts[tris[:, 0]], pts[tris[:, 1]], pts[tris[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    side = 32 * 2 * CFG.bowl_radius * math.sin(math.pi / 32)
    assert area == pytest.approx(side * CFG.bowl_height + 0.5 * 32 * CFG.bowl_radius**2 * math.sin(2 * math.pi / 32))
    with pytest.raises(ValueError, match="segments"):
        vtk.bowl_surface(CFG, segments=2)


def test_bad_frame_is_refused(tmp_path):
    with pytest.raises(ValueError, match="frame"):
        vtk.write_series(tmp_path, CFG, np.zeros(1), np.zeros((1, 2, 3)), np.zeros((1, 2, 3)), frame="disc")
