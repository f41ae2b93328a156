"""Radiometric calibration (issue 7 §2): the shared parts — camera frames grouped by
exposure, calibration files that carry pixel maps — and the lamp-drift model of a campaign.

Where each calibration lives (each is a calibration file with an id, :mod:`calibration.files`,
of kind ``dark``, ``linearity``, ``flat``, ``white`` or ``drift``):

- dark signal, hot pixels, linearity and photon transfer (the sensor's response against
  exposure): :mod:`calibration.linearity`;
- the references one divides by — the camera's flat field (per pixel) and the white
  standard's reflectance (per geometry) — and applying dark and flat to a frame:
  :mod:`calibration.flatfield`;
- the lamp's drift (the white references against time): here.

Units. Camera frames are handled in **DN above the file's black level**: d = x · (white −
black[c]), x the normalized mosaic of :func:`processing.raw.read_raw`, so one DN is one ADC
step and the numbers compare with the sensor's data sheet. ``level_dn`` (white − black of
each pixel's colour) turns DN back into normalized units.

Maps (dark rate, flat gain, …) go beside the calibration file as ``<stem>.<map>.npy``,
written atomically *before* the TOML (the TOML is the commit point); the body records each
map's SHA-256, so the file's id names the maps too, and :func:`load_maps` refuses a map that
was replaced.

Lamp drift. The periodic white references W(t) of a campaign follow the lamp. A line
W = a + b·(t − t0) (weighted least squares), or a cubic smoothing spline whose smoothing is
chosen by generalized cross-validation (Craven & Wahba 1979), is fitted to them; the report
gives the drift in %/h, the peak-to-peak change over the run and the residual about the
model. The model has ``at(t_s) -> (value, sem)`` like
:class:`processing.photocell.ReferenceSeries`, so processing uses it in place of the linear
interpolation between whites (``photocell_brdf(..., whites=model)``): the model averages
the noise of all the whites instead of following each one. It models the raw white reading
(dark included), as ``photocell_brdf`` expects. Outside the whites' span the line
extrapolates; the spline is held at its end values (a cubic runs away when extrapolated).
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

from drivers.config import ConfigError, Table
from drivers.roles import RawCapture
from processing.files import write_bytes_atomically

from .files import CalibrationError, CalibrationFile, make_id, read_calibration, write_calibration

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
            raise CalibrationError(f"{path}: a .npy frame carries no exposure time; read it through its campaign journal "
                                   "(--journal), which records the exposures")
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
    return Plane(str(path), raw.mosaic * level, float(t), raw.saturated, level, raw.colors, raw.color_desc, True, temperature_c)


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


def parse_exposures(text: str, what: str = "--exposures") -> tuple[float, ...]:
    """'0.01,0.1,1' -> (0.01, 0.1, 1.0); every value finite and > 0 s."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{what} {text!r}: expected seconds separated by commas, e.g. 0.01,0.1,1") from None
    if not values or not all(np.isfinite(v) and v > 0 for v in values):
        raise ValueError(f"{what} {text!r}: every exposure must be finite and > 0 s")
    return values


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
        p = map_path(cal.path, name)
        try:
            blob = p.read_bytes()
        except OSError as exc:
            raise ConfigError(cal.path, f"{cal.kind}.maps.{name}", f"map file {p} cannot be read ({exc.strerror})") from None
        if hashlib.sha256(blob).hexdigest() != spec.get("sha256"):
            raise ConfigError(cal.path, f"{cal.kind}.maps.{name}", f"{p} does not match the recorded SHA-256: the map "
                              "was replaced after the calibration was written; recalibrate")
        out[name] = np.load(io.BytesIO(blob), allow_pickle=False)
    return out



# -- lamp drift -----------------------------------------------------------------------------------
DRIFT_MODELS = ("linear", "spline")
#: Smoothing parameters tried by the GCV search, for times scaled to [0, 1].
_SPLINE_LAMBDAS = np.logspace(-9, 3, 49)
#: Points on which the model is evaluated for its peak-to-peak and its mean uncertainty.
_DENSE = 512


