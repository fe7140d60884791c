"""The design runs' shared time step (issue 23): with ``dt`` unset and the rule on
(``design.SHARED_STEP``), the points of a family at one speed run at the smallest of their own
recommended steps, so that points differing only in damping share a lane shape; a ``dt`` the user
set is kept. Off (the default, docs/performance.md: the extra steps cost more than the lanes
gain), each point runs at its own recommended step. No run is made here."""

import pytest
from planetmill import MillConfig
from planetmill import sweep as sweep_mod
from planetmill.loop import BASE_PARAMS, KERNEL_EFFECTS, design
from planetmill.loop.design import Family, milled_start, shared_design_step
from planetmill.store import CODE_VERSION

BASE = MillConfig(settle_seconds=0.05)
SPEED = 350.0
V_LEVELS = BASE_PARAMS["viscous"].levels


@pytest.fixture
def shared(monkeypatch):
    monkeypatch.setattr(design, "SHARED_STEP", True)


def own_step(v):
    """The recommended step of the point V_dn = V_ds = v on its own, made without the loop."""
    return MillConfig(settle_seconds=0.05, speed_rpm=SPEED, viscous_normal=v, viscous_shear=v).step_s


def test_points_differing_in_damping_share_the_smallest_recommended_step(shared):
    fam = Family("air_drag", [BASE_PARAMS["viscous"], *KERNEL_EFFECTS["air_drag"]])
    own = {v: own_step(v) for v in V_LEVELS}
    # The levels need different steps on their own (else the test shows nothing): V = 1 the smallest.
    assert len(set(own.values())) > 1 and min(own, key=own.__getitem__) == 1.0
    configs = [fam.config(BASE, SPEED, values) for values in fam.design()]
    assert {c.step_s for c in configs} == {min(own.values())}
    assert shared_design_step(MillConfig(viscous_normal=v, viscous_shear=v) for v in V_LEVELS) == min(own.values())
    # A point between the levels (a wave's or a direct run's fit) runs at the family's step too.
    assert fam.config(BASE, SPEED, (0.3, 400.0)).step_s == min(own.values())
    # The parameters are set as before; only dt is filled in.
    c = fam.config(BASE, SPEED, (0.5, 800.0))
    assert (c.viscous_normal, c.viscous_shear, c.air_drag_cd, c.speed_rpm) == (0.5, 0.5, 800.0, SPEED)
    assert c.with_(dt=None) == BASE.with_(speed_rpm=SPEED, viscous_normal=0.5, viscous_shear=0.5, air_drag_cd=800.0)


def test_a_user_dt_is_kept(shared):
    base = BASE.with_(dt=1.0e-7)
    fam = Family("none", [BASE_PARAMS["viscous"]])
    assert {fam.config(base, SPEED, (v,)).dt for v in V_LEVELS} == {1.0e-7}


def test_no_point_steps_above_its_own_recommended_step(shared):
    """A range grown past the design box keeps the family's step, except where a new point needs
    a smaller one: restitution 0.01 damps more than any level of the first box (0.1-0.9)."""
    p = BASE_PARAMS["restitution"]
    fam = Family("none", [p])
    first = min(p.apply(BASE.with_(speed_rpm=SPEED), e).step_s for e in p.levels)
    assert fam.step(BASE, SPEED) == first
    fam.params[0] = p.extended("lower")
    assert min(fam.params[0].levels) == 0.01
    own = p.apply(BASE.with_(speed_rpm=SPEED), 0.01).step_s
    assert own < first
    assert fam.config(BASE, SPEED, (0.01,)).step_s == own and fam.config(BASE, SPEED, (0.9,)).step_s == first


def test_a_family_at_one_speed_shares_a_lane_key_and_goes_into_batch_jobs(shared):
    """The base family's four V levels and the air-drag family's points, all continuing one
    milled charge (one start group): one lane key, so a worker gets them four at a time."""
    fams = [Family("none", [BASE_PARAMS["viscous"]]), Family("air_drag", [BASE_PARAMS["viscous"], *KERNEL_EFFECTS["air_drag"]])]
    configs = list(dict.fromkeys(f.config(BASE, SPEED, values) for f in fams for values in f.design()))
    assert len(configs) == 12  # 4 V levels x (air drag off, 800, 1600)
    assert len({sweep_mod._lane_key(c.with_(dt=None)) for c in configs}) > 1  # each at its own step: split
    assert len({sweep_mod._lane_key(c) for c in configs}) == 1
    todo = [(f"run{i}", c) for i, c in enumerate(configs)]
    start_of = {k: milled_start(c, (BASE, 0.5)) for k, c in todo}
    plan = sweep_mod._Plan(todo, 0.15, 0.01, start_of)
    assert len(plan.groups) == 1
    jobs, failed = plan.settled(0, (CODE_VERSION, None), per_job=4)
    assert not failed and [j[0] for j in jobs] == ["batch"] * 3
    assert sorted(k for j in jobs for k in j[1]) == sorted(k for k, _ in todo)


def test_off_each_point_runs_at_its_own_recommended_step(monkeypatch):
    monkeypatch.setattr(design, "SHARED_STEP", False)
    fam = Family("none", [BASE_PARAMS["viscous"]])
    configs = [fam.config(BASE, SPEED, (v,)) for v in V_LEVELS]
    assert all(c.dt is None for c in configs) and [c.step_s for c in configs] == [own_step(v) for v in V_LEVELS]
