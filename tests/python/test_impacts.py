"""Impact events and statistics: closed-form binary collisions, and the events' dissipation
against the kernel's energy sums."""

from __future__ import annotations

import math

import numpy as np
import pytest
from planetmill import _core, impacts
from planetmill.config import MillConfig

BETA = 0.1
DT = 2e-8


def free_space(**kw):
    """Balls in a bowl far larger than they are, no gravity, no motion, no local damping."""
    base = {
        "speed_rpm": 0.0, "gravity": 0.0, "settle_seconds": 0.0, "local_damping": 0.0, "bowl_radius": 0.5, "bowl_height": 1.0,
        "disc_radius": 0.0, "n_balls": 2, "viscous_normal": BETA, "viscous_shear": BETA, "dt": DT,
    }
    base.update(kw)
    return MillConfig(**base).resolved()


def mill_with(cfg, positions, velocities):
    m = _core.Mill(cfg.core_dict())
    m.keep_impact_log = True
    st = m.state()
    n = len(positions)
    st.update(
        positions=np.asarray(positions, float), velocities=np.asarray(velocities, float), spins=np.zeros((n, 3)),
        pair_index=np.zeros((0, 2), dtype=np.int64), pair_history=np.zeros((0, 8)), wall_history=np.zeros((3 * n, 8)),
        step_index=0, milling=True,
    )
    m.restore(st)
    m.reset_ledger()
    return m


def expected(m_c, v, k, beta=BETA):
    e = math.exp(-math.pi * beta / math.sqrt(1 - beta**2))
    duration = math.pi / math.sqrt(k / m_c * (1 - beta**2))
    return e, 0.5 * m_c * v * v * (1 - e * e), duration


def test_head_on_ball_ball_collision_is_one_event_with_closed_form_dissipation():
    cfg = free_space()
    v = 1.0
    m = mill_with(cfg, [[-0.01001, 0, 0.5], [0.01001, 0, 0.5]], [[v, 0, 0], [-v, 0, 0]])
    m.run(4e-5, 0)
    log = m.impact_log()
    mass = impacts.ball_mass(cfg)
    e, diss, duration = expected(0.5 * mass, 2 * v, 1.4e9)
    assert list(log["kind"]) == [0]
    assert log["approach_speed"][0] == pytest.approx(2 * v, rel=1e-12)
    assert log["impact_energy"][0] == pytest.approx(0.5 * 0.5 * mass * 4 * v * v, rel=1e-12)
    assert log["dissipated"][0] == pytest.approx(diss, rel=2e-3)
    assert log["duration"][0] == pytest.approx(duration, abs=2 * DT)
    assert abs(m.velocities()[0, 0]) == pytest.approx(e * v, rel=2e-3)
    # The one event holds all the contact dissipation of the ledger.
    ledger = m.ledger()
    assert log["dissipated"][0] == pytest.approx(sum(ledger[k] for k in impacts.CONTACT_SINKS), rel=1e-12)
    stats = m.impacts()
    assert stats["ball_ball"]["count"] == 1 and stats["ball_wall"]["count"] == 0


def test_head_on_ball_wall_collision_uses_the_ball_mass():
    cfg = free_space(n_balls=1)
    v = 0.5
    r = cfg.ball_radius
    # The bottom plane is z = 0 in the bowl (centre at the origin with disc_radius = 0).
    m = mill_with(cfg, [[0, 0, r + 1e-6]], [[0, 0, -v]])
    m.run(2e-5, 0)
    log = m.impact_log()
    mass = impacts.ball_mass(cfg)
    e, diss, duration = expected(mass, v, 1.4e9)
    assert list(log["kind"]) == [1]
    assert log["approach_speed"][0] == pytest.approx(v, rel=1e-12)
    assert log["impact_energy"][0] == pytest.approx(0.5 * mass * v * v, rel=1e-12)
    assert log["dissipated"][0] == pytest.approx(diss, rel=2e-3)
    assert log["duration"][0] == pytest.approx(duration, abs=2 * DT)
    assert m.velocities()[0, 2] == pytest.approx(e * v, rel=2e-3)


