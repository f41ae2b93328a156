"""Radiometric calibration, the shared parts: camera frames grouped by exposure, and
calibration files that carry pixel maps.

Where each calibration lives (each is a calibration file with an id, :mod:`calibration.files`,
of kind ``dark``, ``linearity``, ``flat``, ``white`` or ``drift``):

- dark signal, hot pixels, linearity and photon transfer (the sensor's response against
  exposure): :mod:`calibration.linearity`;
- the references one divides by — the camera's flat field (per pixel) and the white
  standard's reflectance (per geometry) — and applying dark and flat to a frame:
  :mod:`calibration.flatfield`;
- the lamp's drift (the white references against time): :mod:`calibration.drift`.

Units. Camera frames are handled in **DN above the file's black level**: d = x · (white −
black[c]), x the normalized mosaic of :func:`processing.raw.read_raw`, so one DN is one ADC
step and the numbers compare with the sensor's data sheet. ``level_dn`` (white − black of
each pixel's colour) turns DN back into normalized units.

Maps (dark rate, flat gain, …) go beside the calibration file as ``<stem>.<map>.npy``,
written atomically *before* the TOML (the TOML is the commit point); the body records each
map's SHA-256, so the file's id names the maps too, and :func:`load_maps` refuses a map that
was replaced.
"""

from __future__ import annotations

import hashlib
import io
import logging
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from drivers.config import ConfigError
from drivers.roles import RawCapture
from processing.files import write_bytes_atomically

# the lamp-drift model (calibration.drift), importable from here as before
from .drift import DRIFT_MODELS, DriftModel, fit_drift, load_drift, save_drift  # noqa: F401
from .files import CalibrationError, CalibrationFile, make_id, write_calibration

log = logging.getLogger(__name__)

#: Subsampling step for per-file medians (the checks need a level, not every pixel).
_CHECK_STEP = 4
#: Full scale of a linear frame in [0, 1] (an OpenCV camera's 16-bit frame, stored by the
#: runner as .npy): 65535 "DN", as :mod:`processing.captures` counts it.
FRAME_FULL_SCALE_DN = 65535.0


# -- frames ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Plane:
    """One camera frame in DN above black.

    Attributes
    ----------
    name : str
        The file (or capture) it came from, for messages.
    dn : ndarray (H, W) float32
        Signal above the black level, DN.
    exposure_s : float
        Exposure time, s.
    saturated : ndarray (H, W) bool
        Pixels at the white level.
    level_dn : ndarray (H, W) float32
        Full scale above black (white − black of the pixel's colour), DN.
    colors : ndarray (H, W) uint8 or None
        CFA colour index per pixel (None: monochrome or demosaiced data).
    color_desc : str
        Letter of each colour index ("RGBG"), "" without CFA.
    quantized : bool
        Values are whole ADC steps (raw files): quantization noise is 1/12 DN².
    temperature_c : float or None
        Sensor temperature where the camera reports it, °C.
    """

    name: str
    dn: np.ndarray
    exposure_s: float
    saturated: np.ndarray
    level_dn: np.ndarray
    colors: np.ndarray | None
    color_desc: str
    quantized: bool
    temperature_c: float | None = None


def read_plane(path: str | Path, exposure_s: float | None = None, temperature_c: float | None = None) -> Plane:
    """A raw file (DNG, CR2, …) or a linear ``.npy`` frame (as the runner stores Frames) as a Plane.

    ``exposure_s`` overrides the file's EXIF exposure and is required for ``.npy`` frames
    (values in [0, 1], counted in :data:`FRAME_FULL_SCALE_DN` steps).
    """
    path = Path(path)
    if path.suffix.lower() == ".npy":
        try:
            data = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise CalibrationError(f"{path}: cannot read the frame ({exc})") from None
        if exposure_s is None:
            raise CalibrationError(f"{path}: a .npy frame carries no exposure time; "
                                   "read it through its campaign journal (--journal), which records the exposures")
        data = np.asarray(data, dtype=np.float32)
        if data.ndim == 3:  # demosaiced (H, W, C): the channels' mean, a linear grey
            data = data.mean(axis=-1, dtype=np.float32)
        if data.ndim != 2:
            raise CalibrationError(f"{path}: expected an (H, W) or (H, W, C) frame, got shape {data.shape}")
        return _frame_plane(str(path), data, float(exposure_s), data >= 0.999, temperature_c)
    from processing.raw import RawFormatError, read_raw

    try:
        raw = read_raw(path)
    except (RawFormatError, FileNotFoundError) as exc:
        raise CalibrationError(str(exc)) from None
    t = exposure_s if exposure_s is not None else raw.exposure_s
    if t is None or not t > 0:
        raise CalibrationError(f"{path}: no exposure time in the file's EXIF; read it through its campaign journal "
                               "(--journal), which records the exposures")
    level = (raw.white_level - raw.black_levels[raw.colors]).astype(np.float32)
    return Plane(str(path), raw.mosaic * level, float(t), raw.saturated, level, raw.colors, raw.color_desc, True,
                 temperature_c)


