"""Export a BRDF as an RGL ``.bsdf`` tensor file (Dupuy & Jakob 2018, "An Adaptive
Parameterization for Efficient Material Acquisition and Rendering"), the format of the RGL
material database that Mitsuba 3's ``measured`` BSDF and pbrt-v4's ``measured`` material
load; and evaluate such a file exactly as Mitsuba does.

The format (read by Mitsuba 3 src/bsdfs/measured.cpp, pbrt-v4 src/pbrt/bxdfs.cpp)
--------------------------------------------------------------------------------
A tensor file (:mod:`processing.tensor_file`) with the fields

- ``ndf`` (Nφ, Nθ) float32: the microfacet distribution D(m) on a grid uniform in
  (u, v) = (√(θ/(π/2)), (φ + π)/(2π)) — θ along the last axis;
- ``sigma`` (Nφ, Nθ) float32: the projected area σ(ω) = ∫ D(m) max(0, ω·m) dm, same grid;
- ``theta_i`` (Ti,), ``phi_i`` (Pi,) float32 [rad]: the incident directions of the slices
  (Pi <= 2: isotropic; else φi spans [−π, π], the last slice repeating the first);
- ``vndf`` (Pi, Ti, Hv, Wv) float32: per slice, a density over (u, v) of the half vector
  m, whose continuous 2-D warp (:class:`processing.warp2d.Marginal2D`) maps (u, v) to the
  unit square — the *parametrization*; for an isotropic file v is the azimuth of m
  *relative to* φi. The database writes the visible NDF D(m) max(0, ωi·m) times the
  Jacobian u sin θm of (u, v); we write D(m) u sin θm (below);
- ``spectra`` (Pi, Ti, Λ, n, n) float32: per slice and wavelength, values on the uniform
  n × n grid of that unit square (the *warped* grid: its nodes crowd where the lobe is);
- ``luminance`` (Pi, Ti, n, n) float32: a density on the same grid, for importance
  sampling only (the renderers sample it, then the warp);
- ``wavelengths`` (Λ,) float32 [nm]; ``description`` (uint8 text); ``jacobian`` (1,)
  uint8: 1 = the spectra are to be multiplied by D(m)/(4σ(ωi)), as here (pbrt-v4 always
  multiplies).

The lookup (Mitsuba's ``eval``), for ωi (the direction the slices are of; Mitsuba's
``si.wi``) and ωo: m = normalize(ωi + ωo); s = warp(u(m), v(m) [− φi]; φi, θi), the warp's
tables (normalized data, marginal and conditional CDFs) interpolated linearly between the
slices; f_r cos θo = spectra(s; φi, θi, λ) · D(m) / (4σ(ωi)), ``ndf`` read bilinearly at
m's (u, v) — v relative for an isotropic file — and ``sigma`` at ωi's, the spectra
bilinearly in s, linearly in φi, θi and λ (ends held). Mitsuba's ``eval`` returns
f_r cos θo, pbrt-v4's ``f`` divides it by cos θo. The renderers condition on the direction
towards the viewer, the file on ωi: reciprocity is assumed.

What :func:`write_rgl_bsdf` writes
---------------------------------
1. D from the retro-reflection f(ω, ω) by Dupuy et al. 2015's power iteration ("Extracting
   Microfacet-based BRDF Parameters from Arbitrary Materials with Power Iterations"): a
   microfacet BRDF has f(ω, ω) ∝ D(ω) / (cos θ σ(ω)), so D is the fixed point of
   D ← f(ω, ω) cos θ · σ[D](ω), normalized to ∫ D cos θm dm = 1; :data:`POWER_ITERATIONS`
   iterations from D = f(ω, ω) cos θ (two already reach the exported error; none doubles it
   on Cook–Torrance m = 0.1), then a floor of :data:`NDF_FLOOR` × max D (no division by 0
   below, and a few nodes everywhere; 1e-2 triples the error of a bare m = 0.05 lobe, 1e-6
   doubles it). σ by quadrature of that D. Where f(ω, ω) is not finite (a goniometer
   cannot put its detector on its lamp; a reconstruction may leave retro-reflection
   without data) the neighbours' values fill in: D only shapes the parametrization — the
   exported values are f itself.
2. The warp of the NDF alone, D(m) u sin θm, the same for every slice: then interpolation
   between slices blends values at one and the same m, whereas with the visible NDF's
   warp each slice's nodes sit at other m and the blend mixes different parts of the lobe
   (measured on Cook–Torrance m = 0.1 at 16 θi slices: 3.7 % instead of 9 % error; an
   anisotropic file, whose warp would also turn with φi, 3 % instead of 13 %). The
   visibility max(0, ωi·m) moves into ``luminance`` instead, so the renderer's sampling
   (luminance, then warp) still follows f_r cos θo.
3. The n × n nodes of the warped grid mapped back through the exact inverse of the warp
   (:meth:`processing.warp2d.Marginal2D.sample`) to half vectors m, per slice ωo = 2(ωi·m)m
   − ωi; there the BRDF is evaluated and spectra = f_r cos θo · 4σ(ωi) / D(m) stored (0
   where ωo is below the horizon, where f_r cos θo → 0), luminance = their luminance ×
   max(0, ωi·m). The file therefore reproduces f_r exactly (to float32) at the nodes;
   between them it interpolates — the export's error is resolution-limited, not
   rounding-limited (docs/export.md has the figures).
4. One channel (photocell data: ``eval`` returns f_r (...)): a flat spectrum, the same
   value at 360 and 830 nm (the range renderers sample). RGB (``eval`` returns linear sRGB
   (..., 3), e.g. a MERL table): each rgb upsampled by :class:`processing.spectral.RGBUpsampling`
   (three smooth bands whose projection through the CIE 1931 observer returns the rgb, a
   grey a flat spectrum) at :data:`RGB_WAVELENGTHS_NM` (every 20 nm).

Evaluations of the BRDF (:meth:`RGLResolution.evaluations`): the NDF's nodes
(retro-reflection) plus Ti · n² (isotropic) or Ti · (Pi − 1) · n² (anisotropic) pairs:
73,792 at :data:`ISOTROPIC_RESOLUTION`, 397,312 at :data:`ANISOTROPIC_RESOLUTION`.

:class:`RGLBSDF` evaluates a file (ours or the database's) the way Mitsuba's ``measured``
plugin does, in float64 on the float32 tables, and returns f_r (cosine-free), as a
:class:`processing.models.BRDF`: the one value of a flat spectrum, in general the
luminance (ȳ-weighted mean over the wavelengths, :func:`processing.spectral.luminance_weights`);
:meth:`RGLBSDF.eval_spectral` gives values at wavelengths, :meth:`RGLBSDF.eval_rgb` linear sRGB.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import numpy.typing as npt
from scipy.ndimage import distance_transform_edt

from .geometry import as_directions
from .models import BRDF
from .spectral import RGBUpsampling, check_wavelengths, luminance_weights, rgb_projection
from .tensor_file import read_tensor_file, write_tensor_file
from .warp2d import Marginal2D

#: How :meth:`RGLBSDF._masked` turns the looked-up (sample, (φi, θi), D/(4σ) factor, cos θo) into values.
Compute = Callable[[np.ndarray, tuple[np.ndarray, ...], "np.ndarray | float", np.ndarray], np.ndarray]

log = logging.getLogger(__name__)

__all__ = ["write_rgl_bsdf", "RGLBSDF", "RGLResolution", "ISOTROPIC_RESOLUTION", "ANISOTROPIC_RESOLUTION",
           "read_tensor_file", "estimate_ndf",
           "FLAT_WAVELENGTHS_NM", "RGB_WAVELENGTHS_NM"]

#: Wavelengths of a one-channel (flat) spectrum [nm]: the ends of what renderers sample.
FLAT_WAVELENGTHS_NM = np.array([360.0, 830.0])
#: Wavelengths of an upsampled RGB spectrum [nm].
RGB_WAVELENGTHS_NM = np.arange(360.0, 841.0, 20.0)
#: Power iterations of the NDF estimate (module notes); the warp needs its shape, not digits.
POWER_ITERATIONS = 8
#: Floor of the NDF estimate, relative to its maximum (module notes).
NDF_FLOOR = 1e-4
#: Luminance of linear sRGB (the Y row of the sRGB -> XYZ matrix): the NDF and the sampling
#: density of an RGB export follow it.
_RGB_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
#: BRDF evaluations per batch (bounds the temporaries of e.g. a ScatteredBRDF's k-d tree query).
_BATCH = 65_536


@dataclass(frozen=True)
class RGLResolution:
    """Table sizes of an export. The defaults are :data:`ISOTROPIC_RESOLUTION`;
    :func:`write_rgl_bsdf` takes :data:`ANISOTROPIC_RESOLUTION` for an anisotropic export
    unless told otherwise (their cost and error: docs/export.md).

    theta_i : incident zenith slices in [0, theta_i_max_deg] (spacing: :func:`_slices`)
    phi_i : incident azimuths of an anisotropic export, uniform over 360° (a closing slice
        at +180° repeats −180°); unused by an isotropic one
    warp : n, the warped n × n grid of spectra and luminance
    vndf : the warp table's (u, v) grid, vndf × vndf
    ndf : the NDF and σ tables' nodes in u (and in v, anisotropic; isotropic tables have 2)
    theta_i_max_deg : the last slice's θi; beyond it the renderers hold that slice
    """

    theta_i: int = 32
    phi_i: int = 24
    warp: int = 48
    vndf: int = 64
    ndf: int = 64
    theta_i_max_deg: float = 88.0

    def __post_init__(self) -> None:
        for name in ("theta_i", "phi_i", "warp", "vndf", "ndf"):
            value = getattr(self, name)
            low = 1 if name == "theta_i" else (3 if name == "phi_i" else 2)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"RGLResolution: {name} must be an integer >= {low}, got {value!r}")
        if not 0.0 < float(self.theta_i_max_deg) < 90.0:
            raise ValueError(f"RGLResolution: theta_i_max_deg must lie in (0, 90), got {self.theta_i_max_deg!r}")

    def evaluations(self, isotropic: bool) -> int:
        """BRDF evaluations an export at this resolution makes (at most)."""
        if isotropic:
            return self.ndf + self.theta_i * self.warp**2
        return self.ndf**2 + self.theta_i * self.phi_i * self.warp**2


#: Default of an isotropic export: 73,792 BRDF evaluations.
ISOTROPIC_RESOLUTION = RGLResolution()
#: Default of an anisotropic export: 397,312 BRDF evaluations (its azimuths cost the warp's nodes).
ANISOTROPIC_RESOLUTION = RGLResolution(theta_i=16, phi_i=24, warp=32)


# -- the format's coordinates (measured.cpp's u2theta, theta2u, ...) -----------------------------
def _u2theta(u: np.ndarray) -> np.ndarray:
    return np.square(u) * (np.pi / 2)


def _theta2u(theta: np.ndarray) -> np.ndarray:
    return np.sqrt(theta * (2 / np.pi))


def _u2phi(v: np.ndarray) -> np.ndarray:
    return (2 * v - 1) * np.pi


def _phi2u(phi: np.ndarray) -> np.ndarray:
    return (phi + np.pi) / (2 * np.pi)


def _elevation(d: np.ndarray) -> np.ndarray:
    """θ of unit vectors, as measured.cpp computes it (2 asin(|d − n|/2): exact near the pole)."""
    dist = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + (d[..., 2] - 1.0) ** 2)
    return 2.0 * np.arcsin(np.clip(0.5 * dist, -1.0, 1.0))


def _direction(theta: npt.ArrayLike, phi: npt.ArrayLike) -> np.ndarray:
    theta, phi = np.broadcast_arrays(np.asarray(theta, dtype=np.float64), np.asarray(phi, dtype=np.float64))
    s = np.sin(theta)
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], axis=-1)


# -- the NDF from retro-reflection (Dupuy et al. 2015) -------------------------------------------
def _quadrature_weights(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """dm weights of the (v, u) grid: dω = 2π² u sin θ du dv, trapezoid in u, periodic in v."""
    du = np.full(u.size, 1.0 / (u.size - 1))
    du[[0, -1]] *= 0.5
    wu = 2 * np.pi**2 * u * np.sin(_u2theta(u)) * du
    dv = np.full(v.size, 1.0 / (v.size - 1))
    dv[-1] = 0.0  # v = 1 is v = 0 again
    return dv[:, None] * wu[None, :]


def _sigma_isotropic(d_nodes: np.ndarray, u_nodes: np.ndarray, theta_out: np.ndarray) -> np.ndarray:
    """σ(θ) = ∫ D(θm) max(0, ω·m) dm of an isotropic D given at nodes uniform in u (read
    linearly in u, as the file's table is): the azimuthal integral in closed form,
    ∫0^2π max(0, a + b cos φ) dφ = 2(a φ0 + b sin φ0), φ0 = arccos(clip(−a/b)), and the
    trapezoid rule in u on a grid 8× finer than the nodes."""
    u = np.linspace(0.0, 1.0, 8 * (u_nodes.size - 1) + 1)
    d = np.interp(u, u_nodes, d_nodes)
    tm = _u2theta(u)
    a = np.cos(theta_out)[:, None] * np.cos(tm)[None, :]
    b = np.sin(theta_out)[:, None] * np.sin(tm)[None, :]
    phi0 = np.arccos(np.clip(-a / np.maximum(b, 1e-300), -1.0, 1.0))
    ring = np.where(b > 0, 2 * (a * phi0 + b * np.sin(phi0)), 2 * np.pi * np.maximum(a, 0.0))
    w = np.full(u.size, 1.0 / (u.size - 1))
    w[[0, -1]] *= 0.5
    return ring @ (d * np.sin(tm) * np.pi * u * w)


def _sigma_anisotropic(d_grid: np.ndarray, u: np.ndarray, v: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """σ(ω) at directions ω (k, 3) of D on the (v, u) grid, by the grid's quadrature."""
    m = _direction(_u2theta(u)[None, :], _u2phi(v)[:, None]).reshape(-1, 3)
    dw = (d_grid * _quadrature_weights(u, v)).reshape(-1)
    out = np.empty(omega.shape[0])
    for start in range(0, omega.shape[0], 512):
        stop = start + 512
        out[start:stop] = np.maximum(omega[start:stop] @ m.T, 0.0) @ dw
    return out


def _fill_missing(values: np.ndarray, what: str) -> np.ndarray:
    """Non-finite retro-reflection values filled from their finite neighbours (module notes):
    anisotropic (v, u) tables first give a θ's missing azimuths the mean of its others; θs
    without any value are interpolated linearly in u from the others (nearest at the ends)."""
    bad = ~np.isfinite(values)
    if not bad.any():
        return values
    if bad.all():
        raise ValueError(f"{what}: the BRDF has no finite retro-reflection value f(ω, ω) at any of "
                         f"{values.size} directions; the NDF cannot be estimated")
    log.debug("rgl_bsdf: %d of %d retro-reflection values not finite, filled from neighbours", bad.sum(), values.size)
    table = np.atleast_2d(values)
    ok = np.isfinite(table)
    count = ok.sum(axis=0)
    mean = np.where(ok, table, 0.0).sum(axis=0) / np.maximum(count, 1)
    filled = np.where(ok, table, mean[None, :])
    known = count > 0
    x = np.arange(table.shape[1])
    for row in filled:
        row[~known] = np.interp(x[~known], x[known], row[known])
    return filled.reshape(values.shape)


def estimate_ndf(retro: npt.ArrayLike, u: np.ndarray, v: np.ndarray | None = None, *,
                 iterations: int = POWER_ITERATIONS, floor: float = NDF_FLOOR) -> tuple[np.ndarray, np.ndarray]:
    """D and σ on the format's grid from retro-reflection values (module notes, step 1).

    Parameters
    ----------
    retro : array (Nu,) or (Nv, Nu)
        f(ω, ω) at ω = (θ(u), 0) (isotropic) or at the (v, u) grid's directions, >= 0.
    u, v : arrays
        The grid's nodes in u (and v).

    Returns
    -------
    (D, σ) with the shape of ``retro``: D normalized to ∫ D cos θm dm = 1, floored.
    """
    retro = np.maximum(np.asarray(retro, dtype=np.float64), 0.0)
    theta = _u2theta(u)
    cos = np.cos(theta)
    if retro.ndim == 1:
        def sigma_of(d: np.ndarray) -> np.ndarray:
            return _sigma_isotropic(d, u, theta)

        def normalize(d: np.ndarray) -> np.ndarray:
            return d / max(_sigma_isotropic(d, u, np.zeros(1))[0], 1e-300)  # σ(n) = ∫ D cos θm dm
    else:
        if v is None:
            raise ValueError("estimate_ndf: an anisotropic (Nv, Nu) retro-reflection table needs its v nodes")
        grid_v = v
        omega = _direction(theta[None, :], _u2phi(grid_v)[:, None]).reshape(-1, 3)
        weights = _quadrature_weights(u, grid_v)

        def sigma_of(d: np.ndarray) -> np.ndarray:
            return _sigma_anisotropic(d, u, grid_v, omega).reshape(d.shape)

        def normalize(d: np.ndarray) -> np.ndarray:
            return d / max(float(np.sum(d * cos[None, :] * weights)), 1e-300)
    d = retro * cos
    if not np.any(d > 0):
        d = np.ones_like(d)  # a black BRDF: any D will do
    d = normalize(d)
    for _ in range(iterations):
        d = normalize(retro * cos * sigma_of(d))
        if not np.any(d > 0):
            d = normalize(np.ones_like(d))
    d = normalize(np.maximum(d, floor * np.max(d)))
    return d, sigma_of(d)


# -- writing ---------------------------------------------------------------------------------------
def _channels_of(brdf: Any, path: Path, rgb: bool | None) -> bool:
    probe = np.asarray(brdf.eval(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0])))
    if probe.shape == ():
        found = False
    elif probe.shape == (3,):
        found = True
    else:
        raise ValueError(f"write_rgl_bsdf {path}: brdf.eval returns values of shape {probe.shape} per pair; "
                         "expected one value (one channel) or 3 (linear sRGB)")
    if rgb is not None and bool(rgb) != found:
        raise ValueError(f"write_rgl_bsdf {path}: rgb={rgb!r} but brdf.eval returns "
                         f"{'3 channels' if found else 'one channel'} per pair")
    return found


