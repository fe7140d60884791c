"""The planetmill command line: the simulate contract and bad input."""

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from planetmill import MillConfig
from planetmill.cli import main

SHORT = ["--seconds", "0.01", "--settle", "0.01"]


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "planetmill.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_simulate_json_contract():
    p = run_cli("simulate", "--speed", "300", "--viscous", "0.3", "--json", *SHORT)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    for key in ("speed_rpm", "seconds", "dt", "steps", "power_w", "power_steady_w", "kinetic_per_ball_j",
                "kinetic_rel_per_ball_j", "friction_power_w", "viscous_power_w", "local_damping_power_w",
                "energy_residual", "wall_seconds", "steps_per_second"):
        assert key in out, key
    assert out["speed_rpm"] == 300
    assert out["viscous_normal"] == out["viscous_shear"] == 0.3


def test_simulate_table(capsys):
    assert main(["simulate", *SHORT, "--balls", "5", "--kinematics", "disc-relative", "--dashpot-mode", "3"]) == 0
    out = capsys.readouterr().out
    assert "power (wall work / time)" in out and "disc-relative" in out


def test_options_override_the_config_file(tmp_path, capsys):
    path = tmp_path / "m.toml"
    path.write_text("speed_rpm = 250\nviscous_normal = 0.2\n[run]\nseconds = 0.01\n")
    assert main(["simulate", "--config", str(path), "--settle", "0.01", "--viscous-shear", "0.1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["speed_rpm"], out["viscous_normal"], out["viscous_shear"]) == (250, 0.2, 0.1)
    # A run mills whole steps: the 0.01 s of the file, to the nearest step.
    assert out["seconds"] == pytest.approx(round(0.01 / out["dt"]) * out["dt"], rel=1e-12)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--viscous", "-1"], "viscous_normal"),
        (["--local-damping", "1"], "local_damping"),
        (["--dt", "1e-4"], "dt"),
        (["--balls", "0"], "n_balls"),
        (["--balls", "60"], "n_balls"),
        (["--speed", "nan"], "--speed"),
        (["--seconds", "-2"], "--seconds"),
        (["--config", "/nonexistent/x.toml"], "not found"),
        (["--kinematics", "sideways"], "kinematics"),
        (["--dashpot-mode", "7"], "dashpot-mode"),
        (["--speed", "fast"], "--speed"),
    ],
)
def test_bad_options_exit_2_naming_the_option(args, needle):
    p = run_cli("simulate", *args, "--seconds", "0.01", "--settle", "0.01") if "--seconds" not in args else run_cli("simulate", *args)
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert needle in p.stderr
    assert "Traceback" not in p.stderr


# -- issue 13: what a new user trips over ------------------------------------------------------


@pytest.mark.parametrize("args, needle", [
    (["--dt", "-1e-7"], "dt = -1e-7"),
    (["--speed", "-3e2"], "speed_rpm = -300"),
    (["--settle", "-inf"], "--settle = -inf"),
])
def test_negative_numbers_reach_the_options_own_check(args, needle, capsys):
    # argparse alone calls '-1e-7' an option and says 'expected one argument'.
    assert main(["simulate", *args, *SHORT[:2]]) == 2
    err = capsys.readouterr().err
    assert needle in err and "expected one argument" not in err


