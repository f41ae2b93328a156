"""The figures of the processing report and of the acquisition trade-off, as PNG files.

Pure: every function takes arrays and dicts and writes a PNG (matplotlib, the Agg canvas, no
pyplot state); matplotlib is imported inside the functions that draw, so ``import
processing`` never loads it. :mod:`processing.report` puts them into Markdown.

Numbers with care: a value that cannot be drawn — NaN, ±inf, or <= 0 on a log axis — is
left out of the figure and counted in a *note* (every ``plot_*`` function returns its
notes, and the Markdown prints them under the figure). A figure with nothing left to draw
says so inside its axes, so a report of an all-zero or rank-deficient matrix is still
complete.
"""

from __future__ import annotations

import io
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np
import numpy.typing as npt

from .files import write_bytes_atomically

if TYPE_CHECKING:  # matplotlib itself is imported where a figure is drawn (module notes)
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["Run", "Slice", "plot_spectrum", "plot_error_vs_terms", "plot_error_vs_time", "plot_slices",
           "plot_textures", "plot_tradeoff", "fmt", "FIGURE_DPI"]

log = logging.getLogger(__name__)

#: Resolution of the PNGs [dots per inch]: 110 dpi keeps a 6.4-inch figure ~700 px wide,
#: readable in a Markdown viewer without scrolling.
FIGURE_DPI = 110

#: A linear axis is switched to log when its positive values span more than this factor:
#: a glossy lobe (peak/diffuse ~ 10²–10⁶) would otherwise flatten the diffuse floor to zero.
LOG_SCALE_RANGE = 100.0

#: At most this many texture pairs are drawn (the rest are listed in a note).
MAX_TEXTURE_TERMS = 6


@dataclass(frozen=True)
class Run:
    """One factorization of the sweep: ``method`` at J = ``terms``.

    ``relative_error`` is ‖M − M̂‖_F/‖M‖_F over the measured cells, ``seconds`` its wall
    time [s]; NaN for both (and a ``note``) when the run failed.
    """

    method: str
    terms: int
    relative_error: float
    seconds: float
    note: str = ""
    #: The panel it is drawn in (e.g. the parametrization); runs of one group share a panel.
    group: str = ""


@dataclass(frozen=True)
class Slice:
    """f_r along the plane of incidence at one θi, for :func:`plot_slices`.

    Attributes
    ----------
    theta_i_deg : float
        Zenith of the light [deg].
    delta_phi_deg : float
        Azimuth of the forward half-plane relative to φi [deg] (180 on an even grid).
    theta_o_deg : ndarray (K,)
        Signed view zenith of the cell centres [deg]: < 0 on the light's side (φo = φi),
        > 0 on the forward side (φo = φi + delta_phi_deg).
    measured, measured_sigma : ndarray (K,)
        Cell values and their 1-σ uncertainties [1/sr] (NaN: missing, no error bar).
    symmetry : ndarray (K,) of bool
        The cell was filled from a symmetric one rather than measured itself.
    reconstructed : ndarray (K,)
        The factorization's value at the cells [1/sr].
    fitted : dict of str -> (ndarray (L,), ndarray (L,))
        Name -> (signed θo [deg], f_r [1/sr]) of each fitted model on a fine line.
    """

    theta_i_deg: float
    delta_phi_deg: float
    theta_o_deg: np.ndarray
    measured: np.ndarray
    measured_sigma: np.ndarray
    symmetry: np.ndarray
    reconstructed: np.ndarray
    fitted: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- helpers


def new_figure(width_in: float, height_in: float) -> Figure:
    # A bare Figure on an Agg canvas: no pyplot, so no global figure list to leak or close,
    # and no interactive backend is ever selected.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike[str]) -> Path:
    for ax in fig.axes:
        _tidy_log_ticks(ax)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=FIGURE_DPI)
    return write_atomically(path, buf.getvalue())


