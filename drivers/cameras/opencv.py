"""Cameras behind OpenCV's ``cv2.VideoCapture`` (UVC webcams and machine-vision cameras on
V4L2, or whatever backend OpenCV picks).

Exposure and gain go through ``CAP_PROP_AUTO_EXPOSURE``, ``CAP_PROP_EXPOSURE`` and
``CAP_PROP_GAIN``, whose meaning is backend-specific (OpenCV ``videoio`` docs). Backends
often accept a ``set()`` and do nothing, so every property written is read back and a
mismatch raises :class:`~drivers.errors.DeviceError` naming the property, the value
requested and the value read back. The write/read-back logic is the same for every backend;
only the :class:`ExposureUnit` (seconds ↔ backend value) and the auto-exposure codes differ.

V4L2 facts this module relies on (OpenCV ``modules/videoio/src/cap_v4l.cpp``, V4L2 camera
control reference): ``CAP_PROP_EXPOSURE`` maps to ``V4L2_CID_EXPOSURE_ABSOLUTE`` in units
of 100 µs; ``CAP_PROP_AUTO_EXPOSURE`` maps to ``V4L2_CID_EXPOSURE_AUTO`` (1 = manual,
3 = aperture priority, i.e. auto); values are rounded to integers; ``CAP_PROP_GAIN`` is the
driver's raw integer gain; 16-bit formats (Y16) are reduced to 8 bits unless
``CAP_PROP_CONVERT_RGB`` is 0; frames already queued in the driver's buffers (4 by default)
were exposed with the old settings. None of this was verified on a real device here.

``VideoCapture.read``/``grab`` block inside native code and cannot be interrupted: they run
in a worker thread that the caller waits for with a real-time timeout.
"""

from __future__ import annotations

import logging
import math
import os
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol, Sequence, TypeVar

import cv2
import numpy as np

from ..clock import SYSTEM_CLOCK, Clock
from ..errors import ClosesSafely, DeviceError, DeviceTimeoutError, LimitError, NotConnectedError
from ..roles import Frame

log = logging.getLogger(__name__)

T = TypeVar("T")

_BACKENDS = {"v4l2": "CAP_V4L2", "any": "CAP_ANY"}
_V4L2_NORMALIZED_ENV = "OPENCV_VIDEOIO_V4L_RANGE_NORMALIZED"

# Values read back are floats even for integer controls; anything closer than this (relative)
# is the same value, not a refusal.
_READBACK_RTOL = 1e-6

# Full scale of the integer pixel formats OpenCV delivers.
_FULL_SCALE = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}


class ExposureUnit(Protocol):
    """Conversion between an exposure time in seconds and a backend's ``CAP_PROP_EXPOSURE``.

    ``quantum`` is the smallest step of the backend value (1 for integer V4L2 controls): a
    requested exposure is rounded to it before it is written, so that the read-back can be
    compared exactly and the exposure recorded is the one the device uses.
    """

    @property
    def quantum(self) -> float: ...  # read-only: a frozen dataclass's field satisfies it

    def to_backend(self, exposure_s: float) -> float: ...
    def to_seconds(self, value: float) -> float: ...


@dataclass(frozen=True)
class LinearExposureUnit:
    """``CAP_PROP_EXPOSURE = exposure_s / unit_s``.

    Parameters
    ----------
    unit_s : float
        Length of one backend unit, s (V4L2 ``exposure_absolute``: 100e-6).
    quantum : float
        Smallest step of the backend value, in backend units (V4L2: 1).
    """

    unit_s: float
    quantum: float = 1.0

    def __post_init__(self) -> None:
        if not (self.unit_s > 0 and self.quantum > 0):
            raise ValueError(f"unit_s and quantum must be > 0, got {self.unit_s!r}, {self.quantum!r}")

    def to_backend(self, exposure_s: float) -> float:
        return exposure_s / self.unit_s

    def to_seconds(self, value: float) -> float:
        return value * self.unit_s


V4L2_EXPOSURE_UNIT = LinearExposureUnit(unit_s=100e-6, quantum=1.0)
"""V4L2 ``V4L2_CID_EXPOSURE_ABSOLUTE``: integer multiples of 100 µs."""

V4L2_AUTO_EXPOSURE_MANUAL = 1.0
"""``V4L2_EXPOSURE_MANUAL``; 3 (``V4L2_EXPOSURE_APERTURE_PRIORITY``) is what UVC calls auto."""


def _quantize(value: float, quantum: float) -> float:
    return round(value / quantum) * quantum


