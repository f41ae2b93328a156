"""The error of a product (a matrix, textures, a MERL table, a fitted model, an export) as
its readers will see it, estimated from data it did not see.

A product is a BRDF a user takes away: evaluated by its reader's own lookup (bilinear
textures, MERL's nearest bin, the renderer's interpolation of an export) at any pair of
directions, not only at the ones measured. Its error is judged on the **validation set**:
M direction pairs uniform in solid angle up to the zenith limit, ωi and ωo independent,
each weighted by cos²θi (the trade-off study's metric, :func:`validation_pairs`),

    e(P) = √( Σ_m w_m (P(v_m) − f(v_m))² / Σ_m w_m f(v_m)² ),

with f the BRDF being measured. On real data f is unknown at v_m. The estimate splits the
product's deviation from the truth at v_m into two parts that can both be measured:

    P(v_m) − f(v_m) = [P(v_m) − F(v_m)] + [F(v_m) − f(v_m)],

where F is the reference reconstruction (:class:`processing.scattered.ScatteredBRDF`) of all
the samples. The first part, the product's deviation from the reconstruction, is evaluated
exactly, with the product's own lookup, at the validation pairs. The second, the
reconstruction's error, is taken from the **held-out** residual r_s of the sample s(m)
nearest v_m in the reconstruction's embedding (:meth:`ScatteredBRDF.nearest_samples`): r_s is
the prediction of sample s from the others with s's whole group left out — k-fold over
fly paths, or folds of configurations
(:meth:`ScatteredBRDF.held_out_residuals`). So each validation pair stands for a point of the
uniform measure, and its nearest sample for what the data say about the error there: the
density of the design (dense near the lobe for an adaptive one) does not weight the
estimate. The residual of a measured sample includes its own noise, σ_s² in the mean,
which the product does not carry; Σ w σ² is subtracted (not per pair, which would bias the
sum upwards). The denominator is the reconstruction's Σ w F(v_m)².

So the estimate is

    ê(P) = √( max(Σ w (P − F + r_s)² − Σ w σ_s², 0) / Σ w F² ),

over the pairs where the reconstruction has a value and both zeniths lie within the ones
sampled (its coverage: beyond the outermost samples — the grazing band of a grid whose last
cell centre is at 75° — the reconstruction, its fitted prior and a fitted model extrapolate
alike, so the data cannot tell their error there; the true error over all pairs is given
beside, in simulation). A pair the product has
no value at counts as P = 0 (what a renderer reads from a missing bin). ``against
reconstruction``, √(Σ w (P − F)² / Σ w F²), is the format's own cost on these data: the
reconstruction re-tabulated in the product's format (the **format floor** on real data);
in simulation, the floor is the truth tabulated in that format and the true error e(P)
is known too (:attr:`ProductJudge.truth`).

Where the data cannot tell — no held-out residual (a single group), or the reconstruction
covering less than :data:`MIN_COVERAGE` of the validation measure — the estimate is None
and :attr:`ProductError.note` says why: no small number is printed in its place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:  # the reconstruction judged against; its module loads SciPy's KD-tree
    from .scattered import ScatteredBRDF

__all__ = ["ProductError", "ProductJudge", "validation_pairs", "weighted_relative_error", "DEFAULT_PAIRS",
           "DEFAULT_SEED", "MIN_COVERAGE"]

#: M, the validation set's direction pairs: the estimate's Monte-Carlo spread falls as 1/√M
#: in the smooth part; a glossy peak sees ~1 % of them.
DEFAULT_PAIRS = 20_000
#: The validation set's seed: the same pairs for every product, setting and study.
DEFAULT_SEED = 20_240_601
#: Pairs up to this much beyond the outermost sampled zenith are judged (a sample's
#: neighbourhood reaches past it by about half a grid step).
ZENITH_SLACK_DEG = 0.5
#: Below this fraction of the weighted validation measure covered by the reconstruction,
#: the data cannot tell a product's error: no estimate.
MIN_COVERAGE = 0.5


def validation_pairs(max_zenith_deg: float, n: int = DEFAULT_PAIRS,
                     seed: int = DEFAULT_SEED) -> tuple[np.ndarray, np.ndarray]:
    """(ωi, ωo), each (n, 3): uniform in solid angle up to ``max_zenith_deg``, ωi and ωo
    independent; the same for the same arguments."""
    rng = np.random.default_rng(seed)
    cos_min = math.cos(math.radians(max_zenith_deg))

    def draw() -> np.ndarray:
        cos_t = rng.uniform(cos_min, 1.0, n)
        phi = rng.uniform(0.0, 2 * np.pi, n)
        sin_t = np.sqrt(np.clip(1.0 - cos_t**2, 0.0, None))
        return np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)

    return draw(), draw()


def weighted_relative_error(est: npt.ArrayLike, truth: npt.ArrayLike, weights: npt.ArrayLike) -> tuple[float, float]:
    """(√(Σ w (est − truth)²) / √(Σ w truth²), coverage): pairs where ``est`` is NaN left out,
    coverage the weight of the rest over all; 0 for an exact all-zero truth, inf for a
    nonzero estimate of it."""
    est, truth, weights = (np.asarray(a, dtype=np.float64) for a in (est, truth, weights))
    have = np.isfinite(est)
    num = float(np.sum(np.where(have, weights * (est - truth) ** 2, 0.0)))
    den = float(np.sum(np.where(have, weights * truth**2, 0.0)))
    coverage = float(np.sum(weights[have]) / np.sum(weights)) if weights.size else math.nan
    if den == 0.0:
        return (0.0 if num == 0.0 else math.inf), coverage
    return math.sqrt(num / den), coverage


@dataclass(frozen=True)
class ProductError:
    """One product's error (module notes), relative, cos²θi-weighted on the validation set.

    ``held_out``: the stated estimate (None: the data cannot tell, ``note`` says why);
    ``against_reconstruction``: the product against the reference reconstruction (the
    format's cost on these data); ``floor``: the format's own floor — the truth tabulated
    in the format in simulation, else the reconstruction re-tabulated (= ``against_reconstruction``),
    as ``floor_source`` says; ``truth``: the true error over the pairs judged (simulation
    only, else None), ``truth_all`` over every pair (the uncovered ones too, where the data
    say nothing); ``coverage``: the weight of the validation pairs judged.
    """

    product: str
    held_out: float | None
    against_reconstruction: float
    floor: float | None
    floor_source: str
    coverage: float
    truth: float | None = None
    note: str = ""
    truth_all: float | None = None

    def to_json(self) -> dict:
        fin = lambda x: None if x is None or not math.isfinite(x) else float(x)  # noqa: E731
        return {"product": self.product, "held_out": fin(self.held_out),
                "against_reconstruction": fin(self.against_reconstruction), "floor": fin(self.floor),
                "floor_source": self.floor_source, "coverage": fin(self.coverage), "truth": fin(self.truth),
                "truth_all": fin(self.truth_all), "note": self.note}

    def describe(self) -> str:
        """One phrase: "1.23 % (held out; format floor 0.9 %, truth 1.1 %)"."""
        head = f"{self.held_out:.2%} held out" if self.held_out is not None else f"error unknown ({self.note})"
        parts = []
        if self.floor is not None:
            parts.append(f"format floor {self.floor:.2%} ({self.floor_source})")
        if self.truth is not None:
            parts.append(f"true {self.truth:.2%}")
        return head + (f"; {', '.join(parts)}" if parts else "")


class ProductJudge:
    """Judges products of one campaign against its data (module notes).

    Parameters
    ----------
    reference : ScatteredBRDF
        The reference reconstruction F of the samples (its ``nearest_samples`` and ``eval``).
    held_out : array (S,)
        The held-out residuals of the samples (prediction − value; NaN: none).
    sigma : array (S,)
        Each sample's standard error (NaN or 0: unknown, taken as 0 — the estimate then
        includes the noise and is conservative).
    max_zenith_deg : float
        The validation set's zenith limit (the products' own).
    truth : object with ``eval(wi, wo)``, optional
        The true BRDF (simulation): the true errors and the format floors are then known.
    sampled_zenith_deg : (float, float), optional
        The largest θi and θo sampled [deg]: pairs beyond them are not judged (module
        notes: there the reconstruction, its prior and a fitted model extrapolate alike, and
        the held-out residuals of samples inside cannot tell their error); the coverage says
        how much of the validation measure that leaves out.
    """

    def __init__(self, reference: ScatteredBRDF, held_out: npt.ArrayLike, sigma: npt.ArrayLike, *,
                 max_zenith_deg: float, pairs: int = DEFAULT_PAIRS, seed: int = DEFAULT_SEED, truth: Any = None,
                 sampled_zenith_deg: tuple[float, float] | None = None) -> None:
        self.wi, self.wo = validation_pairs(max_zenith_deg, pairs, seed)
        self.weights = self.wi[:, 2] ** 2
        self.max_zenith_deg = float(max_zenith_deg)
        self.reference_at = np.asarray(reference.eval(self.wi, self.wo), dtype=np.float64)
        owner = reference.nearest_samples(self.wi, self.wo)
        r = np.asarray(held_out, dtype=np.float64)
        s = np.asarray(sigma, dtype=np.float64)
        s = np.where(np.isfinite(s), s, 0.0)
        self._r, self._noise = r[owner], s[owner] ** 2
        self.judged = np.isfinite(self.reference_at)
        if sampled_zenith_deg is not None:  # beyond the outermost samples every product extrapolates alike
            zi, zo = (math.cos(math.radians(min(float(z) + ZENITH_SLACK_DEG, 90.0))) for z in sampled_zenith_deg)
            self.judged &= (self.wi[:, 2] >= zi) & (self.wo[:, 2] >= zo)
        w_all = float(np.sum(self.weights))
        self.coverage = float(np.sum(self.weights[self.judged]) / w_all) if w_all > 0 else 0.0
        self._have_residuals = bool(np.any(np.isfinite(self._r[self.judged])))
        self.truth_at = None if truth is None else _mean_channel(truth.eval(self.wi, self.wo))

    def at(self, brdf: Any) -> np.ndarray:
        """A product's values (M,) at the validation pairs, by its own ``eval`` (channel mean)."""
        return _mean_channel(brdf.eval(self.wi, self.wo))

    def judge(self, product: str, values: npt.ArrayLike, floor_values: npt.ArrayLike | None = None,
              tabulated: bool = True) -> ProductError:
        """The error of a product whose values at the validation pairs are ``values`` (M,)
        (:meth:`at`); ``floor_values``: the truth tabulated in the product's format, at the
        same pairs (simulation), for the floor. ``tabulated=False``: a product that is no
        tabulation (a fitted model, the reconstruction itself) has no format floor."""
        with np.errstate(over="ignore", invalid="ignore"):  # an overflowing product is judged inf, not a warning
            return self._judge(product, values, floor_values, tabulated)

    def _judge(self, product: str, values: npt.ArrayLike, floor_values: npt.ArrayLike | None,
               tabulated: bool) -> ProductError:
        p = np.asarray(values, dtype=np.float64)
        p = np.where(np.isnan(p), 0.0, p)  # no value: a renderer reads 0 (an infinite one stays inf)
        j = self.judged
        w = self.weights[j]
        F = self.reference_at[j]
        den = float(np.sum(w * F**2))
        dev = p[j] - F
        against = math.sqrt(float(np.sum(w * dev**2)) / den) if den > 0 else math.inf
        against = against if math.isfinite(against) else math.inf
        note = ""
        held: float | None = None
        if self.coverage < MIN_COVERAGE:
            note = (f"the reconstruction covers {self.coverage:.0%} of the validation measure (< {MIN_COVERAGE:.0%}): "
                    "the data cannot tell")
        elif not self._have_residuals:
            note = "no held-out residual (the data form a single group)"
        elif den == 0:
            note = "the reconstruction is zero"
        else:
            r = np.where(np.isfinite(self._r[j]), self._r[j], 0.0)
            num = float(np.sum(w * (dev + r) ** 2)) - float(np.sum(w * self._noise[j]))
            held = math.sqrt(max(num, 0.0) / den)
        truth = floor = None
        source = "reconstruction re-tabulated"
        truth_all = None
        if self.truth_at is not None:
            # like with like: the true error over the pairs judged (the coverage says how many),
            # and over all of them (what a renderer meets, the uncovered pairs included)
            truth = weighted_relative_error(p[j], self.truth_at[j], w)[0]
            truth_all = weighted_relative_error(p, self.truth_at, self.weights)[0]
            if floor_values is not None:
                fv = np.asarray(floor_values, dtype=np.float64)
                floor = weighted_relative_error(np.where(np.isfinite(fv[j]), fv[j], 0.0), self.truth_at[j], w)[0]
                source = "truth tabulated"
        if not tabulated:
            floor, source = None, ""
        elif floor is None:
            floor = against
            source = "reconstruction re-tabulated"
        return ProductError(product, held, against, floor, source, self.coverage, truth, note, truth_all)


def _mean_channel(f: npt.ArrayLike) -> np.ndarray:
    f = np.asarray(f, dtype=np.float64)
    return f.mean(axis=-1) if f.ndim == 2 else f
