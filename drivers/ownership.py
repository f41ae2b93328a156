"""One owner per device: an advisory lock per serial port, held while a process has it open.

Two processes on one port interleave their bytes: a ``gonio move`` on the bus of a running
campaign reconfigured its servos (torque off) under it. So every port a driver opens
(:class:`~drivers.serial_line.SerialLine`, :class:`~drivers.dynamixel.link.SdkLink`) is first
held here, and a second process that wants it gets :class:`Busy` — one line naming the
holder's PID, command line and since when — before anything is sent.

- The lock is :func:`fcntl.flock` on a lock file, so the kernel drops it when the holder
  ends, however it ends (exit, crash, SIGKILL, power cut): a lock never outlives its
  process and there is nothing to clean up by hand.
- A port's lock file lives in a per-user runtime folder (:func:`lock_dir`:
  ``$GONIO_LOCK_DIR``, else ``$XDG_RUNTIME_DIR/gonio``, else ``<tmp>/gonio-<uid>``) and is
  named after the port's real path (:func:`os.path.realpath`): a ``/dev/serial/by-id/...``
  link and its ``/dev/ttyUSB0``, or a pty's symlink and its ``/dev/pts/N``, are one device.
- The holder writes its PID, command line and start time into the file; whoever is refused
  reads them for its message. A holder that lets go removes the file while still holding it;
  an acquirer checks after locking that the path still names the file it locked (else it
  locked a removed file, and tries again), so removing is safe.
- Within one process holds are counted (re-entrant): the bench holds all its ports first,
  then each driver holds its own again as it opens it.

:func:`hold` and :func:`holder` take any lock file: ``acquisition.run.folder_lock`` uses them
for the campaign folder's lock.
"""

from __future__ import annotations

import json
import os
import shlex
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from urllib.parse import quote

from .errors import NotConnectedError

try:
    import fcntl
    _HAVE_FLOCK = True
except ImportError:  # pragma: no cover - not POSIX: no advisory locks, nothing held
    _HAVE_FLOCK = False

#: Seconds an acquirer keeps trying while the file is locked but names no live holder: a
#: holder between locking and writing its record, or :func:`holder` peeking (microseconds).
CONTENDED_S = 0.5
_RETRY_S = 0.005


class Busy(NotConnectedError):
    """The port (or folder) is held by another process; nothing was sent or written."""

    def __init__(self, device: str, message: str, holder: "Holder | None") -> None:
        self.holder = holder
        super().__init__(device, message)


@dataclass(frozen=True)
class Holder:
    """Who holds (or held) a lock: as its lock file records it."""

    pid: int | None
    command: str
    since: str

    def describe(self) -> str:
        """E.g. ``PID 4242 (gonio run paint.toml --rig bench.toml --out runs/paint) since
        2025-06-01T10:00:00+02:00``."""
        if self.pid is None:
            return "another process (it has not recorded who it is yet)"
        return f"PID {self.pid} ({self.command}) since {self.since}"


def command_line() -> str:
    """This process's command line, as a person would type it (``gonio run ...``), on one line."""
    argv = list(sys.argv)
    launcher = argv[0] if argv else ""
    if Path(launcher).name == "gonio" or launcher.endswith(os.path.join("acquisition", "cli", "__main__.py")):
        text = shlex.join(["gonio", *argv[1:]])
    else:
        text = shlex.join(getattr(sys, "orig_argv", argv))
    return text.replace("\n", "\\n")


def lock_dir() -> Path:
    """The per-user folder of the ports' lock files (module notes), made if missing."""
    env = os.environ.get("GONIO_LOCK_DIR")
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if env:
        folder = Path(env)
    elif runtime and os.path.isdir(runtime) and os.access(runtime, os.W_OK):
        folder = Path(runtime) / "gonio"
    else:
        folder = Path(tempfile.gettempdir()) / f"gonio-{os.getuid()}"
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    if not env and folder.stat().st_uid != os.getuid():  # a shared /tmp: never trust another user's folder
        raise NotConnectedError("port locks", f"the lock folder {folder} belongs to another user; "
                                "set GONIO_LOCK_DIR to a folder of your own")
    return folder