@pytest.mark.parametrize("args, option", [
    (["--settle", "1e30"], "--settle"),
    (["--settle", "100000000"], "--settle"),
    (["--dt", "1e-30"], "--dt"),
    (["--seconds", "1e9"], "--seconds"),
])
def test_a_run_of_absurdly_many_steps_is_refused_naming_the_setting(args, option, capsys):
    assert main(["simulate", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"invalid option: {option} = " in err
    # The step count it names is (settle + milled) / dt, worked out here from the numbers given.
    steps = float(err.split("would take ")[1].split(" time steps")[0])
    settle = 1e30 if args[1] == "1e30" else 1e8 if args[1] == "100000000" else 0.3
    seconds = 1e9 if args[0] == "--seconds" else 2.0
    dt = 1e-30 if args[0] == "--dt" else MillConfig().resolved().dt
    assert steps == pytest.approx((settle + seconds) / dt, rel=0.05)


@pytest.mark.parametrize("option, value, needle", [
    ("--checkpoint", "/nonexistent_dir/x.ckpt", "directory /nonexistent_dir does not exist"),
    ("--checkpoint", "{tmp}", "is a directory"),
    ("--vtk", "{file}", "is a file, not a directory"),
    ("--vtk", "{file}/sub", "is a file, not a directory"),
])
def test_output_paths_are_checked_before_the_run(option, value, needle, tmp_path, capsys, monkeypatch):
    (tmp_path / "f").write_text("x")
    value = value.format(tmp=tmp_path, file=tmp_path / "f")
    from planetmill import cli

    def no_run(*a, **k):  # the check must come before any stepping
        raise AssertionError("the run started")

    monkeypatch.setattr(cli, "simulate", no_run)
    assert main(["simulate", option, value, *SHORT]) == 2
    err = capsys.readouterr().err
    assert f"invalid option: {option} {value}" in err and needle in err


@pytest.mark.parametrize("command", [["sweep", "--speeds", "100"], ["reproduce", "--tiny"], ["loop"], ["study", "balls", "3"]])
def test_every_commands_output_options_are_checked_first(command, capsys):
    option = "--store" if command[0] == "sweep" else "--out"
    rc = main([*command, option, "/nonexistent_dir/x/y" if option == "--store" else "/etc/passwd/x"])
    assert rc == 2
    assert f"invalid option: {option}" in capsys.readouterr().err


def test_a_failed_checkpoint_write_keeps_the_finished_run(tmp_path, capsys, monkeypatch):
    import planetmill.checkpoint as ck

    ckpt = tmp_path / "x.ckpt"

    def full_disk(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ck, "save", full_disk)
    monkeypatch.chdir(tmp_path)
    rc = main(["simulate", "--checkpoint", str(ckpt), "--json", "--no-progress", *SHORT])
    out, err = capsys.readouterr()
    assert rc == 1
    summary = json.loads(out)  # the run is printed, not thrown away
    assert summary["seconds"] == pytest.approx(0.01, abs=summary["dt"]) and summary["power_w"] > 0
    assert "--checkpoint" in err and "No space left" in err and "Traceback" not in err
    saved = Path(err.split("saved to ")[1].strip())
    assert json.loads(saved.read_text())["power_w"] == summary["power_w"]


def test_chunked_run_with_progress_equals_one_simulate_call(monkeypatch):
    from planetmill.simulate import simulate

    simulate_mod = sys.modules["planetmill.simulate"]  # the package's `simulate` is the function
    from planetmill.sweep import comparable

    monkeypatch.setattr(simulate_mod, "PROGRESS_STEPS", 30_000)  # several chunks
    cfg = MillConfig(speed_rpm=300, settle_seconds=0.01)
    seen = []
    a = simulate(cfg, 0.0523, on_progress=seen.append)  # not a whole number of samples
    b = simulate(cfg, seconds=0.0523)
    assert comparable(a.summary) == comparable(b.summary)
    assert np.array_equal(a.series["wall_work"], b.series["wall_work"])
    assert seen[0] == 0.0 and seen[-1] == pytest.approx(0.0523, abs=a.summary["dt"]) and seen == sorted(seen)
    assert len(seen) > 3


def _stderr_on_a_terminal(*args):
    import fcntl
    import os
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a fresh pty is 0 columns wide
    p = subprocess.Popen([sys.executable, "-m", "planetmill.cli", *args], stdout=subprocess.PIPE, stderr=slave, text=True)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    p.wait(timeout=120)
    os.close(master)
    return p.returncode, b"".join(chunks).decode(errors="replace")


def test_progress_bar_with_time_left_on_a_terminal_only():
    rc, err = _stderr_on_a_terminal("simulate", "--seconds", "0.3", "--settle", "0.01", "--balls", "3")
    assert rc == 0
    assert "milling" in err and "%|" in err and "<" in err  # [elapsed<remaining]
    rc, err = _stderr_on_a_terminal("simulate", "--seconds", "0.05", "--settle", "0.01", "--balls", "3", "--no-progress")
    assert rc == 0 and "%|" not in err
    p = run_cli("simulate", "--seconds", "0.05", "--settle", "0.01", "--balls", "3")  # stderr a pipe
    assert p.returncode == 0 and "%|" not in p.stderr


def test_simulate_vtk_writes_a_paraview_series(tmp_path, capsys):
    from planetmill.vtk import read_pvd

    out = tmp_path / "pv"
    assert main(["simulate", "--vtk", str(out), "--vtk-every", "0.005", "--json", *SHORT, "--balls", "4"]) == 0
    entries = read_pvd(out / "planetmill.pvd")
    times = sorted({t for t, _, _ in entries})
    # 0.01 s milled, a frame every 0.005 s of the 1 ms samples from t = 0: 0, 0.005 and the end, 0.01.
    assert times == pytest.approx([0.0, 0.005, 0.01], abs=1e-6)
    assert all(f.exists() for _, _, f in entries)
    import meshio

    balls = meshio.read(next(f for t, part, f in entries if part == 0))
    assert balls.points.shape == (4, 3)
    # The `spin` field docs/studies.md lists: with velocity_bowl it gives the kinetic energy
    # relative to the bowl that the same run's series holds at its last sample.
    from planetmill import _core, simulate

    cfg = MillConfig(settle_seconds=0.01, n_balls=4)
    run = simulate(cfg, 0.01)
    last = meshio.read(next(f for t, part, f in sorted(entries) if part == 0 and t == times[-1]))
    mass = cfg.ball_density * 4 / 3 * np.pi * cfg.ball_radius**3
    spin_bowl = _core.bowl_motion(cfg.core_dict(), np.array([times[-1]]))["spin"][0]
    w_rel = last.point_data["spin"] - np.array([0.0, 0.0, spin_bowl])
    ek = 0.5 * mass * (last.point_data["velocity_bowl"] ** 2).sum() + 0.5 * 0.4 * mass * cfg.ball_radius**2 * (w_rel**2).sum()
    assert ek == pytest.approx(run.series["kinetic_rel"][-1], rel=1e-9)


def test_loop_base_is_an_alias_of_config(tmp_path, monkeypatch, capsys):
    # Issue 13 item 5: one meaning for the two spellings.
    from planetmill import loop

    path = tmp_path / "m.toml"
    path.write_text("viscous_normal = 0.2\nviscous_shear = 0.2\n")
    seen = []

    class Stop(Exception):
        pass

    def fake_run_loop(data, base, **kw):
        seen.append(base)
        raise Stop

    monkeypatch.setattr(loop, "run_loop", fake_run_loop)
    for option in ("--base", "--config"):
        with pytest.raises(Stop):
            main(["loop", option, str(path), "--seconds", "0.01"])
    assert seen[0] == seen[1] and seen[0].viscous_normal == 0.2
    assert main(["loop", "--base", str(path), "--config", str(path)]) == 2
    assert "--base or --config" in capsys.readouterr().err


def test_the_example_config_loads_and_runs(capsys):
    # examples/my_mill.toml (issue 13 item 6): every key it sets is read, and a short run of it works.
    from planetmill.config import run_settings

    path = Path(__file__).resolve().parents[2] / "examples" / "my_mill.toml"
    cfg = MillConfig.from_toml(path)
    assert (cfg.n_balls, cfg.ball_radius, cfg.ball_density, cfg.speed_rpm, cfg.viscous_normal) == (20, 0.0075, 7800.0, 300.0, 0.5)
    assert run_settings(path) == {"seconds": 2.0, "sample_interval": 0.001}
    assert main(["simulate", "--config", str(path), "--seconds", "0.01", "--settle", "0.01", "--json", "--no-progress"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_balls"] == 20 and out["speed_rpm"] == 300.0 and out["energy_residual"] < 0.01


def test_the_loop_keeps_dt_unset_unless_a_file_or_option_sets_it(tmp_path):
    # The loop's design runs (other V, other effects) each take their own recommended step, so
    # its base config keeps dt unset; a dt from the file or --dt is kept as given.
    import argparse

    from planetmill import _core
    from planetmill.cli import config_from_args

    def args(**kw):
        return argparse.Namespace(**{"config": None, "seconds": None, "dt": None, **kw})

    cfg, _ = config_from_args(args(viscous=0.6), resolve=False)
    assert cfg.dt is None
    resolved, _ = config_from_args(args(viscous=0.6))
    assert resolved.dt == _core.recommended_dt(resolved.core_dict())
    f = tmp_path / "m.toml"
    f.write_text("dt = 1e-7\n")
    assert config_from_args(args(config=str(f)), resolve=False)[0].dt == 1e-7
    assert config_from_args(args(dt=2e-7), resolve=False)[0].dt == 2e-7


# -- issue 24: messages a user can act on ----------------------------------------------------


@pytest.mark.parametrize("argv, needle", [
    (["simulate", "--speed", "400rpm"], "argument --speed: '400rpm': a plain number; the unit (r/min) is implied: write 400"),
    (["simulate", "--seconds", "2s"], "argument --seconds: '2s': a plain number; the unit (s) is implied: write 2"),
    (["sweep", "--speeds", "200", "300rpm"], "the unit (r/min) is implied: write 300"),
    (["reproduce", "--tiny", "--speeds", "200", "200"], "--speeds 200 given twice"),
])
def test_messages_say_what_to_write(argv, needle, capsys, tmp_path):
    try:
        code = main([*argv, "--no-progress"] if argv[0] != "simulate" else argv)
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and needle in err, err


def test_a_typo_in_a_config_file_is_answered_with_the_setting_meant(tmp_path, capsys):
    path = tmp_path / "mine.toml"
    path.write_text("[mill]\nn_ball = 20\n")
    assert main(["simulate", "--config", str(path), *SHORT]) == 2
    assert "unknown setting 'n_ball': did you mean n_balls?" in capsys.readouterr().err


def test_ball_radius_in_mm_is_refused_with_the_si_hint(tmp_path, capsys):
    path = tmp_path / "mine.toml"
    path.write_text("ball_radius = 20\n")
    assert main(["simulate", "--config", str(path), *SHORT]) == 2
    err = capsys.readouterr().err
    assert "ball_radius = 20" in err and "settings are SI units: ball_radius is in m (20 mm would be 0.02)" in err


def test_config_help_names_the_mill_table_of_the_example(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    assert "[mill]" in capsys.readouterr().out.replace("\n", " ")
    assert "[mill]" in (Path(__file__).resolve().parents[2] / "examples" / "my_mill.toml").read_text()


@pytest.mark.parametrize("argv", [
    ["simulate"], ["sweep"], ["reproduce"], ["study", "balls", "5"], ["loop"],
])
def test_every_command_takes_no_progress(argv):
    from planetmill.cli import build_parser

    args = build_parser(argv).parse_args([*argv, "--no-progress"])
    assert args.no_progress is True


def test_study_of_the_number_of_balls_names_it_once():
    from planetmill.study import Study, format_table

    row = {"speed_rpm": 400.0, "value": 5.0, "n_balls": 5, "power_w": 1.0, "regime": "cascading"}
    header = format_table(Study(param="balls", unit="", seconds=0.1, rows=[row])).splitlines()[0].split()
    assert header.count("balls") == 1
    header = format_table(Study(param="friction", unit="", seconds=0.1, rows=[row])).splitlines()[0].split()
    assert "balls" in header and "friction" in header


def test_version_is_the_release_in_pyproject_and_cargo(capsys):
    import tomllib

    root = Path(__file__).resolve().parents[2]
    py = tomllib.loads((root / "pyproject.toml").read_text())["project"]["version"]
    rust = tomllib.loads((root / "Cargo.toml").read_text())["package"]["version"]
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"planetmill {py}" and py == rust == "0.2.0"


@pytest.mark.parametrize("entry, expected_rc", [("run", -signal.SIGINT), ("main", 0)])
def test_a_ctrl_c_while_the_command_exits_ends_it_quietly(entry, expected_rc):
    # A SIGINT sent from an exit handler arrives after the command's work is done. Through
    # `run` (the `planetmill` command) it ends the process by the signal, with nothing printed;
    # `main` alone (as a script calling it would) leaves Python's handler, which complains.
    script = (
        "import atexit, os, signal, sys\n"
        "from planetmill import cli\n"
        "atexit.register(lambda: os.kill(os.getpid(), signal.SIGINT))\n"
        f"code = cli.{entry}()\n"
        "sys.exit(code)\n"
    )
    done = subprocess.run([sys.executable, "-c", script, "config-reference"], capture_output=True, timeout=60,
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert done.returncode == expected_rc, done.stderr.decode()
    assert (b"KeyboardInterrupt" in done.stderr) == (entry == "main"), done.stderr.decode()
    assert b"[mill]" in done.stdout  # the command itself ran to its end
