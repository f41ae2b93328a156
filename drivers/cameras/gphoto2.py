"""A USB-tethered camera driven by the ``gphoto2`` command-line tool.

:class:`GPhoto2Camera` runs the tool for each exchange (gphoto2(1); option semantics checked
against gphoto2's ``actions.c``):

- ``gphoto2 --get-config NAME`` prints ``Label:``, ``Readonly:``, ``Type:``, ``Current: VALUE``
  and, for RADIO/MENU widgets, ``Choice: N VALUE`` lines.
- ``--set-config-value NAME=VALUE`` is used rather than ``--set-config``: for a RADIO widget
  ``--set-config`` takes a value that is not a choice but parses as an integer as a choice
  *index*, so a shutter speed "30" missing from the list would silently select choice 30.
- ``--capture-image-and-download --filename DIR/%f.%C`` (``%f`` the camera's file name
  without suffix, ``%C`` its suffix) with ``--force-overwrite``: without it gphoto2 asks
  "Overwrite? [y|n]" on stdin. stdin is /dev/null anyway, and ``LC_ALL=C`` keeps the output
  parseable.

It decodes nothing: decoding raw files belongs to ``processing`` (rawpy).
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

from ..clock import SYSTEM_CLOCK, Clock
from ..errors import DeviceError, DeviceTimeoutError, LimitError, NotConnectedError
from ..roles import RawCapture
from .raw_files import RawCamera, is_raw_file, transfer_atomically

log = logging.getLogger(__name__)


def parse_shutter_speed(text: str) -> float | None:
    """A camera's shutter-speed string in seconds, or None for "bulb", "auto" and the like.

    Accepts ``1/100``, ``0.3``, ``30``, ``2.5"``, ``1/4000s``, ``30s``.
    """
    return _positive_number(text.strip().rstrip('s"'))


def _positive_number(text: str) -> float | None:
    """``"100"``, ``"0.3"``, ``"1/100"`` as a float; None when not a positive number."""
    try:
        value = float(Fraction(text.strip()))
    except (ValueError, ZeroDivisionError):
        return None
    return value if value > 0 else None


@dataclass(frozen=True)
class ConfigEntry:
    """One ``gphoto2 --get-config`` answer."""

    name: str
    current: str
    choices: tuple[str, ...]
    readonly: bool


def parse_get_config(name: str, text: str) -> ConfigEntry:
    """Parse the output of ``gphoto2 --get-config NAME``.

    Raises
    ------
    ValueError
        No ``Current:`` line.
    """
    current: str | None = None
    choices: list[str] = []
    readonly = False
    for line in text.splitlines():
        key, _, value = line.partition(":")
        value = value.strip()
        if key == "Current":
            current = value
        elif key == "Readonly":
            readonly = value not in ("0", "")
        elif key == "Choice":
            choices.append(value.partition(" ")[2])  # "N VALUE"
    if current is None:
        raise ValueError(f"no 'Current:' line in gphoto2's answer for {name}: {text.strip()[:200]!r}")
    return ConfigEntry(name, current, tuple(choices), readonly)


class GPhoto2Camera(RawCamera):
    """A USB-tethered camera driven by the ``gphoto2`` command-line tool.

    Exposure is the camera's shutter speed, chosen among the values the camera lists; gain is
    the ISO speed. Every setting is read back after writing. Captured raw files are
    downloaded into ``destination`` (atomically: temporary directory there, fsync, rename).

    Parameters
    ----------
    destination : str or os.PathLike
        Folder for the downloaded files (created if missing).
    name : str
        Name used in errors and logs (``"camera <name>"``).
    port : str, optional
        ``--port`` value (e.g. ``"usb:001,004"`` from ``gphoto2 --auto-detect``), needed when
        several cameras are connected.
    shutter_config, iso_config : str
        Configuration entry names (``gphoto2 --list-config``); "shutterspeed" and "iso" on
        most Canon, Nikon and Sony bodies.
    exposure_rtol : float
        Largest relative difference between a requested exposure and a listed shutter
        speed for that speed to be taken (nominal speeds are 1/3 stop ≈ 26 % apart).
    executable : str
        Command name looked up on PATH.
    clock : Clock
        Time stamps. Command timeouts are real time (subprocess).

    Raises
    ------
    NotConnectedError
        The ``gphoto2`` tool is not installed (not on PATH).
    """

    def __init__(self, destination: str | os.PathLike[str], name: str = "dslr", *, port: str | None = None,
                 shutter_config: str = "shutterspeed", iso_config: str = "iso", exposure_rtol: float = 0.02,
                 executable: str = "gphoto2", clock: Clock = SYSTEM_CLOCK) -> None:
        self.name = name
        self.device = f"camera {name}"
        found = shutil.which(executable)
        if found is None:
            raise NotConnectedError(self.device, f"the {executable!r} command-line tool is not on PATH; install "
                                                  "gphoto2 (e.g. apt install gphoto2), or use RawFolderCamera "
                                                  "with the camera's own tethering software")
        self.executable = found
        self.destination = Path(destination)
        self.port = port
        self.shutter_config = shutter_config
        self.iso_config = iso_config
        self.exposure_rtol = exposure_rtol
        self._clock = clock
        self._requested_s: float | None = None
        self._iso: str | None = None
        self._readback: tuple[float, float, str, str] | None = None  # exposure_s, iso, raw strings

    def __repr__(self) -> str:
        return f"GPhoto2Camera({str(self.destination)!r}, name={self.name!r}, port={self.port!r})"

    def command(self, *args: str) -> list[str]:
        """The full command line for gphoto2 ``args`` (with ``--port`` when configured)."""
        return [self.executable, *(["--port", self.port] if self.port else []), *args]

    def set_exposure(self, exposure_s: float, gain: float, timeout_s: float) -> tuple[float, float]:
        """Set shutter speed and ISO, read both back.

        Parameters
        ----------
        exposure_s : float
            Exposure time, s; must match one of the camera's shutter speeds within
            ``exposure_rtol``.
        gain : float
            ISO speed (e.g. 100).
        timeout_s : float
            Limit for the whole exchange (several gphoto2 runs), s.

        Returns
        -------
        (exposure_s, iso) : tuple of float
            Read back: the camera's nominal shutter speed in s, and its ISO.

        Raises
        ------
        LimitError
            ``exposure_s`` is outside the camera's shutter-speed range.
        DeviceError
            ``exposure_s`` is not a listed speed, the entry is read-only (camera not in
            manual mode), gphoto2 failed, or a value read back differs from the one written.
        DeviceTimeoutError
            gphoto2 did not finish in time.
        """
        iso = f"{gain:g}"
        return self._set(exposure_s, iso, time.monotonic() + timeout_s)

    def capture(self, exposure_s: float, timeout_s: float, frames: int = 1) -> RawCapture:
        """Capture one raw file at ``exposure_s`` and download it into ``destination``.

        The shutter speed is set first when it differs from the last one set (ISO is left as
        last set, or as the camera has it).

        Parameters
        ----------
        exposure_s : float
            Exposure time, s.
        timeout_s : float
            Limit for setting, exposing and downloading, s.
        frames : int
            Must be 1.

        Returns
        -------
        RawCapture
            ``exposure_s`` is the nominal shutter speed read back; ``meta`` holds the
            camera's strings, its file name, companion files (e.g. the JPEG of RAW+JPEG,
            moved alongside) and the command run.

        Raises
        ------
        DeviceError
            gphoto2 failed, or delivered no raw file (camera not set to RAW).
        DeviceTimeoutError
            gphoto2 did not finish in time (it is killed).
        """
        self._check_frames(frames)
        deadline = time.monotonic() + timeout_s
        if self._readback is None or self._requested_s is None or not math.isclose(self._requested_s, exposure_s):
            self._set(exposure_s, self._iso, deadline)
        assert self._readback is not None
        exposure_read_s, iso_read, shutter_text, iso_text = self._readback
        self.destination.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".gonio-gphoto2-", dir=self.destination))
        try:
            args = self.command("--capture-image-and-download", "--force-overwrite",
                                "--filename", str(tmp / "%f.%C"))
            self._run(args, deadline, "capture")
            files = sorted(p for p in tmp.iterdir() if p.is_file())
            raws = [p for p in files if is_raw_file(p)]
            if not raws:
                got = ", ".join(p.name for p in files) or "nothing"
                raise DeviceError(self.device, f"capture downloaded {got} but no raw file: set the camera's "
                                                "image format to RAW (or RAW+JPEG)")
            raw = raws[0]
            if len(raws) > 1:
                log.warning("%s: %d raw files from one capture; returning %s", self.device, len(raws), raw.name)
            size = raw.stat().st_size
            final = transfer_atomically(raw, self.destination, raw.name, move=True)
            companions = [str(transfer_atomically(p, self.destination, final.stem + p.suffix, move=True))
                          for p in files if p != raw]
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        now = self._clock.now()
        log.info("%s: captured %s at %s s, ISO %s", self.device, final, shutter_text, iso_text)
        meta: dict[str, Any] = {
            "mode": "gphoto2", "device": self.device, "exposure_requested_s": exposure_s,
            "exposure_s": exposure_read_s, "exposure_source": "read back (nominal shutter speed)",
            "shutterspeed": shutter_text, "iso": iso_read, "iso_text": iso_text,
            "camera_filename": raw.name, "size_bytes": size, "companions": companions, "command": args,
        }
        return RawCapture(path=final, exposure_s=exposure_read_s, time_s=now, meta=meta)

    # -- internals -----------------------------------------------------------------------

    def _set(self, exposure_s: float, iso: str | None, deadline: float) -> tuple[float, float]:
        if not (exposure_s > 0 and math.isfinite(exposure_s)):
            raise ValueError(f"{self.device}: exposure_s must be a positive number, got {exposure_s!r}")
        shutter = self._get(self.shutter_config, deadline)
        if shutter.readonly:
            raise DeviceError(self.device, f"{self.shutter_config} is read-only: put the camera in manual (M) mode")
        choice = self._pick_shutter(shutter, exposure_s)
        values = [f"{self.shutter_config}={choice}"] + ([f"{self.iso_config}={iso}"] if iso is not None else [])
        self._run(self.command(*[a for v in values for a in ("--set-config-value", v)]), deadline, "set-config")
        shutter_back = self._get(self.shutter_config, deadline).current
        iso_back = self._get(self.iso_config, deadline).current
        wrong = []
        if shutter_back != choice:
            wrong.append(f"{self.shutter_config} requested {choice!r}, read back {shutter_back!r}")
        if iso is not None and _positive_number(iso_back) != _positive_number(iso):
            wrong.append(f"{self.iso_config} requested {iso!r}, read back {iso_back!r}")
        if wrong:
            raise DeviceError(self.device, "the camera did not take the settings: " + "; ".join(wrong))
        exposure_read_s = parse_shutter_speed(shutter_back)
        assert exposure_read_s is not None  # it equals a parsed choice
        iso_value = _positive_number(iso_back)  # "Auto" gives None
        iso_read = math.nan if iso_value is None else iso_value
        self._requested_s = exposure_s
        if iso is not None:
            self._iso = iso
        self._readback = (exposure_read_s, iso_read, shutter_back, iso_back)
        log.info("%s: shutter %s (%g s), ISO %s", self.device, shutter_back, exposure_read_s, iso_back)
        return exposure_read_s, iso_read

    def _pick_shutter(self, entry: ConfigEntry, exposure_s: float) -> str:
        speeds = [(s, v) for s in entry.choices if (v := parse_shutter_speed(s)) is not None]
        if not speeds:
            raise DeviceError(self.device, f"{entry.name} lists no numeric shutter speeds: {entry.choices!r}")
        values = [v for _, v in speeds]
        low, high = min(values), max(values)
        if not low * (1 - self.exposure_rtol) <= exposure_s <= high * (1 + self.exposure_rtol):
            raise LimitError(self.device, "exposure", exposure_s, low, high, "s")
        best, value = min(speeds, key=lambda sv: abs(math.log(sv[1] / exposure_s)))
        if abs(value - exposure_s) > self.exposure_rtol * exposure_s:
            near = sorted(speeds, key=lambda sv: abs(math.log(sv[1] / exposure_s)))[:2]
            listed = ", ".join(f"{s} ({v:g} s)" for s, v in near)
            raise DeviceError(self.device, f"exposure {exposure_s:g} s is not one of the camera's shutter speeds "
                                            f"(within {self.exposure_rtol:.0%}); nearest: {listed}")
        return best

    def _get(self, config: str, deadline: float) -> ConfigEntry:
        out = self._run(self.command("--get-config", config), deadline, f"get-config {config}")
        try:
            return parse_get_config(config, out)
        except ValueError as exc:
            raise DeviceError(self.device, str(exc)) from None

    def _run(self, args: list[str], deadline: float, what: str) -> str:
        """Run gphoto2 with the time left before ``deadline`` (real time); return its stdout."""
        timeout_s = deadline - time.monotonic()
        if timeout_s <= 0:
            raise DeviceTimeoutError(self.device, f"no time left for {what}")
        log.debug("%s: running %s", self.device, args)
        env = {**os.environ, "LC_ALL": "C"}  # untranslated, parseable output
        try:
            proc = subprocess.run(args, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                  errors="replace", env=env, timeout=timeout_s, check=False)
        except subprocess.TimeoutExpired:
            raise DeviceTimeoutError(self.device, f"gphoto2 {what} did not finish within {timeout_s:.3g} s "
                                                   "(killed)") from None
        except OSError as exc:
            raise NotConnectedError(self.device, f"cannot run {args[0]!r}: {exc}") from None
        if proc.returncode != 0:
            detail = (proc.stderr.strip() or proc.stdout.strip()).splitlines()[-3:]
            raise DeviceError(self.device, f"gphoto2 {what} failed (exit {proc.returncode}): " + " | ".join(detail))
        return proc.stdout
