"""The piecewise-linear 2-D warp of Mitsuba 3 and pbrt-v4, in numpy: ``Marginal2D`` with
``Continuous=true`` (Mitsuba's include/mitsuba/core/distr_2d.h; pbrt-v4's
``PiecewiseLinear2D``), with its dependence on extra parameters.

A table of N0 × … × Nd × H × W values (float32, as the renderers hold it) defines, for each
parameter slice, a density on [0, 1]² that interpolates the H × W grid bilinearly (x along
the W columns, y along the H rows). The warp maps a point u of [0, 1]² to the sample
s = (F(x | y), F(y)): the marginal CDF over rows and the conditional CDF over columns, both
of the *continuous* (bilinear) density; :meth:`Marginal2D.invert` is that map,
:meth:`Marginal2D.sample` its inverse, :meth:`Marginal2D.eval` the bilinear interpolant.
Between parameter values the tables themselves (normalized data, marginal and conditional
CDFs) are interpolated linearly, entry by entry, exactly as the renderers do; a parameter
outside its grid takes the nearest end (clamped weights).

Construction follows the renderers to the rounding: CDFs are accumulated in float64 and
stored in float32, each slice is scaled by float32(1 / total) when ``normalize`` is set.
The lookups are computed here in float64 on those float32 tables, so results agree with the
renderers' float32 arithmetic to float32 rounding.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import numpy.typing as npt

#: A scalar or an array, in the interpolations.
Num = float | np.ndarray

__all__ = ["Marginal2D"]


def _lerp(a: Num, b: Num, t: Num) -> np.ndarray:
    return np.asarray(a + (b - a) * t)


def _sample_segment(s: np.ndarray, inv_width: float, v0: np.ndarray, v1: np.ndarray) -> np.ndarray:
    """The t in [0, 1] at which ∫0^t of the linear density v0 → v1 (over a patch of width
    1/inv_width) reaches s; the renderers' ``sample_segment``."""
    non_const = np.abs(v0 - v1) > 1e-4 * (v0 + v1)
    divisor = np.where(non_const, v0 - v1, v0 + v1)
    s = s * (2.0 * inv_width)
    s = np.where(non_const, v0 - np.sqrt(np.maximum(v0 * v0 + s * (v1 - v0), 0.0)), s)
    return np.where(divisor != 0, s / np.where(divisor != 0, divisor, 1.0), s)


def _invert_segment(t: np.ndarray, width: float, v0: np.ndarray, v1: np.ndarray) -> np.ndarray:
    """∫0^t of the linear density v0 → v1 times the patch width; the renderers' ``invert_segment``."""
    return t * _lerp(v0, v1, 0.5 * t) * width


