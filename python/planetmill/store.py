"""The results store: every finished run of a sweep or a calibration, in one SQLite file.

One row per run, keyed by ``run_key(config, seconds, sample_interval)``: a SHA-256 of the
resolved settings, the milled time, the sampling interval and ``CODE_VERSION``. A run made with
other settings or by other code therefore has another key and is never returned for this one.

Safety (docs/sweeps.md): WAL journal, a busy timeout so that several processes can write at
once, each row written in one transaction (a killed writer leaves either the whole row or
nothing), and every row checked when read (checksum of the series blob, then decoding): a
damaged row is reported with a warning and treated as absent, so the run is simply made again.
A file that is not a planetmill store is refused with an error naming it and is never written.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import sqlite3
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # typing.Self is Python 3.11+; annotations are not evaluated at run time
    from typing_extensions import Self

    from .simulate import MilledStart

from . import _core
from .config import MillConfig, check_run_time
from .exceptions import DataError

#: Version of the store's tables; a file with another version is refused, never migrated blindly.
SCHEMA_VERSION = 2
#: SQLite ``PRAGMA application_id`` of a planetmill store ("PMIL").
APPLICATION_ID = 0x504D494C
#: How long a writer waits for another process's transaction [ms].
BUSY_TIMEOUT_MS = 60_000

_SQLITE_MAGIC = b"SQLite format 3\x00"
_PY_SOURCES = ("config.py", "simulate.py", "steady.py")


def _code_version() -> str:
    """``<version>+<core hash>.<python hash>``: the package version, the first 12 hex digits of
    the SHA-256 of the compiled core, and 8 of the Python files that turn a run into its summary
    (config.py, simulate.py, steady.py). Any rebuild or edit of these gives a new version."""
    core = hashlib.sha256(Path(_core.__file__).read_bytes()).hexdigest()[:12]
    py = hashlib.sha256()
    here = Path(__file__).parent
    for name in _PY_SOURCES:
        py.update(name.encode() + b"\0" + (here / name).read_bytes())
    return f"{_core.__version__}+{core}.{py.hexdigest()[:8]}"


#: The code that made a run; part of every key, so results from different code never mix.
CODE_VERSION: str = _code_version()

_FLOAT_FIELDS = {
    f.name for f in dataclasses.fields(MillConfig) if str(f.type).replace(" ", "").startswith("float")
}


def _canonical_config(config: MillConfig) -> dict[str, Any]:
    """The resolved core settings with integers in float fields written as floats, so that
    ``speed_rpm=300`` and ``speed_rpm=300.0`` give the same key."""
    d = config.resolved().core_dict()
    for k, v in d.items():
        if k in _FLOAT_FIELDS and isinstance(v, int) and not isinstance(v, bool):
            d[k] = float(v)
    return d


def _canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def run_key(config: MillConfig, seconds: float, sample_interval: float, start: MilledStart | None = None) -> str:
    """The store key of a run: SHA-256 (hex) of the canonical JSON of the resolved core settings,
    the milled time [s], the sampling interval [s], the milled charge it starts from (``start``:
    its config and milled time, when given) and ``CODE_VERSION``.

    Raises ConfigError (naming the setting) for a config the core refuses, or for a config that
    may not continue ``start``.
    """
    seconds = check_run_time(seconds, "seconds", "invalid run setting")
    sample_interval = check_run_time(sample_interval, "sample_interval", "invalid run setting")
    payload: dict[str, Any] = {
        "config": _canonical_config(config),
        "seconds": seconds,
        "sample_interval": sample_interval,
        "code_version": CODE_VERSION,
    }
    if start is not None:
        start.check(config)
        check_run_time(start.seconds, "start seconds", "invalid run setting")
        payload["start"] = _start_dict(start)
    return hashlib.sha256(_canonical_json(payload).encode()).hexdigest()


def _start_dict(start: MilledStart) -> dict[str, Any]:
    """A milled start as the store writes it (and its key hashes it)."""
    return {"config": _canonical_config(start.config), "seconds": float(start.seconds)}


def _start_of(d: dict[str, Any]) -> MilledStart:
    from .simulate import MilledStart

    return MilledStart(MillConfig(**d["config"]), float(d["seconds"]))


@dataclass
class RunRecord:
    """One finished run as a sweep returns it and the store keeps it.

    ``config`` is the resolved config (``dt`` filled in), ``seconds`` the milled time [s],
    ``sample_interval`` the sampling interval of ``series`` [s]; ``summary`` and ``series`` are
    those of ``planetmill.simulate.simulate``. ``reused`` is true where the run came from the
    store instead of being simulated.
    """

    key: str
    config: MillConfig
    seconds: float
    sample_interval: float
    summary: dict
    series: dict[str, np.ndarray] = field(repr=False)
    reused: bool = False
    #: The milled charge the run continued (None: it started from rest).
    start: MilledStart | None = None


def encode_series(series: dict[str, np.ndarray]) -> bytes:
    """The series as a compressed ``.npz`` archive (no pickles)."""
    buf = io.BytesIO()
    # numpy's stub reads **arrays as its keyword options.
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in series.items()})  # type: ignore[arg-type]
    return buf.getvalue()


def decode_series(blob: bytes) -> dict[str, np.ndarray]:
    """The series of ``encode_series``; every array is read (and its zip CRC checked) here."""
    with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS planetmill_meta (
    name TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    key TEXT PRIMARY KEY,
    code_version TEXT NOT NULL,
    config_json TEXT NOT NULL,
    seconds REAL NOT NULL,
    sample_interval REAL NOT NULL,
    speed_rpm REAL NOT NULL,
    summary_json TEXT NOT NULL,
    series BLOB NOT NULL,
    series_sha256 TEXT NOT NULL,
    created_at REAL NOT NULL,
    start_json TEXT
);
INSERT OR IGNORE INTO planetmill_meta (name, value) VALUES ('schema_version', '{SCHEMA_VERSION}');
"""



