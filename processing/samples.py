"""Scattered gonio samples on their way into bins: the input checks every ``from_samples``
shares (:meth:`processing.matrix.BRDFMatrix.from_samples`,
:meth:`processing.isotropic.IsotropicTable.from_samples`,
:meth:`processing.scattered.ScatteredBRDF.from_samples`), and the per-bin mean and variance
of the samples binned (the matrix's cells, the table's bins).

A sample is a light and a view direction in degrees (φi, θi, φo, θo) and a reading f_r
[1/sr] — one channel, or C channels as a row — with, optionally, the variance of the reading.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .geometry import zenith_limit_deg

__all__ = ["ANGLE_NAMES", "checked_samples", "bin_sums", "binned_mean_and_m2", "variance_of_mean"]

#: The four angle arrays of the samples [deg], by their keyword names.
ANGLE_NAMES = ("phi_i_deg", "theta_i_deg", "phi_o_deg", "theta_o_deg")


def checked_samples(who: str, phi_i_deg: npt.ArrayLike, theta_i_deg: npt.ArrayLike, phi_o_deg: npt.ArrayLike,
                    theta_o_deg: npt.ArrayLike, values: npt.ArrayLike, *, max_zenith_deg: float,
                    variances: npt.ArrayLike | None = None, channels: bool = False,
                    within: str = "the limit") -> dict[str, npt.NDArray[np.float64]]:
    """The samples as float64 arrays by name (the four angles, ``values`` and, when given,
    ``variances``), after the checks they all need; a ValueError starting with ``who`` otherwise.

    Checked, in this order: the zenith limit (in (0, 90]); ``values`` of shape (S,) — or (S, C)
    with ``channels``; each angle of shape (S,); ``variances`` of the shape of ``values``;
    every entry finite (naming the array, the count and the first sample); no negative
    variance; θi and θo in [0, ``max_zenith_deg``] (``within``: what the limit is the limit of,
    for the message). What a caller needs beyond these (at least one sample, its own options)
    it checks itself.
    """
    zmax = zenith_limit_deg(max_zenith_deg, who)
    x = np.asarray(values, dtype=np.float64)
    if channels and (x.ndim not in (1, 2) or (x.ndim == 2 and x.shape[1] == 0)):
        raise ValueError(f"{who}: values has shape {x.shape}; expected (S,) or (S, C)")
    if not channels and x.ndim != 1:
        raise ValueError(f"{who}: values has shape {x.shape}; expected (S,) — one channel (reconstruct colour "
                         "channel by channel)")
    arrays = {name: np.asarray(a, dtype=np.float64)
              for name, a in zip(ANGLE_NAMES, (phi_i_deg, theta_i_deg, phi_o_deg, theta_o_deg))}
    like = "like values (1-D)" if x.ndim == 1 else "like values' first axis (1-D)"
    for name, a in arrays.items():
        if a.shape != x.shape[:1]:
            raise ValueError(f"{who}: {name} has shape {a.shape}; expected one value per sample, shape {x.shape[:1]} "
                             f"{like}")
    arrays["values"] = x
    if variances is not None:
        v = np.asarray(variances, dtype=np.float64)
        if v.shape != x.shape:
            raise ValueError(f"{who}: variances has shape {v.shape}; expected the shape of values, {x.shape}")
        arrays["variances"] = v
    for name, a in arrays.items():
        bad = _per_sample(~np.isfinite(a))
        if bad.any():
            s = int(np.argmax(bad))
            raise ValueError(f"{who}: {name} has {int(bad.sum())} non-finite entries, first at sample {s} ({a[s]!r}); "
                             "expected finite numbers")
    if variances is not None:
        bad = _per_sample(arrays["variances"] < 0)
        if bad.any():
            s = int(np.argmax(bad))
            raise ValueError(f"{who}: {int(bad.sum())} negative variances, first at sample {s} "
                             f"({arrays['variances'][s]!r}); expected >= 0")
    for which in ("i", "o"):
        t = arrays[f"theta_{which}_deg"]
        outside = (t < 0) | (t > zmax)
        if outside.any():
            s = int(np.argmax(outside))
            raise ValueError(f"{who}: {int(outside.sum())} sample(s) have theta_{which}_deg outside [0, {zmax:g}] "
                             f"(first: sample {s}, {t[s]!r} deg); expected zenith angles within {within}")
    return arrays


def _per_sample(flags: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    """(S,) from per-entry flags (S,) or (S, C): a sample is flagged when any of its channels is."""
    return np.any(flags, axis=1) if flags.ndim == 2 else flags


def bin_sums(cell: npt.NDArray[np.int64], rows: npt.NDArray[np.float64], n_bins: int) -> npt.NDArray[np.float64]:
    """Per-bin sums (bins, C) of per-sample rows (S, C) falling into bins ``cell`` (S,)."""
    return np.stack([np.bincount(cell, weights=rows[:, c], minlength=n_bins) for c in range(rows.shape[1])], axis=1)


def binned_mean_and_m2(cell: npt.NDArray[np.int64], rows: npt.NDArray[np.float64],
                       count: npt.NDArray[np.int64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Per-bin mean (NaN in an empty bin) and M2 = Σ(x − mean)² (bins, C) of the rows (S, C)
    binned into ``cell`` (S,), ``count`` (bins,) samples per bin; in two passes.

    The mean is the plain one refined by the mean of the deviations from it (the second pass
    of a corrected two-pass algorithm). For a bin of identical values c the refinement makes
    the mean exactly c: the first mean m₁ is within a few ulps of c, so d = c − m₁ is exact
    (Sterbenz) and a small multiple of ulp(c); n·d, (n·d)/n and m₁ + d are then exact too. So
    a constant bin has M2 = 0 exactly; and M2 never comes from Σx² − n·x̄², which cancels
    for large offsets (1e8 + small noise).
    """
    n_bins = count.size
    measured = (count > 0)[:, None]
    safe = np.where(measured[:, 0], count, 1).astype(np.float64)[:, None]
    mean = np.where(measured, bin_sums(cell, rows, n_bins) / safe, np.nan)
    dev = rows - mean[cell]
    mean = mean + np.where(measured, bin_sums(cell, dev, n_bins) / safe, 0.0)
    dev = rows - mean[cell]
    return mean, bin_sums(cell, dev * dev, n_bins)


def variance_of_mean(count: npt.ArrayLike, m2: np.ndarray, variance_sum: np.ndarray | None = None) -> np.ndarray:
    """Variance of the mean of ``count`` (bins,) samples per bin, (bins,) or (bins, C) like
    ``m2``: Σv/n² from the sums of given per-sample variances ``variance_sum``, else
    s²/n = M2/(n(n − 1)) from the spread; NaN where it cannot be estimated (no sample; one
    sample and no given variance)."""
    n = np.asarray(count, dtype=np.float64)
    if variance_sum is not None:
        n = n.reshape(n.shape + (1,) * (variance_sum.ndim - n.ndim))
        return np.divide(variance_sum, n * n, out=np.full(variance_sum.shape, np.nan), where=n > 0)
    n = n.reshape(n.shape + (1,) * (m2.ndim - n.ndim))
    return np.divide(m2, n * (n - 1), out=np.full(m2.shape, np.nan), where=n > 1)
