"""MillConfig: the paper's defaults, TOML files, and refusal of bad settings."""

import math

import planetmill
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from planetmill import ConfigError, MillConfig, _core


def test_defaults_are_the_cores_and_the_papers():
    core = _core.default_config()
    mine = MillConfig().core_dict()
    assert list(core) == list(mine)
    for key, value in core.items():
        assert mine[key] == value, key
    # dt: unset on both sides means the recommended step, and both run the same one (the Rust
    # default was a fixed 2.5e-7 s before; now every side gets recommended_dt, 2.43e-7 s here).
    # The rule, docs/model.md: 0.3 of the stability limit, at most 2.5e-7 s.
    assert core["dt"] is None and mine["dt"] is None
    recommended = _core.recommended_dt(core)
    assert recommended == pytest.approx(min(0.3 * _core.critical_dt(core), 2.5e-7), rel=1e-15)
    assert MillConfig().resolved().dt == recommended == _core.Mill({}).config()["dt"]
    # Table 1 and SPEC §1.
    assert (core["n_balls"], core["ball_radius"], core["ball_density"]) == (15, 0.01, 2650.0)
    assert core["ball_kn"] == 4 * 0.01 * 70e9
    assert core["bowl_radius"] * 2 == pytest.approx(0.0745)
    assert core["kinematics"] == "paper"


def test_dt_none_resolves_to_recommended_step():
    cfg = MillConfig(viscous_normal=1.2, viscous_shear=1.2).resolved()
    assert cfg.dt == pytest.approx(0.3 * _core.critical_dt(cfg.core_dict()))
    # No dashpots: 0.3 of the limit (6.4e-7 s) is over the cap, 2.5e-7 s; V = 0.6: 0.3 of the limit, 2.43e-7 s.
    assert MillConfig(viscous_normal=0.0, viscous_shear=0.0).resolved().dt == 2.5e-7
    v06 = MillConfig(viscous_normal=0.6, viscous_shear=0.6).resolved()
    assert v06.dt == pytest.approx(0.3 * _core.critical_dt(v06.core_dict())) and v06.dt < 2.5e-7


def test_toml_round_trip(tmp_path):
    cfg = MillConfig(speed_rpm=300, viscous_normal=0.3, kinematics="disc-relative", liner_friction=0.4)
    path = tmp_path / "mill.toml"
    path.write_text(cfg.to_toml())
    assert MillConfig.from_toml(path) == cfg


@pytest.mark.parametrize(
    "text, needle",
    [
        ("speed_rpm = 300\nspeeed = 1\n", "speeed"),
        ("ball_radius = -0.01\n", "ball_radius"),
        ("local_damping = 1.0\n", "local_damping"),
        ("kinematics = 'relative'\n", "kinematics"),
        ("n_balls = 'many'\n", "n_balls"),
        ("dashpot_mode = 4\n", "dashpot_mode"),
        ("coulomb_normal = 'dashpot'\n", "coulomb_normal"),
        ("shear_history = 'keep'\n", "shear_history"),
        ("speed_rpm = = 3\n", "not valid TOML"),
        ("[run]\nseconds = -1\n", "seconds"),
    ],
)
def test_bad_config_files_name_the_setting(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=needle):
        MillConfig.from_toml(path)
        planetmill.config.run_settings(path)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        MillConfig.from_toml(tmp_path / "nope.toml")


FIELDS = {
    "ball_radius": st.floats(allow_nan=True, allow_infinity=True),
    "ball_density": st.floats(allow_nan=True, allow_infinity=True),
    "viscous_normal": st.floats(allow_nan=True, allow_infinity=True),
    "local_damping": st.floats(allow_nan=True, allow_infinity=True),
    "ball_friction": st.floats(allow_nan=True, allow_infinity=True),
    "dt": st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
    "n_balls": st.integers(-5, 200),
    "speed_rpm": st.floats(allow_nan=True, allow_infinity=True),
    "dashpot_mode": st.integers(-2, 6),
}


