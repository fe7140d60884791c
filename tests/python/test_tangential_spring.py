"""The Hertz-Mindlin shear spring's form as a config setting (``tangential_spring``,
docs/model.md §4b): 'incremental' by default, 'total' (LIGGGHTS' F_t = -k_t(delta) xi) changes a
Hertz run and keeps its ledger closed, is one spring with the default under the linear law,
travels through config files, and a wrong value is refused naming the field. The closed forms
are Rust tests (tests/integration/total_shear.rs)."""

from __future__ import annotations

import numpy as np
import pytest
from planetmill import MillConfig, _core
from planetmill.exceptions import ConfigError


def _run(**kw):
    cfg = MillConfig(speed_rpm=400.0, settle_seconds=0.02, **kw).resolved()
    mill = _core.Mill(cfg.core_dict())
    mill.settle()
    mill.run(0.01, 1e-3)
    return {k: np.asarray(v) for k, v in dict(mill.series()).items()}


def test_the_default_is_the_incremental_spring():
    assert MillConfig().core_dict()["tangential_spring"] == "incremental"
    assert MillConfig().tangential_spring == "incremental"


def test_under_hertz_the_total_spring_changes_the_run_and_keeps_the_ledger_closed():
    base = _run(contact_law="hertz_mindlin")
    same = _run(contact_law="hertz_mindlin", tangential_spring="incremental")
    total = _run(contact_law="hertz_mindlin", tangential_spring="total")
    assert np.array_equal(base["wall_work"], same["wall_work"])
    assert not np.array_equal(base["wall_work"], total["wall_work"])
    # The change of k_t under a held displacement is booked (shear_stiffness): the residual
    # stays a small share of the wall work, as on the default path.
    assert total["shear_stiffness"][-1] != 0.0
    assert abs(total["residual"][-1]) < 5e-3 * abs(total["wall_work"][-1])


def test_under_the_linear_law_the_total_spring_is_the_default_bit_for_bit():
    base, total = _run(), _run(tangential_spring="total")
    for key in ("wall_work", "friction", "kinetic", "residual"):
        assert np.array_equal(base[key], total[key]), key


def test_the_setting_round_trips_through_a_config_file(tmp_path):
    cfg = MillConfig(contact_law="hertz_mindlin", tangential_spring="total")
    path = tmp_path / "m.toml"
    path.write_text(cfg.to_toml())
    assert "tangential_spring" in path.read_text()
    assert MillConfig.from_toml(path) == cfg


@pytest.mark.parametrize("value", ["totals", "Total", 1, 0.5])
def test_a_bad_value_names_the_field_and_what_is_allowed(value):
    with pytest.raises(ConfigError, match=f"tangential_spring = {value}.*'incremental'.*'total'"):
        MillConfig(tangential_spring=value).resolved()