def write_atomically(path: str | os.PathLike[str], data: bytes) -> Path:
    """Replace ``path`` atomically (processing.files), its folder made if need be."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_bytes_atomically(path, data)


def _tidy_log_ticks(ax: Axes) -> None:
    """Plain numbers on log axes ("0.02", not "2×10⁻²"), minor labels only at 2 and 5 and only
    when the axis spans under two decades — matplotlib's defaults overlap on short axes."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    plain = FuncFormatter(lambda v, _: f"{v:g}")
    for axis, scale, lim in ((ax.xaxis, ax.get_xscale(), ax.get_xlim()), (ax.yaxis, ax.get_yscale(), ax.get_ylim())):
        if scale != "log" or min(lim) <= 0:
            continue
        axis.set_major_formatter(plain)
        axis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
        # the decades as a difference of logs: max/min overflows on an axis down to denormals
        axis.set_minor_formatter(plain if math.log10(max(lim)) - math.log10(min(lim)) < 2 else NullFormatter())


def _drawable(values: npt.ArrayLike, log_axis: bool) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(v)
    return ok & (v > 0) if log_axis else ok


def _dropped_note(what: str, values: npt.ArrayLike, log_axis: bool) -> list[str]:
    """Note on the values of ``what`` that are not drawn (non-finite, or <= 0 on a log axis)."""
    v = np.asarray(values, dtype=np.float64).ravel()
    nan, inf = int(np.isnan(v).sum()), int(np.isinf(v).sum())
    low = int((np.isfinite(v) & (v <= 0)).sum()) if log_axis else 0
    parts = [f"{n} {k}" for n, k in ((nan, "NaN"), (inf, "infinite"), (low, "<= 0 (not on a log axis)")) if n]
    return [f"{what}: {', '.join(parts)} of {v.size} value(s) not drawn"] if parts else []


def _finish(ax: Axes, xlabel: str, ylabel: str, title: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)


def _empty(ax: Axes, message: str) -> None:
    ax.text(0.5, 0.5, message, transform=ax.transAxes, ha="center", va="center", wrap=True)


def _set_value_scale(ax: Axes, values: npt.ArrayLike, axis: str = "y", force_log: bool = False) -> bool:
    """Log scale when the positive finite values span more than LOG_SCALE_RANGE (or forced
    and possible); returns whether the axis is logarithmic."""
    v = np.asarray(values, dtype=np.float64)
    pos = v[np.isfinite(v) & (v > 0)]
    # Never ask for a log axis without positive data: matplotlib warns and draws nothing.
    use = pos.size > 0 and (force_log or pos.max() > LOG_SCALE_RANGE * pos.min())
    if use:
        (ax.set_yscale if axis == "y" else ax.set_xscale)("log")
    return use


# ----------------------------------------------------------------------------- factorization figures


def plot_spectrum(singular_values: npt.ArrayLike, path: str | os.PathLike[str], *, chosen_terms: int | None = None,
                  label: str = "") -> list[str]:
    """σ_j against j on a log axis; returns notes.

    Parameters
    ----------
    singular_values : array_like (K,)
        σ_1 >= σ_2 >= … [1/sr] (the singular values of the f_r matrix carry its unit).
    path : path-like
        The PNG written.
    chosen_terms : int, optional
        J of the factorization in use, marked by a vertical line.
    label : str
        What the spectrum is of (e.g. "missing cells as 0"), for the title.
    """
    s = np.asarray(singular_values, dtype=np.float64).ravel()
    fig = new_figure(6.4, 3.8)
    ax = fig.add_subplot()
    j = np.arange(1, s.size + 1)
    ok = _drawable(s, log_axis=True)
    notes = _dropped_note("singular values", s, log_axis=True)
    if _set_value_scale(ax, s, force_log=True):
        ax.plot(j[ok], s[ok], "o-", ms=3, label="σ_j")
        if ok.sum() > 1:
            # Relative to σ_1 on the right axis: what fraction of the leading term each adds.
            sec = ax.secondary_yaxis("right", functions=(lambda y: y / s[ok][0], lambda r: r * s[ok][0]))
            sec.set_ylabel("σ_j / σ_1")
    else:
        _empty(ax, "no positive singular value: the matrix is all zeros" if s.size else "no singular values")
    if chosen_terms:
        ax.axvline(chosen_terms, color="0.4", ls=":", label=f"J = {chosen_terms} in use")
        ax.legend(loc="upper right")
    _finish(ax, "term j", "singular value σ_j [1/sr]", "Singular value spectrum" + (f" ({label})" if label else ""))
    save_figure(fig, path)
    return notes