@pytest.fixture(scope="module")
def milled():
    """The paper's mill from rest with no settle phase, so every contact is one of milling."""
    cfg = MillConfig(settle_seconds=0.0).resolved()
    m = _core.Mill(cfg.core_dict())
    m.keep_impact_log = True
    m.run(0.03, 1e-3)
    return cfg, m


def test_events_plus_open_contacts_equal_the_ledger(milled):
    _, m = milled
    b = impacts.contact_balance(m.ledger(), m.impacts(), m.state())
    assert b["events_j"] > 0.5
    assert b["accounted_j"] == pytest.approx(b["ledger_j"], rel=1e-10)


def test_streaming_statistics_match_the_log(milled):
    _, m = milled
    stats, log = m.impacts(), m.impact_log()
    for i, kind in enumerate(impacts.KINDS):
        sel = log["kind"] == i
        assert stats[kind]["count"] == sel.sum()
        assert stats[kind]["dissipated_sum"] == pytest.approx(log["dissipated"][sel].sum(), rel=1e-12)
        assert stats[kind]["impact_energy_sum"] == pytest.approx(log["impact_energy"][sel].sum(), rel=1e-12)
        _, counts = impacts.log_histogram(log, "impact_energy", kind, lowest=stats["energy_hist_min"])
        assert np.array_equal(counts, stats[kind]["energy_hist"])


def test_summary_of_synthetic_statistics():
    cfg = MillConfig(n_balls=2)
    hist = np.zeros(60, dtype=np.int64)
    stats = {
        "ball_ball": {"count": 2, "impact_energy_sum": 0.02, "dissipated_sum": 0.01, "approach_speed_sum": 2.0, "duration_sum": 2e-5,
                          "energy_hist": hist, "speed_hist": hist},
        "ball_wall": {"count": 6, "impact_energy_sum": 0.06, "dissipated_sum": 0.03, "approach_speed_sum": 3.0, "duration_sum": 6e-5,
                          "energy_hist": hist, "speed_hist": hist},
        "energy_hist_min": 1e-9, "speed_hist_min": 1e-4, "bins_per_decade": 10,
    }
    s = impacts.impact_summary(stats, 0.5, cfg, power_w=10.0)
    assert s["collision_frequency_hz"] == 16.0
    assert s["collision_frequency_per_ball_hz"] == 8.0
    assert s["mean_impact_energy_j"] == pytest.approx(0.01)
    assert s["ball_wall"]["mean_approach_speed_m_s"] == pytest.approx(0.5)
    assert s["dissipation_share_ball_wall"] == pytest.approx(0.75)
    assert s["specific_power_w_per_kg"] == pytest.approx(10.0 / (2 * 2650 * 4 / 3 * math.pi * 1e-6))
    edges = impacts.hist_edges(stats)
    assert edges[0] == 1e-9 and edges[10] == pytest.approx(1e-8) and len(edges) == 61
    with pytest.raises(ValueError, match="milled time"):
        impacts.impact_summary(stats, 0.0, cfg)


def test_restitution_and_damping_are_inverse():
    for e in (0.05, 0.3, 0.9, 1.0):
        assert impacts.restitution_from_damping(impacts.damping_from_restitution(e)) == pytest.approx(e, rel=1e-12)
    assert impacts.restitution_from_damping(0.6) == pytest.approx(math.exp(-math.pi * 0.6 / 0.8))
    with pytest.raises(ValueError, match="restitution"):
        impacts.damping_from_restitution(0.0)


def test_contacts_open_at_the_start_of_milling_count_from_there():
    """After a settle phase the pile's resting contacts are open when milling starts; their
    dissipation from then on is in the ledger, so it must be in the events too."""
    cfg = MillConfig(settle_seconds=0.02).resolved()
    m = _core.Mill(cfg.core_dict())
    m.run(0.03, 1e-3)
    b = impacts.contact_balance(m.ledger(), m.impacts(), m.state())
    assert b["accounted_j"] == pytest.approx(b["ledger_j"], rel=1e-10)
