"""The sensor's response against exposure — EMVA 1288's linear camera model, at zero light
(dark signal, hot pixels) and under light (linearity, photon transfer) — and a meter's dark
reading and linearity.

Units as in :mod:`calibration.radiometric`: camera signals in DN above the black level.

The dark signal (camera and meter) is :mod:`calibration.dark`.

Linearity (EMVA 1288 §6.6). The response y (ROI mean per colour, or a meter reading) against
the stimulus x (exposure time, or a known relative input) is fitted by y = a + b·x on the
points below ``fit_below`` × the largest response, minimizing the *relative* residuals; the
deviation d = (y − a − b·x)/(a + b·x) of every point is reported. The usable linear range is
the run of consecutive points with |d| <= ``tolerance`` that contains the fitted points; its
upper end is interpolated where |d| crosses the tolerance. The saturation onset is the first
exposure with a saturated pixel in the ROI (an over-range reading for a meter), or else the
first exposure past the linear range where the response grows by less than half as much as
the line.

Photon transfer (EMVA 1288 §6.3; Janesick, *Photon Transfer*, SPIE 2007). With two frames or
more per exposure, the temporal variance σ² (per pixel over frames, averaged over the ROI)
against the mean μ in DN follows σ² = σ0² + μ/K in the linear range below 70 % of its top,
K the conversion gain in e⁻/DN. K turns DN into electrons (read noise, dark current, full
well) and is what :class:`processing.captures.CaptureSettings` calls ``e_per_dn``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.config import Table

from .dark import OVERFLOW, QUANTIZATION_VAR_DN2, CameraDark
from .files import CalibrationError, CalibrationFile, read_calibration, write_calibration
from .radiometric import FrameSet

log = logging.getLogger(__name__)

#: Distinct exposures a linearity fit needs: two for the line, the rest to test it.
MIN_EXPOSURES = 4
#: Photon transfer is fitted below this fraction of the linear range's top, where the
#: variance is not yet compressed by the approaching saturation.
PTC_BELOW = 0.7


@dataclass(frozen=True)
class LinearityFit:
    """The response of one channel against its stimulus (module notes).

    Attributes
    ----------
    channel : str
        "R", "G", "B", "grey" (camera) or "meter".
    x, y : ndarray (n,)
        Stimulus (exposure s, or relative input) and mean response (DN above black, or the
        meter's unit), by increasing x.
    saturated : ndarray (n,) bool
        Points with a saturated pixel (or an over-range reading).
    offset, slope : float
        The line y = offset + slope · x.
    deviation : ndarray (n,)
        (y − line) / line.
    tolerance : float
    linear_min, linear_max : float
        The usable linear range of the response (y units).
    linear_max_x : float
        The stimulus at the range's top.
    saturation_x : float or None
        Saturation onset (stimulus); None if none was reached.
    """

    channel: str
    x: np.ndarray
    y: np.ndarray
    saturated: np.ndarray
    offset: float
    slope: float
    deviation: np.ndarray
    tolerance: float
    linear_min: float
    linear_max: float
    linear_max_x: float
    saturation_x: float | None

    def to_body(self) -> dict:
        body = {"channel": self.channel, "offset": self.offset, "slope": self.slope, "tolerance": self.tolerance,
                "linear_min": self.linear_min, "linear_max": self.linear_max, "linear_max_x": self.linear_max_x,
                "x": self.x.tolist(), "y": self.y.tolist(), "deviation": self.deviation.tolist(),
                "saturated": self.saturated.tolist()}
        if self.saturation_x is not None:
            body["saturation_x"] = self.saturation_x
        return body

    @classmethod
    def from_table(cls, t: Table) -> "LinearityFit":
        fit = cls(t.get("channel", str), np.array(t.get("x", list), float), np.array(t.get("y", list), float),
                  np.array(t.get("saturated", list), bool), t.get("offset", float), t.get("slope", float),
                  np.array(t.get("deviation", list), float), t.get("tolerance", float), t.get("linear_min", float),
                  t.get("linear_max", float), t.get("linear_max_x", float), t.get("saturation_x", float, None))
        t.finish()
        return fit


def fit_linearity(x, y, *, saturated=None, tolerance: float = 0.01, fit_below: float = 0.5, channel: str = "",
                  where: str = "linearity") -> LinearityFit:
    """Fit a response against its stimulus and find the linear range (module notes).

    Parameters
    ----------
    x, y : array (n,)
        Stimulus and mean response; non-finite y (over range) count as saturated points.
    saturated : array (n,) bool, optional
    tolerance : float
        Largest |relative deviation| from the line inside the linear range (0.01 = 1 %).
    fit_below : float
        The line is fitted on the points below this fraction of the largest response.

    Raises
    ------
    CalibrationError
        Fewer than :data:`MIN_EXPOSURES` distinct stimuli, fewer than two below
        ``fit_below``, or a response linear nowhere within the tolerance.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    sat = np.zeros(x.shape, bool) if saturated is None else np.asarray(saturated, dtype=bool).copy()
    order = np.argsort(x, kind="stable")
    x, y, sat = x[order], y[order], sat[order]
    over = ~np.isfinite(y) | (np.abs(y) >= OVERFLOW)
    sat |= over
    if len(np.unique(x[~over])) < MIN_EXPOSURES:
        raise CalibrationError(f"{where}: {len(np.unique(x[~over]))} distinct exposure(s)/stimuli with a reading "
                               f"({', '.join(f'{v:g}' for v in np.unique(x))}); a linearity fit needs at least "
                               f"{MIN_EXPOSURES} (two for the line, the rest to test it)")
    x_first_over = x[over].min() if over.any() else None
    x, y, sat = x[~over], y[~over], sat[~over]
    top = y.max()
    fit = (y <= fit_below * top) & (y > 0) & ~sat
    if fit.sum() < 3:  # a line through two points deviates from neither: it tests nothing
        raise CalibrationError(f"{where}: only {int(fit.sum())} point(s) below {100 * fit_below:g} % "
                               f"of the largest response {top:.4g}, expected at least 3; "
                               "add shorter exposures (or weaker stimuli) to fit the line on")
    # relative least squares: weights 1/y, so every point's *percentage* deviation counts alike
    wts = 1.0 / y[fit]
    design = np.stack([np.ones(int(fit.sum())), x[fit]], axis=1) * wts[:, None]
    (a, b), *_ = np.linalg.lstsq(design, y[fit] * wts, rcond=None)
    line = a + b * x
    dev = np.where(line > 0, (y - line) / np.where(line > 0, line, 1.0), -1.0)
    ok = np.abs(dev) <= tolerance
    inside = np.flatnonzero(fit & ok)
    hi = lo = int(inside.max()) if inside.size else 0  # consecutive points within tolerance around the top fitted one
    while inside.size and hi + 1 < len(x) and ok[hi + 1]:
        hi += 1
    while inside.size and lo > 0 and ok[lo - 1]:
        lo -= 1
    if inside.size == 0 or hi - lo < 2:  # a curve crosses its secant somewhere: one or two points are no range
        raise CalibrationError(f"{where}: the response stays within {100 * tolerance:g} % of a line over fewer than 3 "
                               "consecutive points "
                               f"(fitted points deviate by up to {100 * np.abs(dev[fit]).max():.2f} %): "
                               "not a linear detector (gamma-encoded 8-bit frames?) or an unstable source")
    if hi + 1 < len(x):  # interpolate where |deviation| crosses the tolerance
        target = math.copysign(tolerance, dev[hi + 1])
        f = float(np.clip((target - dev[hi]) / (dev[hi + 1] - dev[hi]), 0.0, 1.0))
        top_x, top_y = x[hi] + f * (x[hi + 1] - x[hi]), y[hi] + f * (y[hi + 1] - y[hi])
    else:
        top_x, top_y = x[hi], y[hi]
    onset = x[sat].min() if sat.any() else None
    if onset is None:  # no flag: the first step past the range that grows less than half as much as the line
        for k in range(hi + 1, len(x)):
            if y[k] - y[k - 1] < 0.5 * b * (x[k] - x[k - 1]):
                onset = float(x[k - 1])
                break
    if onset is None and x_first_over is not None:
        onset = float(x_first_over)
    return LinearityFit(channel, x, y, sat, float(a), float(b), dev, float(tolerance), float(y[lo]), float(top_y),
                        float(top_x), None if onset is None else float(onset))


@dataclass(frozen=True, eq=False)
class Linearity:
    """Linearity of a detector: one fit per channel, and the camera's photon transfer.

    Attributes
    ----------
    detector : {"camera", "meter"}
    unit : str
        "DN" (camera) or the meter's unit.
    fits : tuple of LinearityFit
    e_per_dn, e_per_dn_sem : float or None
        Conversion gain K from the photon transfer curve [e⁻/DN] and its standard error.
    ptc_read_noise_dn : float or None
        σ0 from the photon transfer intercept [DN RMS] (dark noise, a check on the dark calibration).
    roi : (row0, row1, col0, col1) or None
    """

    detector: str
    unit: str
    fits: tuple[LinearityFit, ...]
    e_per_dn: float | None = None
    e_per_dn_sem: float | None = None
    ptc_read_noise_dn: float | None = None
    roi: tuple[int, int, int, int] | None = None
    sources: tuple[str, ...] = ()
    id: str | None = None

    @property
    def linear_max(self) -> float:
        """Top of the linear range of the channel that leaves it first (y units)."""
        return min(f.linear_max for f in self.fits)

    @property
    def full_well_e(self) -> float | None:
        """The linear range's top in electrons (K × linear_max), where K is known."""
        return None if self.e_per_dn is None else self.e_per_dn * self.linear_max

    def to_body(self) -> dict:
        body: dict = {"detector": self.detector, "unit": self.unit, "sources": list(self.sources),
                      "fits": [f.to_body() for f in self.fits]}
        for key in ("e_per_dn", "e_per_dn_sem", "ptc_read_noise_dn"):
            if getattr(self, key) is not None:
                body[key] = getattr(self, key)
        if self.roi is not None:
            body["roi"] = list(self.roi)
        return body


def _roi(shape, fraction: float) -> tuple[int, int, int, int]:
    # the central square of processing.captures (side = fraction × the shorter image side)
    if not 0 < fraction <= 1:
        raise ValueError(f"roi fraction {fraction!r}: expected a value in (0, 1]")
    side = max(2, int(round(min(shape) * fraction)))
    r0, c0 = (shape[0] - side) // 2, (shape[1] - side) // 2
    return r0, r0 + side, c0, c0 + side


def camera_linearity(frames: FrameSet, *, roi_fraction: float = 0.25, tolerance: float = 0.01,
                     fit_below: float = 0.5) -> Linearity:
    """Linearity per colour and photon transfer from frames of a static, lit scene at several
    exposures (a uniform target is best; two frames or more per exposure for the PTC).

    The ROI is the central square of :mod:`processing.captures`, ``roi_fraction`` of the
    shorter image side.
    """
    r0, r1, c0, c1 = _roi(frames.shape, roi_fraction)
    box = (slice(r0, r1), slice(c0, c1))
    if frames.colors is None:
        channels = [("grey", np.ones((r1 - r0, c1 - c0), bool))]
    else:
        colors = frames.colors[box]
        letters = sorted(set(frames.color_desc), key="RGB".find)
        channels = [(ch, np.isin(colors, [i for i, c in enumerate(frames.color_desc) if c == ch])) for ch in letters]
    names = ", ".join(frames.names[:2]) + (" …" if len(frames.names) > 2 else "")
    t = np.array([g.exposure_s for g in frames.groups])
    fits = []
    for ch, mask in channels:
        y = np.array([g.mean_dn[box][mask].mean() for g in frames.groups])
        sat = np.array([g.saturated[box][mask].any() for g in frames.groups])
        fits.append(fit_linearity(t, y, saturated=sat, tolerance=tolerance, fit_below=fit_below, channel=ch,
                                  where=f"linearity {ch} ({names})"))
    k, k_sem, read = _photon_transfer(frames, min(f.linear_max for f in fits))
    lin = Linearity("camera", "DN", tuple(fits), k, k_sem, read, (r0, r1, c0, c1), tuple(frames.names))
    log.info("linearity: linear to %.5g DN (%s), K = %s e-/DN", lin.linear_max, ", ".join(
        f"{f.channel} {f.linear_max:.5g}" for f in fits), k)
    return lin


def _photon_transfer(frames: FrameSet, linear_max: float) -> tuple[float | None, float | None, float | None]:
    """(K [e⁻/DN], its standard error, σ0 [DN]) from every pixel of the frame (not the ROI:
    mean variance against mean signal holds over any region, lit evenly or not), each pixel
    used at the exposures where its own mean lies below PTC_BELOW × the linear range's top."""
    points = []
    for g in frames.groups:
        if g.var_dn2 is None:
            continue
        use = (g.mean_dn <= PTC_BELOW * linear_max) & (g.mean_dn > 0) & ~g.saturated
        if use.sum() > 100:
            points.append((float(g.mean_dn[use].mean()), float(g.var_dn2[use].mean()), int(use.sum()) * (g.frames - 1)))
    if len(points) < 4:  # a line and a scatter for its error
        log.info("linearity: %d photon-transfer point(s) (two frames or more per exposure in the linear range); "
                 "conversion gain not measured", len(points))
        return None, None, None
    mu, var, dof = (np.array(v, dtype=float) for v in zip(*points))
    # a variance estimate scatters by σ²·√(2/dof), σ² ≈ μ/K in the shot-noise regime: weights √dof/μ
    # (not the measured σ², whose low draws would be overweighted and bias K high)
    (slope, v0), cov = np.polyfit(mu, var, 1, w=np.sqrt(dof) / np.maximum(mu, 1.0), cov=True)
    if not slope > 0:
        log.warning("linearity: the temporal variance does not grow with the signal (slope %.3g): "
                    "no conversion gain", slope)
        return None, None, None
    if frames.quantized:
        v0 -= QUANTIZATION_VAR_DN2
    return float(1.0 / slope), float(np.sqrt(cov[0, 0]) / slope**2), float(np.sqrt(v0)) if v0 > 0 else None


def meter_linearity(stimulus, readings, *, tolerance: float = 0.01, unit: str = "A",
                    name: str = "readings") -> Linearity:
    """Linearity of a meter from readings at known relative stimuli (e.g. calibrated neutral
    densities or an inverse-square distance series): ``readings`` (n,) or (n, repeats);
    over-range readings (NaN or ±9.9E37) mark the saturation onset."""
    r = np.asarray(readings, dtype=float)
    r = r.reshape(len(np.ravel(stimulus)), -1)
    over = ~np.all(np.isfinite(r) & (np.abs(r) < OVERFLOW), axis=1)
    y = np.where(over, np.nan, np.where(over[:, None], 0.0, r).mean(axis=1))
    fit = fit_linearity(np.ravel(stimulus), y, tolerance=tolerance, channel="meter", where=f"linearity ({name})")
    return Linearity("meter", unit, (fit,), sources=(name,))


def save_linearity(lin: Linearity, out: str | Path | None = None) -> CalibrationFile:
    return write_calibration("linearity", lin.to_body(), out)


def load_linearity(path: str | Path) -> Linearity:
    cal = read_calibration(path, "linearity")
    t = Table(cal.body, path, "linearity")
    fits = tuple(LinearityFit.from_table(Table(f, path, f"linearity.fits[{k}]"))
                 for k, f in enumerate(t.get("fits", list)))
    roi = t.get("roi", list, None, check=lambda v: None if len(v) == 4 else "expected [row0, row1, col0, col1]")
    box = None if roi is None else (int(roi[0]), int(roi[1]), int(roi[2]), int(roi[3]))
    lin = Linearity(t.get("detector", str, choices=("camera", "meter")), t.get("unit", str), fits,
                    t.get("e_per_dn", float, None), t.get("e_per_dn_sem", float, None),
                    t.get("ptc_read_noise_dn", float, None), box,
                    tuple(t.get("sources", list)), cal.id)
    t.finish()
    return lin


def capture_settings(dark: CameraDark | None = None, linearity: Linearity | None = None, roi_fraction: float = 0.25):
    """:class:`processing.captures.CaptureSettings` from the calibrations: K from the photon
    transfer, the read noise from the dark (in e⁻: its DN × K); the simulated sensor's
    defaults where a calibration is missing."""
    from processing.captures import CaptureSettings

    default = CaptureSettings()
    k = linearity.e_per_dn if linearity is not None and linearity.e_per_dn is not None else default.e_per_dn
    read = dark.read_noise_dn if isinstance(dark, CameraDark) and dark.read_noise_dn is not None else None
    if read is None and linearity is not None:
        read = linearity.ptc_read_noise_dn
    return CaptureSettings(read_noise_e=default.read_noise_e if read is None else read * k, e_per_dn=k,
                           roi_fraction=roi_fraction)