def _evaluate(brdf: Any, wi: np.ndarray, wo: np.ndarray, path: Path, channels: int, *,
              missing_ok: bool = False) -> np.ndarray:
    """f_r at pairs (both above the horizon), batched, checked: of the expected shape,
    finite (unless ``missing_ok``: then NaN where not), negatives -> 0."""
    n = wi.shape[0]
    out = np.empty((n, 3) if channels == 3 else (n,))
    for start in range(0, n, _BATCH):
        stop = min(start + _BATCH, n)
        f = np.asarray(brdf.eval(wi[start:stop], wo[start:stop]), dtype=np.float64)
        expected = (stop - start, 3) if channels == 3 else (stop - start,)
        if f.shape != expected:
            raise ValueError(f"write_rgl_bsdf {path}: brdf.eval returned shape {f.shape} for {stop - start} pairs; "
                             f"expected {expected}")
        bad = np.asarray(~np.isfinite(f).reshape(stop - start, -1).all(axis=1))
        if missing_ok:
            f = np.where(bad.reshape((-1,) + (1,) * (f.ndim - 1)), np.nan, f)
        elif bad.any():
            k = start + int(np.argmax(bad))
            ti, pi = np.degrees(_elevation(wi[k])), np.degrees(np.arctan2(wi[k, 1], wi[k, 0]))
            to, po = np.degrees(_elevation(wo[k])), np.degrees(np.arctan2(wo[k, 1], wo[k, 0]))
            raise ValueError(f"write_rgl_bsdf {path}: brdf.eval returned {int(bad.sum())} non-finite value(s) above "
                             f"the horizon (e.g. at θi={ti:.2f}°, φi={pi:.2f}°, θo={to:.2f}°, φo={po:.2f}°); "
                             "the export needs f_r over the whole hemisphere "
                             "(missing='nearest' fills holes from their neighbours)")
        out[start:stop] = np.maximum(f, 0.0)
    return out


