"""gonio monitor: the state of running, finished, processed and broken folders; security
(traversal, tokens, oversized and malformed requests, methods); the journal read read-only."""

from __future__ import annotations

import argparse
import base64
import contextlib
import json
import shutil
import socket
import sqlite3
import threading
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import pytest

from acquisition.campaign import load_campaign
from acquisition.monitor.server import Monitor, connect_read_only, make_server, start_in_thread
from drivers.rig import load_rig

from ..waiting import HANG_S, REPLY_S, wait_until
from .campaign_examples import CAMPAIGN
from .test_manual import SIM_RIG

try:  # acquisition.session is being renamed acquisition.run.folder
    from acquisition.run.staged import run_campaign
except ImportError:  # pragma: no cover
    from acquisition.session import run_campaign


# ------------------------------------------------------------------------------------------
# helpers, shared with test_monitor_browser
# ------------------------------------------------------------------------------------------

def make_campaign(tmp: Path) -> Path:
    p = tmp / "campaign.toml"
    p.write_text(CAMPAIGN)
    return p


class PausedCampaign:
    """A simulated campaign run in a thread that stops, mid-way, at the sample counts in
    ``pauses`` until the test releases it: the journal holds exactly that many samples
    there, whatever the machine's speed."""

    def __init__(self, folder: Path, pauses=(8, 20)):
        self.folder = folder
        self.reached = {n: threading.Event() for n in pauses}
        self.release = {n: threading.Event() for n in pauses}
        self.error: BaseException | None = None
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _progress(self, done, total, eta_s):
        if done in self.reached:
            self.reached[done].set()
            self.release[done].wait(HANG_S)

    def _run(self):
        try:
            run_campaign(load_campaign(make_campaign(self.folder.parent)), load_rig(SIM_RIG), self.folder,
                         simulate=True, progress=self._progress)
        except BaseException as exc:  # noqa: BLE001 (reported by wait)
            self.error = exc
        finally:
            self.done.set()

    def __enter__(self):
        self.thread.start()
        return self

    def wait(self, n: int) -> None:
        wait_until(lambda: self.reached[n].is_set() or self.done.is_set(), f"the campaign to reach sample {n}")
        assert self.error is None and self.reached[n].is_set(), self.error

    def go_on(self, n: int) -> None:
        self.release[n].set()

    def __exit__(self, *exc):
        for e in self.release.values():
            e.set()
        self.thread.join(HANG_S)
        assert not self.thread.is_alive()


@contextlib.contextmanager
def serving(folder, host="127.0.0.1", token=None):
    """The monitor on a free port, refreshing on every request (no throttling in tests)."""
    url, stop = start_in_thread(folder, host=host, port=0, token=token, refresh_s=0.0, heavy_s=0.0, heavy_share=0.0)
    try:
        yield url
    finally:
        stop()


def port_of(url: str) -> int:
    return int(url.split("://", 1)[1].split("/", 1)[0].rsplit(":", 1)[1])


def raw(port: int, data: bytes, host: str = "127.0.0.1") -> tuple[int, dict, bytes]:
    """Send ``data`` on a fresh connection; (status, headers, body) of the reply."""
    with socket.create_connection((host, port), timeout=REPLY_S) as s:
        try:
            s.sendall(data)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the server may close on an oversized request before reading it all
        chunks = []
        while True:
            try:
                b = s.recv(65536)
            except ConnectionResetError:
                break
            if not b:
                break
            chunks.append(b)
            reply = b"".join(chunks)
            if b"\r\n\r\n" in reply:
                head, _, body = reply.partition(b"\r\n\r\n")
                length = [int(line.split(b":")[1]) for line in head.split(b"\r\n") if line.lower().startswith(b"content-length:")]
                if length and len(body) >= length[0]:
                    break
    reply = b"".join(chunks)
    head, _, body = reply.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split()[1])
    headers = {k.strip().lower(): v.strip() for k, _, v in (line.partition(":") for line in lines[1:])}
    return status, headers, body


def get(port: int, path: str, headers: dict | None = None, method: str = "GET", host="127.0.0.1"):
    extra = "".join(f"{k}: {v}\r\n" for k, v in (headers or {}).items())
    return raw(port, f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n{extra}\r\n".encode(),
               host)


def state(port: int, token: str | None = None) -> dict:
    status, _, body = get(port, "/api/state" + (f"?token={token}" if token else ""))
    assert status == 200
    return json.loads(body)


