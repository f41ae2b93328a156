"""The lamp-drift model of a campaign: a ``drift`` calibration (:mod:`calibration.files`).

The periodic white references W(t) of a campaign follow the lamp. A line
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

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from drivers.config import Table

from .files import CalibrationError, CalibrationFile, read_calibration, write_calibration

log = logging.getLogger(__name__)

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
        raise CalibrationError(f"{where}: {names[k]} at t = {t[k]:.1f} s has no usable reading ({r[k].tolist()}): "
                               "the white reference is saturated or over range; "
                               "use a shorter exposure or a higher range")
    y = r.mean(axis=1)
    if np.any(y <= 0):
        k = int(np.argmax(y <= 0))
        raise CalibrationError(f"{where}: {names[k]} at t = {t[k]:.1f} s reads {y[k]:.4g} {unit}: "
                               "expected a positive signal (light on, reference in place?)")
    span = float(np.ptp(t))
    if not span > 0:
        raise CalibrationError(f"{where}: every white reference was taken at t = {t[0]:g} s; "
                               "a drift needs them spread in time")
    sem = r.std(axis=1, ddof=1) / np.sqrt(r.shape[1]) if r.shape[1] > 1 else np.zeros(len(t))
    order = np.argsort(t)
    t, y, sem, names = t[order], y[order], sem[order], [names[k] for k in order]
    # weights from the stated errors where every white has one; else equal weights
    w = 1.0 / sem**2 if np.all(sem > 0) else np.ones(len(t))
    t0 = float(t[0])
    params, chi2 = (_fit_line if model == "linear" else _fit_spline)((t - t0) / span, y, w, sem, span)
    drift = DriftModel(model, t, y, sem, t0, span, params, chi2, unit, tuple(names))
    log.info("lamp drift (%s): %+.3f %%/h, peak-to-peak %.3f %% over %.2f h, residual %.3f %% rms (chi2/dof %.2f)",
             model, drift.drift_percent_per_h, drift.peak_to_peak_percent, span / 3600, drift.residual_rms_percent,
             chi2)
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