def _grouped(runs: Sequence[Run], key: Callable[[Run], str]) -> dict[str, list[Run]]:
    """Runs by ``key``, in first-seen order."""
    out: dict[str, list[Run]] = {}
    for r in runs:
        out.setdefault(key(r), []).append(r)
    return out


def _by_method(runs: Sequence[Run]) -> dict[str, list[Run]]:
    """Runs by method, each in J order (one line each)."""
    return {m: sorted(rs, key=lambda r: r.terms) for m, rs in _grouped(runs, lambda r: r.method).items()}


_MARKERS = "osD^vP*X"


def _panels(runs: Sequence[Run]) -> dict[str, list[Run]]:
    """Runs by group, in first-seen order (one panel each, side by side)."""
    return _grouped(runs, lambda r: r.group) or {"": []}


def plot_error_vs_terms(runs: Sequence[Run], path: str | os.PathLike[str]) -> list[str]:
    """Relative error against J, one line per method (log error axis), one panel per group
    side by side (sharing the error axis); returns notes."""
    panels = _panels(runs)
    fig = new_figure(max(6.4, 4.6 * len(panels)), 3.8)
    axes = fig.subplots(1, len(panels), sharey=True, squeeze=False)[0]
    notes = []
    order = list(dict.fromkeys(r.method for r in runs))
    for ax, (group, rs_all) in zip(axes, panels.items()):
        groups = _by_method(rs_all)
        log_axis = _set_value_scale(ax, [r.relative_error for r in runs], force_log=True)
        drawn = False
        for n, (method, rs) in enumerate(groups.items()):
            j = np.array([r.terms for r in rs])
            e = np.array([r.relative_error for r in rs], dtype=np.float64)
            ok = _drawable(e, log_axis)
            notes += _dropped_note(f"relative error of {(group + ' ') if group else ''}{method}", e, log_axis)
            if ok.any():
                # Later methods drawn smaller so that coinciding curves (svd ≈ randomized) stay visible.
                k = order.index(method)  # one colour and marker per method across the panels
                ax.plot(j[ok], e[ok], marker=_MARKERS[k % len(_MARKERS)], ms=max(7 - 1.5 * n, 3), lw=1.2, label=method,
                        color=f"C{k % 10}")
                drawn = True
        if drawn:
            ax.legend(title="method", fontsize=7)
        else:
            _empty(ax, "no finite error to draw" + (" (every run failed)" if rs_all else " (no runs)"))
        _finish(ax, "terms J", "relative error ‖M − M̂‖_F / ‖M‖_F" if ax is axes[0] else "",
                group or "Relative error against the number of terms")
    save_figure(fig, path)
    return notes


def plot_error_vs_time(runs: Sequence[Run], path: str | os.PathLike[str]) -> list[str]:
    """Relative error against wall time, every method and J (log-log), one panel per group;
    returns notes."""
    panels = _panels(runs)
    fig = new_figure(max(8.0, 5.0 * len(panels)), 4.0)
    axes = fig.subplots(1, len(panels), sharey=True, squeeze=False)[0]
    notes, labelled = [], set()
    order = list(dict.fromkeys(r.method for r in runs))
    for ax, (group, rs_all) in zip(axes, panels.items()):
        groups = _by_method(rs_all)
        log_e = _set_value_scale(ax, [r.relative_error for r in runs], force_log=True)
        log_t = _set_value_scale(ax, [r.seconds for r in runs], "x", force_log=True)
        drawn = False
        for method, rs in groups.items():
            j = np.array([r.terms for r in rs])
            e = np.array([r.relative_error for r in rs], dtype=np.float64)
            t = np.array([r.seconds for r in rs], dtype=np.float64)
            ok = _drawable(e, log_e) & _drawable(t, log_t)
            lost = int((~ok).sum())
            if lost:
                notes.append(f"error against time of {(group + ' ') if group else ''}{method}: {lost} of {ok.size} "
                             "run(s) not drawn (error or time NaN, infinite, or <= 0 on a log axis)")
            if not ok.any():
                continue
            # Markers only: wall times jitter, and a line through them in J order would zigzag.
            k = order.index(method)  # one colour and marker per method across the panels
            (line,) = ax.plot(t[ok], e[ok], marker=_MARKERS[k % len(_MARKERS)], ms=5, ls="none",
                              label=method if method not in labelled else None, color=f"C{k % 10}")
            labelled.add(method)
            for x, y, jj in zip(t[ok], e[ok], j[ok]):
                ax.annotate(f"{jj}", (x, y), textcoords="offset points", xytext=(4, 3), fontsize=7,
                            color=line.get_color())
            drawn = True
        if not drawn:
            _empty(ax, "no run with a finite error and time")
        _finish(ax, "wall time of the factorization [s]", "relative error ‖M − M̂‖_F / ‖M‖_F" if ax is axes[0] else "",
                group or "Error against run time, every method and J")
    if labelled:
        fig.legend(title="method (labels: J)", loc="outside right upper", fontsize=8)
    save_figure(fig, path)
    return notes