def _fill_holes(values: np.ndarray, above: np.ndarray, path: Path) -> np.ndarray:
    """Non-finite f_r at nodes above the horizon take the f_r of the nearest finite node of
    their slice's warped grid, or, in a slice without any, of the nearest θi slice's
    (``missing="nearest"``); each node keeps its own cos θo · 4σ/D."""
    finite = np.isfinite(values).all(axis=-1)
    holes = above & ~finite
    if not holes.any():
        return values
    known = above & finite
    out = values.copy()
    for a, b in np.ndindex(values.shape[:2]):
        if not holes[a, b].any():
            continue
        donors = [k for k in range(values.shape[1]) if known[a, k].any()]
        if not donors:
            raise ValueError(f"write_rgl_bsdf {path}: brdf.eval returned no finite value above the horizon at any "
                             f"incident zenith of azimuth slice {a}; nothing to fill its holes from")
        k = min(donors, key=lambda d: abs(d - b))  # b itself when it has any
        rows, cols = distance_transform_edt(~known[a, k], return_distances=False, return_indices=True)
        hole = holes[a, b]
        out[a, b][hole] = values[a, k][rows[hole], cols[hole]]
    log.info("rgl_bsdf: %s: %d of %d nodes above the horizon had no finite value and took their nearest neighbour's",
             path, int(holes.sum()), int(above.sum()))
    return out


