"""A camera whose own tethering software writes raw files into a folder.

:class:`RawFolderCamera` watches that folder: ``capture()`` waits for a new raw file to
appear and stop growing. It neither triggers nor configures the camera, and decodes
nothing (decoding raw files belongs to ``processing``, with rawpy).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from ..clock import SYSTEM_CLOCK, Clock
from ..errors import DeviceError, DeviceTimeoutError, NotConnectedError
from ..roles import RawCapture
from .raw_files import RawCamera, is_raw_file, transfer_atomically

log = logging.getLogger(__name__)


class RawFolderCamera(RawCamera):
    """A camera whose tethering software writes raw files into ``folder``.

    The driver does not trigger or configure the camera: ``capture()`` waits until a new raw
    file has appeared *and* its size and mtime are unchanged between two polls, so a file
    still being written is never returned. Files present when ``capture()`` starts are
    ignored; a file rewritten under an existing name after that counts as new.

    Parameters
    ----------
    folder : str or os.PathLike
        The folder the tethering software writes to (not searched recursively).
    name : str
        Name used in errors and logs (``"camera <name>"``).
    destination : str or os.PathLike, optional
        If given, each capture is copied (or moved) here atomically and that path returned.
    move : bool
        Move instead of copy into ``destination``.
    poll_s : float
        Interval between directory scans, s. A writer that pauses longer than this between
        writes would look complete: keep it above the software's pauses (default 0.25 s).
    clock : Clock
        Polling, timeouts and time stamps.

    Raises
    ------
    NotConnectedError
        ``folder`` does not exist.
    """

    def __init__(self, folder: str | os.PathLike[str], name: str = "raw_folder", *,
                 destination: str | os.PathLike[str] | None = None, move: bool = False,
                 poll_s: float = 0.25, clock: Clock = SYSTEM_CLOCK) -> None:
        if not poll_s > 0:
            raise ValueError(f"camera {name}: poll_s must be > 0, got {poll_s}")
        self.name = name
        self.folder = Path(folder)
        self.destination = None if destination is None else Path(destination)
        self.move = move
        self.poll_s = poll_s
        self._clock = clock
        self.device = f"camera {name}"
        if not self.folder.is_dir():
            raise NotConnectedError(self.device, f"watch folder {str(self.folder)!r} does not exist")

    def __repr__(self) -> str:
        return f"RawFolderCamera({str(self.folder)!r}, name={self.name!r})"

    def set_exposure(self, exposure_s: float, gain: float, timeout_s: float) -> tuple[float, float]:
        """Always raises: in folder-watch mode the camera is set up by other software.

        Raises
        ------
        DeviceError
            Explaining that exposure and gain must be set on the camera or in its software;
            ``capture`` records the exposure it is given as ``meta["exposure_source"] ==
            "requested"``.
        """
        raise DeviceError(self.device, f"folder-watch mode cannot set exposure ({exposure_s:g} s) or gain "
                                        f"({gain:g}): set them on the camera or in its tethering software; "
                                        "capture() records the exposure you pass as 'requested'")

    def capture(self, exposure_s: float, timeout_s: float, frames: int = 1) -> RawCapture:
        """Wait for the next complete raw file.

        Parameters
        ----------
        exposure_s : float
            The exposure the caller expects, s; recorded, not set (``meta["exposure_source"]
            == "requested"``); the file's EXIF is authoritative.
        timeout_s : float
            How long to wait for the file to appear and be complete, s (on ``clock``).
        frames : int
            Must be 1.

        Returns
        -------
        RawCapture
            The file (in ``destination`` if configured); ``meta`` holds the source path,
            size in bytes and the time waited.

        Raises
        ------
        DeviceTimeoutError
            No new complete raw file within ``timeout_s`` (names the folder and timeout).
        NotConnectedError
            The folder disappeared.
        """
        self._check_frames(frames)
        start = self._clock.now()
        deadline = start + timeout_s
        baseline = self._scan()
        log.info("%s: waiting up to %g s for a new raw file in %s", self.device, timeout_s, self.folder)
        previous: dict[Path, tuple[int, int]] = {}
        while True:
            current = self._scan()
            fresh = {p: sig for p, sig in current.items() if baseline.get(p) != sig}
            stable = [p for p, sig in fresh.items() if sig[0] > 0 and previous.get(p) == sig]
            if stable:
                path = min(stable, key=lambda p: (fresh[p][1], p.name))  # oldest first
                if len(fresh) > 1:
                    log.warning("%s: %d new raw files; taking %s, the others will be ignored",
                                self.device, len(fresh), path.name)
                return self._finish(path, fresh[path][0], exposure_s, start)
            previous = fresh
            if self._clock.now() >= deadline:
                growing = f" ({', '.join(sorted(p.name for p in fresh))} still being written)" if fresh else ""
                raise DeviceTimeoutError(self.device, f"no new complete raw file in {str(self.folder)!r} "
                                                       f"within {timeout_s:g} s{growing}")
            self._clock.sleep(self.poll_s)

    def _scan(self) -> dict[Path, tuple[int, int]]:
        """Raw files in the folder with their (size in bytes, mtime in ns)."""
        found: dict[Path, tuple[int, int]] = {}
        try:
            entries = list(os.scandir(self.folder))
        except FileNotFoundError:
            raise NotConnectedError(self.device, f"watch folder {str(self.folder)!r} disappeared") from None
        for entry in entries:
            if not is_raw_file(entry.name):
                continue
            try:
                st = entry.stat()
            except FileNotFoundError:
                continue  # renamed or deleted between listing and stat
            if entry.is_file():
                found[Path(entry.path)] = (st.st_size, st.st_mtime_ns)
        return found

    def _finish(self, path: Path, size: int, exposure_s: float, start: float) -> RawCapture:
        final = path
        if self.destination is not None:
            final = transfer_atomically(path, self.destination, path.name, move=self.move)
        now = self._clock.now()
        log.info("%s: got %s (%d bytes)", self.device, final, size)
        meta = {"mode": "folder", "device": self.device, "folder": str(self.folder),
                "source_path": str(path), "size_bytes": size, "exposure_requested_s": exposure_s,
                "exposure_source": "requested", "wait_s": now - start}
        return RawCapture(path=final, exposure_s=exposure_s, time_s=now, meta=meta)
