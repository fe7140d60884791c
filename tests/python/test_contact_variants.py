"""LIGGGHTS' contact-law variants as config settings (docs/peer.md): defaults are PFC's, the
alternatives change a run, and files carry them. The closed forms of what each one changes are
Rust tests (tests/integration/liggghts_variants.rs)."""

from __future__ import annotations

import numpy as np
import pytest
from planetmill import MillConfig, _core
from planetmill.exceptions import ConfigError


def _run(**kw):
    cfg = MillConfig(speed_rpm=400.0, local_damping=0.0, viscous_normal=0.3, viscous_shear=0.3, dashpot_mode=2, dt=2.5e-7,
                     settle_seconds=0.02, **kw).resolved()
    mill = _core.Mill(cfg.core_dict())
    mill.settle()
    mill.run(0.02, 1e-3)
    return {k: np.asarray(v) for k, v in dict(mill.series()).items()}


def test_defaults_are_pfc_and_spelled_out_they_change_nothing():
    cfg = MillConfig().core_dict()
    assert cfg["coulomb_normal"] == "spring" and cfg["shear_history"] == "rotate"
    base = _run()
    same = _run(coulomb_normal="spring", shear_history="rotate")
    assert np.array_equal(base["wall_work"], same["wall_work"]) and np.array_equal(base["friction"], same["friction"])


@pytest.mark.parametrize("setting", [{"coulomb_normal": "total"}, {"shear_history": "project"}])
def test_each_variant_changes_the_run_and_keeps_the_energy_balance(setting):
    base = _run()
    other = _run(**setting)
    assert not np.array_equal(base["wall_work"], other["wall_work"])
    # The ledger still closes: the residual stays a small share of the wall work.
    assert abs(other["residual"][-1]) < 5e-3 * abs(other["wall_work"][-1])


def test_variants_round_trip_through_a_config_file(tmp_path):
    cfg = MillConfig(coulomb_normal="total", shear_history="project")
    path = tmp_path / "m.toml"
    path.write_text(cfg.to_toml())
    assert MillConfig.from_toml(path) == cfg


@pytest.mark.parametrize("field, value, allowed", [("coulomb_normal", "dashpot", "'spring', 'total'"), ("shear_history", 1, "'rotate' or 'project'")])
def test_bad_values_name_the_field_and_what_is_allowed(field, value, allowed):
    with pytest.raises(ConfigError, match=f"{field} = {value}.*{allowed}"):
        MillConfig(**{field: value}).resolved()