class Marginal2D:
    """Mitsuba's ``Marginal2D<Float, D, true>`` / pbrt-v4's ``PiecewiseLinear2D<D>`` (module notes).

    Parameters
    ----------
    data : array (N0, ..., N(D-1), H, W)
        The density's values on the grid (stored as float32); H, W >= 2.
    param_values : sequence of D 1-D arrays
        The parameter values of the slices (float32, increasing), one array per leading axis.
    normalize : bool
        Scale each slice to integrate to 1 (the renderers' ``normalize``).
    sampling : bool
        Build the CDFs (needed by :meth:`invert` and :meth:`sample`).
    """

    def __init__(self, data: npt.ArrayLike, param_values: Sequence[npt.ArrayLike] = (), *, normalize: bool = True,
                 sampling: bool = True) -> None:
        data = np.asarray(data, dtype=np.float32)
        self.param_values = [np.asarray(p, dtype=np.float32).astype(np.float64) for p in param_values]
        dims = len(self.param_values)
        if data.ndim != dims + 2 or data.shape[-2] < 2 or data.shape[-1] < 2:
            raise ValueError(f"Marginal2D: data of shape {data.shape} for {dims} parameter(s); expected "
                             f"({', '.join(['N'] * dims + ['H >= 2', 'W >= 2'])})")
        for axis, p in enumerate(self.param_values):
            if p.ndim != 1 or p.size != data.shape[axis] or p.size < 1:
                raise ValueError(f"Marginal2D: parameter {axis} has {p.size} values for {data.shape[axis]} slices")
        self.H, self.W = data.shape[-2:]
        self.normalize = normalize
        h, w = self.H, self.W
        flat = data.reshape(-1, h, w).astype(np.float64)
        if sampling:
            cond = np.cumsum((0.5 / (w - 1)) * (flat[:, :, :-1] + flat[:, :, 1:]), axis=2)  # (S, H, W-1)
            row_sum = cond[:, :, -1]
            marg = np.cumsum((0.5 / (h - 1)) * (row_sum[:, :-1] + row_sum[:, 1:]), axis=1)  # (S, H-1)
            cond32, marg32 = cond.astype(np.float32), marg.astype(np.float32)
            if normalize:
                with np.errstate(divide="ignore"):
                    norm = (1.0 / marg[:, -1]).astype(np.float32)
            else:
                norm = np.ones(flat.shape[0], dtype=np.float32)
            self._cond = (cond32 * norm[:, None, None]).astype(np.float64)
            self._marg = (marg32 * norm[:, None]).astype(np.float64)
        else:
            if normalize:
                total = (0.25 / ((w - 1) * (h - 1))) * np.sum(flat[:, :-1, :-1] + flat[:, :-1, 1:] + flat[:, 1:, :-1]
                                                              + flat[:, 1:, 1:], axis=(1, 2))
                with np.errstate(divide="ignore"):
                    norm = (1.0 / total).astype(np.float32)
            else:
                norm = np.ones(flat.shape[0], dtype=np.float32)
            self._cond = self._marg = None
        self._data = (data.reshape(-1, h, w) * norm[:, None, None]).astype(np.float64)
        self._shape = data.shape[:-2]

    # -- parameter interpolation --------------------------------------------------------------
    def _corners(self, params: Sequence[np.ndarray], n: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """[(slice index (n,), weight (n,))] over the 2^D corners of the parameters' cells."""
        corners = [(np.zeros(n, dtype=np.int64), np.ones(n))]
        stride = 1
        for axis in reversed(range(len(self.param_values))):
            values = self.param_values[axis]
            p = np.broadcast_to(np.asarray(params[axis], dtype=np.float64), (n,))
            size = values.size
            if size == 1:
                stride *= size
                continue
            # the renderers' find_interval: the last node strictly below p, within [0, size - 2]
            i = np.clip(np.searchsorted(values, p, side="left") - 1, 0, size - 2)
            w1 = np.clip((p - values[i]) / (values[i + 1] - values[i]), 0.0, 1.0)
            corners = [(idx + stride * (i + k), wt * (w1 if k else 1.0 - w1)) for idx, wt in corners for k in (0, 1)]
            stride *= size
        return corners

    @staticmethod
    def _lookup(table: np.ndarray, corners: Sequence[tuple[np.ndarray, np.ndarray]],
                *index: np.ndarray | int) -> np.ndarray:
        """The table's entry at ``index`` (per element), interpolated over the parameter corners."""
        out = np.zeros(())
        for s, wt in corners:
            out = out + wt * table[(s,) + index]
        return out

    def _patch_values(self, corners: Sequence[tuple[np.ndarray, np.ndarray]], row: np.ndarray,
                      col: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The data at a patch's corners (col, row), (col + 1, row), (col, row + 1), (col + 1, row + 1)."""
        d = self._data
        return (self._lookup(d, corners, row, col), self._lookup(d, corners, row, col + 1),
                self._lookup(d, corners, row + 1, col), self._lookup(d, corners, row + 1, col + 1))

    def _prepare(self, u: npt.ArrayLike, params: Sequence[npt.ArrayLike]
                 ) -> tuple[tuple[int, ...], np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
        u = np.asarray(u, dtype=np.float64)
        if u.shape[-1:] != (2,):
            raise ValueError(f"Marginal2D: points must have shape (..., 2), got {u.shape}")
        shape = u.shape[:-1]
        params = [np.broadcast_to(np.asarray(p, dtype=np.float64), shape).reshape(-1) for p in params]
        if len(params) != len(self.param_values):
            raise ValueError(f"Marginal2D: {len(params)} parameter(s) given, the table has {len(self.param_values)}")
        u = u.reshape(-1, 2)
        return shape, u, self._corners(params, u.shape[0])

    def _patch(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Patch indices (col, row) and the position within the patch, as the renderers clamp them."""
        pos = np.clip(u, 0.0, 1.0) * np.array([self.W - 1, self.H - 1])
        col = np.minimum(pos[:, 0].astype(np.int64), self.W - 2)
        row = np.minimum(pos[:, 1].astype(np.int64), self.H - 2)
        return col, row, pos[:, 0] - col, pos[:, 1] - row

    # -- the three operations ------------------------------------------------------------------
    def eval(self, u: npt.ArrayLike, params: Sequence[npt.ArrayLike] = ()) -> np.ndarray:
        """The (normalized) bilinear interpolant at points u (..., 2) = (x, y)."""
        shape, u, corners = self._prepare(u, params)
        col, row, fx, fy = self._patch(u)
        v00, v10, v01, v11 = self._patch_values(corners, row, col)
        return _lerp(_lerp(v00, v10, fx), _lerp(v01, v11, fx), fy).reshape(shape)

    def invert(self, u: npt.ArrayLike, params: Sequence[npt.ArrayLike] = ()) -> tuple[np.ndarray, np.ndarray]:
        """The warp u -> sample s (..., 2), and the density at u (the renderers' ``invert``)."""
        if self._cond is None:
            raise ValueError("Marginal2D.invert: built with sampling=False")
        shape, u, corners = self._prepare(u, params)
        col, row, fx, fy = self._patch(u)
        cond, marg = self._cond, self._marg
        v00, v10, v01, v11 = self._patch_values(corners, row, col)
        c0, c1 = _lerp(v00, v01, fy), _lerp(v10, v11, fy)
        pdf = _lerp(c0, c1, fx)
        x = _invert_segment(fx, 1.0 / (self.W - 1), c0, c1)
        prev = np.maximum(col - 1, 0)
        before = _lerp(self._lookup(cond, corners, row, prev), self._lookup(cond, corners, row + 1, prev), fy)
        x = x + np.where(col > 0, before, 0.0)
        r0 = self._lookup(cond, corners, row, self.W - 2)
        r1 = self._lookup(cond, corners, row + 1, self.W - 2)
        x = x / _lerp(r0, r1, fy)
        y = _invert_segment(fy, 1.0 / (self.H - 1), r0, r1)
        y = y + np.where(row > 0, self._lookup(marg, corners, np.maximum(row - 1, 0)), 0.0)
        if not self.normalize:
            y = y / self._lookup(marg, corners, self.H - 2)
        return np.stack([x, y], axis=-1).reshape(shape + (2,)), pdf.reshape(shape)

    def sample(self, s: npt.ArrayLike, params: Sequence[npt.ArrayLike] = ()) -> tuple[np.ndarray, np.ndarray]:
        """The inverse of :meth:`invert`: sample s (..., 2) -> u, and the density at u.

        Like the renderers' ``sample``, but s is not nudged off 0 and 1 (an exact inverse is
        what a writer of the tables needs, e.g. :func:`processing.rgl_bsdf.write_rgl_bsdf`)."""
        if self._cond is None:
            raise ValueError("Marginal2D.sample: built with sampling=False")
        shape, s, corners = self._prepare(s, params)
        n = s.shape[0]
        cond, marg = self._cond, self._marg
        x, y = np.clip(s[:, 0], 0.0, 1.0), np.clip(s[:, 1], 0.0, 1.0)
        if not self.normalize:
            y = y * self._lookup(marg, corners, np.full(n, self.H - 2))
        # the row: the first whose marginal CDF reaches y
        marg_rows = np.stack([self._lookup(marg, corners, np.full(n, k)) for k in range(self.H - 1)], axis=1)
        row = np.minimum(np.sum(marg_rows[:, :-1] < y[:, None], axis=1), self.H - 2)
        y = y - np.where(row > 0, marg_rows[np.arange(n), np.maximum(row - 1, 0)], 0.0)
        r0 = self._lookup(cond, corners, row, self.W - 2)
        r1 = self._lookup(cond, corners, row + 1, self.W - 2)
        fy = np.clip(_sample_segment(y, self.H - 1, r0, r1), 0.0, 1.0)
        x = x * _lerp(r0, r1, fy)
        cond_cols = np.stack([_lerp(self._lookup(cond, corners, row, np.full(n, k)),
                                    self._lookup(cond, corners, row + 1, np.full(n, k)), fy)
                              for k in range(self.W - 1)], axis=1)
        col = np.minimum(np.sum(cond_cols[:, :-1] < x[:, None], axis=1), self.W - 2)
        x = x - np.where(col > 0, cond_cols[np.arange(n), np.maximum(col - 1, 0)], 0.0)
        v00, v10, v01, v11 = self._patch_values(corners, row, col)
        c0, c1 = _lerp(v00, v01, fy), _lerp(v10, v11, fy)
        fx = np.clip(_sample_segment(x, self.W - 1, c0, c1), 0.0, 1.0)
        u = np.stack([(col + fx) / (self.W - 1), (row + fy) / (self.H - 1)], axis=-1)
        return u.reshape(shape + (2,)), _lerp(c0, c1, fx).reshape(shape)
