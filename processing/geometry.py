"""Directions on the hemisphere above a flat sample.

Conventions (docs/conventions.md): local frame with the normal n = +z; a direction is a unit vector
(x, y, z) with cos θ = z and φ = atan2(y, x). **Both ωi and ωo point away from the
surface** (ωi towards the light, ωo towards the detector), as in pbrt and Mitsuba; the
slides' incoming ray −ωi therefore appears here as ωi, and (−ωi · n) as (ωi · n).

Arrays follow colour-science: any leading shape, vector components on the last axis.
Radians throughout; degrees only at the edges of the program.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

#: Tolerance on |v|² − 1 for a vector to count as a unit direction. float32 round-off is
#: ~1e-7; 2e-3 accepts every honest normalization and rejects e.g. degrees or raw offsets.
UNIT_TOLERANCE = 2e-3


def as_directions(v: npt.ArrayLike, name: str = "direction", dtype: npt.DTypeLike | None = None) -> np.ndarray:
    """Check that ``v`` holds unit vectors (..., 3) and return them renormalized.

    Vectors within :data:`UNIT_TOLERANCE` of unit length are rescaled to exactly unit
    length; anything further off is a caller's mistake and raises ``ValueError`` (we do not
    guess what a vector of length 2 or 0 was meant to be). NaN vectors pass through as NaN.
    Integer input is promoted to float64; float32 stays float32 unless ``dtype`` asks for
    another floating type (the check and renormalization are then done in ``dtype``).
    """
    v = np.asarray(v)
    if v.shape[-1:] != (3,):
        raise ValueError(f"{name}: expected an array of 3-vectors with shape (..., 3), got shape {v.shape}")
    v = _floating(v, dtype)
    n2 = np.einsum("...i,...i->...", v, v)
    bad = np.abs(n2 - 1) > UNIT_TOLERANCE  # NaN compares False: NaN passes through
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"{name}: {int(bad.sum())} vector(s) are not unit length within {UNIT_TOLERANCE:g} "
            f"(e.g. |v| = {float(np.sqrt(n2[idx])):.6g} at index {idx}); pass unit direction vectors"
        )
    return v / np.sqrt(n2)[..., None]


def _floating(a: np.ndarray, dtype: npt.DTypeLike | None) -> np.ndarray:
    """``a`` in ``dtype``, or else in its own floating type (float32 stays float32), integers as float64."""
    if dtype is not None:
        return a.astype(dtype, copy=False)
    return a if np.issubdtype(a.dtype, np.floating) else a.astype(np.float64)


#: Rounding allowance of :func:`as_cosines`, in units of the dtype's machine epsilon. A
#: cosine computed as the dot product of two unit 3-vectors (each renormalized by
#: :func:`as_directions`) is off by <= ~4 eps (2 eps observed over 10^7 random pairs).
COS_ULPS = 4


def as_cosines(c: npt.ArrayLike, name: str = "cosine", lo: float = -1.0, hi: float = 1.0, ulps: float = COS_ULPS,
               dtype: npt.DTypeLike | None = None) -> np.ndarray:
    """Check that ``c`` holds cosines in [lo, hi] up to rounding, and return them clamped.

    Values at most ``ulps`` machine epsilons (of the floating dtype of ``c``) outside
    [lo, hi] are rounding of the computation that produced them and are clamped to the
    interval; anything further out is a caller's mistake (degrees, an unnormalized dot
    product, a sine) and raises ``ValueError`` naming ``name`` and the offending value —
    the cosine counterpart of :func:`as_directions`. NaN passes through as NaN.
    Integer input is promoted to float64; float32 stays float32 (and gets the float32
    allowance) unless ``dtype`` asks for another floating type.
    """
    c = _floating(np.asarray(c), dtype)
    tol = ulps * np.finfo(c.dtype).eps
    bad = (c < lo - tol) | (c > hi + tol)  # NaN compares False: NaN passes through
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"{name}: {int(bad.sum())} value(s) lie outside [{lo:g}, {hi:g}] by more than rounding "
            f"({ulps:g} ulp = {tol:.3g}) (e.g. {float(c[idx])!r} at index {idx}); pass cosines, not angles "
            f"or unnormalized dot products"
        )
    return np.clip(c, lo, hi)


def spherical_to_vector(theta: npt.ArrayLike, phi: npt.ArrayLike) -> np.ndarray:
    """Unit vectors (..., 3) from zenith ``theta`` and azimuth ``phi`` [rad] (broadcast)."""
    theta, phi = np.broadcast_arrays(np.asarray(theta, dtype=float), np.asarray(phi, dtype=float))
    s = np.sin(theta)
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], axis=-1)


def vector_to_spherical(v: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(θ, φ) [rad] of vectors (..., 3); θ ∈ [0, π], φ ∈ (−π, π].

    θ is computed as atan2(√(x² + y²), z), which is accurate near the pole and the horizon,
    unlike arccos(z).
    """
    v = np.asarray(v, dtype=float)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.arctan2(np.hypot(x, y), z), np.arctan2(y, x)