@settings(max_examples=150, deadline=None, derandomize=True)
@given(st.fixed_dictionaries({}, optional=FIELDS))
def test_random_configs_give_only_config_errors(changes):
    """Whatever the values, the core either accepts the config or names a field; it never
    crashes or raises anything else (a bad value is refused at construction)."""
    try:
        resolved = MillConfig(**changes).resolved()
    except ConfigError as e:
        assert "invalid config" in str(e)
        return
    for key in ("ball_radius", "ball_density", "speed_rpm"):
        assert math.isfinite(getattr(resolved, key))
    assert 0 <= resolved.local_damping < 1
    assert resolved.dt <= _core.critical_dt(resolved.core_dict())


def test_unknown_setting_in_with_():
    with pytest.raises(ConfigError, match="speeed"):
        MillConfig().with_(speeed=1)


def test_core_refuses_unknown_keys_and_wrong_types():
    with pytest.raises(ConfigError, match="unknown setting 'bogus'"):
        _core.Mill({"bogus": 1})
    with pytest.raises(ConfigError, match="ball_radius"):
        _core.Mill({"ball_radius": "big"})
    with pytest.raises(ConfigError, match="n_balls"):
        _core.Mill({"n_balls": True})


def test_absurd_damping_is_refused_not_waved_through():
    # Found by hypothesis: V = 9.6e307 made the stability limit NaN, which compared as "not above".
    with pytest.raises(ConfigError, match="dt"):
        MillConfig(viscous_normal=9.6e307).resolved()


def test_config_schema_describes_every_setting_once():
    schema = planetmill.config.config_schema()
    assert [e["name"] for e in schema] == list(_core.default_config())
    assert all(set(e) == {"name", "type", "default", "unit", "range", "doc"} for e in schema)
    by_name = {e["name"]: e for e in schema}
    assert by_name["dt"]["default"] is None and by_name["dt"]["unit"] == "s"
    assert by_name["ball_density"] == {**by_name["ball_density"], "default": 2650.0, "unit": "kg/m^3", "type": "float"}
    assert by_name["n_balls"]["type"] == "int" and by_name["kinematics"]["type"] == "str"
    assert by_name["local_damping"]["range"] == "0 <= x < 1" and by_name["speed_ratio"]["unit"] == ""
    # The dataclass's defaults are the schema's.
    assert {e["name"]: e["default"] for e in schema} == MillConfig().core_dict()


def test_a_mill_table_and_flat_keys_read_alike(tmp_path):
    flat, table = tmp_path / "flat.toml", tmp_path / "table.toml"
    flat.write_text("speed_rpm = 300\nn_balls = 10\n")
    table.write_text("[mill]\nspeed_rpm = 300\nn_balls = 10\n[run]\nseconds = 0.5\n")
    assert MillConfig.from_toml(flat) == MillConfig.from_toml(table) == MillConfig(speed_rpm=300, n_balls=10)
    assert planetmill.config.run_settings(table) == {"seconds": 0.5}


@pytest.mark.parametrize("value", [0, -1.0, float("nan"), float("inf"), True, "2"])
def test_run_time_is_checked_in_one_place(value):
    from planetmill.exceptions import RunSettingError

    with pytest.raises(RunSettingError, match="seconds"):
        planetmill.config.check_run_time(value)
    with pytest.raises(ConfigError, match="seconds"):
        _core.Mill({"settle_seconds": 0.0}).run(-1.0)


def test_docs_config_md_is_the_generated_reference():
    # Issue 13 item 6: docs/config.md is generated from config_schema(), the one place the
    # settings live, so it cannot drift: regenerate with `python -m planetmill.config_doc --out docs/config.md`.
    from pathlib import Path

    from planetmill.config import config_schema
    from planetmill.config_doc import render

    committed = (Path(__file__).resolve().parents[2] / "docs" / "config.md").read_text(encoding="utf-8")
    assert committed == render()
    # Every setting, with its default and unit, is in it, the [mill] and [run] tables too.
    for field in config_schema():
        assert f"| `{field['name']}` |" in committed
    assert "`[mill]`" in committed and "## `[run]`" in committed and "| `seconds` |" in committed


def test_config_reference_command_and_check(tmp_path, capsys):
    from planetmill import cli
    from planetmill.config_doc import render

    assert cli.main(["config-reference"]) == 0
    assert capsys.readouterr().out == render()
    stale = tmp_path / "config.md"
    stale.write_text(render().replace("| `n_balls` |", "| `n_ball` |"))
    assert cli.main(["config-reference", "--check", str(stale)]) == 1
    assert "not the generated config reference" in capsys.readouterr().err