class ResultStore:
    """Finished runs in an SQLite file (created if absent).

    >>> import tempfile, os
    >>> store = ResultStore(os.path.join(tempfile.mkdtemp(), "runs.sqlite"))
    >>> store.keys()
    []

    Raises DataError naming the file if it is not SQLite, is SQLite but not a planetmill store,
    or has another schema version; such a file is left untouched.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._check_file()
        self._conn = self._connect()
        self._init_schema()

    # -- opening -----------------------------------------------------------------------------

    def _check_file(self) -> None:
        p = self.path
        if p.is_dir():
            raise DataError(f"results store {p} is a directory; give a file name")
        if not p.parent.is_dir():
            raise DataError(f"results store {p}: directory {p.parent} does not exist")
        if p.exists() and p.stat().st_size > 0:
            try:
                with open(p, "rb") as f:
                    head = f.read(len(_SQLITE_MAGIC))
            except OSError as e:
                raise DataError(f"results store {p} cannot be read: {e.strerror}") from None
            if head != _SQLITE_MAGIC:
                raise DataError(
                    f"results store {p} is not an SQLite database (not written); "
                    "give a new file name or a planetmill store"
                )

    def _connect(self) -> sqlite3.Connection:
        try:
            conn = sqlite3.connect(str(self.path), timeout=BUSY_TIMEOUT_MS / 1000, isolation_level=None)
        except sqlite3.Error as e:
            raise DataError(f"results store {self.path} cannot be opened: {e}") from None
        try:
            conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
            # Identify the file before changing anything in it.
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            app_id = conn.execute("PRAGMA application_id").fetchone()[0]
        except sqlite3.DatabaseError as e:
            conn.close()
            raise DataError(f"results store {self.path} is not a readable SQLite database ({e}); not written") from None
        if tables:
            if "planetmill_meta" not in tables or "runs" not in tables or app_id != APPLICATION_ID:
                conn.close()
                shown = ", ".join(sorted(tables)[:5])
                raise DataError(
                    f"results store {self.path} is an SQLite database but not a planetmill results store "
                    f"(tables: {shown}); not written, give a new file name"
                )
            row = conn.execute("SELECT value FROM planetmill_meta WHERE name = 'schema_version'").fetchone()
            if row is not None and row[0] == "1":
                self._migrate_from_1(conn)
                row = (str(SCHEMA_VERSION),)
            if row is None or row[0] != str(SCHEMA_VERSION):
                conn.close()
                found = row[0] if row else "none"
                raise DataError(
                    f"results store {self.path} has schema version {found}; this planetmill reads version "
                    f"{SCHEMA_VERSION}; not written, give a new file name"
                )
        self._retry(lambda: conn.execute("PRAGMA journal_mode = WAL"))
        conn.execute("PRAGMA synchronous = NORMAL")
        return conn

    def _migrate_from_1(self, conn: sqlite3.Connection) -> None:
        """Version 1 had no ``start_json`` column (every run started from rest): add it, empty,
        keeping every stored run."""
        try:
            conn.execute("BEGIN IMMEDIATE")
            columns = {r[1] for r in conn.execute("PRAGMA table_info(runs)")}
            if "start_json" not in columns:
                conn.execute("ALTER TABLE runs ADD COLUMN start_json TEXT")
            conn.execute("UPDATE planetmill_meta SET value = ? WHERE name = 'schema_version'", (str(SCHEMA_VERSION),))
            conn.execute("COMMIT")
        except sqlite3.Error as e:
            conn.rollback()
            conn.close()
            raise DataError(f"results store {self.path}: cannot add the start column of schema version {SCHEMA_VERSION} ({e}); "
                            "nothing was changed") from None

    def _init_schema(self) -> None:
        def create() -> None:
            with self._transaction() as c:
                c.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                for stmt in _SCHEMA.split(";"):
                    if stmt.strip():
                        c.execute(stmt)

        self._retry(create)

    def _retry(self, fn: Any, attempts: int = 20) -> Any:
        """Run ``fn``, retrying while another process holds a lock that the busy timeout does
        not cover (changing the journal mode, first creation)."""
        for i in range(attempts):
            try:
                return fn()
            except sqlite3.OperationalError as e:
                if "locked" not in str(e) or i == attempts - 1:
                    raise DataError(f"results store {self.path}: {e}") from None
                time.sleep(0.05 * (i + 1))

    class _Tx:
        def __init__(self, conn: sqlite3.Connection):
            self.conn = conn

        def __enter__(self) -> sqlite3.Connection:
            self.conn.execute("BEGIN IMMEDIATE")
            return self.conn

        def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
            if exc_type is None:
                self.conn.execute("COMMIT")
            else:
                self.conn.execute("ROLLBACK")

    def _transaction(self) -> ResultStore._Tx:
        return ResultStore._Tx(self._conn)

    # -- reading and writing -----------------------------------------------------------------

    def put(self, record: RunRecord) -> None:
        """Write one run in one transaction. A run already stored under the same key is kept
        (the second write is dropped), unless the stored row is damaged, which is replaced."""
        blob = encode_series(record.series)
        digest = hashlib.sha256(blob).hexdigest()
        cfg = _canonical_config(record.config)
        row = (
            record.key,
            CODE_VERSION,
            _canonical_json(cfg),
            float(record.seconds),
            float(record.sample_interval),
            float(cfg["speed_rpm"]),
            json.dumps(record.summary, sort_keys=True),
            sqlite3.Binary(blob),
            digest,
            time.time(),
            None if record.start is None else _canonical_json(_start_dict(record.start)),
        )
        with self._transaction() as c:
            old = c.execute(f"SELECT {self._COLUMNS} FROM runs WHERE key = ?", (record.key,)).fetchone()
            if old is not None and self._parse(old)[0] is not None:
                return
            c.execute(
                "INSERT OR REPLACE INTO runs (key, code_version, config_json, seconds, sample_interval, speed_rpm, "
                "summary_json, series, series_sha256, created_at, start_json) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                row,
            )

    def get(self, key: str) -> RunRecord | None:
        """The run stored under ``key`` (``reused=True``), or None if absent, made by other code,
        or damaged (a warning names it)."""
        row = self._conn.execute(f"SELECT {self._COLUMNS} FROM runs WHERE key = ?", (key,)).fetchone()
        if row is None:
            return None
        return self._decode(row)

    def keys(self) -> list[str]:
        """Keys of all stored runs made by this code version (damaged rows included)."""
        rows = self._conn.execute("SELECT key FROM runs WHERE code_version = ? ORDER BY created_at, key", (CODE_VERSION,))
        return [r[0] for r in rows]

    def records(self) -> list[RunRecord]:
        """All intact runs made by this code version, oldest first (damaged rows are skipped
        with a warning)."""
        return list(self._iter_records())

    def __len__(self) -> int:
        return self._conn.execute("SELECT COUNT(*) FROM runs WHERE code_version = ?", (CODE_VERSION,)).fetchone()[0]

    def __contains__(self, key: str) -> bool:
        return self.get(key) is not None

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ResultStore({str(self.path)!r})"

    _COLUMNS = "key, code_version, config_json, seconds, sample_interval, summary_json, series, series_sha256, start_json"

    def _iter_records(self) -> Iterator[RunRecord]:
        rows = self._conn.execute(
            f"SELECT {self._COLUMNS} FROM runs WHERE code_version = ? ORDER BY created_at, key", (CODE_VERSION,)
        ).fetchall()
        for row in rows:
            rec = self._decode(row)
            if rec is not None:
                yield rec

    def _decode(self, row: tuple) -> RunRecord | None:
        rec, problem = self._parse(row)
        if problem is not None:
            warnings.warn(
                f"results store {self.path}: run {row[0][:12]} is damaged ({problem}); treated as absent",
                RuntimeWarning,
                stacklevel=3,
            )
        return rec

    def _parse(self, row: tuple) -> tuple[RunRecord | None, str | None]:
        """The record of a row, or None and what is wrong with it (None: made by other code)."""
        key, code_version, config_json, seconds, sample_interval, summary_json, blob, digest, start_json = row
        if code_version != CODE_VERSION:
            return None, None
        try:
            if hashlib.sha256(blob).hexdigest() != digest:
                raise ValueError("series checksum does not match")
            series = decode_series(blob)
            summary = json.loads(summary_json)
            config = MillConfig(**json.loads(config_json))
            start = None if start_json is None else _start_of(json.loads(start_json))
            if not isinstance(summary, dict):
                raise ValueError("summary is not an object")  # noqa: TRY004 - reported as a corrupt record below
            if run_key(config, seconds, sample_interval, start) != key:
                raise ValueError("its settings do not match its key")
        except Exception as e:  # noqa: BLE001 - any damage means: make the run again
            return None, f"{type(e).__name__}: {e}"
        record = RunRecord(
            key=key,
            config=config,
            seconds=seconds,
            sample_interval=sample_interval,
            summary=summary,
            series=series,
            reused=True,
            start=start,
        )
        return record, None


__all__ = ["CODE_VERSION", "SCHEMA_VERSION", "ResultStore", "RunRecord", "decode_series", "encode_series", "run_key"]
