"""The typed boundary to the core: MillConfig accepted where a dict is, every error a
planetmill error, and physics Python needs asked of the kernel rather than re-derived."""

import math

import numpy as np
import pytest
from planetmill import ConfigError, DataError, MillConfig, PlanetmillError, StateError, _core, burgio, impacts, motion
from planetmill.exceptions import RunSettingError
from planetmill.store import run_key


def test_a_mill_takes_a_millconfig_as_it_takes_its_dict():
    cfg = MillConfig(n_balls=4, settle_seconds=0.0, speed_rpm=250.0)
    assert _core.Mill(cfg).config() == _core.Mill(cfg.core_dict()).config()
    assert _core.Mill(cfg).config()["speed_rpm"] == 250.0
    with pytest.raises(ConfigError, match="config.*a dict of settings or a planetmill.MillConfig"):
        _core.Mill(42)  # type: ignore[arg-type]


def test_binding_errors_are_planetmill_errors():
    with pytest.raises(ConfigError, match="positions"):
        _core.Mill({"n_balls": 2}, np.zeros((2, 2)))
    with pytest.raises(StateError, match="invalid state: missing 'pair_index'"):
        _core.Mill({"n_balls": 2, "settle_seconds": 0.0}).restore({"step_index": 0, "milling": True})
    with pytest.raises(ConfigError, match="unknown setting 'speeed'"):
        _core.validate_config({"speeed": 1})


def test_exception_hierarchy_is_as_documented():
    assert not issubclass(DataError, ConfigError)
    assert issubclass(DataError, PlanetmillError) and issubclass(DataError, ValueError)
    assert issubclass(RunSettingError, ConfigError) and issubclass(RunSettingError, ValueError)
    with pytest.raises(ConfigError, match="seconds"):
        run_key(MillConfig(), -1.0, 1e-3)


def test_bowl_spin_factor_is_the_kernels_in_both_modules():
    # Paper reading: the bowl turns at -1.82 w; disc-relative: (1 - 1.82) w = -0.82 w.
    paper, relative = MillConfig(), MillConfig(kinematics="disc-relative")
    for spin in (motion.spin_factor, burgio.bowl_spin_factor):
        assert spin(paper) == -1.82
        assert spin(relative) == pytest.approx(-0.82, rel=1e-15)
        # A bad reading is the same ConfigError in both (they disagreed before).
        with pytest.raises(ConfigError, match="kinematics"):
            spin(MillConfig(kinematics="sideways"))
    # And it is the spin the kernel moves the bowl at: angle = spin w t at full speed.
    t = np.array([0.01])
    w = 400 * 2 * math.pi / 60
    assert _core.bowl_motion(paper, t)["spin"][0] == pytest.approx(-1.82 * w, rel=1e-12)


def test_ball_mass_is_the_kernels():
    # 2650 kg/m^3 * 4/3 pi (0.01 m)^3 = 0.011100294 kg (Table 1).
    assert impacts.ball_mass(MillConfig()) == pytest.approx(0.011100294, rel=1e-8)
    assert impacts.ball_mass(MillConfig(ball_radius=0.005)) == _core.ball_mass({"ball_radius": 0.005})
