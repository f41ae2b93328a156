"""The campaign journal: SQLite in the output folder, one transaction per sample.

A row commits only after the capture's files are on disk (written under a temporary name,
fsynced, renamed), so at every instant — Ctrl-C, SIGKILL, power loss — the journal says
exactly what has been measured. SQLite runs with ``synchronous=FULL`` in WAL mode: a
committed row survives a power cut.

Tables
------
meta(key, value)
    campaign fingerprint and text, rig text, software version, creation time.
runs(run_id, started_utc, stopped_utc, status, message, software_version)
samples(seq, kind, ordinal, config_index, phi_i, theta_i, phi_o, theta_o, joints, readings,
        files, exposures_s, t_start_s, t_end_s, wall_utc, temperatures, calibration_ids,
        device_state, run_id)
    ``seq`` is the row's position in the run's deterministic sequence of samples and
    references; ``kind`` is "sample", "dark" or "white" (or "drift", the white configuration
    on the sample); ``config_index`` is the plan position of a sample (NULL for references);
    angles in degrees; JSON columns for lists.

Fly scans (:class:`acquisition.run.runner.Runner` with a fly plan) add one row kind, ``segment``: one row — one
transaction — per segment flown, so a kill leaves a segment either whole or absent. Its
``readings`` are ``[[v0, v1, …]]`` (every buffered reading, in order), its angles those of the
segment's start, ``joints`` the positions at its end, ``config_index`` NULL (a segment passes
through several configurations), and ``device_state["fly"]`` (:data:`FLY_RECORD_KEYS`) holds
what reduction needs: ``segment`` (:meth:`drivers.fly.FlySegment.to_json`), ``item`` and
``configurations`` (the fly plan's), ``count``, ``window_start_s`` (each reading's window
start, bench clock), ``integration_s``, ``interval_s``, ``unit``, ``stream`` ({joint: {"t_s":
[…], "deg": […]}}, the position stream) and ``started`` (the StartedMove as sent). The schema
is unchanged, so stop-and-go journals read as before and readers that select ``sample`` rows
never see a segment; :meth:`Journal.segments` returns them with their record. The fly plan's
items are in meta ``fly_plan`` (:data:`FLY_PLAN_META`).
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterator

from processing.files import write_bytes_atomically

JOURNAL_NAME = "journal.sqlite"
#: Meta key of a fly scan's plan (acquisition.scans.fly.FlyPlan.to_json).
FLY_PLAN_META = "fly_plan"
#: What a ``segment`` row's ``device_state["fly"]`` holds (module notes).
FLY_RECORD_KEYS = ("item", "segment", "configurations", "count", "window_start_s", "integration_s", "interval_s",
                   "unit", "stream", "started")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    run_id INTEGER PRIMARY KEY, started_utc TEXT NOT NULL, stopped_utc TEXT, status TEXT NOT NULL,
    message TEXT, software_version TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS samples (
    seq INTEGER PRIMARY KEY, kind TEXT NOT NULL, ordinal INTEGER NOT NULL, config_index INTEGER,
    phi_i REAL, theta_i REAL, phi_o REAL, theta_o REAL, joints TEXT NOT NULL, readings TEXT NOT NULL,
    files TEXT NOT NULL, exposures_s TEXT NOT NULL, t_start_s REAL NOT NULL, t_end_s REAL NOT NULL,
    wall_utc TEXT NOT NULL, temperatures TEXT NOT NULL, calibration_ids TEXT NOT NULL,
    device_state TEXT NOT NULL, run_id INTEGER NOT NULL);
CREATE UNIQUE INDEX IF NOT EXISTS samples_config ON samples(config_index) WHERE config_index IS NOT NULL;
"""


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def write_file_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that the file is either absent or complete."""
    write_bytes_atomically(path, data)


@dataclass(frozen=True)
class Row:
    seq: int
    kind: str
    ordinal: int
    config_index: int | None
    phi_i: float | None
    theta_i: float | None
    phi_o: float | None
    theta_o: float | None
    joints: dict
    readings: list
    files: list
    exposures_s: list
    t_start_s: float
    t_end_s: float
    wall_utc: str
    temperatures: dict
    calibration_ids: list
    device_state: dict
    run_id: int


_JSON = ("joints", "readings", "files", "exposures_s", "temperatures", "calibration_ids", "device_state")


class Journal:
    """One campaign folder's journal. Use :meth:`create` or :meth:`open`."""

    def __init__(self, folder: Path, conn: sqlite3.Connection):
        self.folder = folder
        self.conn = conn

    @staticmethod
    def path_in(folder: Path) -> Path:
        return Path(folder) / JOURNAL_NAME

    @classmethod
    def is_empty(cls, folder: Path) -> bool:
        """Whether the folder's journal is a file of zero bytes: an empty journal (SQLite's
        empty database; a run was stopped before its first write), which ``gonio run
        --new-run`` starts and nothing else opens."""
        path = cls.path_in(folder)
        return path.is_file() and path.stat().st_size == 0

    @classmethod
    def _connect(cls, path: Path) -> sqlite3.Connection:
        conn = sqlite3.connect(path, isolation_level=None, timeout=10.0)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=FULL")
        return conn

    @classmethod
    def create(cls, folder: Path, meta: dict[str, str]) -> "Journal":
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        conn = cls._connect(cls.path_in(folder))
        for stmt in _SCHEMA.strip().split(";"):
            if stmt.strip():
                conn.execute(stmt)
        conn.execute("BEGIN")
        conn.executemany("INSERT OR REPLACE INTO meta(key, value) VALUES (?, ?)", list(meta.items()))
        conn.execute("COMMIT")
        return cls(folder, conn)

    @classmethod
    def _connect_read_only(cls, path: Path, *, check_same_thread: bool = True) -> sqlite3.Connection:
        """A connection that writes nothing into the folder, for commands that only read: an
        archived, shared or read-only folder reads as it is and stays exactly as it was.

        Without a ``-wal`` (or with an empty one) no run has the journal open and every
        committed row is in the main file: it opens ``immutable=1`` — no locks, no ``-wal`` or
        ``-shm`` created, readable where nothing can be written. With one (a run in progress,
        or one killed before it checkpointed) its rows are needed: ``mode=ro`` reads it through
        the ``-shm``, SQLite's index of it (a lock table, not data); without a ``-shm``, which
        a reader would have to create, a private copy of the journal and its ``-wal`` is read
        instead (copied into memory, the temporary files gone at once)."""
        uri = path.resolve().as_uri()
        wal, shm = Path(f"{path}-wal"), Path(f"{path}-shm")
        if not wal.exists() or wal.stat().st_size == 0:
            return sqlite3.connect(f"{uri}?mode=ro&immutable=1", uri=True, isolation_level=None, timeout=10.0,
                                   check_same_thread=check_same_thread)
        if shm.exists():
            conn = sqlite3.connect(f"{uri}?mode=ro", uri=True, isolation_level=None, timeout=10.0,
                                   check_same_thread=check_same_thread)
            try:
                conn.execute("SELECT count(*) FROM meta").fetchone()
                return conn
            except sqlite3.OperationalError:  # e.g. a -shm it may not read: the copy below
                conn.close()
        import shutil
        import tempfile

        with tempfile.TemporaryDirectory(prefix="gonio-journal-") as tmp:
            copy = Path(tmp) / JOURNAL_NAME
            shutil.copyfile(path, copy)
            shutil.copyfile(wal, Path(f"{copy}-wal"))
            src = sqlite3.connect(copy, isolation_level=None)
            try:
                memory = sqlite3.connect(":memory:", isolation_level=None, check_same_thread=check_same_thread)
                src.backup(memory)  # the -wal's rows replayed into the copy on the way
            finally:
                src.close()
        return memory

    @classmethod
    def open(cls, folder: Path, *, read_only: bool = False) -> "Journal":
        """The folder's journal; ``read_only``: for commands that only read it, a connection
        that writes nothing into the folder (:meth:`_connect_read_only`), so a read-only or
        archived folder opens too."""
        path = cls.path_in(folder)
        if not path.exists():
            raise FileNotFoundError(f"{folder}: no campaign journal ({JOURNAL_NAME}) here")
        if cls.is_empty(folder):  # before connecting: SQLite would write a header into it
            raise ValueError(f"{path}: an empty journal (0 bytes, nothing measured); start the run with gonio run "
                             f"CAMPAIGN.toml --rig RIG.toml --out {folder} --new-run")
        try:
            conn = cls._connect_read_only(path) if read_only else cls._connect(path)
            conn.execute("SELECT count(*) FROM samples").fetchone()
        except (sqlite3.DatabaseError, OSError) as exc:  # OSError: the read-only copy could not be made
            raise ValueError(f"{path}: not a readable campaign journal ({exc})") from None
        return cls(Path(folder), conn)

    def meta(self) -> dict[str, str]:
        return dict(self.conn.execute("SELECT key, value FROM meta"))

    def set_meta(self, key: str, value: str) -> None:
        """Write one meta entry (committed at once)."""
        self.conn.execute("INSERT OR REPLACE INTO meta(key, value) VALUES (?, ?)", (key, value))

    def set_meta_many(self, entries) -> None:
        """Write several meta entries (key, value) in one transaction: all of them or none, so
        a resume never finds, e.g., a stage's record without the plan order it extends."""
        conn = self.conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            conn.executemany("INSERT OR REPLACE INTO meta(key, value) VALUES (?, ?)", list(entries))
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise

    def start_run(self, software_version: str) -> int:
        cur = self.conn.execute("INSERT INTO runs(started_utc, status, software_version) VALUES (?, 'running', ?)",
                                (utc_now(), software_version))
        run_id = cur.lastrowid
        assert run_id is not None  # sqlite3 sets it after an INSERT
        return int(run_id)

    def end_run(self, run_id: int, status: str, message: str = "") -> None:
        self.conn.execute("UPDATE runs SET stopped_utc = ?, status = ?, message = ? WHERE run_id = ?",
                          (utc_now(), status, message, run_id))

    def runs(self) -> list[dict[str, Any]]:
        cur = self.conn.execute("SELECT run_id, started_utc, stopped_utc, status, message, software_version "
                                "FROM runs ORDER BY run_id")
        cols = [d[0] for d in cur.description]
        return [dict(zip(cols, r)) for r in cur]

    def add(self, row: Row) -> None:
        """Commit one sample or reference (its files must already be on disk)."""
        values = [getattr(row, f) for f in Row.__dataclass_fields__]
        values = [json.dumps(v) if name in _JSON else v for name, v in zip(Row.__dataclass_fields__, values)]
        self.conn.execute("BEGIN IMMEDIATE")
        try:
            self.conn.execute(f"INSERT INTO samples VALUES ({', '.join('?' * len(values))})", values)
            self.conn.execute("COMMIT")
        except BaseException:
            self.conn.execute("ROLLBACK")
            raise

    def rows(self, kind: str | None = None, *, since_seq: int = 0) -> Iterator[Row]:
        q = "SELECT * FROM samples WHERE seq >= ?" + (" AND kind = ?" if kind else "") + " ORDER BY seq"
        for r in self.conn.execute(q, (since_seq, kind) if kind else (since_seq,)):
            d = dict(zip(Row.__dataclass_fields__, r))
            for k in _JSON:
                d[k] = json.loads(d[k])
            yield Row(**d)

    def last(self, kind: str | None = None) -> Row | None:
        q = "SELECT seq FROM samples" + (" WHERE kind = ?" if kind else "") + " ORDER BY seq DESC LIMIT 1"
        r = self.conn.execute(q, (kind,) if kind else ()).fetchone()
        return None if r is None else next(self.rows(since_seq=r[0]))

    def segments(self) -> Iterator[tuple[Row, dict]]:
        """A fly scan's ``segment`` rows, each with its ``device_state["fly"]`` record."""
        for row in self.rows("segment"):
            yield row, row.device_state["fly"]

    def count(self, kind: str = "sample") -> int:
        return int(self.conn.execute("SELECT count(*) FROM samples WHERE kind = ?", (kind,)).fetchone()[0])

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> "Journal":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