@dataclass(frozen=True, eq=False)
class DriftModel:
    """The white reference against time (module notes).

    Attributes
    ----------
    model : {"linear", "spline"}
    t_s, values, sem : ndarray (n,)
        The white references fitted: time [s], mean reading, standard error (the reading's unit).
    t0_s, span_s : float
        Start and length of the whites' span, s.
    params : dict
        linear: ``a`` (value at t0), ``b`` (per s), ``cov`` (2×2, of a and b);
        spline: ``knots`` and ``coefficients`` of the cubic B-spline in τ = (t − t0)/span,
        ``sem`` (the model's typical standard error).
    chi2_red : float
        Weighted residual sum of squares per degree of freedom (≈ 1 when the model follows
        the lamp within the whites' noise; 0 when the whites have no stated error).
    unit, sources : str, tuple of str
    """

    model: str
    t_s: np.ndarray
    values: np.ndarray
    sem: np.ndarray
    t0_s: float
    span_s: float
    params: dict
    chi2_red: float
    unit: str = ""
    sources: tuple[str, ...] = ()
    id: str | None = None

    def value(self, t_s) -> np.ndarray:
        """The modelled white reading at ``t_s`` [s]."""
        t = np.asarray(t_s, dtype=float)
        if self.model == "linear":
            return self.params["a"] + self.params["b"] * (t - self.t0_s)
        return self._spline()(np.clip((t - self.t0_s) / self.span_s, 0.0, 1.0))

    def at(self, t_s) -> tuple[np.ndarray, np.ndarray]:
        """(value, standard error) at ``t_s`` — the interface of ``ReferenceSeries.at``."""
        t = np.asarray(t_s, dtype=float)
        if self.model == "linear":
            d = t - self.t0_s
            c = np.asarray(self.params["cov"], dtype=float)
            var = c[0, 0] + 2 * c[0, 1] * d + c[1, 1] * d * d
            return self.value(t), np.sqrt(np.maximum(var, 0.0))
        return self.value(t), np.full(t.shape, float(self.params["sem"]))

    def _spline(self):
        from scipy.interpolate import BSpline

        return BSpline(np.asarray(self.params["knots"]), np.asarray(self.params["coefficients"]), 3, extrapolate=False)

    @property
    def mean(self) -> float:
        return float(np.mean(self.value(np.linspace(self.t0_s, self.t0_s + self.span_s, _DENSE))))

    @property
    def drift_percent_per_h(self) -> float:
        """Net change from the first to the last white, % of the mean per hour."""
        ends = self.value(np.array([self.t0_s, self.t0_s + self.span_s]))
        return float((ends[1] - ends[0]) / self.span_s * 3600.0 / self.mean * 100.0)

    @property
    def peak_to_peak_percent(self) -> float:
        v = self.value(np.linspace(self.t0_s, self.t0_s + self.span_s, _DENSE))
        return float(np.ptp(v) / self.mean * 100.0)

    @property
    def residual_rms_percent(self) -> float:
        r = self.values - self.value(self.t_s)
        return float(np.sqrt(np.mean(r * r)) / self.mean * 100.0)

    def to_body(self) -> dict:
        params = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in self.params.items()}
        return {"model": self.model, "unit": self.unit, "t0_s": self.t0_s, "span_s": self.span_s, "params": params,
                "chi2_red": self.chi2_red, "drift_percent_per_h": self.drift_percent_per_h,
                "peak_to_peak_percent": self.peak_to_peak_percent, "residual_rms_percent": self.residual_rms_percent,
                "t_s": self.t_s.tolist(), "values": self.values.tolist(), "sem": self.sem.tolist(),
                "sources": list(self.sources)}


def fit_drift(t_s, readings, *, model: str = "linear", names: Sequence[str] | None = None, unit: str = "",
              where: str = "white references") -> DriftModel:
    """Fit the lamp drift to white references (module notes).

    Parameters
    ----------
    t_s : array (n,)
        Time of each white reference [s].
    readings : array (n,) or (n, repeats)
        Its readings (raw: dark included); repeats give the standard errors.
    model : {"linear", "spline"}
    names : sequence of str, optional
        A label per reference for the messages (e.g. "white #3 (captures/…)").

    Raises
    ------
    CalibrationError
        Too few references, a saturated / over-range / missing one (naming it), a reading
        at or below zero, or all at one time.
    """
    if model not in DRIFT_MODELS:
        raise ValueError(f"drift model {model!r}: expected one of {', '.join(DRIFT_MODELS)}")
    t = np.asarray(t_s, dtype=float).ravel()
    r = np.asarray(readings, dtype=float).reshape(len(t), -1)
    names = list(names) if names is not None else [f"white #{k}" for k in range(len(t))]
    need = 2 if model == "linear" else 5
    if len(t) < need:
        raise CalibrationError(f"{where}: {len(t)} white reference(s); a {model} drift model needs at least {need}")
    bad = ~np.all(np.isfinite(r) & (np.abs(r) < 9e37), axis=1)  # ±9.9E37: a Keithley overflow
    if bad.any():
        k = int(np.argmax(bad))
        raise CalibrationError(f"{where}: {names[k]} at t = {t[k]:.1f} s has no usable reading ({r[k].tolist()}): the white "
                               "reference is saturated or over range; use a shorter exposure or a higher range")
    y = r.mean(axis=1)
    if np.any(y <= 0):
        k = int(np.argmax(y <= 0))
        raise CalibrationError(f"{where}: {names[k]} at t = {t[k]:.1f} s reads {y[k]:.4g} {unit}: expected a positive signal "
                               "(light on, reference in place?)")
    span = float(np.ptp(t))
    if not span > 0:
        raise CalibrationError(f"{where}: every white reference was taken at t = {t[0]:g} s; a drift needs them spread in time")
    sem = r.std(axis=1, ddof=1) / np.sqrt(r.shape[1]) if r.shape[1] > 1 else np.zeros(len(t))
    order = np.argsort(t)
    t, y, sem, names = t[order], y[order], sem[order], [names[k] for k in order]
    # weights from the stated errors where every white has one; else equal weights
    w = 1.0 / sem**2 if np.all(sem > 0) else np.ones(len(t))
    t0 = float(t[0])
    params, chi2 = (_fit_line if model == "linear" else _fit_spline)((t - t0) / span, y, w, sem, span)
    drift = DriftModel(model, t, y, sem, t0, span, params, chi2, unit, tuple(names))
    log.info("lamp drift (%s): %+.3f %%/h, peak-to-peak %.3f %% over %.2f h, residual %.3f %% rms (chi2/dof %.2f)",
             model, drift.drift_percent_per_h, drift.peak_to_peak_percent, span / 3600, drift.residual_rms_percent, chi2)
    if model == "linear" and chi2 > 4 and np.all(sem > 0):
        log.warning("lamp drift: the whites scatter about the line %.1f times more than their noise: the drift is not "
                    "linear (warm-up?); the spline model follows it", np.sqrt(chi2))
    return drift