def port_lock_path(port: str) -> Path | None:
    """The lock file of a serial port (by its real path), or None for a port that is no
    local device (``loop://``, ``socket://...``: nothing to share)."""
    if "://" in port:
        scheme, rest = port.split("://", 1)
        if scheme != "spy" or not rest.startswith("/"):
            return None
        port = rest.split("?", 1)[0]  # spy:///dev/ttyUSB0?file=...: the port it watches
    return lock_dir() / (quote(os.path.realpath(port), safe="") + ".lock")


class Hold:
    """One hold of a lock (see :func:`hold`); :meth:`release` it, or leave its ``with``."""

    def __init__(self, key: str | None) -> None:
        self._key = key

    def release(self) -> None:
        """Let go of this hold; the lock goes when the process's last hold of it does. Idempotent."""
        key, self._key = self._key, None
        if key is not None:
            _release(key)

    def __enter__(self) -> "Hold":
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


@dataclass
class _Entry:
    fd: int
    count: int


_registry_lock = threading.Lock()
_held: dict[str, _Entry] = {}  # lock file -> this process's descriptor holding it, and its holds


def hold(path: Path, device: str, *, nothing: str = "nothing was sent") -> Hold:
    """Hold the lock file ``path`` for ``device`` (the label errors name).

    Raises
    ------
    Busy
        Another process holds it: ``"DEVICE: in use by PID ... (COMMAND) since ...; NOTHING"``.
    NotConnectedError
        The lock file cannot be made (e.g. its folder is not writable).
    """
    if not _HAVE_FLOCK:  # pragma: no cover
        return Hold(None)
    key = os.path.abspath(path)
    with _registry_lock:
        entry = _held.get(key)
        if entry is not None:
            entry.count += 1
        else:
            _held[key] = _Entry(_acquire(Path(key), device, nothing), 1)
    return Hold(key)


def hold_port(port: str, device: str) -> Hold:
    """Hold the lock of serial port ``port`` (:func:`port_lock_path`) for ``device``; see :func:`hold`."""
    path = port_lock_path(port)
    return Hold(None) if path is None else hold(path, device)


def _acquire(path: Path, device: str, nothing: str) -> int:
    deadline = time.monotonic() + CONTENDED_S
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise NotConnectedError(device, f"cannot make the lock file {path}: {exc}") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            who = _read(fd)
            os.close(fd)
            if (who is None or not _alive(who.pid)) and time.monotonic() < deadline:
                time.sleep(_RETRY_S)  # a holder writing its record, or a peek: over in microseconds
                continue
            raise Busy(device, f"in use by {(who or Holder(None, '', '')).describe()}; {nothing}", who) from None
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if not same:  # locked a file its holder removed on letting go: take the new one
            os.close(fd)
            continue
        record = {"pid": os.getpid(), "command": command_line(), "argv": list(getattr(sys, "orig_argv", sys.argv)),
                  "since": datetime.now().astimezone().isoformat(timespec="seconds"), "device": device}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        return fd


def _release(key: str) -> None:
    with _registry_lock:
        entry = _held[key]
        entry.count -= 1
        if entry.count:
            return
        del _held[key]
        try:
            os.unlink(key)  # still locked: whoever opened it meanwhile sees it gone and starts over
        except FileNotFoundError:
            pass
        os.close(entry.fd)


def _read(fd: int) -> Holder | None:
    try:
        record = json.loads(os.pread(fd, 1 << 16, 0).decode())
        return Holder(int(record["pid"]), str(record["command"]), str(record["since"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None  # empty (being written) or not ours


def _alive(pid: int | None) -> bool:
    if pid is None:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def _peek(path: Path) -> tuple[bool, Holder | None] | None:
    """(whether someone holds ``path`` now, what it records), or None without a file.
    Creates nothing; peeks with a shared lock held for microseconds."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except FileNotFoundError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True, _read(fd)
        return False, _read(fd)
    finally:
        os.close(fd)


def holder(path: Path) -> Holder | None:
    """Who holds the lock file ``path`` now (this process included), or None when nobody does."""
    peek = _peek(path) if _HAVE_FLOCK else None
    if peek is None or not peek[0]:
        return None
    return peek[1] or Holder(None, "", "")


def left_behind(path: Path) -> Holder | None:
    """The holder recorded in ``path`` when nobody holds it any more: a process that ended
    without letting go (killed, crashed, a power cut); None when there is no such record."""
    peek = _peek(path) if _HAVE_FLOCK else None
    return None if peek is None or peek[0] else peek[1]
