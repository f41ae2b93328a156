"""What the monitor's tests share: a campaign, a run paused at chosen sample counts, the
monitor served on a free port, raw HTTP requests to it and a finished folder."""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import zlib
from pathlib import Path

from acquisition.campaign import load_campaign
from acquisition.monitor.server import start_in_thread
from acquisition.run.staged import run_campaign
from drivers.rig import load_rig

from ..waiting import HANG_S, REPLY_S, wait_until
from .campaign_examples import CAMPAIGN
from .test_manual import SIM_RIG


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
        except BaseException as exc:  # reported by wait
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


def finished_folder(tmp_path_factory) -> Path:
    """The test campaign run to its end, simulated, in a folder of its own (each module's
    ``finished`` fixture)."""
    folder = tmp_path_factory.mktemp("finished") / "run"
    run_campaign(load_campaign(make_campaign(folder.parent)), load_rig(SIM_RIG), folder, simulate=True)
    return folder
