"""Spectra sampled at wavelength nodes: the CIE 1931 observer, luminance, linear sRGB, and a
smooth three-band upsampling of linear sRGB to reflectance spectra.

A *node spectrum* is a value per wavelength node λ0 < … < λn−1 [nm], read between the nodes
by linear interpolation and beyond the ends as the end value — exactly how Mitsuba 3 and
pbrt-v4 read the ``spectra`` of an RGL ``.bsdf`` file (:mod:`processing.rgl_bsdf`) at the
wavelengths they sample (360–830 nm). Every projection below integrates that interpolant
over :data:`VISIBLE_NM` on a 1 nm grid.

Observer. The CIE 1931 2° colour-matching functions x̄, ȳ, z̄ in the multi-lobe Gaussian
form of Wyman, Sloan & Shirley 2013 ("Simple Analytic Approximations to the CIE XYZ Color
Matching Functions", JCGT 2(2), their eq. 2; within a few % of the tabulated CIE data,
which is all a reflectance upsampling needs). Luminance of a node spectrum s: the
ȳ-weighted mean ∫ s ȳ dλ / ∫ ȳ dλ, so a flat spectrum's luminance is its value.

RGB. Linear sRGB of a reflectance spectrum s under an equal-energy illuminant, white-
balanced so that the flat spectrum 1 is (1, 1, 1): rgb = diag(1/w) · M · ∫ s x̄ȳz̄ dλ with
M the XYZ → linear sRGB matrix (IEC 61966-2-1) and w = M · ∫ x̄ȳz̄ dλ.

Upsampling (:class:`RGBUpsampling`). Three smooth bands — blue, green, red — that sum to 1
at every wavelength: logistic steps of width :data:`BAND_WIDTH_NM` at :data:`BAND_EDGES_NM`.
The spectrum of an rgb is Σ_k c_k band_k(λ) with the coefficients c = A · rgb, where A is
the inverse of the 3 × 3 matrix of the bands' own rgb (the projection above, of the bands
sampled at the nodes and read as node spectra). Hence (a) projecting the upsampled spectrum
returns the rgb exactly (to rounding), (b) a grey (ρ, ρ, ρ) becomes the flat spectrum ρ —
so a colourless BRDF is exported as the one-channel case is — and (c) the spectrum lies
between the smallest and the largest c_k, hence is >= 0 wherever c >= 0. The edges are
where A is least negative at 10 nm band width (the sRGB primaries' coefficients >= −0.04);
colours beyond that (saturated primaries) get small negative values, which
:meth:`RGBUpsampling.spectra` clamps to 0 (the renderer would otherwise carry negative
reflectance; pbrt-v4 clamps them itself) — the only case where (a) is not exact.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["cie1931_xyz", "luminance_weights", "rgb_projection", "RGBUpsampling", "VISIBLE_NM",
           "XYZ_TO_LINEAR_SRGB", "BAND_EDGES_NM", "BAND_WIDTH_NM"]

#: The wavelength range renderers sample and the projections integrate over [nm].
VISIBLE_NM = (360.0, 830.0)
#: XYZ -> linear sRGB (D65 primaries; IEC 61966-2-1).
XYZ_TO_LINEAR_SRGB = np.array([[3.2404542, -1.5371385, -0.4985314],
                               [-0.9692660, 1.8760108, 0.0415560],
                               [0.0556434, -0.2040259, 1.0572252]])
#: Blue | green and green | red edges of the upsampling bands [nm] (module notes).
BAND_EDGES_NM = (486.0, 588.0)
#: Width (logistic scale) of the band edges [nm].
BAND_WIDTH_NM = 10.0

_FINE_NM = np.arange(VISIBLE_NM[0], VISIBLE_NM[1] + 0.5, 1.0)


def _lobe(lam: np.ndarray, mu: float, s_below: float, s_above: float) -> np.ndarray:
    s = np.where(lam < mu, s_below, s_above)
    return np.exp(-0.5 * ((lam - mu) / s) ** 2)


def cie1931_xyz(wavelengths_nm: npt.ArrayLike) -> np.ndarray:
    """x̄, ȳ, z̄ (..., 3) at the wavelengths [nm]: Wyman, Sloan & Shirley 2013's fit (module notes)."""
    lam = np.asarray(wavelengths_nm, dtype=np.float64)
    x = (1.056 * _lobe(lam, 599.8, 37.9, 31.0) + 0.362 * _lobe(lam, 442.0, 16.0, 26.7)
         - 0.065 * _lobe(lam, 501.1, 20.4, 26.2))
    y = 0.821 * _lobe(lam, 568.8, 46.9, 40.5) + 0.286 * _lobe(lam, 530.9, 16.3, 31.1)
    z = 1.217 * _lobe(lam, 437.0, 11.8, 36.0) + 0.681 * _lobe(lam, 459.0, 26.0, 13.8)
    return np.stack([x, y, z], axis=-1)


