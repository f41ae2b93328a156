"""A BRDF reconstructed from scattered samples by local polynomial regression (LOESS).

Samples may lie anywhere — half/difference designs, adaptive designs, continuous "fly"
scans whose tens of thousands of samples lie on 1-D paths. :class:`ScatteredBRDF` turns any
set of them (φi, θi, φo, θo [deg], f_r [1/sr]) into a :class:`processing.models.BRDF` that
can be evaluated anywhere near the data, and from which a :class:`processing.matrix.BRDFMatrix`
or an :class:`processing.isotropic.IsotropicTable` (the MERL layout) can be filled, so that
the factorizations, fits and file formats downstream take scattered data as they take
binned data.

Coordinates
-----------
Rusinkiewicz's half/difference frame (:func:`processing.geometry.half_diff_angles`), as
points of a Euclidean space in which a k-d tree finds neighbours:

- **isotropic** (3 degrees of freedom, embedded in 4 coordinates): ``(u, s·ωd)`` with
  u = w(θh) the warped half-vector zenith and ωd = (sin θd cos φd, sin θd sin φd, cos θd)
  the difference vector as a unit vector. The vector avoids the seam of φd (period 2π) and
  the pole θd = 0, where φd is undefined; φh is dropped, so a common rotation of ωi and ωo
  about n leaves every coordinate — hence the result — unchanged: isotropy holds exactly
  by construction.
- **anisotropic** (4 degrees of freedom, 5 coordinates): ``(u cos φh, u sin φh, s·ωd')``:
  the warped half vector as a point of the unit disk (no seam in φh, no pole at θh = 0),
  and ωd' = ωi rotated by the *minimal* rotation taking h to n (about h × n, by θh). ωd'
  is Rusinkiewicz's ωd turned back by φh about n; unlike ωd it is continuous at θh = 0,
  where φh is undefined (there ωd' = ωi).

**Warp.** The default u = √(θh / 90°) is MERL's θh spacing: equal steps in u crowd
towards the specular peak, where f changes fastest, so a neighbourhood of k samples is
narrow in θh there and wide at large θh. A lobe of RMS slope m spans u ≈ √(2m/π); a
``warp`` callable (θh [rad] → u, monotone, u ∈ [0, 1] over [0, π/2]) may replace it — the
adaptive design passes the CDF of a fitted lobe.

**Axis scale.** Distances are ``|Δu|² + s²|Δωd|²`` with s = :data:`DIFF_SCALE` (0.35):
one unit of u is the whole θh range, while |Δωd| ≈ Δθd in radians spans π/2 over θd's
range, and f varies more slowly in ωd (Fresnel, shadowing, retro-reflection) than in the
warped θh; s < 1 stretches neighbourhoods along ωd and keeps them narrow in u. Measured on
the tests' samples (10⁴ samples, 1 % noise, the two-lobe + retro-reflection sample with
the fitted prior, local quadratic, k = 25): validation error 4.6 % at s = 0.25, 4.4–4.6 % at
0.35, 7.1 % at 0.5; local linear (k = 12): 7.1 % at 0.25, 6.8 % at 0.35, 7.5 % at 0.5,
12.6 % at 0.7, 27 % at 1.

Symmetries: augmentation, not folding
-------------------------------------
A declared symmetry adds symmetric copies of every sample to the point set rather than
folding queries and samples into a fundamental domain, so a query near the fold's edge has
its complete neighbourhood on both sides:

- ``reciprocal``: ωi ↔ ωo keeps h and rotates ωd by 180° about h: ωd → (−x, −y, z) (the
  same for ωd'). The map is an isometry of the embedding that maps the augmented point set
  onto itself, and the local fit below is equivariant under it, so f(ωi, ωo) = f(ωo, ωi)
  to rounding.
- ``mirror`` (default False; isotropy and reciprocity do **not** imply it — see
  :mod:`processing.isotropic`): reflection in the x–z plane, φ → −φ of both directions:
  ωd → (x, −y, z), and for the anisotropic case also the half vector's y.

Leave-one-out leaves out a sample *and* its copies.

Local regression
----------------
At a query x the k = ``neighbours`` nearest (augmented) samples get tricube weights
wⱼ = (1 − (dⱼ/h)³)³, h the distance of the k-th (× (1 + 1e-4), so every neighbour keeps a
positive weight and the estimate is continuous where neighbours tie), and a polynomial of
degree 2 (1 if k is below 2 samples per coefficient) is fitted by weighted least squares
in *local* coordinates: Δu (or Δ of the disk point) and the projection of sΔωd onto the
tangent plane of the sphere at the query's ωd — the samples lie on a 3-D (4-D) manifold of
the 4-D (5-D) embedding, and a fit in the ambient coordinates would spend a slope on the
normal direction, which only carries curvature. The coefficients β of the non-constant
terms are ridge-regularized: (X̃ᵀWX̃ + Λ) β = X̃ᵀW ỹ with X̃, ỹ centred at their weighted
means and Λ_jj = :data:`RIDGE` · Σw · h^(2·order j) (h² for a slope, h⁴ for a curvature: each
term against its own size across the neighbourhood). A direction in which the
neighbourhood's weighted spread is below √RIDGE · h (3 % of it) gets no slope or
curvature: a neighbourhood of collinear samples (a fly scan's 1-D path) or of a handful of
samples falls back smoothly to the weighted mean across the path — extrapolated flat, never
along a noisy slope — while a well-spread neighbourhood is fitted as by plain local
polynomial least squares. There is no switch between a fit and a fallback, so the estimate
stays continuous and the symmetries exact. The estimate is ȳ − β·x̄ (the fit at the
query); it is then limited to the neighbours' range widened by half of it each way (a guard
against wild extrapolation at the edge of the data) and to >= 0 (f_r is non-negative; noisy
samples may be slightly negative). Everything is batched: one k-d tree query and one stack
of small (p × p, p <= 14) solves per chunk of :data:`_CHUNK`/k queries.

**Why quadratic.** Local linear fits are biased at the lobes' peaks (they flatten them);
a quadratic removes the leading bias at the cost of more variance. Measured (10⁴ samples,
1 % noise): two lobes + retro-reflection with the fitted prior 6.8 % (linear, best k) →
3.5 % (quadratic); the in-family demo sample with the fitted prior 0.37 % → 0.36–0.8 %
(pure noise averaging: larger k wins there).

**Choice of k.** With ``neighbours=None`` (the default) k is chosen among
:data:`NEIGHBOUR_CANDIDATES` — a local linear fit on few neighbours and quadratics on 25, 50,
100 (×1.6 anisotropic) — by the smallest LOO error (below) over at most
:data:`SELECT_MAX_SAMPLES` samples. Smooth residuals with noise (a prior that fits) pick a
wide neighbourhood, which averages noise; sharp structure the prior misses picks a narrow
one; in every case of the tests the choice was the candidate with the smallest true
validation error or within 20 % of it. The chosen k and the scores are in
:attr:`ScatteredBRDF.neighbours` and :attr:`ScatteredBRDF.neighbour_scores`.

Prior
-----
``prior="fit"`` fits a one-channel :class:`processing.models.CookTorrance`
(:func:`processing.fit.fit_cook_torrance`, weighting "solid-angle", at most
:data:`FIT_MAX_SAMPLES` samples taken evenly; fewer than 16 samples or none positive: no
prior) and regresses the *ratio* g = f / p̃ with p̃ = max(prior, floor), multiplying back:
f̂ = ĝ · p̃. Where f is a sharp lobe the prior captures, g is nearly constant, and a local
fit of a nearly constant function is accurate at a neighbourhood size at which f itself is
badly under-resolved (the 1/(cos θi cos θo) growth of a glossy lobe towards grazing, which
dominates the cos²θi-weighted error without a prior, is in the prior too). The floor is
:data:`PRIOR_FLOOR` × the cos²θi-weighted mean of the prior over the samples: it keeps g
bounded where a prior without a diffuse term is vanishingly small (g would then amplify
noise), and is far below any part of the BRDF that carries weight in the error metric. A
BRDF instance given as ``prior`` is used as it is (its channel mean if it has channels;
symmetrized if reciprocity is declared and the model is not reciprocal, e.g. classic Phong).
With ``prior=None`` f itself is regressed.

``prior="cosines"`` is the model-free middle way: p = 1/max(cos θi cos θo,
:data:`COSINE_FLOOR`), i.e. the regression of f cos θi cos θo — the factor every microfacet
lobe carries, whose growth towards grazing dominates the no-prior error. Measured (1 % noise,
2·10³ / 10⁴ / 5·10⁴ samples): the demo sample 14.6 / 8.2 / 7.2 % (None) → 7.5 / 4.8 / 2.8 %;
two lobes + retro-reflection 36 / 19 / 12 % → 21 / 9.7 / 5.5 % (the fitted prior: 10 / 3.5 /
1.3 %).

**Log domain** (``log_domain=True``, the default): the regression is of log max(g, floor),
floor = :data:`LOG_FLOOR` × the cos²θi-weighted RMS of g, and the estimate is exp of the
fit. Lobes are close to Gaussians in the warped θh, i.e. close to quadratics in log, and a
ratio to a prior that is off by a factor varies multiplicatively. Measured (10⁴ samples, 1 %
noise, local quadratic k = 25): the demo sample without prior 15.0 % (linear) → 11.3 %
(log); two lobes + retro-reflection with the fitted prior 4.5 % → 3.5 %; the in-family
demo with the fitted prior 0.76 % either way. The cost: exp of a local mean of logs is a
geometric mean, low by ≈ σ²/2 under relative noise σ (5e-5 at 1 %), and values below the
floor (noise around 0) are lifted to it (irrelevant in the relative L2 metric). If no
target is positive the linear domain is used (zeros reconstruct as zeros).

Coverage
--------
A query whose nearest (augmented) sample is farther than ``coverage_radius`` (in the
embedding's units: 0.25 = a quarter of the u range, or 0.25/s rad ≈ 41° of θd) has no
data near it:
:meth:`ScatteredBRDF.eval` returns NaN there **by design**, and :meth:`coverage` gives the
mask (True where a value is returned). Directions beyond ``max_zenith_deg`` (above the
horizon) are also not covered. Everything else is finite. At and below the horizon the
base class's convention holds (0).

Error estimate
--------------
:meth:`ScatteredBRDF.loo_residuals` predicts every sample from its neighbours without it
and its symmetric copies (the same regression, k neighbours after dropping them) and
returns prediction − value in sample order; :meth:`ScatteredBRDF.error_estimate` turns them
into √(Σ w r²) / √(Σ w f²) with w = cos²θi, the data-driven counterpart of the validation
error of :mod:`acquisition.study.tradeoff`. A LOO residual includes the sample's own noise, so
with relative noise σ the estimate is ≈ √(err² + σ²) — an overestimate where noise
dominates (1 % noise, in-family prior: estimate 1.0 %, true 0.36 %). Where structure is
unresolved it tracks the true error within a factor ~1.5 (tests: 0.5–2); it is low where
rare samples carry large residuals (grazing specular peaks without a prior). With k chosen
by LOO the estimate is slightly optimistic (the minimum over four candidates).

Limitations
-----------
- **Dense 1-D paths** (fly scans): a sample's nearest neighbours are its own path's, which
  predict it well, so the LOO estimate sees the error *along* paths, not *between* them.
  Measured: detector sweeps (θi ∈ 9 values 0…75°, φi = 0, φo every 10°, θo dense,
  32,400 samples, 1 % noise): the two-lobe + retro-reflection sample with the fitted prior
  has a validation error of 35 % (LOO estimate 1.2 %) against 1.8 % from 32,400 random
  samples — the m = 0.08 lobe is narrower than the 10° between the sweep planes near
  grazing, and there the fitted prior's shape, not data, fills the gap (in the family the
  prior is right: 0.6 %). Larger k does not help (33–50 % for k = 25…400). With
  ``groups`` (a path id per sample) LOO leaves out the whole path: the estimate becomes
  5.5 % (fitted prior) and 17 % (no prior; true 48 %) — honest about the order of
  magnitude, still low, because a path's samples predicted from the neighbouring paths
  are not the validation set's pairs halfway between paths.
- A fitted prior is fitted to all samples, and LOO does not refit it: a prior with many
  parameters could overfit unseen by the estimate (a four-parameter Cook–Torrance on
  thousands of samples does not).
- ``mirror`` assumes the prior is mirror-symmetric (every model of
  :mod:`processing.models` is); reciprocity is enforced on the prior (module notes, Prior).
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from .geometry import half_diff_angles, spherical_to_vector, zenith_limit_deg, zenith_limit_rad
from .matrix import BRDFMatrix, CellState, grid_for
from .models import BRDF
from .samples import checked_samples

if TYPE_CHECKING:  # for the annotations; the methods that use them import them
    from .isotropic import IsotropicTable
    from .parametrization import Parametrization

#: A warp of the half-vector zenith: θh [rad] (array) -> u (module notes).
Warp = Callable[[np.ndarray], np.ndarray]

__all__ = ["ScatteredBRDF", "NEIGHBOUR_CANDIDATES", "SELECT_MAX_SAMPLES", "DEFAULT_DEGREE", "LOG_FLOOR", "DIFF_SCALE",
           "DEFAULT_COVERAGE_RADIUS", "RIDGE", "PRIOR_FLOOR", "FIT_MAX_SAMPLES", "COSINE_FLOOR", "InverseCosines"]

log = logging.getLogger(__name__)

#: The k tried when ``neighbours`` is None, isotropic (3 local coordinates: a quadratic has
#: 10 coefficients) and anisotropic (4: 15): the smallest gives a local linear fit (fewer
#: than 2 samples per coefficient of a quadratic), the others local quadratics from 2.5
#: samples per coefficient — determined, and averaging noise — to 10 (module notes).
NEIGHBOUR_CANDIDATES = {True: (16, 25, 50, 100), False: (24, 40, 80, 160)}
#: LOO predictions of at most this many samples (evenly over the sample order) choose k.
SELECT_MAX_SAMPLES = 4000
#: The local polynomial's degree by default (module notes).
DEFAULT_DEGREE = 2
#: LOO scores of two k within this fraction of each other are a tie (the first k tried wins):
#: far above their rounding spread between CPUs and BLAS kernels (~1e-12, measured), far below
#: any difference the choice of k is for.
SAME_SCORE_RTOL = 1e-6

#: A quadratic needs at least this many neighbours per coefficient; below, the fit is linear.
_PER_COEFFICIENT = 2
#: Floor of the log-domain target, relative to its cos²θi-weighted RMS (module notes).
LOG_FLOOR = 1e-3
#: s, the scale of the ωd coordinates against the warped θh (module notes).
DIFF_SCALE = 0.35
#: Default coverage radius, in embedding units (module notes).
DEFAULT_COVERAGE_RADIUS = 0.25
#: Ridge on the local non-constant terms, relative to Σw · h^(2·order) (module notes).
RIDGE = 1e-3
#: Floor on the prior in the ratio, relative to its cos²θi-weighted mean over the samples.
PRIOR_FLOOR = 1e-3
#: Floor on cos θi cos θo of ``prior="cosines"`` (both zeniths ≈ 84°; module notes).
COSINE_FLOOR = 1e-2
#: At most this many samples go into the prior's fit (taken evenly over the sample order).
FIT_MAX_SAMPLES = 10_000
#: Neighbour entries (queries × k) per batch: (queries, k, p) temporaries of a few MB stay
#: in cache, which matters more than the per-batch overhead.
_CHUNK = 16384
#: Evaluations of at least this many pairs log their progress (count, elapsed, ETA) ...
_PROGRESS_MIN = 200_000
#: ... at most this often [s].
_PROGRESS_EVERY_S = 5.0
#: Relative widening of the bandwidth beyond the k-th neighbour.
_BANDWIDTH_SLACK = 1e-4
#: The guard on extrapolation: the neighbours' range widened by this fraction each way.
_RANGE_GUARD = 0.5

_NAME = "ScatteredBRDF.from_samples"


class _Progress:
    """``progress(done)`` logs "what: done of total, elapsed, ETA" at most every
    :data:`_PROGRESS_EVERY_S` seconds, and once at the end (library code logs; the command
    line shows it with ``-v``)."""

    def __init__(self, total: int, what: str) -> None:
        self.total, self.what = int(total), what
        self.t0 = self.last = time.perf_counter()

    def __call__(self, done: int) -> None:
        now = time.perf_counter()
        if now - self.last < _PROGRESS_EVERY_S and done < self.total:
            return
        self.last = now
        spent = now - self.t0
        eta = spent * (self.total - done) / max(done, 1)
        log.info("%s: %d of %d pairs, %.0f s%s", self.what, done, self.total, spent,
                 f", ~{eta:.0f} s left" if done < self.total else " (done)")


def _sqrt_warp(theta_h: np.ndarray) -> np.ndarray:
    """MERL's u = √(θh / 90°)."""
    return np.sqrt(np.clip(theta_h / (np.pi / 2), 0.0, None))


