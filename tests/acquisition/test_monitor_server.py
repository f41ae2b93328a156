"""acquisition.monitor.server: security (traversal, tokens, host names, oversized and
malformed requests, methods), the shared pace, the connection cap, the server in a process
of its own."""

from __future__ import annotations

import shutil
import socket
import threading
from pathlib import Path

import pytest

from acquisition.monitor.server import make_server

from ..waiting import REPLY_S, wait_until
from .monitoring import finished_folder, get, port_of, raw, serving, state


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    return finished_folder(tmp_path_factory)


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
# pace, connections, processes
# ------------------------------------------------------------------------------------------


def test_the_pace_is_shared_and_a_long_backlog_is_refused():
    from acquisition.monitor.server import RateLimit

    pace = RateLimit(1e-3, max_queue_s=5.0)  # one request per 1000 s
    assert pace.wait()  # the first slot is now
    assert not pace.wait()  # the next is 1000 s away: refused at once, without sleeping
    assert RateLimit(0).wait()  # 0: no limit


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
