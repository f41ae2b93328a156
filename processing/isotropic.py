"""Isotropic BRDF tables from measurements: samples binned in Rusinkiewicz's (θh, θd, φd).

An isotropic BRDF does not depend on φh (a common rotation of ωi and ωo about n leaves the
half vector's zenith and the difference vector, taken in the half vector's frame, as they
are), so three angles describe it (:func:`processing.geometry.half_diff_angles`). An
:class:`IsotropicTable` is the MERL layout (:mod:`processing.merl`) at any resolution:

- ``n_h`` bins of θh uniform in √θh over [0, 90°] (they crowd towards the specular peak):
  bin i covers θh ∈ [(i/n_h)², ((i + 1)/n_h)²) · 90°, centre ((i + ½)/n_h)² · 90°;
- ``n_d`` bins of θd uniform over [0, 90°], centre (j + ½)/n_d · 90°;
- ``n_p`` bins of φd uniform over [0, 180°) when reciprocity is declared — φd < 0 is folded
  to φd + 180° as MERL does — or over [0, 360°) when it is not; centre (k + ½)·P/n_p.

Bin centres are turned into directions with φh = 0 (:func:`processing.geometry.half_diff_to_directions`),
as :func:`processing.merl.bin_centre_directions` does.

Symmetries (what is claimed, and why)
-------------------------------------
- **Isotropy** is the premise of the table (φh is dropped when binning).
- **Reciprocity** (``reciprocal=True``, the default): swapping ωi and ωo keeps h and maps d
  to its reflection through h, i.e. rotates d by 180° about h: (θh, θd, φd) → (θh, θd, φd + π).
  It is applied as the fold: each bin over [0, 180°) pools the samples of φd and φd + 180°,
  which are then simply MEASURED. Nothing else follows from isotropy and reciprocity:
  rotations about n preserve the *signed* relative azimuth φo − φi, and reciprocity maps
  (θi, θo, φo − φi) to (θo, θi, φi − φo), swapping the zeniths too — so the mirror symmetry
  φd ↔ −φd (reflection of the configuration in a plane through n and h; with the fold,
  φd ↔ 180° − φd) is **not** implied. It holds for every model of :mod:`processing.models`
  (they see φ only through dot products) but not for, e.g., an isotropic distribution of
  chiral (helical) microstructures. It is therefore a separate declaration, ``mirror=True``,
  which fills a bin nobody measured from its mirror bin n_p − 1 − k (exact: the φd bins are
  uniform, and φd → P − φd maps bin k onto bin n_p − 1 − k) with state SYMMETRY.
- At θh = 0 (h = n) and at θd = 0 (ωi = ωo) isotropy makes f independent of φd — but only
  on those measure-zero sets, not across a bin of finite width, so no bin is filled from it.

Bin states (:class:`processing.matrix.CellState`, the conventions of
:meth:`processing.matrix.BRDFMatrix.from_samples`): MEASURED — the mean of the samples in the
bin; SYMMETRY — copied from its mirror bin (``mirror=True``); MISSING — no data (NaN);
EMPTY — structurally empty: the bin centre's ωi or ωo is at or below the horizon or beyond
the table's ``max_zenith_deg``, and no sample fell into it (value 0; ωi·n and ωo·n are
cos θh cos θd ∓ sin θh sin θd cos φd, so at φd = 0 the bins with θh + θd > 90° are empty).

Evaluation (:meth:`IsotropicTable.eval`, the :class:`processing.models.BRDF` contract):
multilinear interpolation between bin centres in (√θh index, θd, φd), φd periodic (period
180° with the fold, 360° without), θh and θd clamped to the first and last centres. Bins
without a value (MISSING, EMPTY) are left out and the weights of the others renormalized;
where no corner with a positive weight has a value the result is NaN (no data near there).
NaN is also returned where ωi or ωo is beyond ``max_zenith_deg`` but above the horizon.
``interpolation="nearest"`` returns the value of the bin the configuration falls into (NaN
where it has none).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import numpy.typing as npt

from .geometry import (
    ZENITH_SLACK,
    half_diff_angles,
    half_diff_to_directions,
    spherical_to_vector,
    zenith_limit_deg,
    zenith_limit_rad,
)
from .matrix import CellState
from .models import BRDF
from .samples import bin_sums, binned_mean_and_m2, checked_samples, variance_of_mean

__all__ = ["IsotropicTable", "INTERPOLATIONS"]

log = logging.getLogger(__name__)

#: Evaluation modes of an :class:`IsotropicTable`.
INTERPOLATIONS = ("linear", "nearest")
#: Queries evaluated per batch (8 corners × channels of temporaries each).
_BATCH = 200_000

_NAME = "IsotropicTable.from_samples"


def _check_shape(shape: Any) -> tuple[int, int, int]:
    try:
        dims: tuple[Any, ...] = tuple(shape)
    except TypeError:
        dims = ()
    if len(dims) != 3 or any(isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 1 for d in dims):
        raise ValueError(f"IsotropicTable: shape must be three integers (n_h, n_d, n_p) >= 1, got {shape!r}")
    n_h, n_d, n_p = (int(d) for d in dims)
    return n_h, n_d, n_p


class IsotropicTable(BRDF):
    """A measured isotropic BRDF binned in (θh, θd, φd) — the MERL layout at any resolution
    (module notes) — usable as a BRDF.

    Build one with :meth:`from_samples` (measurements) or :meth:`from_model` (a model at
    the bin centres). ``eval(wi, wo)`` follows :class:`processing.models.BRDF`: unit vectors
    (..., 3) in, f_r [1/sr] out ((...) or (..., C)), 0 at or below the horizon, NaN for NaN
    directions; between bins see the module notes.

    Attributes
    ----------
    shape : (n_h, n_d, n_p)
    values : ndarray shape + (C,) or shape, float64
        Mean f_r [1/sr] per bin; NaN where MISSING, 0 where EMPTY.
    count : ndarray shape, int64
        Samples averaged into the value (a SYMMETRY bin: its mirror bin's count; MISSING,
        EMPTY: 0; :meth:`from_model`: 1).
    variance : ndarray like values, float64
        Variance of the mean [(1/sr)²]: Σ vₛ/n² from given per-sample variances, else s²/n
        from the spread (s² with n − 1, two passes); NaN where it cannot be estimated (one
        sample, no given variance) and where MISSING or EMPTY; 0 from :meth:`from_model`.
    state : ndarray shape, uint8
        :class:`processing.matrix.CellState` per bin.
    reciprocal, mirror : bool
        The declared symmetries (module notes).
    max_zenith_deg : float
        The zenith limit on ωi and ωo [deg].
    interpolation : {"linear", "nearest"}
        How :meth:`eval` reads between bins (:meth:`with_interpolation` for the other one).
    n_samples : int
        Samples binned.
    """

    albedo_space = "half"
    #: Measured data promise nothing about ∫ f cos θo dωo.
    energy_conserving = False

    def __init__(self, values: npt.ArrayLike, count: npt.ArrayLike, variance: npt.ArrayLike, state: npt.ArrayLike, *,
                 reciprocal: bool = True, mirror: bool = False, max_zenith_deg: float = 90.0,
                 interpolation: str = "linear", n_samples: int = 0, name: str = "") -> None:
        state = np.array(state, dtype=np.uint8)  # copies: frozen below
        shape = _check_shape(state.shape)
        values = np.array(values, dtype=np.float64)
        if values.shape[:3] != shape or values.ndim not in (3, 4):
            raise ValueError(f"IsotropicTable: values have shape {values.shape}; expected {shape} or {shape} + (C,)")
        count = np.array(count, dtype=np.int64)
        variance = np.array(variance, dtype=np.float64)
        if count.shape != shape or variance.shape != values.shape:
            raise ValueError(f"IsotropicTable: count {count.shape} and variance {variance.shape} must have the shapes "
                             f"{shape} and {values.shape}")
        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"IsotropicTable: interpolation must be one of {', '.join(INTERPOLATIONS)}; "
                             f"got {interpolation!r}")
        self.shape = shape
        self.values, self.count, self.variance, self.state = values, count, variance, state
        for a in (values, count, variance, state):
            a.flags.writeable = False
        self.reciprocal = bool(reciprocal)
        self.mirror = bool(mirror)
        self.max_zenith_deg = zenith_limit_deg(max_zenith_deg, "IsotropicTable")
        self.interpolation = interpolation
        self.n_samples = int(n_samples)
        self.name = name
        self.channels = None if values.ndim == 3 else values.shape[3]
        self._params = {}
        flat = values.reshape(int(np.prod(shape)), -1)  # (bins, C'): one gather per corner
        self._available = ((state == CellState.MEASURED) | (state == CellState.SYMMETRY)).reshape(-1)
        self._flat = np.where(self._available[:, None], flat, 0.0)

    # -- layout -------------------------------------------------------------------------------
    @property
    def period(self) -> float:
        """The φd range [rad]: π with the reciprocity fold, 2π without."""
        return np.pi if self.reciprocal else 2 * np.pi

    @property
    def available(self) -> np.ndarray:
        """Boolean shape: True where the bin has a value (MEASURED or SYMMETRY)."""
        return self._available.reshape(self.shape)

    def fraction(self, state: CellState) -> float:
        """Fraction of the bins in ``state``."""
        return float(np.count_nonzero(self.state == state)) / self.state.size

    @staticmethod
    def centre_angles(shape: tuple[int, int, int],
                      reciprocal: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(θh, θd, φd) [rad] of the bin centres along each axis (module notes)."""
        n_h, n_d, n_p = _check_shape(shape)
        period = np.pi if reciprocal else 2 * np.pi
        return (((np.arange(n_h) + 0.5) / n_h) ** 2 * (np.pi / 2), (np.arange(n_d) + 0.5) / n_d * (np.pi / 2),
                (np.arange(n_p) + 0.5) / n_p * period)

    @classmethod
    def centres(cls, shape: tuple[int, int, int], reciprocal: bool = True,
                max_zenith_deg: float = 90.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ωi, ωo (shape + (3,)) at every bin centre (φh = 0) and ``valid`` (shape): False
        where the bin is structurally empty."""
        th, td, pd = cls.centre_angles(shape, reciprocal)
        th, td, pd = np.meshgrid(th, td, pd, indexing="ij")
        wi, wo = half_diff_to_directions(th, 0.0, td, pd)
        limit = zenith_limit_rad(zenith_limit_deg(max_zenith_deg, "IsotropicTable"))
        valid = (wi[..., 2] > 0) & (wo[..., 2] > 0)
        for w in (wi, wo):
            valid &= np.arctan2(np.hypot(w[..., 0], w[..., 1]), w[..., 2]) <= limit + ZENITH_SLACK
        return wi, wo, valid

    def bin_index(self, wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(i_h, i_d, i_p): the bin each direction pair (..., 3) falls into (module notes);
        directions are not checked here."""
        return _bins(self.shape, *_coords(self.shape, self.period, wi, wo))

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def from_samples(cls, phi_i_deg: npt.ArrayLike, theta_i_deg: npt.ArrayLike, phi_o_deg: npt.ArrayLike,
                     theta_o_deg: npt.ArrayLike, values: npt.ArrayLike, *, shape: tuple[int, int, int] = (90, 90, 180),
                     variances: npt.ArrayLike | None = None, reciprocal: bool = True, mirror: bool = False,
                     max_zenith_deg: float = 90.0, interpolation: str = "linear") -> "IsotropicTable":
        """Bin scattered readings into (θh, θd, φd) bins (module notes).

        Parameters
        ----------
        phi_i_deg, theta_i_deg, phi_o_deg, theta_o_deg : array_like (S,)
            Light and view directions of each sample [deg]: φ any finite angle, θ in
            [0, ``max_zenith_deg``].
        values : array_like (S,) or (S, C)
            f_r readings [1/sr], finite; (S, C) for C channels (e.g. R, G, B) measured
            together.
        shape : (n_h, n_d, n_p)
            Bins in θh (√-spaced), θd, φd; MERL's is (90, 90, 180).
        variances : array_like like values, optional
            Per-sample variances [(1/sr)²], finite and >= 0; without them a bin's variance
            comes from the spread of its samples.
        reciprocal : bool
            Declare Helmholtz reciprocity: φd folded to [0, 180°); otherwise the table
            spans φd ∈ [0, 360°).
        mirror : bool
            Declare mirror symmetry φd ↔ −φd (not implied by isotropy and reciprocity;
            module notes): MISSING bins are filled from their mirror bins (SYMMETRY).
        max_zenith_deg : float
            Zenith limit on ωi and ωo [deg], in (0, 90].
        interpolation : {"linear", "nearest"}
            The table's evaluation mode.

        Returns
        -------
        IsotropicTable
            Bins with samples MEASURED (a bin beside the domain's edge whose centre lies
            outside it included, as in BRDFMatrix.from_samples); MISSING bins whose mirror
            bin is measured SYMMETRY (with ``mirror``); EMPTY bins — centre outside the
            domain, no sample — 0; the rest MISSING (NaN).

        Raises
        ------
        ValueError
            On mismatched shapes, non-finite values or angles, θ outside
            [0, max_zenith_deg], negative variances (each naming the array, the count and
            the first offending sample).
        """
        shape = _check_shape(shape)
        zmax = zenith_limit_deg(max_zenith_deg, "IsotropicTable")
        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"{_NAME}: interpolation must be one of {', '.join(INTERPOLATIONS)}; "
                             f"got {interpolation!r}")
        arrays = checked_samples(_NAME, phi_i_deg, theta_i_deg, phi_o_deg, theta_o_deg, values, variances=variances,
                                 max_zenith_deg=zmax, channels=True, within="the table")
        x = arrays["values"]
        wi = spherical_to_vector(np.radians(arrays["theta_i_deg"]), np.radians(arrays["phi_i_deg"]))
        wo = spherical_to_vector(np.radians(arrays["theta_o_deg"]), np.radians(arrays["phi_o_deg"]))
        n_h, n_d, n_p = shape
        n_bins = n_h * n_d * n_p
        period = np.pi if reciprocal else 2 * np.pi
        ih, idd, ip = _bins(shape, *_coords(shape, period, wi, wo))
        cell = (ih * n_d + idd) * n_p + ip
        _, _, valid = cls.centres(shape, reciprocal, zmax)
        x2 = x.reshape(x.shape[0], 1 if x.ndim == 1 else x.shape[1])  # (S, C')
        v2 = arrays["variances"].reshape(x2.shape) if variances is not None else None
        cnt = np.bincount(cell, minlength=n_bins)
        valid = valid.reshape(-1) | (cnt > 0)  # a bin beside the domain's edge whose centre lies outside, with data
        measured = cnt > 0
        mean, m2 = binned_mean_and_m2(cell, x2, cnt)
        var = variance_of_mean(cnt, m2, None if v2 is None else bin_sums(cell, v2, n_bins))

        state = np.where(measured, CellState.MEASURED, CellState.MISSING).astype(np.uint8)
        count = cnt.astype(np.int64)
        if mirror:
            partner = ((np.arange(n_bins) // n_p) * n_p + (n_p - 1 - np.arange(n_bins) % n_p))
            fill = ~measured & measured[partner] & valid
            mean[fill], var[fill], count[fill] = mean[partner[fill]], var[partner[fill]], count[partner[fill]]
            state[fill] = CellState.SYMMETRY
        mean[~valid] = 0.0
        var[~valid] = np.nan
        state[~valid] = CellState.EMPTY
        vshape = shape if x.ndim == 1 else shape + (x.shape[1],)
        table = cls(mean.reshape(vshape), count.reshape(shape), var.reshape(vshape), state.reshape(shape),
                    reciprocal=reciprocal, mirror=mirror, max_zenith_deg=zmax, interpolation=interpolation,
                    n_samples=int(cell.size))
        log.info("%s: %d samples into %s bins: %.1f%% measured, %.1f%% symmetry, %.1f%% missing, %.1f%% "
                 "structurally empty", _NAME, cell.size, "×".join(map(str, shape)),
                 100 * table.fraction(CellState.MEASURED), 100 * table.fraction(CellState.SYMMETRY),
                 100 * table.fraction(CellState.MISSING), 100 * table.fraction(CellState.EMPTY))
        return table

    @classmethod
    def from_model(cls, model: Any, shape: tuple[int, int, int] = (90, 90, 180), *, reciprocal: bool | None = None,
                   max_zenith_deg: float = 90.0, interpolation: str = "linear") -> "IsotropicTable":
        """A model's f_r at the bin centres (φh = 0): every valid bin MEASURED with count 1
        and variance 0 (exact values), structurally empty bins EMPTY.

        ``reciprocal`` defaults to the model's own ``reciprocal`` attribute (True when it has
        none): folding a non-reciprocal model's φd would keep only half of it.

        Raises
        ------
        ValueError
            If the model gives non-finite values at bin centres, or an unexpected shape.
        """
        shape = _check_shape(shape)
        zmax = zenith_limit_deg(max_zenith_deg, "IsotropicTable")
        if reciprocal is None:
            reciprocal = bool(getattr(model, "reciprocal", True))
        f = model.eval if hasattr(model, "eval") else model
        if not callable(f):
            raise TypeError("IsotropicTable.from_model: model must have eval(wi, wo) or be callable, "
                            f"got {type(model).__name__}")
        wi, wo, valid = cls.centres(shape, reciprocal, zmax)
        idx = np.flatnonzero(valid)
        vals = np.asarray(f(wi.reshape(-1, 3)[idx], wo.reshape(-1, 3)[idx]), dtype=np.float64)
        if vals.shape[:1] != idx.shape or vals.ndim > 2:
            raise ValueError(f"IsotropicTable.from_model: model returned shape {vals.shape} "
                             f"for {idx.size} bin centres; expected (pairs,) or (pairs, C)")
        bad = ~np.isfinite(vals)
        if bad.any():
            b = np.unravel_index(idx[np.argwhere(bad)[0][0]], shape)
            raise ValueError(f"IsotropicTable.from_model: model {model!r} gave {int(bad.sum())} non-finite value(s) "
                             f"at bin centres, e.g. bin {tuple(int(i) for i in b)}; expected finite f_r")
        n_bins = int(np.prod(shape))
        out = np.zeros((n_bins,) + vals.shape[1:])
        out[idx] = vals
        variance = np.where(valid.reshape((-1,) + (1,) * (vals.ndim - 1)), 0.0, np.nan) * np.ones_like(out)
        vshape = shape + vals.shape[1:]
        state = np.where(valid, CellState.MEASURED, CellState.EMPTY).astype(np.uint8)
        return cls(out.reshape(vshape), valid.astype(np.int64), variance.reshape(vshape), state,
                   reciprocal=reciprocal, max_zenith_deg=zmax, interpolation=interpolation,
                   n_samples=int(idx.size), name=repr(model))

    @classmethod
    def from_merl(cls, merl: Any, interpolation: str = "linear") -> "IsotropicTable":
        """A MERL table (:class:`processing.merl.MERLBRDF`, or anything with its ``table``) in
        this layout — which is MERL's —
        so that it can be read between its bins: ``interpolation="linear"`` makes a measured
        file a continuous material (a simulated sample seen through an aperture should not
        jump at bin edges), ``"nearest"`` gives MERL's own lookup back.

        Valid bins are MEASURED (count 1, variance unknown: NaN); invalid ones (MERL's
        negative marker) are MISSING, or MEASURED zeros when the MERLBRDF reads them as zero
        (``invalid="zero"``), so the two evaluate alike.
        """
        table = np.moveaxis(np.asarray(merl.table, dtype=np.float64), 0, -1)  # (90, 90, 180, 3)
        bad = np.any(table < 0, axis=-1)
        zero = getattr(merl, "invalid", "nan") == "zero"
        values = np.where(bad[..., None], 0.0 if zero else np.nan, table)
        state = np.where(bad & ~zero, CellState.MISSING, CellState.MEASURED).astype(np.uint8)
        count = (state == CellState.MEASURED).astype(np.int64)
        variance = np.full(values.shape, np.nan)
        return cls(values, count, variance, state, reciprocal=True, max_zenith_deg=90.0, interpolation=interpolation,
                   n_samples=int(count.sum()), name=getattr(merl, "name", "") or "MERL")

    def with_interpolation(self, interpolation: str) -> "IsotropicTable":
        """The same table evaluated in another mode ("linear" or "nearest")."""
        return type(self)(self.values, self.count, self.variance, self.state, reciprocal=self.reciprocal,
                          mirror=self.mirror, max_zenith_deg=self.max_zenith_deg, interpolation=interpolation,
                          n_samples=self.n_samples, name=self.name)

    def __repr__(self) -> str:
        label = f"name={self.name!r}, " if self.name else ""
        return (f"IsotropicTable({label}shape={self.shape}, reciprocal={self.reciprocal}, mirror={self.mirror}, "
                f"interpolation={self.interpolation!r}, measured {self.fraction(CellState.MEASURED):.1%}, "
                f"missing {self.fraction(CellState.MISSING):.1%})")

    # -- evaluation -------------------------------------------------------------------------
    def _eval(self, wi: np.ndarray, wo: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray,
              above: np.ndarray) -> np.ndarray:
        lead = wi.shape[:-1]
        wi, wo = wi.reshape(-1, 3), wo.reshape(-1, 3)
        out: np.ndarray = np.empty((wi.shape[0], self._flat.shape[1]))
        for start in range(0, wi.shape[0], _BATCH):
            sl = slice(start, start + _BATCH)
            out[sl] = self._lookup(wi[sl], wo[sl])
        limit = zenith_limit_rad(self.max_zenith_deg)
        if limit < np.pi / 2:  # above the horizon but beyond the table: no data
            beyond = np.zeros(wi.shape[0], dtype=bool)
            for w in (wi, wo):
                beyond |= np.arctan2(np.hypot(w[:, 0], w[:, 1]), w[:, 2]) > limit + ZENITH_SLACK
            out[beyond & above.reshape(-1)] = np.nan
        out = out.reshape(lead + out.shape[1:])
        return out if self.channels is not None else out[..., 0]

    def _lookup(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """(M, C') values of M direction pairs by the table's interpolation mode."""
        n_h, n_d, n_p = self.shape
        u_h, u_d, u_p = _coords(self.shape, self.period, wi, wo)
        if self.interpolation == "nearest":
            ih, idd, ip = _bins(self.shape, u_h, u_d, u_p)
            cell = (ih * n_d + idd) * n_p + ip
            return np.where(self._available[cell][:, None], self._flat[cell], np.nan)
        # bin centres at the integers; θ clamped to the end centres, φd periodic
        u_h, u_d, u_p = np.clip(u_h - 0.5, 0.0, n_h - 1), np.clip(u_d - 0.5, 0.0, n_d - 1), u_p - 0.5
        h0 = np.minimum(np.floor(u_h).astype(np.int64), max(n_h - 2, 0))
        d0 = np.minimum(np.floor(u_d).astype(np.int64), max(n_d - 2, 0))
        p0 = np.floor(u_p).astype(np.int64)
        fh, fd, fp = u_h - h0, u_d - d0, u_p - p0  # in [0, 1]
        num = np.zeros((wi.shape[0], self._flat.shape[1]))
        den = np.zeros(wi.shape[0])
        for dh, wh in ((0, 1.0 - fh), (1, fh)):
            hh = np.minimum(h0 + dh, n_h - 1)
            for dd, wd in ((0, 1.0 - fd), (1, fd)):
                di = np.minimum(d0 + dd, n_d - 1)
                base = (hh * n_d + di) * n_p
                whd = wh * wd
                for dp, wp in ((0, 1.0 - fp), (1, fp)):
                    cell = base + (p0 + dp) % n_p
                    w = np.where(self._available[cell], whd * wp, 0.0)
                    num += w[:, None] * self._flat[cell]
                    den += w
        has = den > 0
        return np.divide(num, den[:, None], out=np.full(num.shape, np.nan), where=has[:, None])


def _coords(shape: tuple[int, int, int], period: float, wi: np.ndarray,
            wo: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous bin coordinates (u_h, u_d, u_p) of direction pairs (M, 3): bin k spans
    [k, k + 1) (u_h = √(θh/90°)·n_h, u_d = θd/90°·n_d, u_p = (φd mod P)/P·n_p)."""
    n_h, n_d, n_p = shape
    theta_h, _, theta_d, phi_d = half_diff_angles(wi, wo)
    u_h = np.sqrt(np.clip(theta_h / (np.pi / 2), 0.0, 1.0)) * n_h
    u_d = np.clip(theta_d / (np.pi / 2), 0.0, 1.0) * n_d
    u_p = np.mod(phi_d, period) / period * n_p  # φd < 0 → φd + π (the fold) or + 2π
    return u_h, u_d, u_p


def _bins(shape: tuple[int, int, int], u_h: np.ndarray, u_d: np.ndarray,
          u_p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bin indices of continuous coordinates (floor, clamped: θ = 90° is in the last bin;
    φd wrapped: mod can round up to the period itself, which is bin 0)."""
    n_h, n_d, n_p = shape
    ih = np.clip(np.floor(u_h).astype(np.int64), 0, n_h - 1)
    idd = np.clip(np.floor(u_d).astype(np.int64), 0, n_d - 1)
    ip = np.floor(u_p).astype(np.int64) % n_p
    return ih, idd, ip
