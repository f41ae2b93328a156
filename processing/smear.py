"""The smear of fly-scan readings: box averages along a path, corrected to second order.

A fly scan (``drivers.fly.FlySegment``) moves the arms along a straight joint-space path,
parametrized by its path fraction s ∈ [0, 1], while the detector integrates back to back.
Reading k is the *time* average of the signal f(s) over its window [t_a, t_b]:

    r_k = (1/T) ∫_{t_a}^{t_b} f(s(t)) dt.

Within most windows the arms run at constant acceleration, so s(t) is quadratic in t and
is known from three path fractions: at the window's start, its centre in time and its end
(s_a, s_m, s_b) — a window holding one of the trapezoid's corners (a ramp's end, the
arrival) is quadratic on each side only, and its moments come exactly from the motion
(:func:`path_moments`). Expanding f about the time-weighted centroid

    c = E[s] = (s_a + 4 s_m + s_b)/6                     (Simpson: exact for quadratic s(t))

the first-order term vanishes and

    r = f(c) + ½ f''(c) · V + O(f⁗ w⁴),   V = E[(s − c)²] = w²/12 + q²/45,

with w = s_b − s_a and q = s_a + s_b − 2 s_m (q = 0 at constant speed, where ½V = w²/24:
the box average's familiar bias). So each reading is assigned the configuration at c, and

    f(c) ≈ r − ½ V f''(c),

with f'' from the three-point non-uniform stencil of neighbouring readings of the same
segment (the second derivative of the parabola through them; on box averages rather than
point values it errs at fourth order). The first and last readings of a segment have a
neighbour on one side only: ``ends="one-sided"`` (default) takes the parabola through that
reading and its next two (first order in the spacing, at an end where f'' is usually
small), ``"uncorrected"`` leaves them as they are; either way they are flagged
(``one_sided`` / ``corrected``). A segment with fewer than three distinct window centres is
left uncorrected. Readings of a still arm (w = 0: after the arrival) have no smear.

Noise. The corrected value is a linear combination Σ_j b_j r_j of the stencil's readings
(b_k = 1 − ½ V_k a_k, b_j = −½ V_k a_j for the neighbours, a the stencil's weights), so
its variance is Σ_j b_j² σ_j²: at constant speed, back to back (spacing h = w · interval /
integration), the factor is (1 + 2c)² + 2c² with c = (w/h)²/24 ≈ 0.027 for a 20 ms window
every 25 ms — 11 % more variance. Neighbouring corrected values share readings (their
correlation is about c), which the returned per-reading variances leave out.

When this is enough. The residual is the fourth-order term, f⁗ w⁴/1920 at constant speed,
plus the stencil's error, (w²/24)(h²/12) f⁗ on a uniform spacing h — most of it. For a
Gaussian lobe of width σ_ℓ (in s; |f⁗| ≤ 3 f/σ_ℓ⁴ at its peak) the raw bias is (w/σ_ℓ)²/24
of the peak and the residual about (w/σ_ℓ)⁴ (1/640 + (h/w)²/96) ≈ (w/σ_ℓ)⁴/60 back to back:
a window of a tenth of the lobe leaves 4e-4 raw and 2e-6 after the correction. The model
holds while the smear is small against the lobe — w ≲ σ_ℓ/4, where the residual stays
below the 5e-5 relative shot noise of a 20 ms reading of a few nA — so the planner must
choose the velocities so that it is:
v · T_int ≲ σ_ℓ/4 in joint degrees, slow where the lobe is steep and narrow (the adaptive
design slows down there), fast on the diffuse background. Beyond that the correction fails
visibly (tests/processing/test_smear.py, tests/simulator/test_flyscan.py) rather than
silently: the returned variances do not include the model's residual.
"""

from __future__ import annotations

from typing import Callable, Protocol

import numpy as np
import numpy.typing as npt

__all__ = ["Desmeared", "window_moments", "path_moments", "segment_moments", "trapezoid_corners_s", "desmear"]

