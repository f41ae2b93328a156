"""A live campaign page: ``gonio monitor DIR`` serves a campaign folder's progress.

The page (HTML, JS and CSS in :mod:`acquisition.monitor.page`, no CDN: it works offline)
polls ``/api/state`` every few seconds and redraws itself: campaign, rig and sample;
progress, ETA, samples per hour, time per sample against the planner's estimate; the
current configuration with a drawing of the two arms over the sample; the last readings,
the dark/white/drift references and the lamp drift; the runs (faults, interruptions);
live BRDF slices in the plane of incidence and the matrix fill; for a processed folder,
the report's figures and the factorization's error table.

Why no dependency: the server is :class:`http.server.ThreadingHTTPServer` from the
standard library. The page needs only a handful of GET routes serving a few kilobytes of
JSON and images to a few dozen clients at most, on a lab network; a web framework would
add an install, start-up time and an attack surface for nothing. The drawings are SVG
written here and the matrix fill a PNG encoded with :mod:`zlib`, so the server does not
even import matplotlib — it stays light beside a running campaign (``start_in_thread``).

The state comes from :mod:`acquisition.monitor.state` (the journal read incrementally and
read-only, never in the runner's way; one refresh shared by every client); this module
serves it.

Beside a run: :func:`start_in_thread` serves from a thread of the runner's process (cheap:
about 4 % of a core with 50 clients), :func:`start_in_process` from a process of its own
(no contention for the interpreter lock at all); benchmarks/bench_monitor.py measures both.
Requests are paced (:data:`MAX_REQUESTS_PER_S`, all clients together) and connections
capped (:data:`MAX_CONNECTIONS`), so no client can starve the campaign it watches.

Safe by default: it binds 127.0.0.1; any other address needs a token (one is generated
and printed once when none is given), checked on every request (``?token=``, an
``Authorization: Bearer`` header, or the cookie set after a good ``?token=``). Only files
under the folder's ``products/`` are served, by their resolved path (no ``..``, no
encoded dots, no absolute paths, no symlinks out). Only GET and HEAD; a malformed, oversized
or unknown request gets a 4xx, never a traceback.
"""

from __future__ import annotations

import hmac
import http
import http.server
import ipaddress
import logging
import secrets
import socket
import threading
import time
from pathlib import Path
from typing import Callable
from urllib.parse import parse_qs, unquote, urlsplit

from acquisition.monitor.state import JournalCache, Monitor, connect_read_only  # noqa: F401 (the public API)

log = logging.getLogger(__name__)

#: Longest request line (method, URL, version) accepted [bytes]; longer: 414.
MAX_REQUEST_LINE = 4096
#: Longest header block accepted [bytes]; longer: 431.
MAX_HEADERS = 8192
#: Seconds a connection may stay silent before it is closed (no slow-loris thread pile-up).
CONNECTION_TIMEOUT_S = 10.0
#: Requests per second the server answers at most, all clients together (50 pages polling
#: every 2 s ask about 25, and 2 images each when the slices change); beyond it requests wait
#: (asleep: no CPU taken from the runner) and past ``MAX_QUEUE_S`` of backlog they get 503. A
#: client hammering the server cannot starve the campaign it watches.
MAX_REQUESTS_PER_S = 100.0
MAX_QUEUE_S = 5.0
#: Connections served at once (a thread each); more are closed at once.
MAX_CONNECTIONS = 128
COOKIE = "gonio_monitor"
#: What products/ may serve, by suffix.
CONTENT_TYPES = {".png": "image/png", ".svg": "image/svg+xml", ".json": "application/json",
                 ".md": "text/markdown; charset=utf-8", ".txt": "text/plain; charset=utf-8"}


def safe_product_path(folder: Path, url_path: str) -> Path | None:
    """The file under ``folder/products`` that ``url_path`` (after ``/files/``, still
    percent-encoded) names, or None: no ``..`` or ``.`` segment (encoded or not), no empty
    segment, no backslash or NUL, nothing whose resolved path leaves the folder (symlinks
    out), only the suffixes of :data:`CONTENT_TYPES`."""
    raw = url_path
    for _ in range(3):  # undo double encoding: %252e%252e -> %2e%2e -> ..
        try:
            decoded = unquote(raw, errors="strict") if "%" in raw else raw
        except UnicodeDecodeError:
            return None
        if decoded == raw:
            break
        raw = decoded
    else:
        return None
    parts = raw.split("/")
    if not parts or parts[0] != "products" or any(p in ("", ".", "..") or "\\" in p or "\x00" in p or ":" in p
                                                  for p in parts):
        return None
    if Path(parts[-1]).suffix.lower() not in CONTENT_TYPES:
        return None
    folder = folder.resolve()
    candidate = folder.joinpath(*parts)
    try:
        real = candidate.resolve(strict=True)
    except (OSError, RuntimeError):
        return None
    if not real.is_relative_to(folder / "products") or not real.is_file():
        return None
    return real