def check_wavelengths(wavelengths_nm: npt.ArrayLike, what: str = "wavelengths") -> np.ndarray:
    lam = np.asarray(wavelengths_nm, dtype=np.float64)
    if lam.ndim != 1 or lam.size < 1 or not np.all(np.isfinite(lam)) or np.any(np.diff(lam) <= 0) or np.any(lam <= 0):
        raise ValueError(f"{what}: expected a 1-D array of increasing positive wavelengths [nm], "
                         f"got {np.asarray(wavelengths_nm)!r}")
    return lam


def _hat_weights(wavelengths_nm: npt.ArrayLike) -> np.ndarray:
    """(fine, n): the node spectra's interpolation weights on the 1 nm grid (ends held)."""
    lam = check_wavelengths(wavelengths_nm)
    eye = np.eye(lam.size)
    if lam.size == 1:
        return np.ones((_FINE_NM.size, 1))
    return np.stack([np.interp(_FINE_NM, lam, eye[k]) for k in range(lam.size)], axis=1)


def luminance_weights(wavelengths_nm: npt.ArrayLike) -> np.ndarray:
    """(n,): luminance of a node spectrum s is ``weights @ s`` (the ȳ-weighted mean); they sum to 1."""
    ybar = cie1931_xyz(_FINE_NM)[:, 1]
    w = ybar @ _hat_weights(wavelengths_nm)
    return w / np.sum(w)


def rgb_projection(wavelengths_nm: npt.ArrayLike) -> np.ndarray:
    """(3, n): linear sRGB of a node spectrum s (reflectance, equal-energy white) is ``P @ s`` (module notes)."""
    xyz = cie1931_xyz(_FINE_NM).T @ _hat_weights(wavelengths_nm)  # (3, n), the 1 nm sums
    rgb = XYZ_TO_LINEAR_SRGB @ xyz
    white = rgb.sum(axis=1)  # the flat spectrum 1
    return rgb / white[:, None]


class RGBUpsampling:
    """Linear sRGB -> node spectra at ``wavelengths_nm`` by three smooth bands (module notes).

    Attributes
    ----------
    wavelengths : array (n,)
    bands : array (n, 3)
        Red, green, blue band values at the nodes (each row sums to 1).
    coefficients : array (3, 3)
        A: band coefficients c = A @ rgb.
    basis : array (n, 3)
        The spectra of pure R, G, B: ``bands @ coefficients``.
    """

    def __init__(self, wavelengths_nm: npt.ArrayLike) -> None:
        lam = check_wavelengths(wavelengths_nm)
        if lam.size < 3:
            raise ValueError(f"RGBUpsampling: an RGB spectrum needs at least 3 wavelengths, got {lam.size}")
        self.wavelengths = lam
        blue_green, green_red = BAND_EDGES_NM
        blue = 1.0 / (1.0 + np.exp((lam - blue_green) / BAND_WIDTH_NM))
        red = 1.0 / (1.0 + np.exp(-(lam - green_red) / BAND_WIDTH_NM))
        self.bands = np.stack([red, 1.0 - red - blue, blue], axis=1)
        self.projection = rgb_projection(lam)
        self.coefficients = np.linalg.inv(self.projection @ self.bands)
        self.basis = self.bands @ self.coefficients

    def spectra(self, rgb: npt.ArrayLike) -> np.ndarray:
        """Node spectra (..., n) of linear sRGB values (..., 3), negative values clamped to 0."""
        rgb = np.asarray(rgb, dtype=np.float64)
        if rgb.shape[-1:] != (3,):
            raise ValueError(f"RGBUpsampling.spectra: expected rgb of shape (..., 3), got {rgb.shape}")
        return np.maximum(rgb @ self.basis.T, 0.0)
