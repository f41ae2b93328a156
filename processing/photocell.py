"""Photocell readings -> BRDF values, against dark and white references.

A photocell reading at configuration (ωi, ωo) is I = k·E⊥(t)·cos θi·∫_Ω f_r dω + D(t): a
constant k (responsivity × viewed area), the lamp's irradiance E⊥ at time t, the aperture
Ω, and the dark signal D. A white reference — a Lambertian of reflectance ρ_w (Spectralon)
measured at incidence θw — reads W = k·E⊥(t_w)·cos θw·(ρ_w/π)·Ω + D. So

    f_r = (I − D(t)) / (W(t) − D(t)) · (ρ_w/π) · cos θw / cos θi

is the BRDF averaged over the aperture, independent of k, Ω and the lamp's absolute power.
The lamp's drift is corrected by interpolating the white references linearly in time (and
the darks likewise), so references should bracket the samples; outside them the nearest
reference is used. ``whites`` may be any object with ``at(t_s) -> (value, sem)``, e.g. a
fitted lamp-drift model (:class:`calibration.radiometric.DriftModel`).

A white standard that is not Lambertian (Spectralon departs from ρ_w/π by several per cent
away from normal incidence) enters through its reflectance factor at the white
measurement's geometry: ``white_brf(θw_i, θw_o)`` replaces ρ_w, f_w = R(θw_i, θw_o)/π
(:class:`calibration.flatfield.WhiteReference` is such a callable).

A white level measured beforehand (``white_mode = "calibration"``, no standard in the beam
during the run): :class:`DriftFollowedWhite` gives W(t) − D(t) from that level and the
sample's own readings S(t) at one fixed configuration, (W_cal − D_cal)·(S(t) − D(t))/(S(t₀) −
D(t₀)); it is already dark-subtracted, so it goes in with ``white_darks=NO_DARK``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

import numpy as np
import numpy.typing as npt

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReferenceSeries:
    """References over time: times [s] (k,), mean readings (k,), standard errors (k,)."""

    t_s: np.ndarray
    value: np.ndarray
    sem: np.ndarray

    @classmethod
    def from_repeats(cls, t_s: npt.ArrayLike, readings: npt.ArrayLike) -> "ReferenceSeries":
        r = np.atleast_2d(np.asarray(readings, dtype=float))
        n = r.shape[1]
        sem = r.std(axis=1, ddof=1) / np.sqrt(n) if n > 1 else np.zeros(len(r))
        order = np.argsort(np.asarray(t_s, dtype=float))
        return cls(np.asarray(t_s, dtype=float)[order], r.mean(axis=1)[order], sem[order])

    def at(self, t_s: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Linear interpolation in time (nearest value outside the series)."""
        if len(self.t_s) == 0:
            raise ValueError("no reference measurements")
        t = np.asarray(t_s, dtype=float)
        return np.interp(t, self.t_s, self.value), np.interp(t, self.t_s, self.sem)


#: A white series that is already dark-subtracted takes this as its ``white_darks``.
NO_DARK = ReferenceSeries(np.zeros(1), np.zeros(1), np.zeros(1))