def _fit_line(tau, y, w, sem, span):
    design = np.stack([np.ones_like(tau), tau * span], axis=1)  # a, b per second
    normal = design.T @ (design * w[:, None])
    cov = np.linalg.inv(normal)
    coef = cov @ (design.T @ (w * y))
    resid = y - design @ coef
    dof = len(y) - 2
    chi2 = float(resid @ (w * resid) / dof) if dof > 0 else 0.0
    if np.all(sem > 0):
        cov = cov * max(1.0, chi2)  # whites that scatter more than stated: trust the scatter
    else:
        cov = cov * (chi2 if dof > 0 else 0.0)  # unit weights: the residual variance is σ²
        chi2 = 0.0
    return {"a": float(coef[0]), "b": float(coef[1]), "cov": cov}, chi2


def _fit_spline(tau, y, w, sem, span):
    from scipy.interpolate import make_smoothing_spline

    n = len(y)
    wn = w / w.mean()
    eye = np.eye(n)
    best = None
    for lam in _SPLINE_LAMBDAS:  # GCV: n·RSS_w / (n − tr H)², H the smoother's hat matrix
        hat = make_smoothing_spline(tau, eye, w=wn, lam=lam)  # one column per unit vector
        h = hat(tau)
        free = n - np.trace(h)
        if free < 0.5:  # (nearly) interpolating: no residual left to judge the fit by
            continue
        resid = y - h @ y
        gcv = n * (resid @ (wn * resid)) / free**2
        if best is None or gcv < best[0]:
            best = (gcv, lam, hat, h)
    _, lam, hat, h = best
    edf = float(np.trace(h))
    resid = y - h @ y
    dof = max(n - edf, 1.0)
    chi2 = float(resid @ (w * resid) / dof) if np.all(sem > 0) else 0.0
    var_y = sem**2 * max(1.0, chi2) if np.all(sem > 0) else np.full(n, resid @ resid / dof)
    dense = hat(np.linspace(0.0, 1.0, _DENSE))  # (m, n): the model at τ is dense[τ] @ y
    model_sem = float(np.sqrt(np.mean(dense**2 @ var_y)))
    coefficients = hat.c @ y
    log.debug("drift spline: lambda %.3g, %.2f effective parameters", lam, edf)
    return {"knots": hat.t, "coefficients": coefficients, "sem": model_sem, "lam": float(lam), "edf": edf}, chi2


def save_drift(drift: DriftModel, out: str | Path | None = None) -> CalibrationFile:
    return write_calibration("drift", drift.to_body(), out)


def load_drift(path: str | Path) -> DriftModel:
    """Read a ``drift`` calibration back into a :class:`DriftModel`."""
    cal = read_calibration(path, "drift")
    t = Table(cal.body, path, "drift")
    model = t.get("model", str, choices=DRIFT_MODELS)
    p = t.table("params")
    if model == "linear":
        params = {"a": p.get("a", float), "b": p.get("b", float), "cov": np.array(p.get("cov", list), dtype=float)}
    else:
        params = {"knots": np.array(p.get("knots", list), dtype=float), "sem": p.get("sem", float),
                  "coefficients": np.array(p.get("coefficients", list), dtype=float), "lam": p.get("lam", float),
                  "edf": p.get("edf", float)}
    p.finish()
    for key in ("drift_percent_per_h", "peak_to_peak_percent", "residual_rms_percent"):
        t.take_raw(key)  # derived: recomputed from the model
    d = DriftModel(model, np.array(t.get("t_s", list), dtype=float), np.array(t.get("values", list), dtype=float),
                   np.array(t.get("sem", list), dtype=float), t.get("t0_s", float), t.get("span_s", float), params,
                   t.get("chi2_red", float), t.get("unit", str), tuple(t.get("sources", list)), cal.id)
    t.finish()
    return d
