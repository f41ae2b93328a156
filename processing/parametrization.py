"""Parametrizations of the BRDF matrix: which pair of directions its rows and columns stand for.

A parametrization maps a direction pair (ωi, ωo) to a pair of unit vectors (row, column),
each binned on a :class:`~processing.geometry.HemisphereGrid` of R steps in θ and in φ (the
slides' sequential index k = R·r1 + r2 on both), and back. Where the inverse of a cell
pair's centre has ωi or ωo beyond the grid's zenith limit (or below the horizon) the cell is
*structurally empty*: no measurement can ever fill it, so it is neither data nor "missing".

- ``standard`` — the slides' (12.4.2): rows ωi, columns ωo, uniform in θ up to the zenith
  limit. Every cell pair is valid.
- ``half-diff`` — Rusinkiewicz (1998): rows the half vector ωh, columns the difference
  vector ωd (ωi in the frame where ωh is the pole, :func:`processing.geometry.half_diff_angles`).
  θh cells are uniform in √θh over [0, 90°] (as MERL spaces them: the specular peak is at
  θh = 0 and narrow), ωd cells uniform in θd over [0, 90°] and φd over [0, 360°). An
  isotropic lobe depends on θh alone, and Fresnel on θd alone, so the matrix is of low rank
  where the standard one is φ-circulant (slowly decaying singular values). Isotropy leaves
  f_r unchanged under a shift of φh; reciprocity (ωi ↔ ωo) maps φd to φd + 180°.

(Kautz & McCool's Gram–Schmidt half-angle frame is a third choice in the literature; on
isotropic samples it is the half-diff one up to the φ origin of ωd, so it is not repeated.)
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .geometry import (
    ZENITH_SLACK,
    HemisphereGrid,
    half_diff_angles,
    half_diff_to_directions,
    spherical_to_vector,
    vector_to_spherical,
    zenith_grid,
    zenith_limit_deg,
    zenith_limit_rad,
)

__all__ = ["Parametrization", "PARAMETRIZATIONS", "get_parametrization"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Parametrization:
    """What the rows and columns of a BRDF matrix stand for (module notes).

    Attributes
    ----------
    name : str
        "standard" or "half-diff"; stored with matrices and textures.
    row_label, col_label : str
        The vectors of the rows and columns ("ωi", "ωo" / "ωh", "ωd"), for reports.
    """

    name: str
    row_label: str
    col_label: str

    # -- the two grids -----------------------------------------------------------------------
    def grids(self, resolution: int, max_zenith_deg: float = 90.0) -> tuple[HemisphereGrid, HemisphereGrid]:
        """(row grid, column grid) at R = ``resolution`` for a zenith limit [deg] on ωi, ωo."""
        if self.name == "standard":
            g = zenith_grid(resolution, max_zenith_deg, who="BRDF matrix")
            return g, g
        zenith_limit_deg(max_zenith_deg, "BRDF matrix")
        return HemisphereGrid(resolution, np.pi / 2, "sqrt"), HemisphereGrid(resolution, np.pi / 2)

    def shape(self, resolution: int) -> tuple[int, int]:
        """(rows, columns) of the matrix: (R², R²) for both parametrizations."""
        return resolution**2, resolution**2

    # -- maps ----------------------------------------------------------------------------------
    def to_pairs(self, row_w: npt.ArrayLike, col_w: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(ωi, ωo) of row and column vectors (..., 3), broadcast."""
        if self.name == "standard":
            wi, wo = np.broadcast_arrays(np.asarray(row_w, float), np.asarray(col_w, float))
            return wi, wo
        th, ph = _angles(row_w)
        td, pd = _angles(col_w)
        return half_diff_to_directions(th, ph, td, pd)

    def from_pairs(self, wi: npt.ArrayLike, wo: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(row vector, column vector) of direction pairs (..., 3)."""
        if self.name == "standard":
            row_w, col_w = np.broadcast_arrays(np.asarray(wi, float), np.asarray(wo, float))
            return row_w, col_w
        th, ph, td, pd = half_diff_angles(wi, wo)
        return spherical_to_vector(th, ph), spherical_to_vector(td, pd)

    def cells(self, wi: npt.ArrayLike, wo: npt.ArrayLike, resolution: int,
              max_zenith_deg: float = 90.0) -> tuple[np.ndarray, np.ndarray]:
        """(row cell, column cell) of each pair; −1 where the pair is off the grids or a
        direction is beyond the zenith limit."""
        rg, cg = self.grids(resolution, max_zenith_deg)
        rw, cw = self.from_pairs(wi, wo)
        if self.name != "standard":  # θh, θd <= 90° for any pair above the horizon; rounding may not say so
            rw, cw = _on_or_above(rw), _on_or_above(cw)
        r, c = rg.cell_of(rw), cg.cell_of(cw)
        if self.name != "standard":
            inside = _inside(np.asarray(wi, float), np.asarray(wo, float), max_zenith_deg)
            r, c = np.where(inside, r, -1), np.where(inside, c, -1)
        bad = (r < 0) | (c < 0)
        return np.where(bad, -1, r), np.where(bad, -1, c)

    def centres(self, resolution: int, max_zenith_deg: float = 90.0, rows: int | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ωi, ωo (rows, cols, 3) of every cell pair's centre and ``valid`` (rows, cols):
        False where the pair is structurally empty. ``rows``: only the first ``rows`` rows
        (those an isotropic matrix repeats: :meth:`processing.scattered.ScatteredBRDF.to_matrix`)."""
        rg, cg = self.grids(resolution, max_zenith_deg)
        wi, wo = self.to_pairs(rg.directions()[:rows, None, :], cg.directions()[None, :, :])
        if self.name == "standard":
            return wi, wo, np.ones(wi.shape[:2], dtype=bool)
        return wi, wo, _inside(wi, wo, max_zenith_deg)

    def valid(self, resolution: int, max_zenith_deg: float = 90.0) -> np.ndarray:
        """(rows, cols) bool: the cell pairs that are not structurally empty."""
        if self.name == "standard":
            return np.ones(self.shape(resolution), dtype=bool)
        return self.centres(resolution, max_zenith_deg)[2]

    def solid_angles(self, resolution: int, max_zenith_deg: float = 90.0) -> tuple[np.ndarray, np.ndarray]:
        """Solid angles [sr] of the row cells and of the column cells, each in index order."""
        rg, cg = self.grids(resolution, max_zenith_deg)
        return rg.solid_angles(), cg.solid_angles()

    # -- symmetries ------------------------------------------------------------------------------
    def symmetry_classes(self, resolution: int, isotropic: bool, reciprocal: bool) -> tuple[np.ndarray, int]:
        """Class label of each cell pair (flat, row-major) and the number of labels: cell
        pairs that the declared symmetries make equal share a label."""
        R = resolution
        if self.name == "standard":
            return _standard_classes(R, isotropic, reciprocal)
        # rows (r1h, r2h), columns (r1d, r2d): k = R·r1 + r2 on each
        r1h = np.arange(R, dtype=np.int64).reshape(R, 1, 1, 1)
        r2h = np.arange(R, dtype=np.int64).reshape(1, R, 1, 1)
        r1d = np.arange(R, dtype=np.int64).reshape(1, 1, R, 1)
        r2d = np.arange(R, dtype=np.int64).reshape(1, 1, 1, R)
        if reciprocal and R % 2:
            log.info("half-diff R=%d: reciprocity maps phi_d to phi_d + 180 deg, between cells for an odd R; not used "
                     "to fill cells", R)
            reciprocal = False
        h = (r1h * R + r2h) if not isotropic else (0 * r1h + r2h)
        d = r1d if not reciprocal else np.minimum(r1d, (r1d + R // 2) % R)
        label = (h * R + d) * R + r2d
        label = np.broadcast_to(label, (R, R, R, R))
        _, dense = np.unique(label.reshape(-1), return_inverse=True)
        return dense.reshape(-1).astype(np.int64), int(dense.max()) + 1


def _standard_classes(R: int, isotropic: bool, reciprocal: bool) -> tuple[np.ndarray, int]:
    """The slides' grid: isotropy maps (r1, r2, r3, r4) to the canonical (r2, (r3 − r1) mod R,
    r4) — the shift s = −r1. Reciprocity swaps (k, l); with both, the label is the smaller of
    the isotropic labels of the cell and of its swap, (r4, (r1 − r3) mod R, r2), which is
    constant on the orbit {shifts} × {identity, swap}."""
    n = R * R
    if isotropic:
        r1 = np.arange(R, dtype=np.int64).reshape(R, 1, 1, 1)
        r2 = np.arange(R, dtype=np.int64).reshape(1, R, 1, 1)
        r3 = np.arange(R, dtype=np.int64).reshape(1, 1, R, 1)
        r4 = np.arange(R, dtype=np.int64).reshape(1, 1, 1, R)
        d = (r3 - r1) % R
        label = (r2 * R + d) * R + r4
        if reciprocal:
            label = np.minimum(label, (r4 * R + (-d) % R) * R + r2)
        return label.reshape(-1), R**3
    k = np.arange(n, dtype=np.int64)
    label = k[:, None] * n + k[None, :]
    label = np.minimum(label, label.T)
    return label.reshape(-1), n * n


def _angles(w: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    return vector_to_spherical(w)  # atan2: accurate at the pole, where arccos(z) is not


def _on_or_above(w: np.ndarray) -> np.ndarray:
    w = np.array(w, dtype=float)
    w[..., 2] = np.maximum(w[..., 2], 0.0)
    return w


def _inside(wi: np.ndarray, wo: np.ndarray, max_zenith_deg: float) -> np.ndarray:
    """Both directions above the horizon and within the zenith limit."""
    limit = zenith_limit_rad(float(max_zenith_deg))
    ti, to = vector_to_spherical(wi)[0], vector_to_spherical(wo)[0]
    return (wi[..., 2] > 0) & (wo[..., 2] > 0) & (ti <= limit + ZENITH_SLACK) & (to <= limit + ZENITH_SLACK)


STANDARD = Parametrization("standard", "ωi", "ωo")
HALF_DIFF = Parametrization("half-diff", "ωh", "ωd")

#: Every parametrization, by name.
PARAMETRIZATIONS = {p.name: p for p in (STANDARD, HALF_DIFF)}


def get_parametrization(p: "str | Parametrization") -> Parametrization:
    """The parametrization named ``p`` (or ``p`` itself); ValueError naming the choices."""
    if isinstance(p, Parametrization):
        return p
    try:
        return PARAMETRIZATIONS[p]
    except (KeyError, TypeError):
        raise ValueError(f"parametrization must be one of {', '.join(map(repr, PARAMETRIZATIONS))}; "
                         f"got {p!r}") from None
