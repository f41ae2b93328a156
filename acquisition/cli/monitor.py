"""``gonio monitor DIR``: a live page of a campaign folder, running or finished
(:mod:`acquisition.monitor.server` serves it)."""

from __future__ import annotations

import errno
import socket
import sys
from pathlib import Path

from acquisition.cli.arguments import tcp_port


def add_parsers(sub) -> None:
    p = sub.add_parser("monitor",
                       description="Serve a live page of the campaign in DIR (running or finished): progress, ETA, "
                                   "arms, readings, references and lamp drift, faults, BRDF slices, matrix fill; the "
                                   "report's figures once processed. Reads the journal read-only. Binds 127.0.0.1 "
                                   "by default; any other --host needs a token (generated and printed if not given).")
    p.add_argument("folder", type=Path, metavar="DIR")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=tcp_port, default=8765, help="port (default 8765; 0: any free port)")
    p.add_argument("--token", default=None, metavar="T",
                   help="the token every request must carry (?token=T or Authorization: Bearer T); "
                        "required off loopback, generated when not given")
    p.set_defaults(func=cmd_monitor)


def serve_error(flag: str, host: str, port: int, exc: OSError) -> ValueError:
    """The one line for a page that cannot be served on ``host:port`` (``flag`` gave the port)."""
    if exc.errno == errno.EADDRINUSE:
        return ValueError(f"{flag} {port}: address in use (another gonio monitor?)")
    if exc.errno == errno.EACCES:
        return ValueError(f"{flag} {port}: permission denied (ports below 1024 need privileges; try 8765)")
    if isinstance(exc, socket.gaierror) or exc.errno == errno.EADDRNOTAVAIL:
        return ValueError(f"--host {host}: not an address of this machine ({exc.strerror or exc})")
    return ValueError(f"{flag} {port}: the page cannot be served ({exc.strerror or exc})")


def cmd_monitor(args) -> int:
    from acquisition.monitor.server import make_server

    try:
        server, url, generated = make_server(args.folder, args.host, args.port, args.token)
    except OSError as exc:
        if exc.errno is None:  # not the socket's: e.g. no such folder, already one line
            raise
        raise serve_error("--port", args.host, args.port, exc) from None
    print(f"serving {args.folder} at {url}  (Ctrl-C to stop)", flush=True)
    if generated:
        print("gonio monitor: a token was generated for this address and is shown only here, in the URL; "
              "every request must carry it", file=sys.stderr)
    try:
        server.serve_forever(poll_interval=0.5)
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0
