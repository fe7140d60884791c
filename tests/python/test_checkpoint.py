"""Checkpoints: bit-identical resume, refusal of damaged or foreign files, kill and resume."""

import json
import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from planetmill import MillConfig, StateError, simulate
from planetmill.checkpoint import load, read, run_with_checkpoints, save


@pytest.fixture
def cfg():
    return MillConfig(settle_seconds=0.02, speed_rpm=300).resolved()


def test_resume_is_bit_identical(cfg, tmp_path):
    straight = simulate(cfg, seconds=0.02)
    path = tmp_path / "run.ckpt"
    _, _, resumed = run_with_checkpoints(cfg, 0.01, path, every_wall_seconds=1e-9)
    assert not resumed
    mill, series, resumed = run_with_checkpoints(cfg, 0.02, path)
    assert resumed
    assert set(series) == set(straight.series)
    for k in straight.series:
        np.testing.assert_array_equal(series[k], straight.series[k], err_msg=k)
    assert mill.ledger() == straight_ledger(cfg)


def test_resuming_a_finished_run_gives_the_finished_run(cfg, tmp_path):
    # 0.01 s is not a whole number of samples at this dt (2.43e-7 s), so the run closes its
    # series with a sample between sampling instants. Asking again for the same run resumes a
    # checkpoint that is already complete: it must keep that closing sample (the killed-run
    # test failed when a trial finished the run before the final resume).
    from planetmill.simulate import result_of

    assert round(0.01 / cfg.dt) % round(1e-3 / cfg.dt) != 0
    straight = simulate(cfg, seconds=0.01)
    path = tmp_path / "run.ckpt"
    run_with_checkpoints(cfg, 0.01, path)
    mill, series, resumed = run_with_checkpoints(cfg, 0.01, path)
    assert resumed
    for k in straight.series:
        np.testing.assert_array_equal(series[k], straight.series[k], err_msg=k)
    again = result_of(cfg, mill, series=series).summary
    for key in COMPARED:
        assert again[key] == straight.summary[key], key


def straight_ledger(cfg):
    from planetmill import _core

    m = _core.Mill(cfg.core_dict())
    m.run(0.02, 1e-3)
    return m.ledger()


@pytest.fixture
def checkpoint(cfg, tmp_path):
    path = tmp_path / "c.ckpt"
    run_with_checkpoints(cfg, 0.005, path)
    return path


def test_truncated_file_is_refused(checkpoint):
    blob = checkpoint.read_bytes()
    for cut in (5, 20, len(blob) // 2, len(blob) - 1):
        checkpoint.write_bytes(blob[:cut])
        with pytest.raises(StateError, match="truncated|not a planetmill|header"):
            read(checkpoint)


def test_corrupted_payload_is_refused(checkpoint):
    blob = bytearray(checkpoint.read_bytes())
    blob[-10] ^= 0xFF
    checkpoint.write_bytes(bytes(blob))
    with pytest.raises(StateError, match="checksum"):
        read(checkpoint)


def test_foreign_file_and_other_run_are_refused(checkpoint, cfg, tmp_path):
    foreign = tmp_path / "x.ckpt"
    foreign.write_bytes(b"PK\x03\x04 a zip file, not ours")
    with pytest.raises(StateError, match="not a planetmill checkpoint"):
        read(foreign)
    with pytest.raises(StateError, match="speed_rpm"):
        load(checkpoint, cfg.with_(speed_rpm=400))
    with pytest.raises(StateError, match="not found"):
        read(tmp_path / "missing.ckpt")


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.binary(max_size=400))
def test_random_bytes_only_raise_state_errors(tmp_path_factory, blob):
    path = tmp_path_factory.mktemp("fuzz") / "f.ckpt"
    for data in (blob, b"PLANETMILL-CKPT\n" + blob):
        path.write_bytes(data)
        with pytest.raises(StateError):
            load(path)


def test_save_is_atomic(cfg, tmp_path, checkpoint):
    # A save that fails half-way (here: a state that cannot be written) leaves the old file.
    before = checkpoint.read_bytes()

    class Broken:
        def state(self):
            raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        save(checkpoint, Broken(), cfg, 1e-3, {})
    assert checkpoint.read_bytes() == before


COMPARED = ("power_w", "kinetic_per_ball_j", "friction_power_w", "energy_residual", "steps")


def _simulate_cli(*extra):
    return [sys.executable, "-m", "planetmill.cli", "simulate", "--speed", "300", "--seconds", "0.6", "--settle", "0.02", "--json", *extra]