def angle_between(a: npt.ArrayLike, b: npt.ArrayLike) -> np.ndarray:
    """Angle [rad] between unit vectors, stable for nearly equal and nearly opposite vectors.

    Uses 2·atan2(|a − b|, |a + b|) (Kahan), which keeps full precision where arccos(a·b)
    loses half the digits (at 1e-8 rad arccos returns 0).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return 2.0 * np.arctan2(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))


def half_vector(wi: npt.ArrayLike, wo: npt.ArrayLike) -> np.ndarray:
    """h = (ωi + ωo)/|ωi + ωo|; where ωi = −ωo (h undefined) the normal +z is returned."""
    s = np.asarray(wi) + np.asarray(wo)
    norm = np.linalg.norm(s, axis=-1, keepdims=True)
    degenerate = norm < 1e-12
    n = np.zeros_like(s)
    n[..., 2] = 1.0
    return np.where(degenerate, n, s / np.where(degenerate, 1.0, norm))


def mirror(w: npt.ArrayLike) -> np.ndarray:
    """Mirror direction about the normal: r = 2(n·ω)n − ω = (−x, −y, z)."""
    w = np.asarray(w)
    return w * np.array([-1.0, -1.0, 1.0], dtype=w.dtype if np.issubdtype(w.dtype, np.floating) else float)


def half_diff_angles(wi: npt.ArrayLike, wo: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rusinkiewicz's half/difference angles (θh, φh, θd, φd) [rad] (Rusinkiewicz 1998).

    h is the half vector; d is ωi expressed in the frame in which h is the pole: ωi rotated
    by −φh about n, then by −θh about the binormal (y). θh, θd ∈ [0, π/2] for directions on
    the hemisphere; φd ∈ (−π, π] (MERL folds it to [0, π) by reciprocity).
    """
    wi = np.asarray(wi, dtype=float)
    h = half_vector(wi, np.asarray(wo, dtype=float))
    theta_h, phi_h = vector_to_spherical(h)
    d = _rotate_z(wi, -phi_h)
    d = _rotate_y(d, -theta_h)
    theta_d, phi_d = vector_to_spherical(d)
    return theta_h, phi_h, theta_d, phi_d


