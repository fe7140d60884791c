"""Checkpoints: the full state of a run in one file, and runs that resume from it.

A checkpoint holds positions, velocities, spins, every contact's shear history, the energy
sums, the time, the config and the series sampled so far. Resuming continues bit for bit as if
the run had never stopped. The file is written to a temporary name, flushed and renamed, so a
crash mid-write leaves the previous checkpoint intact. Layout::

    16 bytes   magic b"PLANETMILL-CKPT\\n"
    8 bytes    header length H, little-endian
    H bytes    JSON header: format_version, code_version, config, sample_interval,
               payload_bytes, payload_sha256
    payload    numpy .npz of the state arrays and the series

A truncated, corrupted or foreign file is refused with a StateError before anything is loaded.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import struct
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from . import _core
from .config import MillConfig
from .exceptions import StateError, read_input

MAGIC = b"PLANETMILL-CKPT\n"
FORMAT_VERSION = 1
STATE_ARRAYS = ("positions", "velocities", "spins", "pair_index", "pair_history", "wall_history", "ledger")


class CheckpointWriteError(StateError):
    """The run finished but its closing checkpoint could not be written. The finished run is
    kept: ``mill`` and ``series`` are the run as it ended, so the caller can still report it."""

    def __init__(self, path: str | Path, error: OSError, mill: Any, series: dict[str, np.ndarray]):
        super().__init__(f"checkpoint {path} could not be written: {error.strerror or error}")
        self.path = Path(path)
        self.mill = mill
        self.series = series


class CheckpointInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a checkpointed run; the run so far was saved (``saved``) to ``path``,
    or could not be (``saved`` False, the message says why). A KeyboardInterrupt still."""

    def __init__(self, path: str | Path, milled_seconds: float, saved: bool, why: str = ""):
        if saved:
            text = f"the run so far ({milled_seconds:.4g} s milled) is saved in {path}; the same command resumes it"
        else:
            text = f"nothing saved in {path}: {why}"
        super().__init__(text)
        self.path = Path(path)
        self.milled_seconds = milled_seconds
        self.saved = saved


def _code_version() -> str:
    from .store import CODE_VERSION

    return CODE_VERSION


