"""The references one divides by: the camera's flat field (per pixel) and the white
standard's reflectance (per geometry); and applying dark and flat to a camera frame.

Flat field (EMVA 1288 Release 4.0 §8.4, photo-response non-uniformity; the "dark and flat"
reduction of astronomical imaging). Frames of a uniformly lit Lambertian target, less their
dark signal (a ``dark`` calibration: offset + rate · t per pixel; without one only the black
level is removed), are averaged and normalized to mean 1 over each CFA position (each
colour, the two greens apart) — the per-pixel gain map g, which holds the lens's vignetting
and the pixels' own response non-uniformity (PRNU). A smooth vignetting model v (a 2-D
Legendre polynomial of total degree ``degree`` per CFA position, least squares, also mean 1)
separates the two: PRNU = std(g / v). Processing applies the flat as a division, x / g (or
x / v with ``smooth=True``, when the flat's shot noise matters more than the PRNU); pixels
whose gain is below :data:`MIN_GAIN` (outside the image circle, dead) and hot pixels are
flagged, not divided.

White reference. The white standard (Spectralon) enters processing through its reflectance
factor R(θi, θo) at the geometry it is measured in: f_w = R/π. A constant R = ρ_w is the
Lambertian idealization; a table of BRF against (θi, θo) (the standard's certificate, in the
plane of incidence) is interpolated linearly over its triangulated (θi, θo) points, mirrored
across θi = θo first (Helmholtz reciprocity: R(θi, θo) = R(θo, θi)); evaluating outside the
table is an error, not an extrapolation. :func:`processing.photocell.photocell_brdf` takes
it as ``white_brf``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivers.config import ConfigError, Table, load_toml

from .files import CalibrationError, CalibrationFile, read_calibration, read_csv_columns, write_calibration
from .radiometric import FrameSet, load_maps, write_with_maps
from .white_level import WhiteLevel

log = logging.getLogger(__name__)

#: Gains below this are no image (outside the image circle, a dead pixel): flagged, not divided.
MIN_GAIN = 0.05
#: A flat whose median is below this fraction of full scale is blank (cap on, light off).
MIN_FLAT_LEVEL = 0.05
#: A flat with more than this fraction of saturated pixels is over-exposed.
MAX_SATURATED = 1e-3
#: Pixels per CFA position used for the smooth fit (a subsample: the model has ~50 terms).
_FIT_PIXELS = 40_000


@dataclass(frozen=True, eq=False)
class FlatField:
    """A camera's flat field (module notes).

    Attributes
    ----------
    gain, vignetting : ndarray (H, W) float32
        Per-pixel gain and the smooth vignetting model, each mean 1 per CFA position.
    bad : ndarray (H, W) bool
        Pixels not to divide: gain < MIN_GAIN, or hot in the dark calibration used.
    degree : int
        Total degree of the vignetting polynomial.
    prnu_percent : float
        Pixel response non-uniformity, std(g / v) [%] (includes the flat's own shot noise).
    corner_falloff_percent : float
        1 − (vignetting in the corners / at the centre) [%].
    level : float
        Median flat signal, fraction of full scale.
    """

    gain: np.ndarray
    vignetting: np.ndarray
    bad: np.ndarray
    degree: int
    prnu_percent: float
    corner_falloff_percent: float
    level: float
    exposures_s: tuple[float, ...]
    frames: tuple[int, ...]
    dark_id: str | None = None
    sources: tuple[str, ...] = ()
    id: str | None = None

    def to_body(self) -> dict:
        body = {"shape": list(self.gain.shape), "degree": self.degree, "prnu_percent": self.prnu_percent,
                "corner_falloff_percent": self.corner_falloff_percent, "level": self.level,
                "exposures_s": list(self.exposures_s), "frames": list(self.frames), "bad_count": int(self.bad.sum()),
                "sources": list(self.sources)}
        if self.dark_id:
            body["dark_id"] = self.dark_id
        return body


def _positions(shape, mono: bool):
    """Slices of each CFA position (one slice pair for a mono or demosaiced plane)."""
    if mono:
        return [(slice(None), slice(None))]
    return [(slice(dy, None, 2), slice(dx, None, 2)) for dy in (0, 1) for dx in (0, 1)]


def _smooth(plane: np.ndarray, use: np.ndarray, degree: int) -> np.ndarray:
    """Least-squares 2-D Legendre polynomial of total degree ``degree`` over ``plane``,
    evaluated everywhere; separable evaluation (rows × cols), so no (pixels × terms) array."""
    from numpy.polynomial import legendre

    h, w = plane.shape
    u = np.linspace(-1.0, 1.0, w)
    v = np.linspace(-1.0, 1.0, h)
    vu, vv = legendre.legvander(u, degree), legendre.legvander(v, degree)  # (w, D+1), (h, D+1)
    terms = [(j, i) for j in range(degree + 1) for i in range(degree + 1 - j)]
    step = max(1, int(math.ceil(math.sqrt(plane.size / _FIT_PIXELS))))
    rows, cols = np.arange(0, h, step), np.arange(0, w, step)
    sub_use = use[np.ix_(rows, cols)]
    if sub_use.sum() < 3 * len(terms):  # well over one pixel per coefficient, or the fit is noise
        raise CalibrationError(f"flat field: {int(sub_use.sum())} usable pixels per CFA position "
                               f"cannot fix a degree-{degree} vignetting model ({len(terms)} terms); lower the degree")
    design = np.stack([np.outer(vv[rows, j], vu[cols, i])[sub_use] for j, i in terms], axis=1)
    # normal equations: Legendre products are near-orthogonal on [-1, 1]² (well conditioned),
    # and this is ~100× faster than an SVD least squares of the (pixels × terms) design
    coef = np.linalg.solve(design.T @ design, design.T @ plane[np.ix_(rows, cols)][sub_use])
    c = np.zeros((degree + 1, degree + 1))
    for (j, i), value in zip(terms, coef):
        c[j, i] = value
    return vv @ c @ vu.T


def flat_field(frames: FrameSet, *, dark=None, degree: int = 8, min_level: float = MIN_FLAT_LEVEL,
               max_saturated: float = MAX_SATURATED) -> FlatField:
    """The flat field from frames of a uniformly lit target (module notes).

    Parameters
    ----------
    frames : FrameSet
        Flat frames (any exposures; each exposure is normalized on its own, then averaged).
    dark : calibration.dark.CameraDark, optional
        Subtracted per pixel (offset + rate · t); its hot pixels are flagged.
    degree : int
        Total degree of the smooth vignetting model (>= 0).

    Raises
    ------
    CalibrationError
        A blank, saturated or constant flat (naming the files), or a dark of another size.
    """
    if isinstance(degree, bool) or not isinstance(degree, int) or degree < 0:
        raise ValueError(f"flat field: degree must be an integer >= 0, got {degree!r}")
    if dark is not None and dark.rate_dn_per_s.shape != frames.shape:
        raise CalibrationError(f"flat field: the dark calibration {dark.id or ''} is {dark.rate_dn_per_s.shape}, "
                               f"the flats {frames.shape}: not the same camera mode")
    hot = dark.hot if dark is not None else np.zeros(frames.shape, bool)
    total, weight, levels = np.zeros(frames.shape), 0, []
    mono = frames.colors is None
    for g in frames.groups:
        files = ", ".join(g.names[:2]) + (" …" if len(g.names) > 2 else "")
        low = [(n, v) for n, v in zip(g.names, g.levels) if v < min_level]
        if low:
            raise CalibrationError(f"flat frame {low[0][0]} ({g.exposure_s:g} s): "
                                   f"median signal {100 * low[0][1]:.2f} % of full scale, "
                                   f"expected at least {100 * min_level:g} %: a blank frame (lens cap on, light off?)")
        sat = float(g.saturated.mean())
        if sat > max_saturated:
            raise CalibrationError(f"flat frames {files} ({g.exposure_s:g} s): "
                                   f"{100 * sat:.2f} % of the pixels saturated, "
                                   f"expected at most {100 * max_saturated:g} %: use a shorter exposure")
        m = g.mean_dn - (dark.offset_dn + dark.rate_dn_per_s * g.exposure_s if dark is not None else 0.0)
        if np.ptp(m[~hot]) == 0:
            raise CalibrationError(f"flat frames {files} ({g.exposure_s:g} s): "
                                   f"every pixel reads {float(m.flat[0]):g} DN: a constant image holds no flat field "
                                   "(synthetic, clipped or a stuck sensor)")
        for rows, cols in _positions(m.shape, mono):
            sub, keep = m[rows, cols], ~hot[rows, cols]
            m[rows, cols] = sub / sub[keep].mean()
        total += g.frames * m
        weight += g.frames
        levels += list(g.levels)
    gain = total / weight
    bad = hot | (gain < MIN_GAIN)
    vig = np.empty_like(gain)
    for rows, cols in _positions(gain.shape, mono):
        sub, use = gain[rows, cols], ~bad[rows, cols]
        model = _smooth(sub, use, degree)
        vig[rows, cols] = model / model[use].mean()
    good = ~bad
    ratio = gain[good] / np.where(vig[good] > MIN_GAIN, vig[good], 1.0)
    h, w = gain.shape
    b = max(2, min(h, w) // 20)  # 5 % boxes in the corners and at the centre
    corners = np.concatenate([vig[:b, :b].ravel(), vig[:b, -b:].ravel(), vig[-b:, :b].ravel(), vig[-b:, -b:].ravel()])
    centre = vig[h // 2 - b // 2:h // 2 + b // 2 + 1, w // 2 - b // 2:w // 2 + b // 2 + 1]
    flat = FlatField(gain.astype(np.float32), vig.astype(np.float32), bad, degree, float(100 * ratio.std()),
                     float(100 * (1 - corners.mean() / centre.mean())), float(np.median(levels)),
                     tuple(g.exposure_s for g in frames.groups), tuple(g.frames for g in frames.groups),
                     dark.id if dark is not None else None, tuple(frames.names))
    log.info("flat field: corner falloff %.2f %%, PRNU %.3f %%, %d bad pixels", flat.corner_falloff_percent,
             flat.prnu_percent, int(bad.sum()))
    return flat


def save_flat(flat: FlatField, out: str | Path | None = None) -> CalibrationFile:
    """Write a ``flat`` calibration with its gain, vignetting and bad-pixel maps beside it."""
    return write_with_maps("flat", flat.to_body(), {"gain": flat.gain, "vignetting": flat.vignetting, "bad": flat.bad},
                           out)


def load_flat(path: str | Path) -> FlatField:
    cal = read_calibration(path, "flat")
    t = Table(cal.body, path, "flat")
    maps = load_maps(cal)
    for key in ("shape", "bad_count", "maps"):
        t.take_raw(key)
    f = FlatField(maps["gain"], maps["vignetting"], maps["bad"].astype(bool), t.get("degree", int),
                  t.get("prnu_percent", float), t.get("corner_falloff_percent", float), t.get("level", float),
                  tuple(t.get("exposures_s", list)), tuple(t.get("frames", list)), t.get("dark_id", str, None),
                  tuple(t.get("sources", list)), cal.id)
    t.finish()
    return f


def correct_mosaic(mosaic, exposure_s: float, level_dn, *, dark=None, flat: FlatField | None = None,
                   smooth: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Apply dark and flat calibrations to a normalized mosaic (``RawImage.mosaic``).

    x' = (x − (offset + rate · t) / level) / g, g the flat's gain (its vignetting model with
    ``smooth``).

    Parameters
    ----------
    mosaic : array (H, W)
        Normalized linear values (0 = black, 1 = white level).
    exposure_s : float
        Its exposure, s.
    level_dn : float or array (H, W)
        White − black level of each pixel, DN (``RawImage.white_level − black_levels[colors]``).

    Returns
    -------
    corrected : ndarray (H, W) float64
        Flagged pixels hold 0 (finite, so that :func:`processing.hdr.merge_hdr` accepts them).
    flagged : ndarray (H, W) bool
        Hot pixels and pixels the flat cannot correct: pass them to ``merge_hdr(saturated=…)``
        or leave them out of ROI means.
    """
    x = np.asarray(mosaic, dtype=float)
    flagged = np.zeros(x.shape, bool)
    given = ([("dark", dark.id, dark.rate_dn_per_s.shape)] if dark is not None else []) + \
        ([("flat", flat.id, flat.gain.shape)] if flat is not None else [])
    for name, cal_id, shape in given:
        if shape != x.shape:
            raise ValueError(f"{name} calibration {cal_id or ''} is for {shape[1]}x{shape[0]} px frames, the frame is "
                             f"{x.shape[1]}x{x.shape[0]}")
    if dark is not None:
        x = x - (dark.offset_dn + dark.rate_dn_per_s * float(exposure_s)) / np.asarray(level_dn, dtype=float)
        flagged |= dark.hot
    if flat is not None:
        g = flat.vignetting if smooth else flat.gain
        bad = flat.bad | ~(g >= MIN_GAIN)
        x = x / np.where(bad, 1.0, g)
        flagged |= bad
    return np.where(flagged, 0.0, x), flagged


# -- white reference ------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class WhiteReference:
    """The white standard's reflectance factor (module notes): a constant, or a BRF table.

    Parameters
    ----------
    name : str
        What the standard is (e.g. "Spectralon SRS-99 #1234").
    reflectance : float, optional
        Constant reflectance factor ρ_w in (0, 1] (the certificate's 8°/hemispherical value).
    theta_i_deg, theta_o_deg, brf : array (n,), optional
        A BRF table instead: incidence and viewing zeniths [deg, in [0, 90)] and the
        reflectance factor there (> 0; Spectralon exceeds 1 towards grazing).
    source : str
        The file the table came from.
    level : calibration.white_level.WhiteLevel, optional
        The standard's reading measured on the rig beforehand (``white_mode =
        "calibration"``), stored as ``[white.measured]``.
    """

    name: str = ""
    reflectance: float | None = None
    theta_i_deg: np.ndarray | None = None
    theta_o_deg: np.ndarray | None = None
    brf: np.ndarray | None = None
    source: str = ""
    id: str | None = None
    level: WhiteLevel | None = None
    _interp: Any = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        where = self.source or f"white reference {self.name!r}"
        table = (self.theta_i_deg, self.theta_o_deg, self.brf)
        has_table = all(v is not None for v in table)
        if (self.reflectance is None) != has_table or (not has_table and any(v is not None for v in table)):
            raise CalibrationError(f"{where}: give either a constant reflectance "
                                   "or a table (theta_i_deg, theta_o_deg, brf)")
        if self.reflectance is not None:
            if not (math.isfinite(self.reflectance) and 0 < self.reflectance <= 1):
                raise CalibrationError(f"{where}: reflectance {self.reflectance!r}: expected a number in (0, 1]")
            return
        ti, to, r = (np.asarray(v, dtype=float).ravel() for v in table)
        if not (ti.size == to.size == r.size) or ti.size == 0:
            raise CalibrationError(f"{where}: theta_i_deg, theta_o_deg and brf must be non-empty and of one length, "
                                   f"got {ti.size}, {to.size}, {r.size}")
        for key, v in (("theta_i_deg", ti), ("theta_o_deg", to)):
            bad = ~(np.isfinite(v) & (v >= 0) & (v < 90))
            if bad.any():
                raise CalibrationError(f"{where}: {key} {float(v[bad][0])!r} (row {int(np.argmax(bad)) + 1}): "
                                       "expected degrees in [0, 90)")
        bad = ~(np.isfinite(r) & (r > 0))
        if bad.any():
            raise CalibrationError(f"{where}: brf {float(r[bad][0])!r} (row {int(np.argmax(bad)) + 1}): "
                                   "expected a finite value > 0")
        for key, v in (("theta_i_deg", ti), ("theta_o_deg", to), ("brf", r)):
            object.__setattr__(self, key, v)
        object.__setattr__(self, "_interp", _brf_interpolator(ti, to, r, where))

    def __call__(self, theta_i_deg, theta_o_deg) -> np.ndarray:
        """Reflectance factor at (θi, θo) [deg] (arrays broadcast); the ``white_brf`` hook.

        Raises
        ------
        ValueError
            An angle outside the table's (reciprocity-mirrored) coverage.
        """
        ti, to = np.broadcast_arrays(np.asarray(theta_i_deg, dtype=float), np.asarray(theta_o_deg, dtype=float))
        if self.reflectance is not None:
            return np.full(ti.shape, self.reflectance)
        if callable(self._interp):
            out = np.asarray(self._interp(ti, to), dtype=float)
        else:  # a one-point table
            out = np.full(ti.shape, float(self._interp))
        outside = ~np.isfinite(out)
        if outside.any():
            assert self.theta_i_deg is not None and self.theta_o_deg is not None  # a table: no constant reflectance
            k = np.argwhere(outside)[0]
            raise ValueError(f"white reference {self.source or self.name}: "
                             f"no BRF at theta_i {ti[tuple(k)]:g} deg, theta_o {to[tuple(k)]:g} deg: "
                             f"outside the table (theta_i {self.theta_i_deg.min():g}-{self.theta_i_deg.max():g}, "
                             f"theta_o {self.theta_o_deg.min():g}-{self.theta_o_deg.max():g} deg, "
                             "mirrored by reciprocity); extend the table")
        return out

    def to_body(self) -> dict:
        body: dict[str, Any] = {"name": self.name}
        if self.reflectance is not None:
            body["reflectance"] = float(self.reflectance)
        else:
            assert self.theta_i_deg is not None and self.theta_o_deg is not None and self.brf is not None  # a table
            body.update(source=self.source, theta_i_deg=self.theta_i_deg.tolist(),
                        theta_o_deg=self.theta_o_deg.tolist(), brf=self.brf.tolist())
        if self.level is not None:
            body["measured"] = self.level.to_body()
        return body


def _brf_interpolator(ti: np.ndarray, to: np.ndarray, r: np.ndarray, where: str):
    from scipy.interpolate import LinearNDInterpolator
    from scipy.spatial import QhullError

    pts = np.round(np.concatenate([np.stack([ti, to], 1), np.stack([to, ti], 1)]), 9)  # + the reciprocal points
    vals = np.concatenate([r, r])
    uniq, inverse = np.unique(pts, axis=0, return_inverse=True)
    mean = np.bincount(inverse.ravel(), vals) / np.bincount(inverse.ravel())  # a point listed twice: its mean
    if len(uniq) == 1:
        return float(mean[0])
    try:
        return LinearNDInterpolator(uniq, mean, fill_value=np.nan)
    except (QhullError, ValueError):
        raise CalibrationError(f"{where}: the table's (theta_i, theta_o) points lie on one line "
                               "even with their reciprocal points; "
                               "a BRF table needs points spanning both angles") from None


def white_from_table(path: str | Path, name: str | None = None) -> WhiteReference:
    """A BRF table from a CSV (columns theta_i_deg, theta_o_deg, brf; ``#`` comments) or a
    TOML file (arrays ``theta_i_deg``, ``theta_o_deg``, ``brf``, optional ``name``)."""
    path = Path(path)
    cols = ("theta_i_deg", "theta_o_deg", "brf")
    if path.suffix.lower() == ".toml":
        t = Table(load_toml(path), path)
        data = {k: t.get(k, list) for k in cols}
        name = name if name is not None else t.get("name", str, "")
        t.finish()
        for k, v in data.items():
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
                raise ConfigError(path, k, "expected an array of numbers")
    else:
        data = read_csv_columns(path, cols)
    theta_i, theta_o, brf = (np.array(data[k], dtype=float) for k in cols)
    return WhiteReference(name or path.stem, None, theta_i, theta_o, brf, source=str(path))


def save_white(white: WhiteReference, out: str | Path | None = None) -> CalibrationFile:
    return write_calibration("white", white.to_body(), out)


def load_white(path: str | Path) -> WhiteReference:
    """Read a ``white`` calibration; the result is the ``white_brf`` callable."""
    cal = read_calibration(path, "white")
    t = Table(cal.body, path, "white")
    name = t.get("name", str)
    level = WhiteLevel.from_table(t.table("measured")) if t.has("measured") else None
    if t.has("reflectance"):
        w = WhiteReference(name, t.get("reflectance", float), id=cal.id, level=level)
    else:
        theta_i, theta_o, brf = (np.array(t.get(k, list), dtype=float) for k in ("theta_i_deg", "theta_o_deg", "brf"))
        w = WhiteReference(name, None, theta_i, theta_o, brf, source=t.get("source", str, ""), id=cal.id, level=level)
    t.finish()
    return w