# ------------------------------------------------------------------------------------------
# The HTTP server
# ------------------------------------------------------------------------------------------

def is_loopback(host: str) -> bool:
    if host in ("localhost", "ip6-localhost"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class _Handler(http.server.BaseHTTPRequestHandler):
    server_version = "gonio-monitor"
    sys_version = ""
    protocol_version = "HTTP/1.1"
    default_request_version = "HTTP/1.1"  # error replies to unparsable requests get a status line
    timeout = CONNECTION_TIMEOUT_S
    server: "MonitorServer"

    # -- no tracebacks, no stderr noise ----------------------------------------------------
    def log_message(self, format, *args):  # the base class's names
        log.debug("%s %s", self.address_string(), format % args)

    def handle_one_request(self):
        try:
            self.raw_requestline = self.rfile.readline(MAX_REQUEST_LINE + 1)
            if len(self.raw_requestline) > MAX_REQUEST_LINE:
                self.requestline, self.request_version, self.command = "", "HTTP/1.1", ""
                self._error(414, "request line too long")
                return
            if not self.raw_requestline:
                self.close_connection = True
                return
            if not self.parse_request():  # sends 400 / 431 / 505 itself
                self.close_connection = True
                return
            size = sum(len(k) + len(v) + 4 for k, v in self.headers.items())
            if size > MAX_HEADERS:
                self._error(431, "request headers too large")
                return
            if getattr(self.headers, "defects", None) or (self.request_version == "HTTP/1.1"
                                                          and not self.headers.get("Host")):
                self._error(400, "malformed headers (HTTP/1.1 needs a Host header)")
                return
            if not self.server.rate.wait():
                self._error(503, "too many requests: try again later", extra={"Retry-After": "5"})
            elif self.command in ("GET", "HEAD"):
                self._serve(head=self.command == "HEAD")
            else:
                self._error(405, "only GET and HEAD", extra={"Allow": "GET, HEAD"})
            self.wfile.flush()
        except (TimeoutError, socket.timeout, ConnectionError, BrokenPipeError):
            self.close_connection = True
        except Exception as exc:  # never a traceback, to the client or on the terminal
            log.warning("monitor: a request failed: %s: %s", type(exc).__name__, exc)
            log.debug("monitor: the error", exc_info=True)
            self.close_connection = True
            try:
                self._error(500, "internal error")
            except Exception:
                pass

    def send_error(self, code, message=None, explain=None):
        # the request's own text is not echoed back; an unparsable request gets a 1.1 status line
        if self.request_version not in ("HTTP/1.0", "HTTP/1.1"):
            self.request_version = "HTTP/1.1"
        try:
            phrase = http.HTTPStatus(code).phrase.lower()
        except ValueError:
            phrase = "error"
        self._error(code, phrase)

    def setup(self):
        super().setup()
        try:  # one write per reply, sent at once (no Nagle / delayed-ACK stall of 40 ms a request)
            self.connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError:
            pass

    def _write(self, code: int, headers: list[tuple[str, str]], body: bytes, head: bool) -> None:
        """The status line, headers and body in one write."""
        try:
            phrase = http.HTTPStatus(code).phrase
        except ValueError:
            phrase = ""
        lines = [f"HTTP/1.1 {code} {phrase}", f"Date: {self.date_time_string()}", "Server: gonio-monitor",
                 f"Content-Length: {len(body)}", *(f"{k}: {v}" for k, v in headers)]
        if self.close_connection:
            lines.append("Connection: close")
        self.wfile.write(("\r\n".join(lines) + "\r\n\r\n").encode("latin-1") + (b"" if head else body))
        self.log_request(code)

    def _error(self, code: int, text: str, extra: dict | None = None) -> None:
        body = f"{code} {text}\n".encode()
        self.close_connection = self.close_connection or (code >= 400 and code not in (401, 403, 404))
        try:
            self._write(code, [("Content-Type", "text/plain; charset=utf-8"), ("X-Content-Type-Options", "nosniff"),
                               *(extra or {}).items()], body, getattr(self, "command", "") == "HEAD")
        except OSError:
            self.close_connection = True

    _SECURITY = [("Cache-Control", "no-store"), ("X-Content-Type-Options", "nosniff"), ("X-Frame-Options", "DENY"),
                 ("Referrer-Policy", "no-referrer"),
                 ("Content-Security-Policy", "default-src 'self'; img-src 'self' data:; style-src 'self'; "
                                             "script-src 'self'; frame-ancestors 'none'")]

    def _send(self, code: int, ctype: str, body: bytes, head: bool, extra: dict | None = None) -> None:
        self._write(code, [("Content-Type", ctype), *self._SECURITY, *(extra or {}).items()], body, head)

    # -- routes --------------------------------------------------------------------------------
    def _authorized(self, query: dict) -> tuple[bool, bool]:
        """(allowed, set the cookie)."""
        token = self.server.token
        if token is None:
            host = (self.headers.get("Host") or "").rsplit(":", 1)[0] if "]" not in (self.headers.get("Host") or "") \
                else (self.headers.get("Host") or "").split("]")[0] + "]"
            return (not host or is_loopback(host)), False  # no token: loopback names only (DNS rebinding)
        given = query.get("token", [None])[0]
        if given is not None and hmac.compare_digest(given.encode(), token.encode()):
            return True, True
        auth = self.headers.get("Authorization") or ""
        if auth.startswith("Bearer ") and hmac.compare_digest(auth[7:].strip().encode(), token.encode()):
            return True, False
        for part in (self.headers.get("Cookie") or "").split(";"):
            name, _, value = part.strip().partition("=")
            if name == COOKIE and hmac.compare_digest(value.encode(), token.encode()):
                return True, False
        return False, False

    def _serve(self, head: bool) -> None:
        target = self.path
        if not target.startswith("/") or target.startswith("//"):  # absolute URLs, scheme-relative paths
            self._error(404, "not found")
            return
        parts = urlsplit(target)
        try:
            query = parse_qs(parts.query, max_num_fields=20)
        except ValueError:
            self._error(400, "bad query")
            return
        allowed, set_cookie = self._authorized(query)
        if not allowed:
            self._error(401 if self.server.token else 403, "a valid token is needed" if self.server.token
                        else "not a loopback host name",
                        extra={"WWW-Authenticate": "Bearer"} if self.server.token else None)
            return
        extra = {"Set-Cookie": f"{COOKIE}={self.server.token}; HttpOnly; SameSite=Strict; Path=/"} if set_cookie else {}
        path = parts.path
        from acquisition.monitor.page import PAGE_CSS, PAGE_HTML, PAGE_JS

        monitor = self.server.monitor
        if path in ("/", "/index.html"):
            self._send(200, "text/html; charset=utf-8", PAGE_HTML.encode(), head, extra)
        elif path == "/monitor.js":
            self._send(200, "text/javascript; charset=utf-8", PAGE_JS.encode(), head, extra)
        elif path == "/monitor.css":
            self._send(200, "text/css; charset=utf-8", PAGE_CSS.encode(), head, extra)
        elif path == "/api/state":
            self._send(200, "application/json", monitor.state_json(), head, extra)
        elif path.startswith("/img/"):
            got = monitor.image(path[5:])
            if got is None:
                self._error(404, "not found")
            else:
                self._send(200, got[0], got[1], head, extra)
        elif path.startswith("/files/"):
            real = safe_product_path(monitor.folder, path[7:])
            if real is None:
                self._error(404, "not found")
                return
            try:
                body = real.read_bytes()
            except OSError:
                self._error(404, "not found")
                return
            self._send(200, CONTENT_TYPES[real.suffix.lower()], body, head, extra)
        else:
            self._error(404, "not found")


class RateLimit:
    """A shared pace: each request reserves the next slot, ``1 / rate`` seconds after the last."""

    def __init__(self, rate_per_s: float, max_queue_s: float = MAX_QUEUE_S):
        self.spacing = 1.0 / rate_per_s if rate_per_s > 0 else 0.0
        self.max_queue_s = max_queue_s
        self._next = 0.0
        self._lock = threading.Lock()

    def wait(self) -> bool:
        """Sleep until this request's slot; False (and no slot taken) if the backlog is too long."""
        if not self.spacing:
            return True
        with self._lock:
            now = time.monotonic()
            slot = max(now, self._next)
            if slot - now > self.max_queue_s:
                return False
            self._next = slot + self.spacing
        if slot > now:
            time.sleep(slot - now)
        return True


class MonitorServer(http.server.ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    request_queue_size = 64

    def __init__(self, address, monitor: Monitor, token: str | None, max_requests_per_s: float = MAX_REQUESTS_PER_S,
                 max_connections: int = MAX_CONNECTIONS):
        self.monitor, self.token = monitor, token
        self.rate = RateLimit(max_requests_per_s)
        self._slots = threading.BoundedSemaphore(max_connections)
        host = address[0]
        if ":" in host:
            self.address_family = socket.AF_INET6
        super().__init__(address, _Handler)

    def process_request(self, request, client_address):
        if not self._slots.acquire(blocking=False):  # too many connections open: this one is closed
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._slots.release()
            raise

    def process_request_thread(self, request, client_address):
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()

    def handle_error(self, request, client_address):  # never a traceback on stderr
        log.debug("monitor: error with %s", client_address, exc_info=True)


def resolve_token(host: str, token: str | None) -> tuple[str | None, bool]:
    """(the token in force, whether it was generated): any non-loopback bind needs one."""
    if token is not None:
        if len(token) < 8:
            raise ValueError("--token: at least 8 characters")
        return token, False
    if is_loopback(host):
        return None, False
    return secrets.token_urlsafe(24), True


def make_server(folder: str | Path, host: str = "127.0.0.1", port: int = 8765, token: str | None = None, *,
                max_requests_per_s: float = MAX_REQUESTS_PER_S, **monitor_options) -> tuple[MonitorServer, str, bool]:
    """The server (not yet serving), its URL (with the token) and whether the token was generated."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such campaign folder")
    token, generated = resolve_token(host, token)
    server = MonitorServer((host, port), Monitor(folder, **monitor_options), token, max_requests_per_s)
    bound_host, bound_port = server.server_address[:2]
    shown = host if host not in ("0.0.0.0", "::", "") else socket.gethostname()
    shown = f"[{shown}]" if ":" in shown else shown
    url = f"http://{shown}:{bound_port}/" + (f"?token={token}" if token else "")
    return server, url, generated


def start_in_thread(folder: str | Path, host: str = "127.0.0.1", port: int = 8765, token: str | None = None,
                    **monitor_options) -> tuple[str, Callable[[], None]]:
    """Serve ``folder`` from a daemon thread (beside a run): returns (url, stop). ``port=0``
    picks a free port. ``stop()`` shuts the server down and closes its socket.
    ``monitor_options``: ``max_requests_per_s`` (the server's pace), ``refresh_s``,
    ``heavy_s`` and ``heavy_share`` (:class:`Monitor`)."""
    server, url, _ = make_server(folder, host, port, token, **monitor_options)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.2}, name="gonio-monitor",
                              daemon=True)
    thread.start()

    def stop() -> None:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)

    return url, stop


def _serve_child(folder, host, port, token, options, conn) -> None:
    """The monitor in a process of its own (see :func:`start_in_process`)."""
    import os
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the runner's: it stops the monitor by stop()
    parent = os.getppid()
    try:
        server, url, _ = make_server(folder, host, port, token, **options)
    except Exception as exc:  # the errno too: the parent says "address in use" from it
        conn.send(("error", (getattr(exc, "errno", None), f"{type(exc).__name__}: {exc}")))
        return
    conn.send(("url", url))

    def orphan_watch():  # the runner gone (even SIGKILLed): stop serving
        while os.getppid() == parent:
            time.sleep(1.0)
        server.shutdown()

    threading.Thread(target=orphan_watch, daemon=True).start()
    try:
        server.serve_forever(poll_interval=0.2)
    finally:
        server.server_close()


def start_in_process(folder: str | Path, host: str = "127.0.0.1", port: int = 8765, token: str | None = None,
                     **monitor_options) -> tuple[str, Callable[[], None]]:
    """Like :func:`start_in_thread`, in a separate process: the monitor then never competes
    with the runner for the interpreter lock, only for a core (the runner's samples/s with
    50 polling clients: benchmarks/bench_monitor.py --process). The process ignores Ctrl-C
    (the runner's), stops with ``stop()`` and by itself when the runner's process is gone.
    Errors in starting (a port in use, no folder) are raised here."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    ours, theirs = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_serve_child, args=(str(folder), host, port, token, monitor_options, theirs),
                       name="gonio-monitor", daemon=True)
    proc.start()
    theirs.close()
    try:
        if not ours.poll(60.0):
            raise OSError("the monitor's process did not start")
        kind, value = ours.recv()
    except EOFError:
        kind, value = "error", f"the monitor's process ended (exit code {proc.exitcode})"
    finally:
        ours.close()
    if kind == "error":
        proc.join(5)
        code, text = value if isinstance(value, tuple) else (None, value)
        raise OSError(code, f"gonio monitor: {text}") if code else OSError(f"gonio monitor: {text}")

    def stop() -> None:
        if proc.is_alive():
            proc.terminate()
        proc.join(10)

    return value, stop