def _slices(resolution: RGLResolution, isotropic: bool) -> tuple[np.ndarray, np.ndarray]:
    """φi and θi of the slices (float32, as stored). θi: half uniform, half sine spacing,
    θmax (t + sin(πt/2))/2 for t uniform in [0, 1] — steps shrink towards grazing, where
    Fresnel and shadowing change fastest (on Cook–Torrance m = 0.1 the export's error drops
    by a fifth against uniform steps; Lambert unchanged)."""
    t = np.linspace(0.0, 1.0, resolution.theta_i)
    theta_i = (np.radians(resolution.theta_i_max_deg) * 0.5 * (t + np.sin(0.5 * np.pi * t))).astype(np.float32)
    if isotropic:
        phi_i = np.zeros(1, dtype=np.float32)
    else:
        phi_i = np.linspace(-np.pi, np.pi, resolution.phi_i + 1).astype(np.float32)
    return phi_i, theta_i


def write_rgl_bsdf(path: str | os.PathLike[str], brdf: Any, *, isotropic: bool, description: str = "",
                   resolution: RGLResolution | None = None, wavelengths: npt.ArrayLike | None = None,
                   rgb: bool | None = None,
                   missing: str = "raise", overwrite: bool = False) -> Path:
    """Write ``brdf`` as an RGL ``.bsdf`` tensor file (module notes), atomically.

    Parameters
    ----------
    path : path-like
        Destination (its folder must exist).
    brdf : object with ``eval(wi, wo)``
        f_r [1/sr] (cosine-free) at unit directions (..., 3) in the sample frame (normal
        +z, both pointing away from the surface), e.g. any :class:`processing.models.BRDF`,
        a :class:`processing.scattered.ScatteredBRDF`, a :class:`processing.merl.MERLBRDF`;
        one value per pair, or linear sRGB (..., 3). Above the horizon it must be finite.
    isotropic : bool
        Write one azimuth of incidence (φi = 0; the renderer rotates it) or
        ``resolution.phi_i`` of them.
    description : str
        The file's ``description`` text.
    resolution : RGLResolution, optional
        Table sizes; default :data:`ISOTROPIC_RESOLUTION` or :data:`ANISOTROPIC_RESOLUTION`.
    wavelengths : array_like, optional
        Wavelength nodes [nm] of the spectra: default :data:`FLAT_WAVELENGTHS_NM` (one
        channel) or :data:`RGB_WAVELENGTHS_NM` (RGB, at least 3).
    rgb : bool, optional
        Whether ``brdf.eval`` returns linear sRGB; None: found from one probe evaluation.
    missing : {"raise", "nearest"}
        What a non-finite value above the horizon is: an error ("raise"), or a hole that
        takes the f_r of the nearest node of the same slice's warped grid that has one
        ("nearest"; a slice without any takes the nearest θi slice's) — for reconstructions
        without data at some grazing pairs, e.g. a :class:`processing.scattered.ScatteredBRDF`
        beyond its coverage; the count is logged.
    overwrite : bool
        Replace an existing file; otherwise an existing ``path`` raises FileExistsError.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        A BRDF returning non-finite values above the horizon, or values of another shape;
        ``rgb`` contradicting what it returns; bad wavelengths or resolution; the message
        names the file.
    """
    path = Path(path)
    if missing not in ("raise", "nearest"):
        raise ValueError(f"write_rgl_bsdf {path}: missing must be 'raise' or 'nearest', got {missing!r}")
    if resolution is None:
        resolution = ISOTROPIC_RESOLUTION if isotropic else ANISOTROPIC_RESOLUTION
    if not isinstance(resolution, RGLResolution):
        raise ValueError(f"write_rgl_bsdf {path}: resolution must be an RGLResolution, got {resolution!r}")
    if not hasattr(brdf, "eval"):
        raise ValueError(f"write_rgl_bsdf {path}: {brdf!r} has no eval(wi, wo)")
    if path.exists() and not overwrite:
        raise FileExistsError(f"write_rgl_bsdf: {path} exists (pass overwrite=True to replace it)")
    is_rgb = _channels_of(brdf, path, rgb)
    if wavelengths is None:
        lam = RGB_WAVELENGTHS_NM if is_rgb else FLAT_WAVELENGTHS_NM
    else:
        lam = check_wavelengths(wavelengths, f"write_rgl_bsdf {path}: wavelengths")
    upsampling = RGBUpsampling(lam) if is_rgb else None
    channels = 3 if is_rgb else 1
    isotropic = bool(isotropic)
    res = resolution

    # 1. NDF and σ from retro-reflection
    u_ndf = np.linspace(0.0, 1.0, res.ndf)
    v_ndf = np.linspace(0.0, 1.0, 2 if isotropic else res.ndf)
    if isotropic:
        omega = _direction(_u2theta(u_ndf), 0.0)
    else:
        omega = _direction(_u2theta(u_ndf)[None, :], _u2phi(v_ndf)[:, None]).reshape(-1, 3)
    retro = np.zeros(omega.shape[0])
    up = omega[:, 2] > 0  # u = 1 is the horizon: f = 0 there
    retro_vals = _evaluate(brdf, omega[up], omega[up], path, channels, missing_ok=True)
    retro[up] = retro_vals @ _RGB_LUMINANCE if is_rgb else retro_vals
    retro = _fill_missing(retro if isotropic else retro.reshape(v_ndf.size, u_ndf.size), f"write_rgl_bsdf {path}")
    d, sigma = estimate_ndf(retro, u_ndf, None if isotropic else v_ndf)
    if isotropic:
        d, sigma = np.tile(d, (2, 1)), np.tile(sigma, (2, 1))
    ndf32, sigma32 = d.astype(np.float32), sigma.astype(np.float32)
    ndf_table = Marginal2D(ndf32, normalize=False, sampling=False)
    sigma_table = Marginal2D(sigma32, normalize=False, sampling=False)

    # 2. the warp: the NDF's own, D(m) u sin θm, the same for every slice (module notes)
    phi_i, theta_i = _slices(res, isotropic)
    pp, tt = np.meshgrid(phi_i.astype(np.float64), theta_i.astype(np.float64), indexing="ij")
    wi_slices = _direction(tt, pp)  # (Pi, Ti, 3)
    u_v = np.linspace(0.0, 1.0, res.vndf)
    uu, vv = np.meshgrid(u_v, u_v)  # rows v, columns u
    warp_density = (ndf_table.eval(np.stack([uu, vv], axis=-1)) * uu * np.sin(_u2theta(uu))).astype(np.float32)
    vndf32 = np.ascontiguousarray(np.broadcast_to(warp_density, pp.shape + warp_density.shape))

    # 3. the warped grid's nodes -> half vectors (one map for all slices) -> outgoing directions
    s_nodes = np.linspace(0.0, 1.0, res.warp)
    sx, sy = np.meshgrid(s_nodes, s_nodes)  # rows: y (the marginal), columns: x
    u_m, _ = Marginal2D(warp_density).sample(np.stack([sx, sy], axis=-1).reshape(-1, 2))
    theta_m, v_phi = _u2theta(u_m[:, 0]), _u2phi(u_m[:, 1])
    d_m = ndf_table.eval(u_m)
    wi_parts, wo_parts, scale_parts, visible_parts = [], [], [], []
    evaluated = (pp.shape[0] - (0 if isotropic else 1), pp.shape[1])  # the closing slice repeats the first
    for a, b in np.ndindex(evaluated):
        m = _direction(theta_m, v_phi + (pp[a, b] if isotropic else 0.0))  # isotropic: v is relative to φi
        cos_im = m @ wi_slices[a, b]
        wi = np.broadcast_to(wi_slices[a, b], m.shape)
        wo = 2.0 * cos_im[:, None] * m - wi  # below the horizon wherever ωi·m <= 0
        wo /= np.linalg.norm(wo, axis=1, keepdims=True)
        sigma_i = float(sigma_table.eval(np.array([_theta2u(tt[a, b]), _phi2u(pp[a, b])])))
        wi_parts.append(wi)
        wo_parts.append(wo)
        scale_parts.append(np.where(wo[:, 2] > 0, wo[:, 2], 0.0) * 4.0 * sigma_i / d_m)  # f_r -> spectra
        visible_parts.append(np.maximum(cos_im, 0.0))
    wi_all, wo_all, scale = np.concatenate(wi_parts), np.concatenate(wo_parts), np.concatenate(scale_parts)
    above = scale > 0
    values = np.zeros((wi_all.shape[0], channels))
    values[above] = _evaluate(brdf, wi_all[above], wo_all[above], path, channels,
                              missing_ok=missing == "nearest").reshape(-1, channels)
    if missing == "nearest":
        values = _fill_holes(values.reshape(evaluated + (res.warp, res.warp, channels)),
                             above.reshape(evaluated + (res.warp, res.warp)), path).reshape(-1, channels)
    remainder = values * scale[:, None]  # (slices · nodes, channels)
    visible = np.concatenate(visible_parts)
    if upsampling is not None:
        spec = upsampling.spectra(remainder)  # (…, Λ)
        lum = remainder @ _RGB_LUMINANCE * visible
    else:
        spec = np.repeat(remainder, lam.size, axis=1)
        lum = remainder[:, 0] * visible
    shape = evaluated + (res.warp, res.warp)
    spectra = np.moveaxis(spec.reshape(shape + (lam.size,)), -1, 2)  # (Pi, Ti, Λ, n, n)
    luminance = lum.reshape(shape)
    empty = ~(luminance > 0).any(axis=(2, 3))
    luminance[empty] = 1.0  # a black slice: sample uniformly (a zero slice cannot be normalized)
    if not isotropic:  # the closing slice at φi = +180° is the one at −180°
        spectra = np.concatenate([spectra, spectra[:1]])
        luminance = np.concatenate([luminance, luminance[:1]])

    fields = {
        "description": description,
        "jacobian": np.array([1], dtype=np.uint8),
        "ndf": ndf32,
        "sigma": sigma32,
        "vndf": vndf32,
        "luminance": luminance.astype(np.float32),
        "spectra": spectra.astype(np.float32),
        "wavelengths": lam.astype(np.float32),
        "theta_i": theta_i,
        "phi_i": phi_i,
    }
    write_tensor_file(path, fields)
    log.debug("rgl_bsdf: wrote %s (%d BRDF evaluations)", path, int(above.sum()) + retro_vals.shape[0])
    return path


