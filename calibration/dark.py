"""Dark signal of a camera (per pixel: offset + rate · t, read noise, hot pixels) and of a
meter (offset + drift · time, temperature coefficient) — EMVA 1288 Release 4.0, §4 and §8.

Per pixel the mean dark DN over the frames of each exposure is fitted by offset + rate · t
(least squares, frames as weights). The temporal dark noise is the per-pixel variance over the
frames of one exposure (fixed pattern does not enter), averaged over the pixels and fitted by
σ² = σ0² + s·t; σ0² less the quantization noise 1/12 DN² (raw files only) is the read noise.
Hot pixels: rate more than ``hot_sigma`` robust standard deviations (1.4826 · MAD) above the
median rate. Units as in :mod:`calibration.radiometric`: DN above the black level.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.config import ConfigError, Table

from .files import CalibrationError, CalibrationFile, read_calibration, write_calibration
from .radiometric import FrameSet, load_maps, write_with_maps

log = logging.getLogger(__name__)

#: A robust σ from the median absolute deviation of Gaussian scatter (1/Φ⁻¹(3/4)).
MAD_TO_SIGMA = 1.4826
#: Quantization noise of an ideal ADC, DN² (uniform over one step).
QUANTIZATION_VAR_DN2 = 1.0 / 12.0
#: A dark frame whose median reads above this fraction of full scale was not dark.
MAX_DARK_LEVEL = 0.02
#: Temperatures spread less than this say nothing about a temperature coefficient.
MIN_TEMPERATURE_SPREAD_K = 0.5
#: The Keithley 6485 reports an overflow as ±9.9E37; anything this large is over range.
OVERFLOW = 9e37


# -- dark -----------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CameraDark:
    """A camera's dark signal (module notes). Maps are (H, W), DN above the black level.

    Attributes
    ----------
    offset_dn, rate_dn_per_s : ndarray (H, W) float32
        Per-pixel dark offset at t = 0 [DN] and dark rate [DN/s].
    read_noise_dn : float or None
        Temporal dark noise at t = 0, quantization removed for raw files [DN RMS]; None
        when no exposure had two frames.
    hot : ndarray (H, W) bool
        Hot pixels.
    hot_threshold_dn_per_s : float
        The rate above which a pixel is hot.
    exposures_s, frames : tuple
        The exposures and frames per exposure measured.
    rate_temperature_coefficient_per_k : float or None
        Relative change of the median dark rate per kelvin (when temperatures were reported).
    level_dn : float
        Median full scale above black, DN.
    sources : tuple of str
    id : str or None
        The calibration file's id once saved or loaded.
    """

    offset_dn: np.ndarray
    rate_dn_per_s: np.ndarray
    read_noise_dn: float | None
    hot: np.ndarray
    hot_threshold_dn_per_s: float
    hot_sigma: float
    exposures_s: tuple[float, ...]
    frames: tuple[int, ...]
    rate_temperature_coefficient_per_k: float | None
    level_dn: float
    sources: tuple[str, ...] = ()
    id: str | None = None

    @property
    def median_rate_dn_per_s(self) -> float:
        return float(np.median(self.rate_dn_per_s[~self.hot]))

    @property
    def median_offset_dn(self) -> float:
        return float(np.median(self.offset_dn[~self.hot]))

    @property
    def hot_pixels(self) -> np.ndarray:
        """(n, 2) int: (row, col) of every hot pixel."""
        return np.argwhere(self.hot)

    def to_body(self) -> dict:
        rows, cols = self.hot_pixels.T
        body = {"detector": "camera", "shape": list(self.rate_dn_per_s.shape), "exposures_s": list(self.exposures_s),
                "frames": list(self.frames), "level_dn": self.level_dn,
                "median_offset_dn": self.median_offset_dn, "median_rate_dn_per_s": self.median_rate_dn_per_s,
                "hot_sigma": self.hot_sigma, "hot_threshold_dn_per_s": self.hot_threshold_dn_per_s,
                "hot_count": int(self.hot.sum()), "hot_rows": rows.tolist(), "hot_cols": cols.tolist(),
                "sources": list(self.sources)}
        if self.read_noise_dn is not None:
            body["read_noise_dn"] = self.read_noise_dn
        if self.rate_temperature_coefficient_per_k is not None:
            body["rate_temperature_coefficient_per_k"] = self.rate_temperature_coefficient_per_k
        return body


def _robust_sigma(values: np.ndarray) -> tuple[float, float]:
    med = float(np.median(values))
    return med, MAD_TO_SIGMA * float(np.median(np.abs(values - med)))


def camera_dark(frames: FrameSet, *, hot_sigma: float = 6.0, max_level: float = MAX_DARK_LEVEL) -> CameraDark:
    """Fit the dark signal of a camera from dark frames at several exposures (module notes).

    Parameters
    ----------
    frames : FrameSet
        Dark frames (:func:`stack_frames`), at two exposures or more; two frames or more at
        one exposure at least for the read noise.
    hot_sigma : float
        Hot-pixel threshold, robust σ above the median rate.
    max_level : float
        A frame whose median exceeds this fraction of full scale is refused (light on).

    Raises
    ------
    CalibrationError
        A frame that is not dark (naming it), or fewer than two exposures.
    """
    for g in frames.groups:
        for name, level in zip(g.names, g.levels):
            if level > max_level:
                raise CalibrationError(f"dark frame {name} ({g.exposure_s:g} s): median signal {100 * level:.1f} % of "
                                       f"full scale, expected below {100 * max_level:g} %: the light is on or the lens "
                                       "is uncovered; dark frames need the light off")
    t = np.array([g.exposure_s for g in frames.groups])
    n = np.array([g.frames for g in frames.groups], dtype=float)
    if len(t) < 2:
        raise CalibrationError(f"dark frames {', '.join(frames.names[:3])}: all at {t[0]:g} s; the dark rate needs "
                               "frames at two exposures or more (e.g. 0.01, 1, 4 s)")
    m = np.stack([g.mean_dn for g in frames.groups])
    # weighted least squares of m = offset + rate·t; the same design for every pixel
    w_sum, wt, wtt = n.sum(), (n * t).sum(), (n * t * t).sum()
    wm = np.tensordot(n, m, axes=1)
    wtm = np.tensordot(n * t, m, axes=1)
    rate = (w_sum * wtm - wt * wm) / (w_sum * wtt - wt * wt)
    offset = (wm - rate * wt) / w_sum
    med, sigma = _robust_sigma(rate)
    # rates are quantized at 1 DN over the exposure span: never a threshold finer than that
    sigma = max(sigma, 1.0 / (np.ptp(t) * np.sqrt(n.sum())))
    threshold = med + hot_sigma * sigma
    hot = rate > threshold
    read = _read_noise(frames, hot)
    coeff = _rate_temperature_coefficient(frames, hot)
    dark = CameraDark(offset.astype(np.float32), rate.astype(np.float32), read, hot, float(threshold), float(hot_sigma),
                      tuple(float(v) for v in t), tuple(int(v) for v in n), coeff,
                      float(np.median(frames.level_dn)), tuple(frames.names))
    log.info("dark: median rate %.4g DN/s, offset %.4g DN, read noise %s DN, %d hot pixels (> %.4g DN/s)",
             dark.median_rate_dn_per_s, dark.median_offset_dn, read, int(hot.sum()), threshold)
    return dark


def _read_noise(frames: FrameSet, hot: np.ndarray) -> float | None:
    pairs = [(g.exposure_s, g.frames - 1, float(g.var_dn2[~hot].mean()))
             for g in frames.groups if g.var_dn2 is not None]
    if not pairs:
        log.info("dark: no exposure with two frames or more: read noise not measured")
        return None
    t, dof, var = (np.array(v) for v in zip(*pairs))
    if len(t) >= 2 and np.ptp(t) > 0:  # σ² = σ0² + s·t: dark shot noise grows with t
        # a variance estimate scatters by σ²·√(2/dof): weights √dof/σ², so short exposures lead
        _, v0 = np.polyfit(t, var, 1, w=np.sqrt(dof) / np.maximum(var, QUANTIZATION_VAR_DN2))
        v0 = v0 if v0 > 0 else var.min()
    else:
        v0 = var.min()
    if frames.quantized:
        v0 = max(v0 - QUANTIZATION_VAR_DN2, 0.0)
    return float(np.sqrt(v0))


def _rate_temperature_coefficient(frames: FrameSet, hot: np.ndarray) -> float | None:
    temps = np.array([np.nan if g.temperature_c is None else g.temperature_c for g in frames.groups])
    if not np.all(np.isfinite(temps)) or np.ptp(temps) < MIN_TEMPERATURE_SPREAD_K or len(temps) < 4:
        return None
    t = np.array([g.exposure_s for g in frames.groups])
    s = np.array([g.mean_dn[~hot].mean() for g in frames.groups])
    design = np.stack([np.ones_like(t), t, t * (temps - temps.mean())], axis=1)
    scaled = design / np.linalg.norm(design, axis=0)
    if np.linalg.cond(scaled) > 1e6:  # temperatures that follow the exposures: no separate coefficient
        log.warning("dark: the temperatures change with the exposures; no temperature coefficient fitted")
        return None
    (_, b, c), *_ = np.linalg.lstsq(design, s, rcond=None)
    return float(c / b) if b > 0 else None


def save_camera_dark(dark: CameraDark, out: str | Path | None = None) -> CalibrationFile:
    """Write a ``dark`` calibration with its offset and rate maps beside it."""
    return write_with_maps("dark", dark.to_body(), {"rate_dn_per_s": dark.rate_dn_per_s, "offset_dn": dark.offset_dn,
                                                    "hot": dark.hot}, out)


@dataclass(frozen=True)
class MeterDark:
    """A meter's dark reading (module notes), in the meter's unit (A or W).

    ``dark`` is the mean reading and ``noise`` the scatter about the fitted model; ``drift_per_h``
    the change of the dark per hour and ``temperature_coefficient_per_k`` per kelvin (None
    unless times / temperatures varied), each with its standard error (``*_sem_*``);
    ``settings`` the mean and scatter per integration time.
    """

    unit: str
    dark: float
    dark_sem: float
    noise: float
    readings: int
    drift_per_h: float | None
    temperature_coefficient_per_k: float | None
    settings: tuple[dict, ...]
    drift_sem_per_h: float | None = None
    temperature_coefficient_sem_per_k: float | None = None
    sources: tuple[str, ...] = ()
    id: str | None = None

    def to_body(self) -> dict:
        body = {"detector": "meter", "unit": self.unit, "dark": self.dark, "dark_sem": self.dark_sem,
                "noise": self.noise, "readings": self.readings, "settings": list(self.settings),
                "sources": list(self.sources)}
        for key in ("drift_per_h", "drift_sem_per_h", "temperature_coefficient_per_k",
                    "temperature_coefficient_sem_per_k"):
            if getattr(self, key) is not None:
                body[key] = getattr(self, key)
        return body


def meter_dark(readings, *, integration_s=None, t_s=None, temperature_c=None, unit: str = "A",
               name: str = "readings", max_dark: float | None = None) -> MeterDark:
    """Fit a meter's dark readings (light off).

    Parameters
    ----------
    readings : array (n,)
        Dark readings in ``unit``.
    integration_s : array (n,), optional
        Integration time of each reading, s (summarized per setting).
    t_s : array (n,), optional
        Time of each reading, s: fits a drift.
    temperature_c : array (n,), optional
        Detector temperature, °C: fits a temperature coefficient.
    max_dark : float, optional
        Readings above this (in ``unit``) are refused: the light was on.
    """
    r = np.asarray(readings, dtype=float).ravel()
    if r.size < 3:
        raise CalibrationError(f"{name}: {r.size} dark reading(s); at least 3 are needed for a mean and a scatter")
    bad = ~np.isfinite(r) | (np.abs(r) >= OVERFLOW)
    if bad.any():
        raise CalibrationError(f"{name}: reading #{int(np.argmax(bad))} is {float(r[bad][0])!r}: over range or missing")
    if max_dark is not None and np.median(r) > max_dark:
        raise CalibrationError(f"{name}: median dark reading {np.median(r):.4g} {unit} exceeds {max_dark:g} {unit}: "
                               "the light is on; dark readings need the light off")
    columns, labels = [np.ones_like(r)], ["offset"]
    for key, values in (("t", t_s), ("T", temperature_c)):
        if values is None:
            continue
        v = np.asarray(values, dtype=float).ravel()
        if v.shape != r.shape:
            raise CalibrationError(f"{name}: {v.size} {'times' if key == 't' else 'temperatures'} "
                                   f"for {r.size} readings")
        if np.ptp(v) > 0:  # centred, so that the offset is the mean dark
            columns.append(v - v.mean())
            labels.append(key)
    if len(labels) == 3 and abs(np.corrcoef(columns[1], columns[2])[0, 1]) > 0.98:
        raise CalibrationError(f"{name}: the times and the temperatures change together (correlation "
                               f"{np.corrcoef(columns[1], columns[2])[0, 1]:+.3f}): "
                               "a drift and a temperature coefficient cannot be told apart; give only one of them")
    design = np.stack(columns, axis=1)
    coef, *_ = np.linalg.lstsq(design, r, rcond=None)
    resid = r - design @ coef
    noise = float(np.sqrt(resid @ resid / max(r.size - len(coef), 1)))
    sem = np.sqrt(np.diag(np.linalg.inv(design.T @ design))) * noise  # least-squares standard errors
    fitted, errors = dict(zip(labels, coef)), dict(zip(labels, sem))
    settings = []
    if integration_s is not None:
        it = np.broadcast_to(np.asarray(integration_s, dtype=float), r.shape)
        for v in np.unique(it):
            sel = r[it == v]
            settings.append({"integration_s": float(v), "readings": int(sel.size), "mean": float(sel.mean()),
                             "noise": float(sel.std(ddof=1)) if sel.size > 1 else 0.0})
    per_h = {k: (float(v * 3600.0) if k == "t" else float(v)) for k, v in fitted.items()}
    per_h_sem = {k: (float(v * 3600.0) if k == "t" else float(v)) for k, v in errors.items()}
    dark = MeterDark(unit, float(r.mean()), float(noise / np.sqrt(r.size)), noise, int(r.size), per_h.get("t"),
                     per_h.get("T"), tuple(settings), drift_sem_per_h=per_h_sem.get("t"),
                     temperature_coefficient_sem_per_k=per_h_sem.get("T"), sources=(name,))
    log.info("meter dark: %.4g %s ± %.2g (noise %.3g), drift %s ± %s /h", dark.dark, unit, dark.dark_sem, noise,
             dark.drift_per_h, dark.drift_sem_per_h)
    return dark


def save_meter_dark(dark: MeterDark, out: str | Path | None = None) -> CalibrationFile:
    return write_calibration("dark", dark.to_body(), out)


def load_dark(path: str | Path) -> CameraDark | MeterDark:
    """Read a ``dark`` calibration (camera, with its maps checked, or meter)."""
    try:
        return _load_dark(path)
    except KeyError as exc:  # a key or map this version writes is missing
        raise ConfigError(path, "dark", f"missing {exc}: not a dark calibration this gonio wrote") from None


def _load_dark(path: str | Path) -> CameraDark | MeterDark:
    cal = read_calibration(path, "dark")
    t = Table(cal.body, path, "dark")
    kind = t.get("detector", str, choices=("camera", "meter"))
    if kind == "meter":
        m = MeterDark(t.get("unit", str), t.get("dark", float), t.get("dark_sem", float), t.get("noise", float),
                      t.get("readings", int), t.get("drift_per_h", float, None),
                      t.get("temperature_coefficient_per_k", float, None),
                      tuple(dict(s) for s in t.get("settings", list)), t.get("drift_sem_per_h", float, None),
                      t.get("temperature_coefficient_sem_per_k", float, None), tuple(t.get("sources", list)), cal.id)
        t.finish()
        return m
    maps = load_maps(cal)
    for key in ("shape", "level_dn", "median_offset_dn", "median_rate_dn_per_s", "hot_count", "hot_rows", "hot_cols",
                "maps"):
        t.take_raw(key)
    d = CameraDark(maps["offset_dn"], maps["rate_dn_per_s"], t.get("read_noise_dn", float, None),
                   maps["hot"].astype(bool),
                   t.get("hot_threshold_dn_per_s", float), t.get("hot_sigma", float),
                   tuple(t.get("exposures_s", list)), tuple(t.get("frames", list)),
                   t.get("rate_temperature_coefficient_per_k", float, None), float(cal.body["level_dn"]),
                   tuple(t.get("sources", list)), cal.id)
    t.finish()
    return d


# -- linearity ------------------------------------------------------------------------------------