def plane_from_capture(capture: Any, name: str = "capture") -> Plane:
    """A camera capture (``RawCapture`` with a file, or a linear ``Frame``) as a Plane."""
    if isinstance(capture, RawCapture):
        return read_plane(capture.path, capture.exposure_s, capture.meta.get("temperature_c"))
    meta = getattr(capture, "meta", {})
    if meta.get("linear") is False:
        raise CalibrationError(f"{name}: an 8-bit gamma-encoded frame is not linear; radiometric calibration needs "
                               "raw files or linear (16-bit) frames")
    data = np.asarray(capture.data, dtype=np.float32)
    data = data.mean(axis=-1, dtype=np.float32) if data.ndim == 3 else data
    sat = np.asarray(meta.get("saturated_mask", data >= 0.999), dtype=bool)
    return _frame_plane(name, data, float(capture.exposure_s), sat, meta.get("temperature_c"))


def _frame_plane(name: str, data: np.ndarray, exposure_s: float, saturated: np.ndarray, temperature_c) -> Plane:
    # demosaiced data: no CFA, and interpolation has averaged the noise (not whole ADC steps)
    level = np.full(data.shape, FRAME_FULL_SCALE_DN, dtype=np.float32)
    return Plane(name, data * level, exposure_s, saturated, level, None, "", False, temperature_c)


@dataclass(frozen=True)
class ExposureGroup:
    """The frames of one exposure, reduced per pixel.

    Attributes
    ----------
    exposure_s : float
    frames : int
    mean_dn : ndarray (H, W) float64
        Temporal mean, DN above black.
    var_dn2 : ndarray (H, W) float64 or None
        Temporal variance (ddof 1), DN²; None for a single frame.
    saturated : ndarray (H, W) bool
        Saturated in any frame.
    names : tuple of str
        The frames' files.
    levels : tuple of float
        Each frame's median signal as a fraction of full scale (for the checks).
    temperature_c : float or None
        Mean temperature of the frames, °C (None unless every frame reports one).
    """

    exposure_s: float
    frames: int
    mean_dn: np.ndarray
    var_dn2: np.ndarray | None
    saturated: np.ndarray
    names: tuple[str, ...]
    levels: tuple[float, ...]
    temperature_c: float | None


@dataclass(frozen=True)
class FrameSet:
    """Frames grouped by exposure (increasing), with what they share."""

    groups: tuple[ExposureGroup, ...]
    level_dn: np.ndarray
    colors: np.ndarray | None
    color_desc: str
    quantized: bool

    @property
    def shape(self) -> tuple[int, int]:
        return self.level_dn.shape

    @property
    def names(self) -> list[str]:
        return [n for g in self.groups for n in g.names]