# -- reading and evaluating ------------------------------------------------------------------------
def _field(fields: dict, name: str, path: Path, ndim: int, dtype: str) -> np.ndarray:
    if name not in fields:
        raise ValueError(f"{path}: not an RGL BSDF file: field {name!r} is missing")
    arr = fields[name]
    if arr.ndim != ndim or arr.dtype != np.dtype(dtype):
        raise ValueError(f"{path}: field {name!r} has shape {arr.shape} and dtype {arr.dtype}; "
                         f"expected {ndim} dimension(s) of {np.dtype(dtype)}")
    return arr


class RGLBSDF(BRDF):
    """An RGL ``.bsdf`` file evaluated as Mitsuba 3's ``measured`` plugin does (module notes).

    ``eval(wi, wo)`` follows :class:`processing.models.BRDF` and returns f_r [1/sr]: the
    file's value divided by cos θo; its channel is the luminance of the spectrum (for a flat
    spectrum its one value). ωi is the direction the file's slices condition on (Mitsuba's
    ``si.wi``).

    Attributes
    ----------
    path : Path
    description : str
    wavelengths : array (Λ,) [nm]
    isotropic : bool
    jacobian : bool
    reduction : int
        Mitsuba's azimuthal reduction of an anisotropic file (1: φi spans 360°; 2, 4: the
        file holds a half or a quarter, mirrored into it).
    fields : dict
        The file's fields as read.
    """

    reciprocal = False
    energy_conserving = False
    albedo_space = "half"

    def __init__(self, fields: dict, path: str | os.PathLike[str] = "<fields>") -> None:
        path = Path(path)
        self.path = path
        self.channels = None
        self._params = {}
        theta_i = _field(fields, "theta_i", path, 1, "<f4")
        phi_i = _field(fields, "phi_i", path, 1, "<f4")
        ndf = _field(fields, "ndf", path, 2, "<f4")
        sigma = _field(fields, "sigma", path, 2, "<f4")
        vndf = _field(fields, "vndf", path, 4, "<f4")
        luminance = _field(fields, "luminance", path, 4, "<f4")
        if "wavelengths" not in fields and "rgb" in fields:
            raise ValueError(f"{path}: an RGB-variant file (field 'rgb', no 'wavelengths') is not supported; "
                             "use the spectral file")
        spectra = _field(fields, "spectra", path, 5, "<f4")
        wavelengths = _field(fields, "wavelengths", path, 1, "<f4")
        description = _field(fields, "description", path, 1, "u1")
        jacobian = _field(fields, "jacobian", path, 1, "u1")
        slices = (phi_i.size, theta_i.size)
        checks = [
            ("vndf", vndf.shape[:2] == slices),
            ("luminance", luminance.shape[:2] == slices and luminance.shape[2] == luminance.shape[3]),
            ("spectra", spectra.shape[:3] == slices + (wavelengths.size,) and spectra.shape[3:] == luminance.shape[2:]),
            ("jacobian", jacobian.size == 1),
        ]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"{path}: field {name!r} has shape {fields[name].shape}, which does not fit "
                                 f"phi_i {phi_i.shape}, theta_i {theta_i.shape}, wavelengths {wavelengths.shape}, "
                                 f"luminance {luminance.shape}")
        for name, arr in (("ndf", ndf), ("sigma", sigma), ("vndf", vndf), ("spectra", spectra)):
            if arr.shape[-1] < 2 or arr.shape[-2] < 2 or not np.all(np.isfinite(arr)):
                raise ValueError(f"{path}: field {name!r} must be finite with at least 2 × 2 nodes per table, "
                                 f"got shape {arr.shape}")
        for name, arr in (("theta_i", theta_i), ("phi_i", phi_i), ("wavelengths", wavelengths)):
            if arr.size < 1 or not np.all(np.isfinite(arr)) or np.any(np.diff(arr) <= 0):
                raise ValueError(f"{path}: field {name!r} must hold at least one finite value, strictly increasing; "
                                 f"got {arr.tolist()!r}")
        self.fields = fields
        self.description = bytes(description).decode("utf-8", errors="replace")
        self.wavelengths = wavelengths.astype(np.float64)
        self.isotropic = phi_i.size <= 2
        self.jacobian = bool(jacobian[0])
        self.reduction = 1
        if not self.isotropic:
            self.reduction = int(np.rint(2 * np.pi / (float(phi_i[-1]) - float(phi_i[0]))))
        params = [phi_i, theta_i]
        self._ndf = Marginal2D(ndf, normalize=False, sampling=False)
        self._sigma = Marginal2D(sigma, normalize=False, sampling=False)
        self._vndf = Marginal2D(vndf, params)
        self._spectra = Marginal2D(spectra, params + [wavelengths], normalize=False, sampling=False)
        # the luminance is linear in the spectra: one table of Σ_k w_k spectra_k (module notes)
        weights = luminance_weights(self.wavelengths)
        channel = np.einsum("k,abkyx->abyx", weights, spectra.astype(np.float64))
        flat = np.all(spectra == spectra[:, :, :1], axis=2).all()
        self.flat = bool(flat)
        self._channel = Marginal2D(spectra[:, :, 0] if flat else channel, params, normalize=False, sampling=False)

    @classmethod
    def from_file(cls, path: str | os.PathLike[str]) -> "RGLBSDF":
        """Read an RGL ``.bsdf`` file (raises ValueError naming the file and field if it is not one)."""
        return cls(read_tensor_file(path), path)

    def __repr__(self) -> str:
        return f"RGLBSDF({str(self.path)!r})"

    def _lookup(self, wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, ...], np.ndarray | float]:
        """(sample s, params (φi, θi), D/(4σ) factor) at float64 pairs above the horizon."""
        if self.reduction >= 2:  # measured.cpp: mirror into the part of the azimuths the file holds
            sy = wi[:, 1]
            sx = wi[:, 0] if self.reduction == 4 else sy
            # drjit's mulsign_neg(a, b): a if b's sign bit is set, else −a
            flip = np.stack([np.where(np.signbit(sx), 1.0, -1.0), np.where(np.signbit(sy), 1.0, -1.0),
                             np.ones_like(sy)], axis=1)
            wi, wo = wi * flip, wo * flip
        m = wi + wo
        m = m / np.linalg.norm(m, axis=1, keepdims=True)
        theta_i, phi_i = _elevation(wi), np.arctan2(wi[:, 1], wi[:, 0])
        theta_m, phi_m = _elevation(m), np.arctan2(m[:, 1], m[:, 0])
        u_wi = np.stack([_theta2u(theta_i), _phi2u(phi_i)], axis=1)
        v_m = _phi2u(phi_m - phi_i if self.isotropic else phi_m)
        u_m = np.stack([_theta2u(theta_m), v_m - np.floor(v_m)], axis=1)
        params = (phi_i, theta_i)
        s, _ = self._vndf.invert(u_m, params)
        factor = self._ndf.eval(u_m) / (4.0 * self._sigma.eval(u_wi)) if self.jacobian else 1.0
        return s, params, factor

    def _masked(self, wi: npt.ArrayLike, wo: npt.ArrayLike, compute: Compute,
                trailing: tuple[int, ...] = ()) -> np.ndarray:
        wi, wo = np.asarray(wi), np.asarray(wo)
        out_dtype = np.result_type(wi.dtype, wo.dtype, np.float16)
        wi = as_directions(wi, f"{self!r}.eval wi", dtype=np.float64)
        wo = as_directions(wo, f"{self!r}.eval wo", dtype=np.float64)
        wi, wo = np.broadcast_arrays(wi, wo)
        shape = wi.shape[:-1]
        wi, wo = wi.reshape(-1, 3), wo.reshape(-1, 3)
        nan = np.isnan(wi).any(axis=1) | np.isnan(wo).any(axis=1)
        ok = ~nan & (wi[:, 2] > 0) & (wo[:, 2] > 0)
        out = np.zeros((wi.shape[0],) + trailing)
        if ok.any():
            s, params, factor = self._lookup(wi[ok], wo[ok])
            out[ok] = compute(s, params, factor, wo[ok, 2])
        out[nan] = np.nan
        return out.reshape(shape + trailing).astype(out_dtype, copy=False)

    def eval(self, wi: npt.ArrayLike, wo: npt.ArrayLike) -> np.ndarray:
        """f_r(ωi → ωo) [1/sr]: the luminance channel (module notes)."""
        def compute(s: np.ndarray, params: tuple[np.ndarray, ...], factor: np.ndarray | float,
                    cos_o: np.ndarray) -> np.ndarray:
            return self._channel.eval(s, params) * factor / cos_o
        return self._masked(wi, wo, compute)

    def eval_spectral(self, wi: npt.ArrayLike, wo: npt.ArrayLike, wavelengths_nm: npt.ArrayLike) -> np.ndarray:
        """f_r (..., k) at the wavelengths [nm] (interpolated linearly, ends held, as the renderers read them)."""
        lam = np.atleast_1d(np.asarray(wavelengths_nm, dtype=np.float64))

        def compute(s: np.ndarray, params: tuple[np.ndarray, ...], factor: np.ndarray | float,
                    cos_o: np.ndarray) -> np.ndarray:
            cols = [self._spectra.eval(s, params + (np.full(s.shape[0], w),)) for w in lam]
            return np.stack(cols, axis=1) * (factor / cos_o)[:, None]
        return self._masked(wi, wo, compute, (lam.size,))

    def eval_rgb(self, wi: npt.ArrayLike, wo: npt.ArrayLike) -> np.ndarray:
        """f_r as linear sRGB (..., 3): the spectrum's projection (:func:`processing.spectral.rgb_projection`)."""
        projection = rgb_projection(self.wavelengths)
        return self.eval_spectral(wi, wo, self.wavelengths) @ projection.T
