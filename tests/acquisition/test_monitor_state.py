"""acquisition.monitor.state: what the page shows of running, finished, processed and broken
folders (through the server, as a browser asks for it), and the journal read read-only,
never in the writer's way."""

from __future__ import annotations

import base64
import json
import shutil
import sqlite3
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from acquisition.campaign import load_campaign
from acquisition.monitor.server import make_server
from acquisition.monitor.state import Monitor, connect_read_only
from acquisition.run.staged import run_campaign
from drivers.rig import load_rig

from ..waiting import wait_until
from .monitoring import PausedCampaign, finished_folder, get, make_campaign, png_size, port_of, serving, state
from .test_manual import SIM_RIG


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    return finished_folder(tmp_path_factory)


def test_a_finished_folder_state_and_images(finished):
    with serving(finished) as url:
        port = port_of(url)
        s = state(port)
        assert s["campaign"] == "grey-test" and s["rig"] == "sim" and s["sample"] == "simulated grey"
        assert s["done"] == s["planned"] > 0 and s["finished"] and not s["running"]
        assert s["unit"] == "A" and s["per_sample_s_hardware"] > 0 and s["per_sample_s_estimate"] > 0
        assert s["values_basis"].startswith("f_r from acquisition.reduction.reduce.load_samples")
        assert s["slices_count"] > 0
        assert sum(s["fill"][k] for k in ("measured", "symmetry", "missing", "empty")) == pytest.approx(1.0)
        assert s["reference_counts"]["white"] >= 2 and s["drift_percent"] is not None
        assert s["runs"][0]["status"] == "complete" and s["faults"] == [] and s["products"] is None
        assert s["current"] is not None and set(s["joints"]) >= {"light_zenith", "detector_zenith"}
        assert s["images"]["arms.svg"].startswith("data:image/svg+xml;base64,")  # inline: changes with every row
        for name, path in s["images"].items():
            if path.startswith("data:"):
                status, headers, body = 200, {"content-type": path[5:].split(";")[0]}, base64.b64decode(path.split(",")[1])
            else:
                status, headers, body = get(port, path)
            assert status == 200, name
            if name.endswith(".png"):
                assert headers["content-type"] == "image/png" and min(png_size(body)) > 0
            else:
                root = ET.fromstring(body)  # well-formed SVG
                assert root.tag.endswith("svg") and len(root) > 3
        status, headers, body = get(port, "/")
        assert status == 200 and b"monitor.js" in body and "no-referrer" in headers["referrer-policy"]
        assert get(port, "/monitor.js")[0] == get(port, "/monitor.css")[0] == 200
        assert get(port, "/img/nothing.svg")[0] == 404


def test_a_running_campaign_is_read_while_it_runs_and_progress_advances(tmp_path):
    folder = tmp_path / "run"
    with PausedCampaign(folder) as run:
        run.wait(8)
        with serving(folder) as url:
            port = port_of(url)
            first = state(port)
            assert first["done"] == 8 and first["running"] and not first["finished"]
            assert first["eta_s"] > 0 and first["planned"] == 32
            run.go_on(8)
            run.wait(20)
            second = state(port)
            assert second["done"] == 20 and second["version"] > first["version"]
            run.go_on(20)
            wait_until(run.done.is_set, "the campaign to finish")
            assert run.error is None
            assert state(port)["finished"]


def test_a_processed_folder_shows_the_figures_and_the_error_table(finished, tmp_path):
    from acquisition.products.process import process_folder

    folder = tmp_path / "run"
    shutil.copytree(finished, folder)
    process_folder(folder)
    with serving(folder) as url:
        port = port_of(url)
        p = state(port)["products"]
        assert p["report"] and "slices.png" in p["figures"]
        # every candidate that ran has its error at the samples; one that could not run says why
        assert p["candidates"] and any(c["terms"] for c in p["candidates"])
        assert all(c["sample_error"] is not None if c["terms"] else c["note"] for c in p["candidates"])
        assert p["factorization"]["parametrization"] in {c["parametrization"] for c in p["candidates"]}
        for name in p["figures"]:
            status, headers, body = get(port, f"/files/products/figures/{name}")
            assert status == 200 and headers["content-type"] == "image/png" and min(png_size(body)) > 0
        assert get(port, "/files/products/report.md")[0] == 200
        assert get(port, "/files/products/matrix.npz")[0] == 404  # not a suffix the page serves


def test_missing_and_corrupt_journals_give_a_clear_state(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "journal.sqlite").write_bytes(b"this is not SQLite" * 100)
    with serving(empty) as url:
        s = state(port_of(url))
        assert "no campaign journal" in s["error"]
        assert get(port_of(url), "/")[0] == 200
    with serving(corrupt) as url:
        s = state(port_of(url))
        assert "not a readable campaign journal" in s["error"]
        (corrupt / "journal.sqlite").unlink()  # the folder of a run about to start (gonio run --monitor)
        assert "no campaign journal" in state(port_of(url))["error"]
        run_campaign(load_campaign(make_campaign(tmp_path)), load_rig(SIM_RIG), corrupt, simulate=True)
        s = state(port_of(url))
        assert "error" not in s and s["done"] == s["planned"] == 32
    with pytest.raises(FileNotFoundError):
        make_server(tmp_path / "nowhere", port=0)


def test_the_journal_is_opened_read_only(finished):
    conn = connect_read_only(finished / "journal.sqlite")
    try:
        assert conn.execute("SELECT count(*) FROM samples").fetchone()[0] > 0
        with pytest.raises(sqlite3.OperationalError, match="readonly"):
            conn.execute("DELETE FROM samples")
    finally:
        conn.close()


def test_raw_readings_stand_in_before_the_first_white(finished, tmp_path):
    """Without a white reference there is no f_r: the slices show raw readings and say so."""
    copy = tmp_path / "copy"
    copy.mkdir()
    src, dst = connect_read_only(finished / "journal.sqlite"), sqlite3.connect(copy / "journal.sqlite")
    src.backup(dst)
    src.close()
    dst.execute("DELETE FROM samples WHERE kind IN ('white', 'drift')")
    dst.commit()
    dst.close()
    m = Monitor(copy, refresh_s=0, heavy_s=0, heavy_share=0)
    s = json.loads(m.state_json())
    assert s["values_basis"].startswith("raw readings") and "no white reference yet" in s["values_basis"]
    assert s["slices_count"] > 0 and s["drift_percent"] is None


def test_a_reader_never_holds_the_writer_up(finished, tmp_path):
    """WAL: a read transaction held open by the monitor does not delay a commit (timeout 0)."""
    folder = tmp_path / "run"
    shutil.copytree(finished, folder)
    writer = sqlite3.connect(folder / "journal.sqlite", isolation_level=None, timeout=0.0)
    writer.execute("PRAGMA journal_mode=WAL")
    reader = connect_read_only(folder / "journal.sqlite")
    try:
        reader.execute("BEGIN")
        before = reader.execute("SELECT count(*) FROM meta").fetchone()[0]
        writer.execute("BEGIN IMMEDIATE")
        writer.execute("INSERT INTO meta(key, value) VALUES ('bench', 'x')")
        writer.execute("COMMIT")  # would raise 'database is locked' if the reader blocked it
        assert reader.execute("SELECT count(*) FROM meta").fetchone()[0] == before  # its snapshot
        reader.execute("COMMIT")
        assert reader.execute("SELECT count(*) FROM meta").fetchone()[0] == before + 1
    finally:
        reader.close()
        writer.close()