def png_size(data: bytes) -> tuple[int, int]:
    """Width and height of a PNG, after checking that its image data decompresses."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    pos, idat = 8, b""
    while pos < len(data):
        n = int.from_bytes(data[pos:pos + 4], "big")
        if data[pos + 4:pos + 8] == b"IDAT":
            idat += data[pos + 8:pos + 8 + n]
        pos += 12 + n
    assert len(zlib.decompress(idat)) > 0
    return w, h


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("finished") / "run"
    run_campaign(load_campaign(make_campaign(folder.parent)), load_rig(SIM_RIG), folder, simulate=True)
    return folder


# ------------------------------------------------------------------------------------------
# what the page shows
# ------------------------------------------------------------------------------------------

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


# ------------------------------------------------------------------------------------------
# security
# ------------------------------------------------------------------------------------------

TRAVERSALS = [
    "/files/../journal.sqlite", "/files/products/../../secret.txt", "/files/products/%2e%2e/%2e%2e/secret.txt",
    "/files/products/%2E%2E/%2E%2E/secret.txt", "/files/products/%252e%252e/%252e%252e/secret.txt",
    "/files/products/..%2f..%2fsecret.txt", "/files/products/..%5c..%5csecret.txt", "/files/%2fetc%2fpasswd",
    "/files//etc/passwd", "//etc/passwd", "/files/products/./report.md", "/files/products/figures/../../journal.sqlite",
    "/files/products/link.txt", "/files/products/linkdir/secret.txt", "/files/journal.sqlite", "/../secret.txt",
    "/%2e%2e/secret.txt", "http://127.0.0.1/../secret.txt", "/files/products/%00.png", "/files/products/C:/x.png",
    "/files/products/report.md%00.png", "/files/products/%ff%fe.png", "/files/products/%c0%ae%c0%ae/secret.txt",
    "/files/products/%u002e%u002e/secret.txt", "/files/products/" + "%2e" * 2 + "%2f" + "secret.txt",
]


def test_no_path_outside_the_products_is_served(finished, tmp_path):
    root = tmp_path / "root"
    folder = root / "run"
    shutil.copytree(finished, folder)
    (root / "secret.txt").write_text("secret")
    products = folder / "products"
    products.mkdir()
    (products / "report.md").write_text("# report")
    (products / "link.txt").symlink_to(root / "secret.txt")
    (products / "linkdir").symlink_to(root, target_is_directory=True)
    with serving(folder) as url:
        port = port_of(url)
        assert get(port, "/files/products/report.md")[0] == 200
        for path in TRAVERSALS:
            status, _, body = get(port, path)
            assert status in (400, 404), path
            assert b"secret" not in body, path


def test_a_non_loopback_bind_needs_the_token_on_every_request(finished, capsys):
    server, url, generated = make_server(finished, "0.0.0.0", 0)
    server.server_close()
    assert generated and server.token and f"token={server.token}" in url
    with pytest.raises(ValueError):
        make_server(finished, "127.0.0.1", 0, token="short")
    token = "a-test-token-0123456789"
    with serving(finished, host="0.0.0.0", token=token) as url:
        port = port_of(url)
        assert get(port, "/api/state")[0] == 401
        assert get(port, "/api/state?token=wrong")[0] == 401
        assert get(port, "/", {"Authorization": "Bearer wrong"})[0] == 401
        assert get(port, "/img/slices.svg")[0] == 401
        assert get(port, f"/files/products/x.png?token={token}x")[0] == 401
        status, headers, _ = get(port, f"/?token={token}")
        assert status == 200 and token in headers["set-cookie"] and "HttpOnly" in headers["set-cookie"]
        assert get(port, "/api/state", {"Cookie": f"gonio_monitor={token}"})[0] == 200
        assert get(port, "/api/state", {"Cookie": "gonio_monitor=wrong"})[0] == 401
        assert get(port, "/api/state", {"Authorization": f"Bearer {token}"})[0] == 200
        assert state(port, token)["done"] > 0
    # a token given on loopback is checked too
    with serving(finished, token=token) as url:
        assert get(port_of(url), "/api/state")[0] == 401
        assert get(port_of(url), f"/api/state?token={token}")[0] == 200


def test_without_a_token_only_loopback_host_names_are_answered(finished):
    """DNS rebinding: a page of another site that resolves its name to 127.0.0.1 is refused."""
    with serving(finished) as url:
        port = port_of(url)
        assert raw(port, b"GET /api/state HTTP/1.1\r\nHost: evil.example:80\r\nConnection: close\r\n\r\n")[0] == 403
        assert raw(port, b"GET /api/state HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n")[0] == 200


def test_oversized_malformed_and_other_methods_get_a_4xx_never_a_traceback(finished, capfd):
    with serving(finished) as url:
        port = port_of(url)
        assert get(port, "/" + "a" * 10_000)[0] == 414
        assert get(port, "/", {"X-Big": "b" * 10_000})[0] == 431
        assert get(port, "/", {f"X-{i}": "v" for i in range(150)})[0] == 431
        for method in ("POST", "PUT", "DELETE", "PATCH", "OPTIONS", "TRACE", "CONNECT", "PROPFIND"):
            status, headers, _ = get(port, "/", method=method)
            assert status == 405 and headers["allow"] == "GET, HEAD", method
        for junk in (b"GARBAGE\r\n\r\n", b"GET\r\n\r\n", b"GET / HTTP/1.1 extra\r\n\r\n", b"\x00\xff\xfe\r\n\r\n",
                     b"GET / HTTP/x.y\r\nHost: 127.0.0.1\r\n\r\n", b"GET / HTTP/1.1\r\nno colon here\r\n\r\n",
                     "GET /é HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode()):
            status = raw(port, junk)[0]
            assert 400 <= status < 500, junk
        status, headers, body = get(port, "/", method="HEAD")
        assert status == 200 and body == b"" and int(headers["content-length"]) > 0
        assert get(port, "/api/state")[0] == 200  # still serving
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err


# ------------------------------------------------------------------------------------------
# the command
# ------------------------------------------------------------------------------------------

class _Sub:
    def __init__(self):
        self.parser = argparse.ArgumentParser(prog="gonio")
        self.sub = self.parser.add_subparsers(dest="command")

    def add_parser(self, name, **kwargs):
        return self.sub.add_parser(name, **kwargs)


def test_the_command_line_arguments(capsys):
    from acquisition.cli import main
    from acquisition.cli import monitor as command

    sub = _Sub()
    command.add_parsers(sub)
    args = sub.parser.parse_args(["monitor", "DIR"])
    assert (args.host, args.port, args.token, args.func) == ("127.0.0.1", 8765, None, command.cmd_monitor)
    args = sub.parser.parse_args(["monitor", "DIR", "--host", "0.0.0.0", "--port", "0", "--token", "T" * 8])
    assert (str(args.folder), args.host, args.port, args.token) == ("DIR", "0.0.0.0", 0, "T" * 8)
    assert main(["monitor", "DIR", "--port", "70000"]) == 2  # one line, exit 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--port: expected an integer in [0, 65535], got 70000" in err


def test_the_pace_is_shared_and_a_long_backlog_is_refused():
    from acquisition.monitor.server import RateLimit

    pace = RateLimit(1e-3, max_queue_s=5.0)  # one request per 1000 s
    assert pace.wait()  # the first slot is now
    assert not pace.wait()  # the next is 1000 s away: refused at once, without sleeping
    assert RateLimit(0).wait()  # 0: no limit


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


def test_gonio_monitor_prints_its_url_once_and_stops_on_ctrl_c(finished):
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "acquisition.cli", "monitor", str(finished), "--host", "0.0.0.0",
                             "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith(f"serving {finished} at http://") and "?token=" in line, line
        token = line.split("?token=")[1].split()[0]
        port = int(line.split("://")[1].split("/")[0].rsplit(":", 1)[1])
        assert get(port, "/api/state")[0] == 401
        assert state(port, token)["campaign"] == "grey-test"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=HANG_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0 and "Traceback" not in err and token not in err + out
    assert "token was generated" in err


def test_the_monitor_in_a_process_of_its_own(finished, tmp_path):
    from acquisition.monitor.server import start_in_process

    url, stop = start_in_process(finished, port=0, refresh_s=0.0)
    try:
        assert state(port_of(url))["done"] == 32
    finally:
        stop()
    with pytest.raises(OSError):
        get(port_of(url), "/api/state")  # gone
    with pytest.raises(OSError, match="no such campaign folder"):
        start_in_process(tmp_path / "nowhere", port=0)


def test_connections_beyond_the_limit_are_closed_and_the_rest_served(finished):
    server, url, _ = make_server(finished, "127.0.0.1", 0)
    server._slots = threading.BoundedSemaphore(2)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    port = server.server_address[1]
    idle = [socket.create_connection(("127.0.0.1", port), timeout=REPLY_S) for _ in range(2)]  # silent: hold their slots
    try:
        wait_until(lambda: server._slots._value == 0, "both idle connections to take a slot")
        with pytest.raises((ConnectionError, IndexError, ValueError)):
            get(port, "/api/state")  # closed at once, no reply
        idle[0].close()
        wait_until(lambda: server._slots._value == 1, "a slot to come free")
        assert get(port, "/api/state")[0] == 200
    finally:
        for s in idle:
            s.close()
        server.shutdown()
        server.server_close()