def save(path: str | Path, mill: Any, config: MillConfig, sample_interval: float, series: dict[str, np.ndarray]) -> None:
    """Write ``mill``'s state and the ``series`` so far to ``path``, atomically."""
    state = mill.state()
    arrays = {k: np.asarray(state[k]) for k in STATE_ARRAYS}
    arrays.update({f"series/{k}": np.asarray(v) for k, v in series.items()})
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]  # numpy's stub reads **arrays as options
    payload = buf.getvalue()
    header = {
        "format_version": FORMAT_VERSION,
        "code_version": _code_version(),
        "config": config.core_dict(),
        "sample_interval": sample_interval,
        "step_index": int(state["step_index"]),
        "milling": bool(state["milling"]),
        "payload_bytes": len(payload),
        "payload_sha256": hashlib.sha256(payload).hexdigest(),
    }
    head = json.dumps(header, sort_keys=True).encode()
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(MAGIC + struct.pack("<Q", len(head)) + head + payload)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read(path: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The header and arrays of a checkpoint, after checking magic, version, length and checksum."""
    p = Path(path)
    blob = read_input(p, "checkpoint", StateError)
    if not blob.startswith(MAGIC):
        raise StateError(f"{p} is not a planetmill checkpoint (no magic header)")
    if len(blob) < len(MAGIC) + 8:
        raise StateError(f"{p}: truncated checkpoint (no header length)")
    (n,) = struct.unpack("<Q", blob[len(MAGIC) : len(MAGIC) + 8])
    start = len(MAGIC) + 8
    if n > len(blob) - start:
        raise StateError(f"{p}: truncated checkpoint (header of {n} bytes, file too short)")
    try:
        header = json.loads(blob[start : start + n])
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise StateError(f"{p}: checkpoint header is not valid JSON") from None
    if not isinstance(header, dict):
        raise StateError(f"{p}: checkpoint header is not a JSON object")
    if header.get("format_version") != FORMAT_VERSION:
        raise StateError(f"{p}: checkpoint format version {header.get('format_version')!r}, this planetmill reads {FORMAT_VERSION}")
    payload = blob[start + n :]
    if len(payload) != header.get("payload_bytes"):
        raise StateError(f"{p}: truncated checkpoint ({len(payload)} of {header.get('payload_bytes')} payload bytes)")
    if hashlib.sha256(payload).hexdigest() != header.get("payload_sha256"):
        raise StateError(f"{p}: checkpoint checksum mismatch (the file is corrupted)")
    try:
        with np.load(io.BytesIO(payload), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 - numpy raises several kinds on a bad archive
        raise StateError(f"{p}: checkpoint payload cannot be read: {e}") from None
    missing = [k for k in STATE_ARRAYS if k not in arrays]
    if missing:
        raise StateError(f"{p}: checkpoint lacks {missing[0]!r}")
    return header, arrays


def load(path: str | Path, config: MillConfig | None = None) -> tuple[Any, MillConfig, float, dict[str, np.ndarray]]:
    """A mill restored from ``path``, with its config, sample interval and series so far.

    With ``config``, the checkpoint must have been written by a run of exactly that config
    (dt resolved); otherwise a StateError names the first setting that differs.
    """
    header, arrays = read(path)
    stored = header.get("config")
    if not isinstance(stored, dict):
        raise StateError(f"{path}: checkpoint has no config")
    if header.get("code_version") != _code_version():
        raise StateError(
            f"{path}: checkpoint written by planetmill {header.get('code_version')}, this is {_code_version()}; "
            "results from different code are not mixed"
        )
    if config is not None:
        mine = config.resolved().core_dict()
        for key in sorted(set(mine) | set(stored)):
            if mine.get(key) != stored.get(key):
                raise StateError(f"{path}: checkpoint is of another run: {key} = {stored.get(key)!r} there, {mine.get(key)!r} here")
    cfg = MillConfig.from_dict(stored, source=str(path))
    mill = _core.Mill(cfg.core_dict())
    state: dict[str, Any] = {k: arrays[k] for k in STATE_ARRAYS}
    state["step_index"] = int(header["step_index"])
    state["milling"] = bool(header["milling"])
    mill.restore(state)
    series = {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("series/")}
    return mill, cfg, float(header["sample_interval"]), series


def run_with_checkpoints(
    config: MillConfig,
    seconds: float,
    path: str | Path,
    *,
    sample_interval: float = 1e-3,
    every_wall_seconds: float = 60.0,
    on_progress: Callable[[float], None] | None = None,
) -> tuple[Any, dict[str, np.ndarray], bool]:
    """Mill ``config`` for ``seconds``, checkpointing to ``path`` every ``every_wall_seconds`` of
    wall time and at the end. If ``path`` holds a checkpoint of the same run, resume from it.

    Returns the mill, the full series and whether the run was resumed. The run advances in
    chunks of whole sampling intervals, so the series is the same as an uninterrupted run's.
    ``on_progress(milled_seconds)`` is called after each chunk (a progress bar). A checkpoint
    that cannot be written mid-run is warned about and the run goes on; if the closing one
    cannot be written, CheckpointWriteError carries the finished run. Ctrl-C (KeyboardInterrupt)
    saves the run as it stands and raises CheckpointInterrupted saying where (before milling
    starts there is nothing to save: it says so).
    """
    cfg = config.resolved()
    if not (math.isfinite(every_wall_seconds) and every_wall_seconds > 0):
        raise StateError(f"invalid option: checkpoint interval {every_wall_seconds}: a number > 0 s")
    resumed = Path(path).exists()
    try:
        return _run(cfg, seconds, path, sample_interval, every_wall_seconds, on_progress, resumed)
    except CheckpointInterrupted:
        raise
    except KeyboardInterrupt:
        why = "the checkpoint there is as it was" if resumed else "milling had not started"
        raise CheckpointInterrupted(path, 0.0, False, why) from None


def _run(
    cfg: MillConfig,
    seconds: float,
    path: str | Path,
    sample_interval: float,
    every_wall_seconds: float,
    on_progress: Callable[[float], None] | None,
    resumed: bool,
) -> tuple[Any, dict[str, np.ndarray], bool]:
    """``run_with_checkpoints`` past its checks; Ctrl-C while milling saves here."""
    series: dict[str, np.ndarray] = {}
    if resumed:
        mill, _, stored_interval, series = load(path, cfg)
        if stored_interval != sample_interval:
            raise StateError(f"{path}: checkpoint samples every {stored_interval} s, this run every {sample_interval} s")
    else:
        mill = _core.Mill(cfg.core_dict())
        mill.settle()
    dt = cfg.step_s
    every = max(1, round(sample_interval / dt))
    total = round(seconds / dt)
    if series and len(series["time"]) and round(series["time"][-1] / dt) % every != 0 and mill.step_index < total:
        # The stored run ended between samples and closed its series there; a longer run has no
        # such sample, so drop it when extending (a run already complete keeps it).
        series = {k: v[:-1] for k, v in series.items()}
    # Chunks of whole sampling intervals, about a tenth of the checkpoint interval of wall time.
    chunk = every * max(1, round(2e5 / every))
    last = time.monotonic()

    def merged() -> dict[str, np.ndarray]:
        new = mill.series()
        if not series:
            return dict(new)
        # The resumed mill repeats no sample: its series starts after the checkpoint.
        return {k: np.concatenate([series[k], new[k]]) for k in series}

    if on_progress is not None:
        on_progress(max(0, mill.step_index) * dt)
    try:
        while mill.step_index < total:
            n = min(chunk, total - mill.step_index)
            mill.run_steps(n, every)
            if on_progress is not None:
                on_progress(mill.step_index * dt)
            if time.monotonic() - last >= every_wall_seconds:
                try:
                    save(path, mill, cfg, sample_interval, merged())
                except OSError as e:
                    warnings.warn(f"checkpoint {path} could not be written ({e.strerror or e}); the run goes on", stacklevel=3)
                last = time.monotonic()
    except KeyboardInterrupt:
        # Ctrl-C lands between chunks (the kernel steps a chunk without Python): the mill is
        # whole, so keep what was milled rather than lose up to a checkpoint interval of it.
        try:
            save(path, mill, cfg, sample_interval, merged())
        except OSError as e:
            raise CheckpointInterrupted(path, mill.step_index * dt, False, f"it could not be written ({e.strerror or e})") from None
        raise CheckpointInterrupted(path, mill.step_index * dt, True) from None
    full = merged()
    try:
        save(path, mill, cfg, sample_interval, full)
    except OSError as e:
        raise CheckpointWriteError(path, e, mill, full) from e
    return mill, full, resumed