class PathSegment(Protocol):
    """What :func:`segment_moments` reads of a fly segment (a :class:`drivers.fly.FlySegment`;
    processing does not import drivers)."""

    @property
    def length_deg(self) -> float: ...
    @property
    def velocity_deg_s(self) -> float: ...
    @property
    def acceleration_deg_s2(self) -> float: ...
    def fraction(self, t_s: npt.ArrayLike) -> np.ndarray: ...


#: Window centres closer than this (in s) count as the same point (the still readings after
#: an arrival all sit at s = 1).
SAME_S = 1e-12


class Desmeared(tuple):
    """What :func:`desmear` returns: unpacks as ``(values, s_centre, variances, corrected)``.

    Attributes (arrays of the readings' shape, in their order)
    ----------
    values : the corrected readings, estimates of f at ``s_centre``.
    s_centre : the time-weighted centroid c of each window's path fractions.
    variances : the propagated variances (None when none were given).
    corrected : True where the value is the second-order estimate (a central or one-sided
        stencil, or a still reading that needs none); False where left as read.
    one_sided : True where the stencil was one-sided (a segment's end).
    correction : what was subtracted, ½ V f''.
    """

    one_sided: np.ndarray
    correction: np.ndarray

    def __new__(cls, values: np.ndarray, s_centre: np.ndarray, variances: np.ndarray | None, corrected: np.ndarray,
                one_sided: np.ndarray, correction: np.ndarray) -> "Desmeared":
        self = super().__new__(cls, (values, s_centre, variances, corrected))
        self.one_sided, self.correction = one_sided, correction
        return self

    values = property(lambda self: self[0])
    s_centre = property(lambda self: self[1])
    variances = property(lambda self: self[2])
    corrected = property(lambda self: self[3])