def plot_slices(slices: Sequence[Slice], path: str | os.PathLike[str], *,
                reconstructed_label: str = "reconstructed") -> list[str]:
    """Measured vs reconstructed vs fitted f_r in the plane of incidence, one panel per θi."""
    n = max(len(slices), 1)
    fig = new_figure(min(4.2 * n, 13.0), 4.0)
    axes = fig.subplots(1, n, sharey=True, squeeze=False)[0]
    notes: list[str] = []
    drawn = [np.ravel(s.measured) for s in slices] + [np.ravel(s.reconstructed) for s in slices]
    drawn += [np.ravel(v) for s in slices for _, v in s.fitted.values()]
    every = np.concatenate(drawn) if drawn else np.zeros(0)
    log_axis = _set_value_scale(axes[0], every)
    if not slices:
        _empty(axes[0], "no plane-of-incidence slice has a measured cell")
    for ax, s in zip(axes, slices):
        where = f"θi = {s.theta_i_deg:.0f}°"
        x = np.asarray(s.theta_o_deg, dtype=np.float64)
        m = np.asarray(s.measured, dtype=np.float64)
        sig = np.asarray(s.measured_sigma, dtype=np.float64)
        sym = np.asarray(s.symmetry, dtype=bool)
        ok = _drawable(m, log_axis)
        notes += _dropped_note(f"measured f_r at {where}", m, log_axis)
        # Error bars only where σ is known; unknown σ (one sample) draws a bare marker.
        yerr = np.where(np.isfinite(sig), sig, 0.0)
        if log_axis:  # a bar reaching below 0 cannot be drawn on a log axis: clip it at the value's 1/10
            yerr = np.stack([np.minimum(yerr, 0.9 * np.where(ok, m, 1.0)), yerr])
        else:
            yerr = np.stack([yerr, yerr])
        for sel, style, label in ((ok & ~sym, dict(fmt="o", color="k"), "measured (cell mean ± 1σ)"),
                                  (ok & sym, dict(fmt="o", color="k", mfc="none"), "filled by symmetry")):
            if sel.any():
                ax.errorbar(x[sel], m[sel], yerr=yerr[:, sel], ms=5, capsize=2, label=label, **style)
        r = np.asarray(s.reconstructed, dtype=np.float64)
        rok = _drawable(r, log_axis)
        notes += _dropped_note(f"reconstructed f_r at {where}", r, log_axis)
        if rok.any():
            ax.plot(x[rok], r[rok], "s", ms=4, color="tab:orange", label=reconstructed_label)
        for k, (name, (fx, fy)) in enumerate(s.fitted.items()):
            fx, fy = np.asarray(fx, dtype=np.float64), np.asarray(fy, dtype=np.float64)
            fok = _drawable(fy, log_axis)
            notes += _dropped_note(f"{name} fit at {where}", fy, log_axis)
            # NaN breaks the line where values are not drawable instead of bridging the gap.
            ax.plot(fx, np.where(fok, fy, np.nan), ls=("-", "--", "-.", ":")[k % 4], lw=1.3, label=f"fit: {name}")
        ax.axvline(s.theta_i_deg, color="0.6", ls=":", lw=1)  # the specular direction θo = θi (forward)
        _finish(ax, "θo [deg]  (< 0: light's side, > 0: forward)", "f_r [1/sr]" if ax is axes[0] else "",
                f"{where}  (forward Δφ = {s.delta_phi_deg:.0f}°)")
    legend: dict[str, Artist] = {}
    for ax in axes:  # a label may appear in one panel only (e.g. no symmetry-filled cell at θi = 5°)
        for hnd, lab in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(lab, hnd)
    if legend:
        axes[0].legend(list(legend.values()), list(legend), fontsize=8, loc="best")
    save_figure(fig, path)
    return notes


