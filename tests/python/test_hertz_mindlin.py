"""Hertz–Mindlin as a setting (docs/model.md §4b): a mill of material data runs through the
user's path and closes its ledger, the example file is such a mill, real moduli are accepted,
and bad values name the field. The physics' closed forms are Rust tests
(tests/integration/hertz_impacts.rs, hertz_mill.rs)."""

from __future__ import annotations

from pathlib import Path

import pytest
from planetmill import MillConfig, simulate
from planetmill.exceptions import ConfigError

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "hertz_mill.toml"


def test_a_hertz_mindlin_mill_runs_and_closes_its_ledger():
    cfg = MillConfig(contact_law="hertz_mindlin", speed_rpm=400.0, settle_seconds=0.05)
    r = simulate(cfg, seconds=0.05)
    assert r.summary["power_w"] > 0
    # The residual of Mindlin's overlap-dependent k_t stays ~6e-4 of the wall work (docs/validation.md).
    assert r.summary["energy_residual"] < 5e-3
    # The recommended step is the Hertz rule's, not the linear law's 2.43e-7 s.
    assert r.config.dt is not None and r.config.dt > 5e-7
    linear = simulate(cfg.with_(contact_law="linear"), seconds=0.05)
    assert linear.summary["power_w"] != r.summary["power_w"]


def test_the_example_file_is_a_hertz_mindlin_mill():
    cfg = MillConfig.from_toml(EXAMPLE)
    assert cfg.contact_law == "hertz_mindlin" and cfg.hertz_damping == "exact"
    assert cfg.ball_young == 70e9


def test_real_moduli_are_accepted_and_stiffer_balls_step_finer():
    # Steel balls in a steel bowl (210 GPa): no `hard_particles` switch, the step follows.
    agate = MillConfig(contact_law="hertz_mindlin").resolved()
    steel = MillConfig(contact_law="hertz_mindlin", ball_density=7800.0, ball_young=210e9, ball_poisson=0.3,
                       wall_young=210e9, wall_poisson=0.3, lid_young=210e9, lid_poisson=0.3).resolved()
    assert steel.dt is not None and agate.dt is not None and steel.dt < agate.dt


@pytest.mark.parametrize("field, value, allowed", [
    ("contact_law", "hertz", "'linear', 'hertz_mindlin'"),
    ("hertz_damping", "edem", "'exact', 'liggghts'"),
    ("ball_poisson", 0.6, "0 <= ball_poisson < 0.5"),
    ("wall_restitution", 0.0, "0 < wall_restitution <= 1"),
    ("lid_young", -1.0, "> 0"),
])
def test_bad_values_name_the_field_and_what_is_allowed(field, value, allowed):
    with pytest.raises(ConfigError, match=f"{field} = .*{allowed}"):
        MillConfig(**{"contact_law": "hertz_mindlin", field: value}).resolved()