def stack_frames(planes: Iterable[Plane], what: str = "frames") -> FrameSet:
    """Group planes by exposure and reduce each group per pixel (streaming: one pass,
    Welford's update, so memory is ~17 bytes per pixel per exposure, not per frame)."""
    acc: dict[float, dict[str, Any]] = {}
    first: Plane | None = None
    for p in planes:
        if first is None:
            first = p
        elif p.dn.shape != first.dn.shape:
            raise CalibrationError(f"{p.name}: frame of {p.dn.shape[1]}x{p.dn.shape[0]} px, but {first.name} is "
                                   f"{first.dn.shape[1]}x{first.dn.shape[0]}: {what} must come from one camera mode")
        key = float(f"{p.exposure_s:.6g}")  # EXIF round-off must not split an exposure
        a = acc.setdefault(key, {"n": 0, "mean": np.zeros(p.dn.shape), "m2": np.zeros(p.dn.shape),
                                 "sat": np.zeros(p.dn.shape, bool), "names": [], "levels": [], "temps": []})
        a["n"] += 1
        delta = p.dn - a["mean"]
        a["mean"] += delta / a["n"]
        a["m2"] += delta * (p.dn - a["mean"])
        a["sat"] |= p.saturated
        a["names"].append(p.name)
        sub = (slice(None, None, _CHECK_STEP),) * 2
        a["levels"].append(float(np.median(p.dn[sub] / p.level_dn[sub])))
        a["temps"].append(p.temperature_c)
    if first is None:
        raise CalibrationError(f"no {what} given")
    groups = []
    for t in sorted(acc):
        a = acc[t]
        temps = a["temps"]
        groups.append(ExposureGroup(t, a["n"], a["mean"], a["m2"] / (a["n"] - 1) if a["n"] > 1 else None, a["sat"],
                                    tuple(a["names"]), tuple(a["levels"]),
                                    None if any(v is None for v in temps) else float(np.mean(temps))))
    return FrameSet(tuple(groups), first.level_dn, first.colors, first.color_desc, first.quantized)


def capture_frames(camera, exposures_s: Sequence[float], frames: int, *, timeout_margin_s: float = 10.0) -> list[Plane]:
    """Capture ``frames`` frames at each exposure from an open camera (the live calibrations)."""
    planes = []
    for t in exposures_s:
        for k in range(int(frames)):
            shot = camera.capture(float(t), timeout_s=float(t) + timeout_margin_s)
            planes.append(plane_from_capture(shot, f"capture {t:g} s #{k}"))
    log.info("captured %d frames at %d exposures", len(planes), len(exposures_s))
    return planes


# -- calibration files with maps ------------------------------------------------------------------
def _npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def map_path(toml_path: str | Path, name: str) -> Path:
    """Where the map ``name`` of a calibration file lives: ``<stem>.<name>.npy`` beside it."""
    p = Path(toml_path)
    return p.with_name(f"{p.stem}.{name}.npy")


def write_with_maps(kind: str, body: Mapping[str, Any], maps: Mapping[str, np.ndarray],
                    out: str | Path | None = None) -> CalibrationFile:
    """Write a calibration file and its maps (module notes); ``out`` as for
    :func:`calibration.files.write_calibration`."""
    blobs = {name: _npy_bytes(a) for name, a in maps.items()}
    body = dict(body)
    body["maps"] = {name: {"sha256": hashlib.sha256(b).hexdigest(), "shape": list(maps[name].shape),
                           "dtype": str(maps[name].dtype)} for name, b in blobs.items()}
    when = datetime.now(timezone.utc).replace(microsecond=0)
    cal_id, _ = make_id(kind, body, when)
    out = Path("calibrations") if out is None else Path(out)
    path = out if out.suffix == ".toml" else out / f"{cal_id}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    for name, b in blobs.items():  # maps first: a TOML on disk implies its maps are complete
        write_bytes_atomically(map_path(path, name), b)
    return write_calibration(kind, body, path, when=when)


def load_maps(cal: CalibrationFile) -> dict[str, np.ndarray]:
    """The maps a calibration file lists, each checked against its recorded SHA-256."""
    out = {}
    for name, spec in dict(cal.body.get("maps", {})).items():
        if cal.path is None:  # maps live beside their calibration file: one made in memory has none
            raise ValueError(f"{cal.kind} calibration {cal.id}: lists the map {name!r} but was not read from a file")
        p = map_path(cal.path, name)
        try:
            blob = p.read_bytes()
        except OSError as exc:
            raise ConfigError(cal.path, f"{cal.kind}.maps.{name}",
                              f"map file {p} cannot be read ({exc.strerror})") from None
        if hashlib.sha256(blob).hexdigest() != spec.get("sha256"):
            raise ConfigError(cal.path, f"{cal.kind}.maps.{name}", f"{p} does not match the recorded SHA-256: the map "
                              "was replaced after the calibration was written; recalibrate")
        out[name] = np.load(io.BytesIO(blob), allow_pickle=False)
    return out