@dataclass(frozen=True)
class DriftFollowedWhite:
    """The white at time t from a level measured beforehand and drift readings on the sample.

    ``at(t)`` = level · (S(t) − D(t)) / (S(t₀) − D(t₀)), dark-subtracted (module notes), with
    its standard error: the relative errors of the level, of S(t) − D(t) and of S(t₀) − D(t₀)
    added in quadrature (at t = t₀ the two drift terms are one reading counted twice: a
    conservative bound).

    level, level_sem : W_cal − D_cal and its standard error; drift : the drift readings
    (raw), anything with ``at``; darks : the dark series (None: nothing subtracted); t0_s :
    the time the level is carried to (the first drift reading).
    """

    level: float
    level_sem: float
    drift: ReferenceSeries
    darks: ReferenceSeries | None
    t0_s: float

    def _net(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, s_sem = self.drift.at(t)
        if self.darks is None or not len(self.darks.t_s):
            return np.asarray(s, dtype=float), np.asarray(s_sem, dtype=float)
        d, d_sem = self.darks.at(t)
        return s - d, np.hypot(s_sem, d_sem)

    def at(self, t_s: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        net, net_sem = self._net(np.asarray(t_s, dtype=float))
        net0, net0_sem = (float(np.ravel(v)[0]) for v in self._net(np.array([self.t0_s])))
        if not (net0 > 0 and np.all(np.isfinite(net) & (net > 0))):
            raise ValueError("the drift readings on the sample read no more than the dark signal: the lamp cannot be "
                             "followed there; choose a reference.white_config_deg where the sample reflects light")
        value = self.level * net / net0
        rel = np.sqrt((self.level_sem / self.level) ** 2 + (net_sem / net) ** 2 + (net0_sem / net0) ** 2)
        return value, value * rel


@dataclass(frozen=True)
class PhotocellBRDF:
    """f_r [1/sr] per sample with its standard uncertainty, and which samples are usable."""

    f_r: np.ndarray
    sigma: np.ndarray
    valid: np.ndarray


def photocell_brdf(readings: npt.ArrayLike, t_s: npt.ArrayLike, theta_i_deg: npt.ArrayLike, *, whites: ReferenceSeries,
                   darks: ReferenceSeries | None, white_reflectance: float | None = None, white_theta_i_deg: float,
                   white_darks: ReferenceSeries | None = None,
                   white_brf: Callable[[float, float], npt.ArrayLike] | None = None,
                   white_theta_o_deg: float | None = None) -> PhotocellBRDF:
    """BRDF values from photocell readings (see the module notes).

    Parameters
    ----------
    readings : array (n, repeats)
        Raw readings [A or W] per sample and repeat.
    t_s : array (n,)
        Hardware time of each sample [s].
    theta_i_deg : array (n,)
        Incidence zenith of each sample [deg].
    whites, darks : ReferenceSeries
        White references (raw, dark not yet subtracted) and dark readings over time. Without
        darks (a detector that is dark-corrected itself) D = 0.
    white_reflectance : float
        ρ_w of the white standard, in (0, 1] (a Lambertian white); give it or ``white_brf``.
    white_theta_i_deg : float
        Incidence zenith of the white measurement [deg].
    white_brf : callable (theta_i_deg, theta_o_deg) -> float, optional
        Reflectance factor of the white standard (e.g. a Spectralon BRF table), evaluated
        at the white measurement's (``white_theta_i_deg``, ``white_theta_o_deg``); in place
        of the constant ``white_reflectance``.
    white_theta_o_deg : float, optional
        Viewing zenith of the white measurement [deg]; required with ``white_brf``.

    Returns
    -------
    PhotocellBRDF
        ``valid`` is False where the reading is not finite or the light came in at or below
        the horizon; f_r and sigma are NaN there (never inf).
    """
    r = np.atleast_2d(np.asarray(readings, dtype=float))
    t = np.asarray(t_s, dtype=float)
    cos_i = np.cos(np.radians(np.asarray(theta_i_deg, dtype=float)))
    if (white_reflectance is None) == (white_brf is None):
        raise ValueError("give the white standard's reflectance as white_reflectance (a constant) or white_brf "
                         "(a function of the angles), not both or neither")
    if white_brf is not None:
        if white_theta_o_deg is None:
            raise ValueError("white_brf needs white_theta_o_deg, the viewing zenith of the white measurement")
        rho = float(np.asarray(white_brf(white_theta_i_deg, white_theta_o_deg)))
        if not (np.isfinite(rho) and rho > 0):
            raise ValueError(f"white_brf({white_theta_i_deg!r}, {white_theta_o_deg!r}) = {rho!r}: "
                             "expected a reflectance factor > 0")
    else:
        assert white_reflectance is not None  # exactly one of the two was given (checked above)
        rho = white_reflectance
        if not 0 < rho <= 1:
            raise ValueError(f"white reflectance {white_reflectance!r} must lie in (0, 1]")
    cos_w = np.cos(np.radians(white_theta_i_deg))
    if cos_w <= 1e-9:
        raise ValueError(f"white reference incidence {white_theta_i_deg!r} deg must be above the horizon")
    finite = np.all(np.isfinite(r), axis=1)  # a NaN/inf reading makes its sample unusable, silently never
    r = np.where(finite[:, None], r, 0.0)
    n_rep = r.shape[1]
    mean = r.mean(axis=1)
    # one repeat says nothing about the noise: NaN, not a (falsely exact) 0
    sem = r.std(axis=1, ddof=1) / np.sqrt(n_rep) if n_rep > 1 else np.full(len(r), np.nan)
    dark, dark_sem = darks.at(t) if darks is not None and len(darks.t_s) else (np.zeros_like(t), np.zeros_like(t))
    w_raw, w_sem = whites.at(t)
    wd = white_darks or darks
    w_dark, w_dark_sem = wd.at(t) if wd is not None and len(wd.t_s) else (np.zeros_like(t), np.zeros_like(t))
    white = w_raw - w_dark
    if np.any(np.isfinite(white) & (white <= 0)):
        raise ValueError("the white reference reads no more than the dark signal: "
                         "is the lamp on, the reference in place, the detector saturated?")
    signal = mean - dark
    scale = rho / np.pi * cos_w
    valid = finite & np.isfinite(signal) & np.isfinite(white) & (cos_i > 1e-9)
    safe_cos = np.where(valid, cos_i, 1.0)
    white = np.where(valid, white, 1.0)
    f = np.where(valid, signal / white * scale / safe_cos, np.nan)
    rel_w = np.hypot(w_sem, w_dark_sem) / white
    sig_signal = np.hypot(sem, dark_sem)
    sigma = np.where(valid, np.hypot(sig_signal / white, np.abs(signal / white) * rel_w) * scale / safe_cos, np.nan)
    return PhotocellBRDF(f, sigma, valid)