def plot_textures(g: npt.ArrayLike, h: npt.ArrayLike, sigma: npt.ArrayLike, resolution: int,
                  path: str | os.PathLike[str], *, max_zenith_deg: float = 90.0,
                  axes_of: Mapping[str, tuple[str, str, float]] | None = None) -> list[str]:
    """The texture pairs as R×R images (rows φ, columns θ), g_j above h_j; returns notes.

    ``g``, ``h``: (N, J) row and column textures [√(1/sr)] in the sequential index
    k = R·r1 + r2 (N = R²); ``sigma``: σ_j [1/sr] for the titles; ``max_zenith_deg``: the
    θ extent of the images [deg]. ``axes_of``: per texture ("g", "h") a (title, θ label,
    θ extent) — default the standard parametrization's light ωi / view ωo over θ.
    """
    from .textures import to_images

    R = int(resolution)
    g, h = np.asarray(g, dtype=np.float64), np.asarray(h, dtype=np.float64)
    sigma = np.asarray(sigma, dtype=np.float64).ravel()
    J = g.shape[1] if g.ndim == 2 else 0
    shown = min(J, MAX_TEXTURE_TERMS)
    notes = [f"textures: only the first {shown} of {J} pairs are drawn"] if J > shown else []
    fig = new_figure(max(2.6 * max(shown, 1), 4.0), 5.2)
    if shown == 0:
        _empty(fig.add_subplot(), "no texture pairs")
        save_figure(fig, path)
        return notes
    axes = fig.subplots(2, shown, squeeze=False)
    images = {"g": to_images(g, R), "h": to_images(h, R)}
    axes_of = dict(axes_of or {})
    axes_of.setdefault("g", ("light ωi", "θ [deg]", max_zenith_deg))
    axes_of.setdefault("h", ("view ωo", "θ [deg]", max_zenith_deg))
    for name, row in (("g", 0), ("h", 1)):
        title, xlabel, extent = axes_of[name]
        for j in range(shown):
            ax = axes[row, j]
            img = images[name][j]
            bad = ~np.isfinite(img)
            if bad.any():
                notes.append(f"texture {name}{j}: {int(bad.sum())} non-finite pixel(s) drawn blank")
            a = float(np.max(np.abs(img[~bad]))) if (~bad).any() else 0.0
            a = a if a > 0 else 1.0  # an all-zero texture still gets a valid colour range
            # A diverging map centred on 0: the sign of a texture is its information.
            im = ax.imshow(np.where(bad, np.nan, img), origin="lower", aspect="auto", cmap="RdBu_r", vmin=-a, vmax=a,
                           extent=(0.0, extent, 0.0, 360.0), interpolation="nearest")
            fig.colorbar(im, ax=ax, shrink=0.85, label="√(1/sr)")
            s = f"σ = {sigma[j]:.3g} 1/sr" if j < sigma.size and np.isfinite(sigma[j]) else "σ n/a"
            ax.set_title(f"{name}{j} ({title}), {s}", fontsize=9)
            ax.set_xlabel(xlabel)
            if j == 0:
                ax.set_ylabel("φ [deg]")
    save_figure(fig, path)
    return notes


# ----------------------------------------------------------------------------- trade-off figure


