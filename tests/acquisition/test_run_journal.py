"""acquisition.run.journal on real SQLite: rows and meta round-trip, a transaction is all or
nothing, a configuration is journalled once, runs are recorded, and a folder opens with a clear
error when its journal is missing, empty or not a journal; read-only opening writes nothing
into the folder, also when a killed run left a ``-wal`` and no ``-shm``."""

from __future__ import annotations

import shutil
import sqlite3
from dataclasses import replace
from pathlib import Path

import pytest

from acquisition.run.journal import FLY_PLAN_META, JOURNAL_NAME, Journal, Row, write_file_atomically


def row(seq: int, kind: str = "sample", config_index: int | None = None, **changes) -> Row:
    angles = (None, None, None, None) if kind in ("dark", "segment") else (10.0 * seq, 20.0, 180.0, 30.0)
    r = Row(seq, kind, seq, config_index, *angles, joints={"light_zenith": 20.0}, readings=[[1e-9, 1.1e-9]],
            files=[], exposures_s=[0.02], t_start_s=float(seq), t_end_s=seq + 0.5, wall_utc="2026-01-01T00:00:00+00:00",
            temperatures={}, calibration_ids=["dark-1"], device_state={"range": 2e-9}, run_id=1)
    return replace(r, **changes)


@pytest.fixture
def journal(tmp_path):
    with Journal.create(tmp_path / "run", {"campaign_fingerprint": "abc", "rig": "sim"}) as j:
        yield j


def test_rows_and_meta_read_back_as_written(journal):
    written = [row(0, "dark"), row(1, "sample", 0), row(2, "white", device_state={"white": True}), row(3, "sample", 5)]
    for r in written:
        journal.add(r)
    assert list(journal.rows()) == written  # the JSON columns too
    assert list(journal.rows("sample")) == [written[1], written[3]]
    assert list(journal.rows(since_seq=2)) == written[2:]
    assert journal.last() == written[3] and journal.last("white") == written[2] and journal.last("drift") is None
    assert (journal.count(), journal.count("dark"), journal.count("segment")) == (2, 1, 0)
    journal.set_meta("plan_order", "[0, 5]")
    assert journal.meta() == {"campaign_fingerprint": "abc", "rig": "sim", "plan_order": "[0, 5]"}
    journal.close()
    with Journal.open(journal.folder) as again:
        assert list(again.rows()) == written and again.meta()["plan_order"] == "[0, 5]"


def test_a_configuration_is_journalled_once(journal):
    journal.add(row(0, "sample", 7))
    with pytest.raises(sqlite3.IntegrityError):
        journal.add(row(1, "sample", 7))
    journal.add(row(1, "white"))  # references have no config_index: as many as the cadence takes
    journal.add(row(2, "white"))
    assert [r.seq for r in journal.rows()] == [0, 1, 2]  # the refused row rolled back, the journal goes on


def test_several_meta_entries_are_written_all_or_none(journal):
    journal.set_meta_many([("stage_000", "{}"), ("plan_order", "[1]")])
    with pytest.raises(sqlite3.IntegrityError):
        journal.set_meta_many([("stage_001", "{}"), ("plan_order", "[1, 2]"), ("broken", None)])  # NOT NULL
    meta = journal.meta()
    assert "stage_001" not in meta and meta["plan_order"] == "[1]"  # none of the three


def test_runs_are_recorded_with_their_end(journal):
    first = journal.start_run("1.0")
    journal.end_run(first, "interrupted", "Ctrl-C")
    second = journal.start_run("1.1")
    runs = journal.runs()
    assert [(r["run_id"], r["status"], r["message"], r["software_version"]) for r in runs] == \
        [(first, "interrupted", "Ctrl-C", "1.0"), (second, "running", None, "1.1")]
    assert runs[0]["stopped_utc"] >= runs[0]["started_utc"] and runs[1]["stopped_utc"] is None


def test_segments_come_with_their_fly_record(journal):
    fly = {"item": 3, "segment": {"start": {}}, "configurations": [4, 5], "count": 2}
    journal.add(row(0, "sample", 0))
    journal.add(row(1, "segment", device_state={"fly": fly}))
    (got,) = list(journal.segments())
    assert got[0].kind == "segment" and got[0].config_index is None and got[1] == fly
    assert journal.count("sample") == 1  # readers of samples never see a segment
    assert FLY_PLAN_META == "fly_plan"


def test_a_missing_empty_or_foreign_journal_is_one_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match=rf"^{tmp_path}: no campaign journal \(journal.sqlite\) here$"):
        Journal.open(tmp_path)
    (tmp_path / JOURNAL_NAME).touch()  # a run stopped before its first write
    assert Journal.is_empty(tmp_path)
    for read_only in (False, True):
        with pytest.raises(ValueError) as e:
            Journal.open(tmp_path, read_only=read_only)
        assert str(e.value).startswith(f"{tmp_path / JOURNAL_NAME}: an empty journal (0 bytes, nothing measured)")
        assert f"--out {tmp_path} --new-run" in str(e.value)
    assert (tmp_path / JOURNAL_NAME).stat().st_size == 0  # SQLite wrote no header into it
    (tmp_path / JOURNAL_NAME).write_bytes(b"not SQLite at all " * 64)
    assert not Journal.is_empty(tmp_path)
    for read_only in (False, True):
        with pytest.raises(ValueError, match=rf"^{tmp_path / JOURNAL_NAME}: not a readable campaign journal \("):
            Journal.open(tmp_path, read_only=read_only)


def listing(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_closed_journal_opens_read_only_without_a_file_written(journal):
    journal.add(row(0, "sample", 0))
    folder = journal.folder
    journal.close()
    before = listing(folder)
    assert sorted(before) == [JOURNAL_NAME]  # closed cleanly: checkpointed, no -wal left
    with Journal.open(folder, read_only=True) as j:
        assert j.count() == 1
        with pytest.raises(sqlite3.OperationalError, match="readonly"):
            j.set_meta("x", "y")
    assert listing(folder) == before


def test_a_killed_runs_wal_is_read_from_a_private_copy(journal, tmp_path):
    """A ``-wal`` without its ``-shm`` (a killed run's, copied): its rows are read, the folder
    is left as it was."""
    journal.add(row(0, "sample", 0))
    journal.conn.execute("PRAGMA wal_autocheckpoint=0")
    for k in range(1, 4):
        journal.add(row(k, "sample", k))
    copy = tmp_path / "copy"
    copy.mkdir()
    for name in (JOURNAL_NAME, f"{JOURNAL_NAME}-wal"):  # the -wal holds rows the main file does not
        shutil.copyfile(journal.folder / name, copy / name)
    assert (copy / f"{JOURNAL_NAME}-wal").stat().st_size > 0
    before = listing(copy)
    with Journal.open(copy, read_only=True) as j:
        assert [r.seq for r in j.rows()] == [0, 1, 2, 3]
    assert listing(copy) == before  # no -shm made, nothing checkpointed


def test_a_file_written_atomically_is_whole_and_alone(tmp_path):
    target = tmp_path / "out.toml"
    write_file_atomically(target, b"first")
    write_file_atomically(target, b"second, longer")
    assert target.read_bytes() == b"second, longer" and [p.name for p in tmp_path.iterdir()] == ["out.toml"]