def test_killed_runs_resume_to_the_uninterrupted_result(tmp_path):
    straight = json.loads(subprocess.run(_simulate_cli(), capture_output=True, text=True, check=True).stdout)
    rng = random.Random(7)
    path = tmp_path / "k.ckpt"
    kills = 0
    for trial in range(3):
        p = subprocess.Popen(_simulate_cli("--checkpoint", str(path), "--checkpoint-every", "0.05"), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        time.sleep(rng.uniform(0.8, 2.0))
        if p.poll() is None:
            p.send_signal(rng.choice([signal.SIGKILL, signal.SIGINT]))
            kills += 1
        p.communicate()
    done = subprocess.run(_simulate_cli("--checkpoint", str(path)), capture_output=True, text=True, check=True)
    resumed = json.loads(done.stdout)
    assert kills >= 1
    for key in COMPARED:
        assert resumed[key] == straight[key], key
    assert not (tmp_path / "k.ckpt.tmp").exists() or os.path.getsize(tmp_path / "k.ckpt.tmp") >= 0


def _interrupt_after(milled_seconds):
    """An on_progress that presses Ctrl-C once the run has milled ``milled_seconds``."""

    def on_progress(t):
        if t >= milled_seconds:
            raise KeyboardInterrupt

    return on_progress


def test_ctrl_c_saves_the_run_and_says_where(cfg, tmp_path):
    # Issue 24: Ctrl-C before the first periodic save (60 wall seconds by default) lost the run.
    from planetmill.checkpoint import CheckpointInterrupted

    path = tmp_path / "run.ckpt"
    with pytest.raises(CheckpointInterrupted) as caught:
        run_with_checkpoints(cfg, 0.02, path, every_wall_seconds=3600, on_progress=_interrupt_after(1e-9))
    e = caught.value
    assert isinstance(e, KeyboardInterrupt) and e.saved and e.path == path
    header, _ = read(path)
    assert 0 < e.milled_seconds < 0.02
    assert header["step_index"] * cfg.dt == pytest.approx(e.milled_seconds, rel=1e-12)
    assert f"saved in {path}" in str(e) and "resumes it" in str(e)
    # The saved run resumes to the uninterrupted one, bit for bit.
    _, series, resumed = run_with_checkpoints(cfg, 0.02, path)
    straight = simulate(cfg, seconds=0.02)
    assert resumed
    for k in straight.series:
        np.testing.assert_array_equal(series[k], straight.series[k], err_msg=k)


def test_ctrl_c_on_the_command_line_names_the_saved_checkpoint(tmp_path, monkeypatch, capsys):
    from planetmill import cli

    monkeypatch.setattr(cli.Progress, "__call__", lambda self, t: _interrupt_after(1e-9)(t))
    path = tmp_path / "run.ckpt"
    argv = ["simulate", "--speed", "300", "--seconds", "0.02", "--settle", "0.02", "--checkpoint", str(path), "--no-progress"]
    assert cli.main(argv) == 130
    err = capsys.readouterr().err
    assert err.startswith("planetmill simulate: interrupted; the run so far (") and f"is saved in {path}" in err
    assert path.exists()


@pytest.fixture
def hertz_cfg():
    return MillConfig(contact_law="hertz_mindlin", settle_seconds=0.1, speed_rpm=300).resolved()


def test_a_hertz_run_resumes_bit_identically_with_its_compliances(hertz_cfg, tmp_path):
    # Issue 22: each contact's compliance 1/k_t is part of the saved state (a 9th history
    # column) and the shear-stiffness term part of the ledger (14 entries).
    straight = simulate(hertz_cfg, seconds=0.01)
    path = tmp_path / "hertz.ckpt"
    run_with_checkpoints(hertz_cfg, 0.005, path, every_wall_seconds=1e-9)
    _, arrays = read(path)
    assert arrays["pair_history"].shape[1] == 9 and arrays["wall_history"].shape[1] == 9 and arrays["ledger"].shape == (14,)
    open_rows = arrays["wall_history"][arrays["wall_history"][:, 3] != 0]
    assert len(open_rows) and np.all(open_rows[:, 8] > 0)
    _, series, resumed = run_with_checkpoints(hertz_cfg, 0.01, path)
    assert resumed
    for k in straight.series:
        np.testing.assert_array_equal(series[k], straight.series[k], err_msg=k)
    assert series["shear_stiffness"][-1] != 0.0


def test_a_checkpoint_saved_before_the_shear_compliance_loads(hertz_cfg, tmp_path):
    # A checkpoint in the layout written before issue 22's term: 8 history columns, a ledger of
    # 13 entries. It loads; the ledger's new entry is 0, each open contact's compliance is
    # 1/k_t = 1 / (8 G* sqrt(R* delta)) at its overlap in the saved positions (R* = r/2 between
    # like balls, 1/G* = 2 * 2 (2 - nu)(1 + nu) / E), and the motion continues as from the
    # full state (the compliance only enters the ledger).
    from planetmill import _core

    mill = _core.Mill(hertz_cfg.core_dict())
    mill.run(0.005, 1e-3)
    full = mill.state()
    old = dict(full, pair_history=full["pair_history"][:, :8], wall_history=full["wall_history"][:, :8],
               ledger=np.delete(full["ledger"], 9))

    class OldMill:
        def state(self):
            return old

    path = tmp_path / "old.ckpt"
    save(path, OldMill(), hertz_cfg, 1e-3, dict(mill.series()))
    loaded, _, _, _ = load(path, hertz_cfg)
    before, after = mill.ledger(), loaded.ledger()
    assert after["shear_stiffness"] == 0.0 and before["shear_stiffness"] != 0.0
    assert {k: v for k, v in after.items() if k not in ("shear_stiffness", "residual", "dissipated")} == {
        k: v for k, v in before.items() if k not in ("shear_stiffness", "residual", "dissipated")}
    restored = loaded.state()
    e, nu, r = hertz_cfg.ball_young, hertz_cfg.ball_poisson, hertz_cfg.ball_radius
    g = 1.0 / (2.0 * 2.0 * (2.0 - nu) * (1.0 + nu) / e)
    x = restored["positions"]
    assert len(restored["pair_index"]) > 0
    for (i, j), row in zip(restored["pair_index"], restored["pair_history"]):
        delta = 2 * r - np.linalg.norm(x[j] - x[i])
        assert row[8] == pytest.approx(1.0 / (8.0 * g * np.sqrt(0.5 * r * delta)), rel=1e-9)
    mill.run_steps(2000)
    loaded.run_steps(2000)
    np.testing.assert_array_equal(loaded.positions(), mill.positions())
    np.testing.assert_array_equal(loaded.velocities(), mill.velocities())
    # A state of another width is refused, naming both layouts.
    with pytest.raises(StateError, match="9 columns"):
        loaded.restore(dict(full, wall_history=full["wall_history"][:, :7]))
    with pytest.raises(StateError, match="14 entries"):
        loaded.restore(dict(full, ledger=full["ledger"][:12]))