def plot_tradeoff(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> list[str]:
    """Reconstruction error against planned hardware hours, one line per series and symmetry.

    Parameters
    ----------
    rows : sequence of mappings
        Each with ``hours`` (planned [h]), ``error`` (the matrix's reconstruction error on the
        validation set of direction pairs, :mod:`acquisition.study.tradeoff`), ``cell_error`` (error
        at the measured cells, the noise level) and ``symmetry`` (str); optionally ``label``
        (the point's annotation, e.g. "R=8"; default ``resolution`` as text), ``series`` (the
        line the point belongs to besides its symmetry, e.g. the sampling "half-diff, fly";
        default ""), ``setting`` (how a note names the point; default its label and symmetry),
        ``dotted`` (bool: the series is drawn dotted, e.g. a scan that moves while measuring)
        and ``scattered_error`` (the reconstruction from the scattered samples: drawn where it
        is finite, in place of ``error``); NaN errors mark settings not simulated.
    path : path-like
    """
    fig = new_figure(7.2, 4.6)
    ax = fig.add_subplot()
    hours, cell = (np.array([r[k] for r in rows], dtype=np.float64) for k in ("hours", "cell_error"))
    scattered = np.array([r.get("scattered_error", np.nan) for r in rows], dtype=np.float64)
    matrix = np.array([r["error"] for r in rows], dtype=np.float64)
    err = np.where(np.isfinite(scattered), scattered, matrix)
    log_e = _set_value_scale(ax, np.concatenate([err, cell]), force_log=True)
    log_h = _set_value_scale(ax, hours, "x", force_log=True)
    labels = [str(r.get("label", r.get("resolution", ""))) for r in rows]
    series = [str(r.get("series", "")) for r in rows]
    dotted = [bool(r.get("dotted", False)) for r in rows]
    groups = list(dict.fromkeys((s, r["symmetry"]) for s, r in zip(series, rows)))
    several = len({s for s, _ in groups}) > 1
    notes: list[str] = []
    drawn = False
    for n, (ser, sym) in enumerate(groups):
        sel = sorted((i for i, r in enumerate(rows) if r["symmetry"] == sym and series[i] == ser),
                     key=lambda i: hours[i])
        h, e, c = hours[sel], err[sel], cell[sel]
        ok = _drawable(h, log_h) & _drawable(e, log_e)
        name = f"{ser}, {sym}" if several else sym
        for i in np.array(sel)[~ok]:
            setting = rows[i].get("setting", f"{labels[i]}, symmetry {sym}")
            notes.append(f"{setting}: not drawn (error {fmt(err[i])}, {fmt(hours[i])} h planned)")
        if not ok.any():
            continue
        how = "from the samples" if np.isfinite(scattered[sel]).any() else "matrix"
        (line,) = ax.plot(h[ok], e[ok], marker=_MARKERS[n % len(_MARKERS)], lw=1.4, ls=":" if dotted[sel[0]] else "-",
                          label=f"{name}: validation set ({how})")
        cok = ok & _drawable(c, log_e)
        if cok.any():
            ax.plot(h[cok], c[cok], marker=_MARKERS[n % len(_MARKERS)], ms=3, lw=0.8, ls="--", color=line.get_color(),
                    label=f"{name}: at the cells (noise)")
        for i, x, y in zip(np.array(sel)[ok], h[ok], e[ok]):
            ax.annotate(labels[i], (x, y), textcoords="offset points", xytext=(5, 4), fontsize=7,
                        color=line.get_color())
        drawn = True
    if drawn:
        ax.legend(title="design, symmetry reduction" if several else "symmetry reduction", fontsize=7)
    else:
        _empty(ax, "no setting was simulated")
    ax.margins(x=0.1)  # room for the labels of the outermost points
    _finish(ax, "planned hardware time [h]", "relative reconstruction error",
            "Measurement time against reconstruction error")
    save_figure(fig, path)
    return notes


def fmt(value: Any, spec: str = ".3g") -> str:
    """``format(value, spec)``, or "n/a" for None, NaN and ±inf."""
    if value is None:
        return "n/a"
    try:
        x = float(value)
    except (TypeError, ValueError):
        return str(value)
    return format(x, spec) if math.isfinite(x) else "n/a"