def _rot_z(v: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([c * x - s * y, s * x + c * y, z], axis=-1)


class ScatteredBRDF(BRDF):
    """A BRDF reconstructed from scattered samples by local polynomial regression in the
    half/difference frame (module notes). Build one with :meth:`from_samples`.

    ``eval(wi, wo)`` follows :class:`processing.models.BRDF` (unit vectors (..., 3) in, f_r
    [1/sr] out, 0 at or below the horizon, NaN for NaN directions), except that pairs
    without data near them — see :meth:`coverage` — give NaN by design.

    Attributes
    ----------
    isotropic, reciprocal, mirror : bool
        The declared symmetries.
    neighbours : int
        k of the local fits (given, or chosen by LOO).
    degree : int
        1 (local linear) or 2 (local quadratic), as k allows (module notes).
    neighbour_scores : dict of int -> float
        The LOO error of each candidate k when k was chosen (empty when it was given).
    log_domain : bool
        Whether the logarithm of the target is regressed (module notes).
    grouped : bool
        Whether LOO leaves out whole groups (paths) rather than single samples.
    prior : BRDF or None
        The model whose ratio is regressed (module notes).
    coverage_radius : float
        In embedding units (module notes).
    max_zenith_deg : float
        Zenith limit of ωi and ωo [deg]; beyond it (above the horizon) no value.
    n_samples : int
        The samples given (before augmentation).
    """

    albedo_space = "half"
    #: Measured data promise nothing about ∫ f cos θo dωo.
    energy_conserving = False

    def __init__(self, wi: np.ndarray, wo: np.ndarray, values: np.ndarray, *, isotropic: bool, reciprocal: bool,
                 mirror: bool, prior: BRDF | None, neighbours: int, warp: Warp | None, max_zenith_deg: float,
                 coverage_radius: float, diff_scale: float, log_domain: bool, degree: int = 1,
                 groups: np.ndarray | None = None) -> None:
        """Internal: use :meth:`from_samples` (it checks the arguments)."""
        self.isotropic, self.reciprocal, self.mirror = bool(isotropic), bool(reciprocal), bool(mirror)
        self._requested_degree = int(degree)
        self.neighbour_scores: dict[int, float] = {}
        self._set_neighbours(int(neighbours))
        self.max_zenith_deg = float(max_zenith_deg)
        self.coverage_radius = float(coverage_radius)
        self.diff_scale = float(diff_scale)
        self.log_domain = bool(log_domain)
        self._warp = warp or _sqrt_warp
        self.channels = None
        self._params = {}
        self.prior = prior
        self.n_samples = values.shape[0]
        self._wi, self._wo, self._values = wi, wo, values
        self._cos2_i = wi[:, 2] ** 2
        flat, d = self._coords(wi, wo, "samples")
        if prior is not None:
            p = self._prior_at(wi, wo)
            w = self._cos2_i
            scale = float(np.sum(w * np.abs(p)) / np.sum(w)) if np.sum(w) > 0 else float(np.mean(np.abs(p)))
            self.prior_floor = PRIOR_FLOOR * scale if scale > 0 else 1.0
            target = values / np.maximum(p, self.prior_floor)
        else:
            self.prior_floor = 0.0
            target = values
        if self.log_domain and not np.any(target > 0):
            self.log_domain = False  # nothing positive: the linear fit of zeros gives zeros
        if self.log_domain:
            w = self._cos2_i if np.sum(self._cos2_i) > 0 else np.ones_like(target)
            self.log_floor = LOG_FLOOR * float(np.sqrt(np.sum(w * target**2) / np.sum(w)))
            target = np.log(np.maximum(target, self.log_floor))
        else:
            self.log_floor = 0.0
        # augmentation by the declared symmetries (module notes)
        flats, ds = [flat], [d]
        if self.reciprocal:
            flats.append(flat)
            ds.append(d * np.array([-1.0, -1.0, 1.0]))
        if self.mirror:
            flip = np.array([1.0, -1.0]) if flat.shape[1] == 2 else np.array([1.0])
            flats += [f * flip for f in flats]
            ds += [x * np.array([1.0, -1.0, 1.0]) for x in ds]
        self.copies = len(flats)
        self._points = np.concatenate([np.concatenate([f, self.diff_scale * x], axis=1) for f, x in zip(flats, ds)])
        self._flat_dims = flat.shape[1]
        self._target = np.tile(target, self.copies)
        # LOO leaves out points by key: the sample's index, or its group (a path id)
        if groups is None:
            self._sample_key = np.arange(self.n_samples)
            self._group_hint = 1
        else:
            self._sample_key = groups
            self._group_hint = int(min(np.bincount(groups).max(), 64))
        self.grouped = groups is not None
        self._point_key = np.tile(self._sample_key, self.copies)
        # sliding-midpoint splits and 32 points a leaf: ~20 % faster k = 25 queries on these
        # point sets (measured, 2·10⁴ points on the 3-D manifold of the 4-D embedding) than
        # the default median splits and 16; the neighbours are the same (exact search)
        self._tree = cKDTree(self._points, leafsize=32, balanced_tree=False)
        self._loo: np.ndarray | None = None  # the leave-one-out residuals, computed on first use

    def _set_neighbours(self, k: int) -> None:
        """k and the degree it supports: a quadratic only with neighbours enough to determine it."""
        p_local = 3 if self.isotropic else 4
        quad = (p_local + 1) * (p_local + 2) // 2
        self.neighbours = k
        self.degree = 2 if self._requested_degree == 2 and k >= _PER_COEFFICIENT * quad else 1
        self._loo = None

    def _loo_predictions(self, rows: np.ndarray) -> np.ndarray:
        """LOO predictions f̂ of the samples ``rows`` (NaN where none exists)."""
        q = self._points[rows]  # the first n_samples points are the samples themselves
        _, d = self._coords(self._wi[rows], self._wo[rows], "samples")
        g, _ = self._regress(q, d, key=self._sample_key[rows])
        pred = np.full(rows.size, np.nan)
        ok = np.isfinite(g)
        pred[ok] = self._finish(g[ok], self._wi[rows][ok], self._wo[rows][ok])
        return pred

    def _choose_neighbours(self, candidates: Sequence[int]) -> None:
        """Set k to the candidate with the smallest LOO error estimate over (at most
        :data:`SELECT_MAX_SAMPLES` of) the samples (module notes)."""
        n = self.n_samples
        rows = np.unique(np.linspace(0, n - 1, min(n, SELECT_MAX_SAMPLES)).round().astype(np.int64))
        w = self._cos2_i[rows]
        den = float(np.sum(w * self._values[rows] ** 2))
        scores = []
        for k in candidates:
            self._set_neighbours(k)
            r = self._loo_predictions(rows) - self._values[rows]
            ok = np.isfinite(r)
            scores.append(float(np.sum(w[ok] * r[ok] ** 2)) / den if den > 0 and ok.any() else np.inf)
        # a score within SAME_SCORE_RTOL of the lowest ties, and the first candidate of the tie
        # wins: the scores agree across CPUs only to ~1e-12, and the choice must not follow that
        lowest = min(scores)
        best = (next(i for i, v in enumerate(scores) if v <= lowest * (1 + SAME_SCORE_RTOL)) if np.isfinite(lowest)
                else 0)
        self.neighbour_scores = dict(zip(candidates, (float(np.sqrt(v)) for v in scores)))
        self._set_neighbours(candidates[best])

    # -- coordinates ---------------------------------------------------------------------------
    def _coords(self, wi: np.ndarray, wo: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
        """(flat (n, 1 or 2), ωd or ωd' (n, 3)) of direction pairs (module notes)."""
        theta_h, phi_h, theta_d, phi_d = half_diff_angles(wi, wo)
        u = np.asarray(self._warp(theta_h), dtype=np.float64)
        if u.shape != theta_h.shape or not np.all(np.isfinite(u)):
            raise ValueError(f"ScatteredBRDF: warp must map θh [rad] to finite u of the same shape; got "
                             f"{'non-finite values' if u.shape == theta_h.shape else f'shape {u.shape}'} "
                             f"for the {what}")
        d = spherical_to_vector(theta_d, phi_d)
        if self.isotropic:
            return u[:, None], d
        c, s = np.cos(phi_h), np.sin(phi_h)
        d = _rot_z(d, c, s)  # ωd' = R_z(φh) ωd (module notes)
        return np.stack([u * c, u * s], axis=1), d

    def _prior_at(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """The prior's value (channel mean; non-finite as 0). A prior that is not reciprocal
        while reciprocity is declared is used symmetrized, ½(p(ωi, ωo) + p(ωo, ωi)): the
        symmetric copies of a sample carry its ratio to the prior, which must then be the
        same at both orientations. Without a prior the target is f itself: a ratio to 1."""
        prior = self.prior
        if prior is None:
            return np.ones(wi.shape[0])

        def one(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            p = np.asarray(prior.eval(a, b), dtype=np.float64)
            return p.mean(axis=1) if p.ndim == 2 else p

        p = one(wi, wo)
        if self.reciprocal and not getattr(prior, "reciprocal", True):
            p = 0.5 * (p + one(wo, wi))
        return np.where(np.isfinite(p), p, 0.0)

    # -- construction --------------------------------------------------------------------------
    @classmethod
    def from_samples(cls, phi_i_deg: npt.ArrayLike, theta_i_deg: npt.ArrayLike, phi_o_deg: npt.ArrayLike,
                     theta_o_deg: npt.ArrayLike, values: npt.ArrayLike, *, isotropic: bool,
                     reciprocal: bool, mirror: bool = False, prior: str | BRDF | None = None,
                     neighbours: int | None = None, warp: Warp | None = None, max_zenith_deg: float = 90.0,
                     coverage_radius: float = DEFAULT_COVERAGE_RADIUS, diff_scale: float = DIFF_SCALE,
                     log_domain: bool = True, degree: int = DEFAULT_DEGREE,
                     groups: npt.ArrayLike | None = None) -> "ScatteredBRDF":
        """Reconstruct a BRDF from scattered readings (module notes).

        Parameters
        ----------
        phi_i_deg, theta_i_deg, phi_o_deg, theta_o_deg : array_like (S,)
            Light and view directions of each sample [deg]: φ any finite angle, θ in
            [0, ``max_zenith_deg``].
        values : array_like (S,)
            f_r readings [1/sr], finite (one channel: reconstruct colour channel by channel).
        isotropic : bool
            Declare isotropy: φh is dropped from the coordinates.
        reciprocal : bool
            Declare Helmholtz reciprocity: every sample is also used at ωi ↔ ωo.
        mirror : bool
            Declare the mirror symmetry φ → −φ (not implied by the other two).
        prior : None, "fit", "cosines" or BRDF
            Regress f itself (None), the ratio to a Cook–Torrance fitted to the samples
            ("fit"), f cos θi cos θo ("cosines"), or the ratio to the given model.
        neighbours : int or None
            k of the local fits (>= 1; fewer samples than k: all of them); None: chosen
            by leave-one-out among :data:`NEIGHBOUR_CANDIDATES` (module notes).
        warp : callable, optional
            θh [rad] → u (module notes); default √(θh/90°).
        max_zenith_deg : float
            Zenith limit of the samples and of the reconstruction [deg], in (0, 90].
        coverage_radius : float
            A query farther than this from every sample has no value (module notes); > 0.
        diff_scale : float
            s, the scale of the ωd coordinates (module notes); > 0.
        log_domain : bool
            Regress the logarithm of the target (the default) or the target itself
            (module notes).
        degree : {1, 2}
            Local linear or (the default) quadratic; a quadratic needs k >= 20
            (isotropic) or 30 (anisotropic) and is otherwise reduced to linear.
        groups : array_like (S,), optional
            A path id per sample (e.g. one per fly-scan segment; any integers or
            labels): leave-one-out then leaves out the sample's whole group, so that the
            error estimate (and the choice of k) sees the error between paths, not only
            along them (module notes, Limitations). The reconstruction itself is the same.

        Raises
        ------
        ValueError
            On mismatched shapes, no samples, non-finite angles or values (naming the
            array, the count and the first offending sample), θ outside
            [0, max_zenith_deg], neighbours < 1, a non-positive radius or scale, a prior
            that is neither None, "fit" nor a BRDF.
        """
        arrays = checked_samples(_NAME, phi_i_deg, theta_i_deg, phi_o_deg, theta_o_deg, values,
                                 max_zenith_deg=max_zenith_deg)
        x, zmax = arrays["values"], zenith_limit_deg(max_zenith_deg, _NAME)
        if x.size == 0:
            raise ValueError(f"{_NAME}: no samples (values is empty); need at least one")
        candidates = None
        if neighbours is None:
            candidates = NEIGHBOUR_CANDIDATES[bool(isotropic)]
            neighbours = candidates[0]
        if isinstance(neighbours, bool) or not isinstance(neighbours, (int, np.integer)) or neighbours < 1:
            raise ValueError(f"{_NAME}: neighbours must be an integer >= 1, got {neighbours!r}")
        for name, v in (("coverage_radius", coverage_radius), ("diff_scale", diff_scale)):
            if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{_NAME}: {name} must be a finite number > 0, got {v!r}")
        if degree not in (1, 2) or isinstance(degree, bool):
            raise ValueError(f"{_NAME}: degree must be 1 (local linear) or 2 (local quadratic), got {degree!r}")
        if warp is not None and not callable(warp):
            raise ValueError(f"{_NAME}: warp must be a callable θh [rad] -> u or None, got {type(warp).__name__}")
        if groups is not None:
            g = np.asarray(groups)
            if g.shape != x.shape:
                raise ValueError(f"{_NAME}: groups has shape {g.shape}; "
                                 f"expected one path id per sample, shape {x.shape}")
            if g.dtype.kind == "f" and not np.all(np.isfinite(g)):
                bad = ~np.isfinite(g)
                raise ValueError(f"{_NAME}: groups has {int(bad.sum())} non-finite entries, first at sample "
                                 f"{int(np.argmax(bad))}; expected path ids")
            groups = np.unique(g, return_inverse=True)[1].reshape(-1).astype(np.int64)
        wi = spherical_to_vector(np.radians(arrays["theta_i_deg"]), np.radians(arrays["phi_i_deg"]))
        wo = spherical_to_vector(np.radians(arrays["theta_o_deg"]), np.radians(arrays["phi_o_deg"]))
        if isinstance(prior, str):
            if prior not in ("fit", "cosines"):
                raise ValueError(f"{_NAME}: prior must be None, 'fit', 'cosines' or a BRDF, got {prior!r}")
            prior = _fit_prior(wi, wo, x) if prior == "fit" else InverseCosines()
        elif prior is not None and not isinstance(prior, BRDF):
            raise ValueError(f"{_NAME}: prior must be None, 'fit', 'cosines' or a BRDF, got {type(prior).__name__}")
        out = cls(wi, wo, x, isotropic=isotropic, reciprocal=reciprocal, mirror=mirror, prior=prior,
                  neighbours=neighbours, warp=warp, max_zenith_deg=zmax, coverage_radius=float(coverage_radius),
                  diff_scale=float(diff_scale), log_domain=log_domain, degree=degree, groups=groups)
        if candidates is not None:
            out._choose_neighbours(candidates)
        log.info("%s: %d samples (%d with symmetric copies), k=%d, prior %s", _NAME, x.size, out._points.shape[0],
                 out.neighbours, "none" if prior is None else repr(prior))
        return out

    def __repr__(self) -> str:
        return (f"ScatteredBRDF(n_samples={self.n_samples}, isotropic={self.isotropic}, reciprocal={self.reciprocal}, "
                f"mirror={self.mirror}, neighbours={self.neighbours}, prior={self.prior!r})")

    # -- the regression ------------------------------------------------------------------------
    def _query_points(self, wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        flat, d = self._coords(wi, wo, "queries")
        return np.concatenate([flat, self.diff_scale * d], axis=1), d

    def _neighbours(self, q: np.ndarray, k: int,
                    key: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(dist, idx, valid), each (m, k): the k nearest points to q (m, D) by distance,
        those whose :attr:`_point_key` equals the query's ``key`` (m,) left out (LOO: the
        sample, or its group, and their copies). Rows are completed by querying more
        points, doubling, until k are left or every point was seen; ``valid`` marks the
        entries that are neighbours (all, without ``key``)."""
        m, n_pts = q.shape[0], self._points.shape[0]
        if key is None:
            dist, idx = self._tree.query(q, k=k)
            return dist.reshape(m, k), idx.reshape(m, k), np.ones((m, k), dtype=bool)
        dist_out = np.full((m, k), np.inf)
        idx_out = np.zeros((m, k), dtype=np.int64)
        valid_out = np.zeros((m, k), dtype=bool)
        todo = np.arange(m)
        kq = min(k + self.copies * self._group_hint, n_pts)
        while todo.size:
            dist, idx = self._tree.query(q[todo], k=kq)
            dist, idx = dist.reshape(todo.size, kq), idx.reshape(todo.size, kq)
            keep = self._point_key[idx] != key[todo, None]
            done = (keep.sum(axis=1) >= k) | (kq >= n_pts)
            order = np.argsort(~keep, axis=1, kind="stable")[:, :k]  # the kept ones first, by distance
            rows = todo[done]
            idx_out[rows] = np.take_along_axis(idx, order, axis=1)[done]
            dist_out[rows] = np.take_along_axis(dist, order, axis=1)[done]
            valid_out[rows] = np.take_along_axis(keep, order, axis=1)[done]
            todo = todo[~done]
            kq = min(2 * kq, n_pts)
        return dist_out, idx_out, valid_out

    def _regress(self, q: np.ndarray, d_q: np.ndarray, key: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Local polynomial estimates of the target at points q (m, D) (module notes); with
        ``key`` (m,), the points whose exclusion key equals it are left out (LOO).
        Returns (estimate (m,), distance to the nearest used point (m,)); NaN and inf where
        no point is left."""
        m = q.shape[0]
        n_pts = self._points.shape[0]
        k = min(self.neighbours, n_pts)
        est = np.empty(m)
        near = np.empty(m)
        fd = self._flat_dims
        chunk = max(64, _CHUNK // k)
        p1 = fd + 2  # local coordinates: the flat ones and two along the sphere of ωd
        a_, b_ = np.triu_indices(p1) if self.degree == 2 else (np.zeros(0, int), np.zeros(0, int))
        p = p1 + a_.size
        order2 = 2.0 * np.concatenate([np.ones(p1), np.full(a_.size, 2.0)])  # 2·order of each column
        diag = np.arange(p)
        progress = _Progress(m, "ScatteredBRDF: local fits") if m >= _PROGRESS_MIN else None
        for a in range(0, m, chunk):
            b = min(a + chunk, m)
            c = b - a
            dist, idx, valid = self._neighbours(q[a:b], k, None if key is None else key[a:b])
            count = valid.sum(axis=1)
            have = count > 0
            last = np.take_along_axis(dist, np.maximum(count - 1, 0)[:, None], axis=1)[:, 0]
            dist = np.where(valid, dist, 0.0)
            h = np.where(have, last, 0.0) * (1.0 + _BANDWIDTH_SLACK) + 1e-12
            r = dist / h[:, None]
            w = 1.0 - r * r * r
            w = np.where(valid, w * w * w, 0.0)  # tricube, by products (np.power is slow)
            y = self._target[idx]
            delta = self._points[idx] - q[a:b, None, :]  # (c, k, D)
            # tangent basis of the sphere at the query's ωd
            dq = d_q[a:b]
            ref = np.where((np.abs(dq[:, 2]) < 0.9)[:, None], np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
            e1 = np.cross(dq, ref)
            e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
            e2 = np.cross(dq, e1)
            # the design matrix (c, k, p) filled in place: linear terms, then their products
            X = np.empty((c, k, p))
            X[:, :, :fd] = delta[:, :, :fd]
            np.matmul(delta[:, :, fd:], np.stack([e1, e2], axis=2), out=X[:, :, fd:p1])
            if a_.size:
                np.multiply(X[:, :, a_], X[:, :, b_], out=X[:, :, p1:])
            sw = np.where(have, w.sum(axis=1), 1.0)
            xbar = np.matmul(w[:, None, :], X)[:, 0, :] / sw[:, None]
            ybar = np.einsum("ck,ck->c", w, y) / sw
            X -= xbar[:, None, :]  # centred
            yc = y - ybar[:, None]
            Xw = X * w[:, :, None]
            XwT = Xw.transpose(0, 2, 1)
            A = np.matmul(XwT, X)  # a batched BLAS product
            # ridge λ_j = RIDGE · Σw · h^(2·order_j): relative to the size of column j on the scale h
            A[:, diag, diag] += RIDGE * sw[:, None] * h[:, None] ** order2 + 1e-300
            rhs = np.matmul(XwT, yc[:, :, None])
            beta = np.linalg.solve(A, rhs)[..., 0]
            e = ybar - np.einsum("cp,cp->c", beta, xbar)
            ok = np.isfinite(e)
            e = np.where(ok, e, ybar)
            lo = np.where(valid, y, np.inf).min(axis=1)
            hi = np.where(valid, y, -np.inf).max(axis=1)
            span = np.where(have, _RANGE_GUARD * (hi - lo), 0.0)
            est[a:b] = np.where(have, np.clip(e, np.where(have, lo - span, 0.0), np.where(have, hi + span, 0.0)),
                                np.nan)
            near[a:b] = np.where(have, dist[:, 0], np.inf)
            if progress is not None:
                progress(b)
        return est, near

    def _finish(self, g: np.ndarray, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """f̂ from the regressed target at the pairs (undo log and the prior's ratio)."""
        if self.log_domain:
            g = np.exp(np.minimum(g, 700.0))
        if self.prior is not None:
            g = g * np.maximum(self._prior_at(wi, wo), self.prior_floor)
        return np.maximum(g, 0.0)

    def _predict(self, wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(f̂, covered) at flat arrays of pairs above the horizon."""
        est = np.full(wi.shape[0], np.nan)
        limit = zenith_limit_rad(self.max_zenith_deg)
        inside = (wi[:, 2] >= np.cos(limit) - 1e-12) & (wo[:, 2] >= np.cos(limit) - 1e-12)
        covered = np.zeros(wi.shape[0], dtype=bool)
        if inside.any():
            q, d = self._query_points(wi[inside], wo[inside])
            g, near = self._regress(q, d)
            near_ok = near <= self.coverage_radius
            f = self._finish(g, wi[inside], wo[inside])
            est[np.flatnonzero(inside)[near_ok]] = f[near_ok]
            covered[np.flatnonzero(inside)[near_ok]] = True
        return est, covered

    def _eval(self, wi: np.ndarray, wo: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray,
              above: np.ndarray) -> np.ndarray:
        shape = above.shape
        out = np.zeros(shape)
        idx = np.flatnonzero(above)
        if idx.size:
            f, _ = self._predict(wi.reshape(-1, 3)[idx], wo.reshape(-1, 3)[idx])
            out.reshape(-1)[idx] = f
        return out

    def coverage(self, wi: npt.ArrayLike, wo: npt.ArrayLike) -> np.ndarray:
        """Boolean (...): True where :meth:`eval` returns a value from data — a pair above
        the horizon, within ``max_zenith_deg``, whose nearest sample (or symmetric copy) is
        within ``coverage_radius`` — and also at and below the horizon (the value 0 is
        then known, not missing). False elsewhere, and for NaN directions."""
        f = self.eval(wi, wo)
        return np.isfinite(f)

    # -- error estimate ------------------------------------------------------------------------
    def loo_residuals(self) -> np.ndarray:
        """Leave-one-out residuals (S,), prediction − value, in sample order.

        Each sample is predicted from its k nearest neighbours other than itself and its
        own symmetric copies — with ``groups``, other than every sample of its group and
        their copies (duplicates measured separately do count as neighbours), with
        the same regression and prior as :meth:`eval`; no coverage limit. With a single
        sample (or a single group) there is nothing to predict it from: NaN.
        """
        if self._loo is None:
            self._loo = self._loo_predictions(np.arange(self.n_samples)) - self._values
            self._loo.flags.writeable = False
        return self._loo

    def error_estimate(self, weights: npt.ArrayLike | None = None) -> float:
        """√(Σ w r²) / √(Σ w f²) over the LOO residuals r (module notes); w = cos²θi by
        default, else an array (S,) of weights >= 0. NaN if no residual exists (one
        sample); 0 for an all-zero BRDF reproduced exactly; inf if f is 0 but r is not."""
        r = self.loo_residuals()
        if weights is None:
            w = self._cos2_i
        else:
            w = np.asarray(weights, dtype=np.float64)
            if w.shape != r.shape or not np.all(np.isfinite(w)) or np.any(w < 0):
                raise ValueError(f"ScatteredBRDF.error_estimate: weights must be finite, >= 0 and of shape {r.shape}; "
                                 f"got shape {w.shape}")
        ok = np.isfinite(r)
        if not ok.any():
            return float("nan")
        num = float(np.sum(w[ok] * r[ok] ** 2))
        den = float(np.sum(w[ok] * self._values[ok] ** 2))
        if den == 0.0:
            return 0.0 if num == 0.0 else float("inf")
        return float(np.sqrt(num / den))

    def held_out_residuals(self, groups: npt.ArrayLike) -> np.ndarray:
        """Residuals (S,), prediction − value, of each sample predicted with every sample of
        its group in ``groups`` (S,) — and their symmetric copies — left out: k-fold over
        whole groups (e.g. adaptive stages, fly paths), with this reconstruction's k, degree,
        prior and warp (chosen from all the data: a small leak, four prior parameters and one
        k against S samples). NaN where nothing is left to predict from (a single group)."""
        g = np.asarray(groups)
        if g.shape != (self.n_samples,):
            raise ValueError(f"{_NAME}.held_out_residuals: groups has shape {g.shape}; expected ({self.n_samples},)")
        keys = np.unique(g, return_inverse=True)[1].reshape(-1).astype(np.int64)
        if np.array_equal(keys, self._sample_key):  # its own grouping (or one sample a group): its own LOO
            return self.loo_residuals()
        twin = ScatteredBRDF(self._wi, self._wo, self._values, isotropic=self.isotropic, reciprocal=self.reciprocal,
                             mirror=self.mirror, prior=self.prior, neighbours=self.neighbours, warp=self._warp,
                             max_zenith_deg=self.max_zenith_deg, coverage_radius=self.coverage_radius,
                             diff_scale=self.diff_scale, log_domain=self.log_domain, degree=self._requested_degree,
                             groups=keys)
        return twin.loo_residuals()

    def nearest_samples(self, wi: npt.ArrayLike, wo: npt.ArrayLike) -> np.ndarray:
        """The index (M,) of the sample nearest each pair (M, 3) in the reconstruction's own
        embedding, symmetric copies included (a pair near a sample's reciprocal copy belongs
        to that sample): the sample whose neighbourhood stands for the pair."""
        wi = np.asarray(wi, dtype=np.float64).reshape(-1, 3)
        wo = np.asarray(wo, dtype=np.float64).reshape(-1, 3)
        q, _ = self._query_points(wi, wo)
        _, idx = self._tree.query(q, k=1)
        return np.asarray(idx, dtype=np.int64).reshape(-1) % self.n_samples  # copies are stacked in sample order

    # -- to binned forms -------------------------------------------------------------------------
    def to_matrix(self, resolution: int, *, parametrization: "str | Parametrization" = "standard",
                  max_zenith_deg: float | None = None) -> BRDFMatrix:
        """A :class:`processing.matrix.BRDFMatrix` from the reconstruction at the cell centres.

        Cell pairs whose centre is covered are MEASURED (count: the k neighbours of the
        fit; variance NaN — not estimated), valid uncovered ones MISSING (NaN), structurally
        empty ones EMPTY (0), as :meth:`BRDFMatrix.from_samples` states them.
        ``max_zenith_deg`` defaults to the reconstruction's.
        """
        from .parametrization import get_parametrization

        zmax = self.max_zenith_deg if max_zenith_deg is None else float(max_zenith_deg)
        p = get_parametrization(parametrization)
        grid_for(resolution, zmax)  # checks resolution and zenith
        shape = p.shape(resolution)
        wi, wo, valid = p.centres(resolution, zmax, rows=resolution if self.isotropic else None)
        # Isotropic, in half-diff rows: a row's cell is (φh index r1, θh index r2), k = R·r1 + r2,
        # and neither f nor the zeniths of a pair depend on φh — every r1 repeats the rows
        # of r1 = 0 (up to the rounding of the rotation by φh). So R³ evaluations, not R⁴.
        # Isotropic, standard: f depends on φo − φi alone, and the φ cells are uniform, so row
        # (r1, r2), column (r3, r4) is row (0, r2), column ((r3 − r1) mod R, r4): the first R
        # rows (R³ evaluations) give every row. (A specular pair, θi = θo and Δφ = 180°, has
        # θh = 0 and no φd: eval's ωd there follows the rounding of φh, which differs between
        # rotations — by up to ~1 % in f̂, measured at R = 32 — so every rotation of one takes
        # the r1 = 0 value, as isotropy says it must.)
        rows = resolution if self.isotropic and p.name in ("standard", "half-diff") else shape[0]
        wi, wo, valid = wi[:rows].reshape(-1, 3), wo[:rows].reshape(-1, 3), valid[:rows].reshape(-1)
        if self.isotropic and p.name == "standard":
            R = resolution
            r1 = np.arange(R).reshape(R, 1, 1, 1)
            r2 = np.arange(R).reshape(1, R, 1, 1)
            r3 = np.arange(R).reshape(1, 1, R, 1)
            r4 = np.arange(R).reshape(1, 1, 1, R)
            vals, have, state = (a.reshape(R, R, R)[r2, (r3 - r1) % R, r4].reshape(-1)
                                 for a in self._at_centres(wi, wo, valid))
        else:
            vals, have, state = (np.tile(a.reshape(rows, shape[1]), (shape[0] // rows, 1)).reshape(-1)
                                 for a in self._at_centres(wi, wo, valid))
        count = np.where(have, min(self.neighbours, self._points.shape[0]), 0).astype(np.int64)
        variance = np.full(vals.shape, np.nan)
        return BRDFMatrix(int(resolution), zmax, vals.reshape(shape), count.reshape(shape), variance.reshape(shape),
                          state.reshape(shape), self.isotropic, self.reciprocal, p.name)

    def _at_centres(self, wi: np.ndarray, wo: np.ndarray,
                    valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(values, covered, CellState) of flat cell centres: evaluated where ``valid`` (0
        elsewhere), MEASURED where covered, MISSING where not, EMPTY where not valid."""
        vals = np.zeros(valid.shape)
        idx = np.flatnonzero(valid)
        f = self.eval(wi[idx], wo[idx])
        vals[idx] = f
        have = np.zeros(valid.shape, dtype=bool)
        have[idx] = np.isfinite(f)
        state = np.where(valid, np.where(have, CellState.MEASURED, CellState.MISSING), CellState.EMPTY).astype(np.uint8)
        return vals, have, state

    def to_isotropic_table(self, shape: tuple[int, int, int] = (90, 90, 180)) -> "IsotropicTable":
        """An :class:`processing.isotropic.IsotropicTable` (the MERL layout at any
        resolution) from the reconstruction at the bin centres: covered bins MEASURED,
        uncovered MISSING, structurally empty EMPTY. Needs ``isotropic``; the table folds φd
        when ``reciprocal`` was declared. ``shape=(90, 90, 180)`` with reciprocity gives
        MERL's array (``processing.merl.write_merl`` takes the table)."""
        from .isotropic import IsotropicTable

        if not self.isotropic:
            raise ValueError("ScatteredBRDF.to_isotropic_table: the reconstruction was not declared isotropic")
        wi, wo, valid = IsotropicTable.centres(shape, self.reciprocal, self.max_zenith_deg)
        tshape = valid.shape
        wi, wo, valid = wi.reshape(-1, 3), wo.reshape(-1, 3), valid.reshape(-1)
        vals, have, state = self._at_centres(wi, wo, valid)
        count = have.astype(np.int64)
        variance = np.full(valid.shape, np.nan)
        return IsotropicTable(vals.reshape(tshape), count.reshape(tshape), variance.reshape(tshape),
                              state.reshape(tshape), reciprocal=self.reciprocal, mirror=self.mirror,
                              max_zenith_deg=self.max_zenith_deg, n_samples=self.n_samples, name=repr(self))


class InverseCosines(BRDF):
    """1 / max(cos θi cos θo, :data:`COSINE_FLOOR`) [1/sr per unit]: the prior of
    ``prior="cosines"`` (module notes). Reciprocal and isotropic; not a physical BRDF."""

    energy_conserving = False
    albedo_space = "half"

    def __init__(self) -> None:
        self.channels = None
        self._params = {}

    def __repr__(self) -> str:
        return "InverseCosines()"

    def _eval(self, wi: np.ndarray, wo: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray,
              above: np.ndarray) -> np.ndarray:
        return 1.0 / np.maximum(cos_i * cos_o, COSINE_FLOOR)


def _fit_prior(wi: np.ndarray, wo: np.ndarray, f: np.ndarray) -> BRDF | None:
    """A one-channel Cook–Torrance fitted to (at most FIT_MAX_SAMPLES of) the samples; None
    (no prior) when there are too few samples to fit its four parameters, or nothing to fit."""
    from .fit import fit_cook_torrance

    n = f.shape[0]
    if n < 16 or not np.any(f > 0):
        log.info("%s: prior='fit' with %d samples (%s): regressing f itself", _NAME, n,
                 "too few to fit" if n < 16 else "all <= 0")
        return None
    take = np.unique(np.linspace(0, n - 1, min(n, FIT_MAX_SAMPLES)).round().astype(np.int64))
    above = (wi[take, 2] > 0) & (wo[take, 2] > 0)
    take = take[above]
    if take.size < 16:
        return None
    # The fit's initial grid search tries roughness down to 1e-3, whose lobe can be ~0 at
    # every sample; the exact kd, ks at that node then overflow (an infinite cost, never
    # chosen). That is the search working, not a failure: overflow is not reported.
    with np.errstate(over="ignore", under="ignore"):
        result = fit_cook_torrance(wi[take], wo[take], f[take], weighting="solid-angle")
    log.info("%s: prior %r (fit residual rms %.3g)", _NAME, result.model, result.residual_rms)
    return result.model