def _same(a: float, b: float) -> bool:
    return math.isfinite(a) and abs(a - b) <= _READBACK_RTOL * max(1.0, abs(b))


class OpenCVCamera(ClosesSafely):
    """A :class:`~drivers.roles.Camera` on ``cv2.VideoCapture``, delivering averaged frames.

    Parameters
    ----------
    index_or_path : int or str or os.PathLike
        Device index (``/dev/videoN`` on V4L2), device path, or a video file / stream URL.
    name : str
        Name used in errors and logs (``"camera <name>"``).
    backend : {"v4l2", "any"}
        ``"v4l2"`` opens with ``cv2.CAP_V4L2`` (Linux only); ``"any"`` lets OpenCV choose
        (``cv2.CAP_ANY``; FFMPEG for files). The exposure unit of ``"any"`` is unknown:
        pass ``exposure_unit`` and ``auto_exposure_manual`` for the backend you get.
    width, height : int, optional
        Frame size to request, px; read back and checked. None keeps the device default.
    clock : Clock
        Time stamps (``Frame.time_s``). Timeouts of blocking native calls are real time.
    exposure_unit : ExposureUnit
        Seconds ↔ ``CAP_PROP_EXPOSURE``. Default: :data:`V4L2_EXPOSURE_UNIT` (100 µs).
    auto_exposure_manual : float
        ``CAP_PROP_AUTO_EXPOSURE`` value meaning "manual" (V4L2: 1; DirectShow is reported
        to use 0.25 — unverified here).
    gain_quantum : float
        Smallest step of ``CAP_PROP_GAIN``, backend units (V4L2 controls are integers: 1).
    exposure_control : bool
        False for a source whose exposure is fixed elsewhere (a video file, a camera set up
        by its own tool): ``set_exposure`` then raises, and ``capture`` records the exposure
        the caller states as ``meta["exposure_source"] = "stated by caller"``.
    convert_rgb : bool
        ``CAP_PROP_CONVERT_RGB``, passed when opening. False keeps 16-bit formats 16-bit
        (V4L2 Y16, FFV1 gray16) instead of converting them to 8-bit BGR.
    settle_frames : int, optional
        Frames discarded after exposure or gain change, because the driver's queued buffers
        were exposed with the old settings. None: ``CAP_PROP_BUFFERSIZE + 1`` on V4L2
        (5 if unknown), 0 otherwise.
    close_timeout_s : float
        How long ``close()`` waits for a read that timed out to come back, s.

    Raises
    ------
    NotConnectedError
        The device or file cannot be opened.
    DeviceError
        The requested frame size or ``convert_rgb`` was not taken.
    """

    def __init__(
        self,
        index_or_path: int | str | os.PathLike[str],
        name: str = "opencv",
        backend: str = "v4l2",
        width: int | None = None,
        height: int | None = None,
        clock: Clock = SYSTEM_CLOCK,
        *,
        exposure_unit: ExposureUnit = V4L2_EXPOSURE_UNIT,
        auto_exposure_manual: float = V4L2_AUTO_EXPOSURE_MANUAL,
        gain_quantum: float = 1.0,
        exposure_control: bool = True,
        convert_rgb: bool = True,
        settle_frames: int | None = None,
        close_timeout_s: float = 2.0,
    ) -> None:
        if backend not in _BACKENDS:
            raise ValueError(f"camera {name}: backend must be one of {sorted(_BACKENDS)}, got {backend!r}")
        if backend == "v4l2" and not sys.platform.startswith("linux"):
            raise ValueError(f"camera {name}: backend 'v4l2' exists only on Linux; use backend='any' "
                             "with the exposure_unit of your platform's backend")
        if backend == "v4l2" and os.environ.get(_V4L2_NORMALIZED_ENV, "").strip().lower() in {"1", "true", "on", "yes"}:
            # OpenCV then maps exposure and gain to [0, 1): exposure_unit would be wrong.
            raise ValueError(f"camera {name}: {_V4L2_NORMALIZED_ENV} is set; unset it so that V4L2 "
                             "properties are in device units")
        if settle_frames is not None and settle_frames < 0:
            raise ValueError(f"camera {name}: settle_frames must be >= 0, got {settle_frames}")
        self.name = name
        self.backend = backend
        self.exposure_unit = exposure_unit
        self.auto_exposure_manual = float(auto_exposure_manual)
        self.gain_quantum = float(gain_quantum)
        self.exposure_control = exposure_control
        self.close_timeout_s = close_timeout_s
        self._clock = clock
        self._source: int | str = index_or_path if isinstance(index_or_path, int) else os.fspath(index_or_path)
        self.device = f"camera {name}"
        self._lock = threading.Lock()
        self._stuck: threading.Thread | None = None  # worker still blocked after a timeout
        self._stuck_what = ""
        self._requested: tuple[float, float] | None = None  # (exposure_s, gain) last set
        self._readback: tuple[float, float] | None = None
        self._pending_settle = 0
        self._closed = False

        api = getattr(cv2, _BACKENDS[backend])
        params = [] if convert_rgb else [cv2.CAP_PROP_CONVERT_RGB, 0]
        try:
            self._cap = cv2.VideoCapture(self._source, api, params)
        except cv2.error as exc:  # e.g. a backend refusing an open parameter
            self._closed = True
            raise NotConnectedError(self.device, f"cannot open {self._source!r} with cv2.{_BACKENDS[backend]}: "
                                                  f"{exc}") from None
        if not self._cap.isOpened():
            self._cap.release()
            self._closed = True
            hint = ""
            if isinstance(self._source, str) and "://" not in self._source and not Path(self._source).exists():
                hint = " (no such file)"
            raise NotConnectedError(self.device, f"cannot open {self._source!r} with cv2.{_BACKENDS[backend]}{hint}")
        self.backend_name = self._cap.getBackendName()
        log.info("%s: opened %r with %s", self.device, self._source, self.backend_name)
        try:
            checks: list[tuple[str, float]] = [("CAP_PROP_CONVERT_RGB", 1.0 if convert_rgb else 0.0)]
            if width is not None:
                checks.append(("CAP_PROP_FRAME_WIDTH", float(width)))
            if height is not None:
                checks.append(("CAP_PROP_FRAME_HEIGHT", float(height)))
            # CONVERT_RGB was passed at open; only check it, and write the frame size.
            self._apply(checks[1:], check_too=checks[:1])
            if settle_frames is None:
                settle_frames = self._default_settle_frames()
            self.settle_frames = settle_frames
        except BaseException:
            self._release()
            raise

    def __repr__(self) -> str:
        return f"OpenCVCamera({self._source!r}, name={self.name!r}, backend={self.backend!r})"

    def close(self) -> None:
        """Release the capture. Idempotent.

        A read that timed out may still be blocked in native code; releasing the capture
        under it would free memory it is using, so ``close`` waits ``close_timeout_s`` for
        it and otherwise leaves the capture unreleased (logged as an error).
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            stuck = self._stuck
            if stuck is not None:
                stuck.join(self.close_timeout_s)
                if stuck.is_alive():
                    log.error("%s: %s is still blocked after %g s; leaving the capture unreleased",
                              self.device, self._stuck_what, self.close_timeout_s)
                    return
            self._release()

    def _release(self) -> None:
        self._closed = True
        self._cap.release()
        log.info("%s: released", self.device)

    # -- Camera role ---------------------------------------------------------------------

    def set_exposure(self, exposure_s: float, gain: float, timeout_s: float) -> tuple[float, float]:
        """Switch to manual exposure, set exposure and gain, read them back.

        Parameters
        ----------
        exposure_s : float
            Exposure time, s; rounded to the backend's quantum (V4L2: 100 µs).
        gain : float
            ``CAP_PROP_GAIN`` in the backend's units (V4L2: the driver's raw gain).
        timeout_s : float
            Real-time limit for the property calls, s.

        Returns
        -------
        (exposure_s, gain) : tuple of float
            The read-back values, exposure in s.

        Raises
        ------
        DeviceError
            ``exposure_control`` is False, or the backend did not take a value (names the
            property, the value requested and the value read back).
        LimitError
            The exposure rounds to zero backend units.
        DeviceTimeoutError
            The backend did not return within ``timeout_s``.
        """
        with self._lock:
            self._check_usable()
            return self._set_exposure(exposure_s, gain, timeout_s)

    def capture(self, exposure_s: float, timeout_s: float, frames: int = 1) -> Frame:
        """Average ``frames`` frames at ``exposure_s``.

        Sets the exposure first when it differs from the last one set (keeping the last gain,
        or the device's current gain), then discards ``settle_frames`` frames.

        Parameters
        ----------
        exposure_s : float
            Exposure time, s.
        timeout_s : float
            Real-time limit for the whole capture (exposure setting included), s.
        frames : int
            Number of frames averaged (float64 accumulation).

        Returns
        -------
        Frame
            ``data`` (H, W) or (H, W, C) float64 in [0, 1]: the mean of the integer frames
            divided by their full scale (255 or 65535). Channel order is OpenCV's (BGR).
            8-bit frames are *not* linear (usually gamma-encoded; response unknown):
            ``meta["linear"]`` is False and the camera response must be recovered in
            processing (``cv2.createCalibrateDebevec`` on 8-bit brackets). 16-bit frames are
            taken as linear. ``meta`` also records exposure and gain read back, frame count,
            dtype, shape, settle frames discarded and saturated pixels.

        Raises
        ------
        DeviceTimeoutError
            The frames did not arrive within ``timeout_s``.
        DeviceError
            ``grab()``/``retrieve()`` failed (device gone, end of a file), or frames changed
            dtype or shape, or an unsupported pixel type came back.
        """
        if frames < 1:
            raise ValueError(f"{self.device}: frames must be >= 1, got {frames}")
        if not timeout_s > 0:
            raise ValueError(f"{self.device}: timeout_s must be > 0, got {timeout_s}")
        with self._lock:
            self._check_usable()
            deadline = time.monotonic() + timeout_s
            time_start_s = self._clock.now()
            if self.exposure_control:
                if self._requested is None or not _same(self._requested[0], exposure_s):
                    gain = self._requested[1] if self._requested is not None else self._call(
                        lambda _cancel: self._cap.get(cv2.CAP_PROP_GAIN), timeout_s, "reading CAP_PROP_GAIN")
                    self._set_exposure(exposure_s, gain, deadline - time.monotonic())
                assert self._readback is not None
                exposure_used_s, gain_used = self._readback
                source = "read back"
            else:
                exposure_used_s, gain_used, source = exposure_s, math.nan, "stated by caller"
            remaining_s = deadline - time.monotonic()
            settle = self._pending_settle
            grabbed = self._call(
                lambda cancel: self._grab_average(frames, settle, cancel),
                remaining_s, f"capture of {frames} frame(s) (+{settle} settle)", reported_timeout_s=timeout_s)
            # None only once cancelled, and _call cancels only after it has raised its timeout.
            assert grabbed is not None
            mean, first, saturated = grabbed
            self._pending_settle = 0
            data = mean / _FULL_SCALE[first.dtype]
            linear = first.dtype == np.uint16
            meta: dict[str, Any] = {
                "device": self.device, "backend": self.backend_name, "source": self._source,
                "exposure_requested_s": exposure_s, "exposure_s": exposure_used_s,
                "exposure_source": source, "gain": gain_used, "frames": frames,
                "settle_frames": settle, "dtype": str(first.dtype), "shape": tuple(first.shape),
                "full_scale": _FULL_SCALE[first.dtype], "channel_order": "BGR" if first.ndim == 3 else "gray",
                "linear": linear, "saturated_pixels": saturated, "time_start_s": time_start_s,
            }
            if not linear:
                meta["response"] = ("unknown: 8-bit frames are usually gamma-encoded; recover the camera "
                                    "response in processing (cv2.createCalibrateDebevec)")
            return Frame(data=data, exposure_s=exposure_used_s, gain=gain_used,
                         time_s=self._clock.now(), meta=meta)

    # -- internals -----------------------------------------------------------------------

    def _check_usable(self) -> None:
        if self._closed:
            raise DeviceError(self.device, "is closed")
        if self._stuck is not None:
            if self._stuck.is_alive():
                raise DeviceError(self.device, f"{self._stuck_what} is still blocked in the backend; "
                                                "close() and reopen the camera")
            self._stuck = None

    def _set_exposure(self, exposure_s: float, gain: float, timeout_s: float) -> tuple[float, float]:
        if not self.exposure_control:
            raise DeviceError(self.device, f"exposure is not controlled by this driver (exposure_control=False); "
                                            f"cannot set {exposure_s:g} s")
        if not (exposure_s > 0 and math.isfinite(exposure_s)):
            raise ValueError(f"{self.device}: exposure_s must be a positive number, got {exposure_s!r}")
        unit = self.exposure_unit
        value = _quantize(unit.to_backend(exposure_s), unit.quantum)
        if value <= 0:
            raise LimitError(self.device, "exposure", exposure_s, unit.to_seconds(unit.quantum), math.inf, "s")
        if not _same(unit.to_seconds(value), exposure_s):
            log.info("%s: exposure %g s rounded to %g s (backend value %g)",
                     self.device, exposure_s, unit.to_seconds(value), value)
        gain_value = _quantize(float(gain), self.gain_quantum)
        settings = [("CAP_PROP_AUTO_EXPOSURE", self.auto_exposure_manual),
                    ("CAP_PROP_EXPOSURE", value), ("CAP_PROP_GAIN", gain_value)]
        got = self._call(lambda _cancel: self._apply(settings), timeout_s, "setting exposure and gain")
        readback = (unit.to_seconds(got["CAP_PROP_EXPOSURE"]), got["CAP_PROP_GAIN"])
        self._requested, self._readback = (exposure_s, float(gain)), readback
        self._pending_settle = self.settle_frames
        log.info("%s: exposure %g s, gain %g (read back)", self.device, *readback)
        return readback

    def _apply(self, settings: Sequence[tuple[str, float]],
               check_too: Sequence[tuple[str, float]] = ()) -> dict[str, float]:
        """Write every property in order, then read all back; raise listing each mismatch.

        Reading back only after all writes matters: V4L2 applies the frame size when both
        width and height have been written, and exposure only once auto exposure is off.
        """
        accepted = {prop: bool(self._cap.set(getattr(cv2, prop), value)) for prop, value in settings}
        got: dict[str, float] = {}
        wrong = []
        for prop, value in [*check_too, *settings]:
            got[prop] = float(self._cap.get(getattr(cv2, prop)))
            if not _same(got[prop], value):
                how = "" if prop not in accepted else f" (set() returned {accepted[prop]})"
                wrong.append(f"{prop} requested {value:g}, read back {got[prop]:g}{how}")
        if wrong:
            raise DeviceError(self.device, f"backend {self.backend_name} did not take the settings: "
                                            + "; ".join(wrong))
        return got

    def _default_settle_frames(self) -> int:
        if self.backend != "v4l2":
            return 0
        buffers = self._cap.get(cv2.CAP_PROP_BUFFERSIZE)
        # One more than the queued buffers: the frame being exposed during the change.
        return int(buffers) + 1 if buffers >= 1 else 5

    def _grab_average(self, frames: int, settle: int,
                      cancel: threading.Event) -> tuple[np.ndarray, np.ndarray, int] | None:
        """Discard ``settle`` frames, then sum ``frames`` frames in float64 (worker thread)."""
        total: np.ndarray | None = None
        first: np.ndarray | None = None
        saturated: np.ndarray | None = None
        top = 0  # the pixel type's largest value (its full scale): saturation
        for i in range(settle + frames):
            if cancel.is_set():
                return None
            if not self._cap.grab():
                raise DeviceError(self.device, f"grab() returned False at frame {i + 1} of {settle + frames} "
                                                f"from {self._source!r}: device disconnected or end of stream")
            if i < settle:
                continue
            ok, img = self._cap.retrieve()
            if not ok or img is None:
                raise DeviceError(self.device, f"retrieve() returned no image at frame {i + 1} from {self._source!r}")
            if first is None:
                if img.dtype not in _FULL_SCALE:
                    raise DeviceError(self.device, f"unsupported pixel type {img.dtype} (expected uint8 or uint16)")
                first = img.copy()
                total = np.zeros(img.shape, dtype=np.float64)
                saturated = np.zeros(img.shape, dtype=bool)
                top = int(_FULL_SCALE[img.dtype])
            elif img.dtype != first.dtype or img.shape != first.shape:
                raise DeviceError(self.device, f"frame {i + 1} is {img.dtype} {img.shape}, "
                                                f"the first was {first.dtype} {first.shape}")
            assert total is not None and saturated is not None  # made with the first frame
            total += img
            saturated |= img == top
        assert total is not None and first is not None and saturated is not None
        return total / frames, first, int(np.count_nonzero(saturated))

    def _call(self, fn: Callable[[threading.Event], T], timeout_s: float, what: str,
              reported_timeout_s: float | None = None) -> T:
        """Run ``fn`` in a worker thread; wait at most ``timeout_s`` real seconds.

        Native VideoCapture calls cannot be interrupted, so a call that overruns is left
        running (told to stop at the next frame); the camera refuses further calls until it
        has come back. ``reported_timeout_s`` is the caller's whole budget, for the message.
        """
        box: dict[str, Any] = {}
        cancel = threading.Event()

        def run() -> None:
            try:
                box["value"] = fn(cancel)
            except BaseException as exc:  # handed to the caller, never lost in the thread
                box["error"] = exc

        worker = threading.Thread(target=run, name=f"{self.device}: {what}", daemon=True)
        worker.start()
        worker.join(max(timeout_s, 0.0))
        if worker.is_alive():
            cancel.set()
            self._stuck, self._stuck_what = worker, what
            limit_s = timeout_s if reported_timeout_s is None else reported_timeout_s
            raise DeviceTimeoutError(self.device, f"{what} did not finish within {limit_s:g} s")
        if "error" in box:
            raise box["error"]
        return box["value"]