def window_moments(s_start: npt.ArrayLike, s_end: npt.ArrayLike,
                   s_mid: npt.ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(c, V): each window's time-weighted centroid and variance of s (module notes).

    ``s_mid`` is s at the window's centre in time; None assumes constant speed
    (s_mid = (s_start + s_end)/2, so c is the midpoint and V = w²/12).
    """
    a = np.asarray(s_start, dtype=float)
    b = np.asarray(s_end, dtype=float)
    m = 0.5 * (a + b) if s_mid is None else np.asarray(s_mid, dtype=float)
    w = b - a
    q = a + b - 2.0 * m
    return (a + 4.0 * m + b) / 6.0, w * w / 12.0 + q * q / 45.0


def path_moments(fraction: Callable[[np.ndarray], npt.ArrayLike], t_start: npt.ArrayLike, t_end: npt.ArrayLike,
                 corners: npt.ArrayLike = (), nodes: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """(c, V): the time-weighted centroid and variance of s over each window, exactly.

    The three-fraction moments of :func:`window_moments` assume constant acceleration
    within a window; a window holding a corner of the trapezoid (the end of a ramp, the
    arrival) is quadratic on each side of it only. Here the window is split at the
    ``corners`` (times, same clock as ``t_start``/``t_end``; for a FlySegment started at
    t0: t0 + t_acc, t0 + T − t_acc, t0 + T with t_acc = min(v, √(L a))/a, T its duration —
    :func:`trapezoid_corners_s`) and each piece integrated by Gauss–Legendre, exact for
    E[s] and E[s²] of a quadratic s(t) with 3 nodes.

    Parameters
    ----------
    fraction : callable
        s(t), vectorized (e.g. ``lambda t: segment.fraction(t - t0)``).
    t_start, t_end : array (n,)
    corners : array (K,) or (n, K)
    """
    ta = np.asarray(t_start, dtype=float)
    tb = np.asarray(t_end, dtype=float)
    k = np.asarray(corners, dtype=float)
    k = np.broadcast_to(k, ta.shape + k.shape[-1:]) if k.ndim <= 1 else k
    bounds = np.concatenate([ta[:, None], np.sort(np.clip(k, ta[:, None], tb[:, None]), axis=1), tb[:, None]], axis=1)
    x, w = np.polynomial.legendre.leggauss(nodes)
    width = tb - ta
    pieces = []
    for q in range(bounds.shape[1] - 1):
        lo, hi = bounds[:, q], bounds[:, q + 1]
        half = 0.5 * (hi - lo)
        sv = np.asarray(fraction(lo[:, None] + half[:, None] * (x[None, :] + 1.0)), dtype=float)
        pieces.append((half, sv))
    m1 = sum(half * (sv * w).sum(axis=1) for half, sv in pieces)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(width > 0, m1 / width, np.asarray(fraction(ta), dtype=float))
        m2 = sum(half * ((sv - c[:, None]) ** 2 * w).sum(axis=1) for half, sv in pieces)  # centred: no cancellation
        V = np.where(width > 0, m2 / width, 0.0)
    return c, V


def segment_moments(segment: PathSegment, t0_s: float, t_start: npt.ArrayLike,
                    t_end: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """:func:`path_moments` of windows along a fly segment started at ``t0_s``: anything
    with ``fraction(t)``, ``length_deg``, ``velocity_deg_s`` and ``acceleration_deg_s2``
    (a :class:`drivers.fly.FlySegment`), its corners from :func:`trapezoid_corners_s`."""
    corners = trapezoid_corners_s(segment.length_deg, segment.velocity_deg_s, segment.acceleration_deg_s2, t0_s)
    return path_moments(lambda t: segment.fraction(np.asarray(t, dtype=float) - t0_s), t_start, t_end, corners)


def trapezoid_corners_s(length: npt.ArrayLike, velocity: npt.ArrayLike, acceleration: npt.ArrayLike,
                        t0_s: float = 0.0) -> np.ndarray:
    """The instants [s] where a rest-to-rest trapezoid's acceleration jumps — the end of the
    ramp up, the start of the ramp down, the arrival (:mod:`drivers.motion`'s profile;
    a triangle has the first two equal) — for :func:`path_moments`."""
    L, v, a = (np.asarray(x, dtype=float) for x in (length, velocity, acceleration))
    v_peak = np.minimum(v, np.sqrt(L * a))
    t_acc = v_peak / a
    T = np.where(L < v * v / a, 2.0 * np.sqrt(L / a), L / v + v / a)
    return np.stack([t0_s + t_acc, t0_s + (T - t_acc), t0_s + T], axis=-1)


def _parabola_weights(x0: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weights (a0, a1, a2) with f'' ≈ a0 f(x0) + a1 f(x1) + a2 f(x2) (distinct points)."""
    return (2.0 / ((x0 - x1) * (x0 - x2)), 2.0 / ((x1 - x0) * (x1 - x2)), 2.0 / ((x2 - x0) * (x2 - x1)))


def desmear(values: npt.ArrayLike, s_start: npt.ArrayLike, s_end: npt.ArrayLike, segment_index: npt.ArrayLike,
            variances: npt.ArrayLike | None = None, *, s_mid: npt.ArrayLike | None = None,
            moments: tuple[npt.ArrayLike, npt.ArrayLike] | None = None, ends: str = "one-sided") -> Desmeared:
    """Correct fly-scan readings for their box average along the path, to second order.

    Parameters
    ----------
    values : array (n,)
        The readings, in any unit (a current, a BRDF value: the model is linear).
    s_start, s_end : array (n,)
        Path fraction at each window's start and end (along its segment; the caller maps
        s to joints and angles, e.g. ``FlySegment.at_fraction``).
    segment_index : array of int (n,)
        The segment of each reading; stencils never cross segments. Readings of a segment
        need not be contiguous or ordered.
    variances : array (n,), optional
        Each reading's noise variance, propagated to the corrected values.
    s_mid : array (n,), optional
        Path fraction at each window's centre in time (module notes); default constant
        speed. Give it: in the trapezoid's ramps the speed changes within a window.
    moments : (array (n,), array (n,)), optional
        Each window's centroid c and variance V of s, when known exactly
        (:func:`path_moments`: a window holding a corner of the trapezoid); overrides
        ``s_start``/``s_mid``/``s_end`` for c and V (``s_start``, ``s_end`` still checked).
    ends : {"one-sided", "uncorrected"}
        What the first and last readings of a segment get (module notes).

    Returns
    -------
    Desmeared
    """
    if ends not in ("one-sided", "uncorrected"):
        raise ValueError(f"desmear: ends must be 'one-sided' or 'uncorrected', got {ends!r}")
    r = np.asarray(values, dtype=float)
    n = r.shape[0] if r.ndim else 0
    arrays = {"s_start": s_start, "s_end": s_end, "segment_index": segment_index}
    if s_mid is not None:
        arrays["s_mid"] = s_mid
    if variances is not None:
        arrays["variances"] = variances
    for name, a in arrays.items():
        if np.shape(a) != (n,):
            raise ValueError(f"desmear: {name} has shape {np.shape(a)}, expected ({n},) like values")
    if moments is not None:
        c, V = (np.asarray(m, dtype=float) for m in moments)
        if c.shape != (n,) or V.shape != (n,):
            raise ValueError(f"desmear: moments have shapes {c.shape}, {V.shape}, expected ({n},) like values")
    else:
        c, V = window_moments(s_start, s_end, s_mid)
    if np.any(~np.isfinite(c)) or np.any(~np.isfinite(r)):
        raise ValueError("desmear: values and path fractions must be finite")
    seg = np.asarray(segment_index)
    var = None if variances is None else np.asarray(variances, dtype=float)

    corr = np.zeros(n)
    out_var = None if var is None else var.copy()
    still_all = V <= SAME_S**2  # a still window needs nothing (exact moments leave rounding)
    corrected = still_all.copy()
    one_sided = np.zeros(n, dtype=bool)
    for g in np.unique(seg):
        idx = np.flatnonzero(seg == g)
        idx = idx[np.argsort(c[idx], kind="stable")]
        cs = c[idx]
        # distinct centres: the first reading of each run of equal centres stands for them
        distinct = np.concatenate([[True], np.diff(cs) > SAME_S])
        pts = idx[distinct]  # readings used as stencil points, by increasing s
        xs = c[pts]
        if len(pts) < 3:
            continue
        pos = np.cumsum(distinct) - 1  # each reading's point among pts
        left, right = pos - 1, pos + 1
        central = (left >= 0) & (right < len(pts))
        lo_end = left < 0  # (else central, or at the high end: the two points below)
        # the three stencil points per reading, as indices into pts
        p0 = np.where(central, left, np.where(lo_end, pos, pos - 2))
        p1, p2 = p0 + 1, p0 + 2
        still = still_all[idx]
        use = ~still & (central | (ends == "one-sided"))
        k_rows = idx[use]
        i0, i1, i2 = pts[p0[use]], pts[p1[use]], pts[p2[use]]
        a0, a1, a2 = _parabola_weights(xs[p0[use]], xs[p1[use]], xs[p2[use]])
        half_v = 0.5 * V[k_rows]
        corr[k_rows] = half_v * (a0 * r[i0] + a1 * r[i1] + a2 * r[i2])
        corrected[k_rows] = True
        one_sided[k_rows] = ~central[use]
        if var is not None:
            assert out_var is not None  # a copy of var, made above
            # b_j = δ_jk − ½V a_j over the three points, one of which is the reading itself
            # (or its equal-centre stand-in, which is then an other reading)
            total = np.zeros(len(k_rows))
            self_b = np.ones(len(k_rows))
            for ij, aj in ((i0, a0), (i1, a1), (i2, a2)):
                is_self = ij == k_rows
                self_b = self_b - np.where(is_self, half_v * aj, 0.0)
                total = total + np.where(is_self, 0.0, (half_v * aj) ** 2 * var[ij])
            out_var[k_rows] = self_b**2 * var[k_rows] + total
    return Desmeared(values=r - corr, s_centre=c, variances=out_var, corrected=corrected, one_sided=one_sided,
                     correction=corr)