def half_diff_to_directions(theta_h: npt.ArrayLike, phi_h: npt.ArrayLike, theta_d: npt.ArrayLike,
                            phi_d: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`half_diff_angles`: (ωi, ωo) from (θh, φh, θd, φd)."""
    d = spherical_to_vector(theta_d, phi_d)
    h = spherical_to_vector(theta_h, phi_h)
    wi = _rotate_z(_rotate_y(d, np.asarray(theta_h, float)), np.asarray(phi_h, float))
    wo = 2.0 * np.einsum("...i,...i->...", wi, h)[..., None] * h - wi
    return wi, wo


def _rotate_z(v: np.ndarray, angle: npt.ArrayLike) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(np.broadcast_arrays(c * x - s * y, s * x + c * y, z), axis=-1)


def _rotate_y(v: np.ndarray, angle: npt.ArrayLike) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(np.broadcast_arrays(c * x + s * z, y, -s * x + c * z), axis=-1)


#: How close [cells] a cell coordinate must be to an edge to be taken as on it: far above
#: the ulp-level noise of a direction's angles (~1e-15 rad, ~1e-12 cells even at R = 1000)
#: and far below any meaningful angular difference (1e-9 cells is < 1e-8 deg at any R).
EDGE_SNAP = 1e-9


def _snap_to_edges(x: npt.ArrayLike) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    edge = np.rint(x)
    return np.where(np.abs(x - edge) <= EDGE_SNAP, edge, x)


#: Slack on a zenith limit when deciding whether a direction or a cell centre is within it
#: [rad]: one computed to lie on the limit (rounding) is inside.
ZENITH_SLACK = 1e-12

#: θ spacings of a :class:`HemisphereGrid`.
SPACINGS = ("uniform", "sqrt")


@dataclass(frozen=True)
class HemisphereGrid:
    """The slides' discretization of the hemisphere: R cells in θ and R cells in φ.

    Cells are uniform in θ over [0, ``max_zenith``] and in φ over [0, 2π); the sample point
    of a cell is its centre. Cells are numbered with the slides' sequential index
    ``k = R·r1 + r2`` — r1 the φ index (major), r2 the θ index (minor) — here 0-based
    (the slides count from 1): k ∈ [0, N), N = R².

    Parameters
    ----------
    resolution : int
        R, the number of steps in θ and in φ (>= 1).
    max_zenith : float
        Upper edge of the last θ cell [rad], in (0, π/2].
    spacing : {"uniform", "sqrt"}
        "uniform": θ edges θmax·k/R (the slides'). "sqrt": θ edges θmax·(k/R)², cells
        uniform in √θ — fine near the pole, as MERL spaces its θh bins to resolve a
        specular peak; a cell's centre is the midpoint in √θ.
    """

    resolution: int
    max_zenith: float = np.pi / 2
    spacing: str = "uniform"

    def __post_init__(self) -> None:
        if (isinstance(self.resolution, bool) or not isinstance(self.resolution, (int, np.integer))
                or self.resolution < 1):
            raise ValueError(f"hemisphere grid: resolution must be an integer >= 1, got {self.resolution!r}")
        if not (0 < self.max_zenith <= np.pi / 2 + 1e-12):
            raise ValueError(f"hemisphere grid: max_zenith must be in (0, pi/2] rad, got {self.max_zenith!r}")
        if self.spacing not in SPACINGS:
            raise ValueError(f"hemisphere grid: spacing must be one of {', '.join(SPACINGS)}, got {self.spacing!r}")

    def _theta_of(self, u: np.ndarray) -> np.ndarray:
        """θ at the fraction u ∈ [0, 1] of the θ range (u uniform across cells)."""
        return self.max_zenith * (u if self.spacing == "uniform" else u * u)

    @property
    def size(self) -> int:
        """N = R², the number of cells."""
        return self.resolution**2

    @property
    def theta_edges(self) -> np.ndarray:
        return self._theta_of(np.linspace(0.0, 1.0, self.resolution + 1))

    @property
    def phi_edges(self) -> np.ndarray:
        return np.linspace(0.0, 2 * np.pi, self.resolution + 1)

    @property
    def theta_centers(self) -> np.ndarray:
        if self.spacing == "uniform":
            e = self.theta_edges
            return 0.5 * (e[:-1] + e[1:])
        return self._theta_of((np.arange(self.resolution) + 0.5) / self.resolution)

    @property
    def phi_centers(self) -> np.ndarray:
        e = self.phi_edges
        return 0.5 * (e[:-1] + e[1:])

    def index(self, phi_index: npt.ArrayLike, theta_index: npt.ArrayLike) -> np.ndarray:
        """k = R·r1 + r2 from the φ index r1 and the θ index r2 (0-based)."""
        r1, r2 = np.asarray(phi_index), np.asarray(theta_index)
        R = self.resolution
        if np.any((r1 < 0) | (r1 >= R) | (r2 < 0) | (r2 >= R)):
            raise ValueError(f"hemisphere grid: cell indices must lie in [0, {R}), got phi {r1}, theta {r2}")
        return R * r1 + r2

    def split(self, k: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(r1, r2) = (φ index, θ index) of the sequential index k."""
        k = np.asarray(k)
        if np.any((k < 0) | (k >= self.size)):
            raise ValueError(f"hemisphere grid: index must lie in [0, {self.size}), got {k}")
        return np.divmod(k, self.resolution)

    def angles(self, k: npt.ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(φ, θ) [rad] of cell centres for indices ``k`` (all N cells in index order by default)."""
        k = np.arange(self.size) if k is None else k
        r1, r2 = self.split(k)
        return self.phi_centers[r1], self.theta_centers[r2]

    def directions(self, k: npt.ArrayLike | None = None) -> np.ndarray:
        """Unit vectors (..., 3) of cell centres (all N in index order by default)."""
        phi, theta = self.angles(k)
        return spherical_to_vector(theta, phi)

    def theta_coordinate(self, theta: npt.ArrayLike) -> np.ndarray:
        """The grid's own continuous θ cell coordinate of ``theta`` [rad], in [0, R]: θ/θmax·R
        ("uniform") or √(θ/θmax)·R ("sqrt"), so cell r2 spans [r2, r2 + 1) and its centre sits
        at r2 + ½. θ outside [0, θmax] is clamped."""
        x = np.clip(np.asarray(theta, dtype=float) / self.max_zenith, 0.0, 1.0)
        return (x if self.spacing == "uniform" else np.sqrt(x)) * self.resolution

    def lookup(self, w: npt.ArrayLike, interpolation: str = "bilinear") -> tuple[np.ndarray, np.ndarray]:
        """Cells (..., K) and weights (..., K) of unit vectors w (..., 3): the containing cell
        (``"nearest"``, K = 1), or the four cell centres around w (``"bilinear"``, K = 4) — φ
        periodic, θ clamped to the end centres, linear in the grid's own θ coordinate (√θ on a
        "sqrt" grid). Directions beyond the zenith limit get the last ring's cells: whether
        that is inside is the caller's question."""
        if interpolation == "nearest":
            k = self._containing_cell(vector_to_spherical(w))
            return k[..., None], np.ones(k.shape + (1,))
        if interpolation != "bilinear":
            raise ValueError(f"hemisphere grid: interpolation must be 'nearest' or 'bilinear', got {interpolation!r}")
        theta, phi = vector_to_spherical(w)
        R = self.resolution
        u = np.mod(phi, 2 * np.pi) / (2 * np.pi) * R  # φ cell coordinate: cell r1 spans [r1, r1 + 1)
        v = self.theta_coordinate(theta)
        # centre coordinates; θ clamped to the end centres. A direction within EDGE_SNAP of a
        # centre is on it: all its weight there, not 1 − 1e-16 and a 1e-16 that the last ulp
        # gives to a neighbour or not (whether a pair has an estimate must not depend on it)
        u, v = _snap_to_edges(u - 0.5), _snap_to_edges(np.clip(v - 0.5, 0.0, R - 1.0))
        i0, j0 = np.floor(u), np.minimum(np.floor(v), R - 2 if R > 1 else 0)
        a, b = u - i0, v - j0
        i0 = i0.astype(np.int64) % R
        j0 = j0.astype(np.int64)
        i1, j1 = (i0 + 1) % R, np.minimum(j0 + 1, R - 1)
        cells = np.stack([R * i0 + j0, R * i0 + j1, R * i1 + j0, R * i1 + j1], axis=-1)
        weights = np.stack([(1 - a) * (1 - b), (1 - a) * b, a * (1 - b), a * b], axis=-1)
        return cells, weights

    def cell_of(self, w: npt.ArrayLike) -> np.ndarray:
        """Sequential index of the cell containing each direction (..., 3); −1 outside the grid."""
        theta, phi = vector_to_spherical(w)
        inside = np.isfinite(theta) & np.isfinite(phi) & (theta <= self.max_zenith + ZENITH_SLACK)
        return np.where(inside, self._containing_cell((theta, phi)), -1)

    def _containing_cell(self, angles: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """The sequential index of the cell containing (θ, φ) [rad]: the one rule of binning
        (:meth:`cell_of`) and of the renderer-side lookup (:meth:`lookup` "nearest"), so a
        sample is read back from the cell it was binned into.

        A coordinate within :data:`EDGE_SNAP` cells of an edge is taken to lie on it (and so
        in the cell above): samples on a measurement grid often sit exactly on an edge (an
        in-plane pair has φd = π, an edge for even R), where the last ulp of sin, cos and
        atan2 — which differs between CPUs' SIMD paths and between a vector and its
        renormalized copy — would otherwise pick the cell. θ beyond the grid's range is
        clamped into the end cells; NaN gives cell 0 (callers mask it)."""
        theta, phi = angles
        R = self.resolution
        u = _snap_to_edges(np.mod(phi, 2 * np.pi) / (2 * np.pi) * R)  # φ cell coordinate: r1 spans [r1, r1 + 1)
        v = _snap_to_edges(self.theta_coordinate(theta))
        u, v = np.where(np.isfinite(u), u, 0.0), np.where(np.isfinite(v), v, 0.0)
        i = np.floor(u).astype(np.int64) % R  # (φ → 2π by rounding wraps to cell 0)
        j = np.clip(np.floor(v).astype(np.int64), 0, R - 1)  # θ = max lies in the last cell
        return R * i + j

    def solid_angles(self) -> np.ndarray:
        """Solid angle [sr] of each cell (N,), in index order; they sum to 2π(1 − cos θmax).

        Δφ (cos θ0 − cos θ1), with the difference of cosines written as
        2 sin((θ0 + θ1)/2) sin((θ1 − θ0)/2) so that thin cells near the pole keep their digits.
        """
        e = self.theta_edges
        per_theta = (2.0 * np.sin(0.5 * (e[1:] + e[:-1])) * np.sin(0.5 * (e[1:] - e[:-1]))
                     * (2 * np.pi / self.resolution))
        return np.tile(per_theta, self.resolution)


# ----------------------------------------------------------------------------- zenith limits


def zenith_limit_deg(max_zenith_deg: float, who: str) -> float:
    """``max_zenith_deg`` [deg] as a float in (0, 90]; otherwise a ValueError naming ``who``
    (the one check of a zenith limit: matrices, tables, textures and reconstructions share it)."""
    try:
        z = float(max_zenith_deg)
    except (TypeError, ValueError):  # None, "abc": the same one-line refusal as 95
        z = float("nan")
    if not np.isfinite(z) or not (0.0 < z <= 90.0):
        raise ValueError(f"{who}: max_zenith_deg must be in (0, 90] degrees, got {max_zenith_deg!r}")
    return z


def zenith_limit_rad(max_zenith_deg: float) -> float:
    """The zenith limit [rad] of a checked ``max_zenith_deg`` [deg]: exactly π/2 at 90°, so that
    comparisons with the horizon are exact."""
    return np.pi / 2 if max_zenith_deg == 90.0 else float(np.radians(max_zenith_deg))


def zenith_grid(resolution: int, max_zenith_deg: float, spacing: str = "uniform", *, who: str) -> HemisphereGrid:
    """The :class:`HemisphereGrid` of R = ``resolution`` cells up to ``max_zenith_deg`` [deg],
    the limit checked by :func:`zenith_limit_deg` (its error naming ``who``)."""
    return HemisphereGrid(resolution, zenith_limit_rad(zenith_limit_deg(max_zenith_deg, who)), spacing)
