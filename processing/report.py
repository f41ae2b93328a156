"""The processing report in Markdown: facts, tables and the figures of :mod:`processing.figures`.

Pure: :func:`write_processing_report` takes arrays and dicts, draws the figures (when
matplotlib is installed) and writes ``report.md`` atomically. A table cell that is not
finite reads "n/a" and is counted in a note printed under the table, as the figures' own
notes are printed under each figure.
"""

from __future__ import annotations

import importlib.util
import logging
import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import numpy.typing as npt

from .figures import (  # noqa: F401
    FIGURE_DPI,
    Run,
    Slice,
    fmt,
    plot_error_vs_terms,
    plot_error_vs_time,
    plot_slices,
    plot_spectrum,
    plot_textures,
    plot_tradeoff,
    write_atomically,
)

__all__ = ["write_processing_report", "markdown_table", "fmt", "fit_lines", "FIGURES", "Run", "Slice"]

log = logging.getLogger(__name__)

def markdown_table(headers: Sequence[str], rows: Sequence[Sequence],
                   formats: Sequence[str] | None = None) -> tuple[str, list[str]]:
    """(table, notes): a Markdown table of ``rows`` under ``headers``.

    Numbers are formatted by ``formats`` (one spec per column; "" for ``str()``); None, NaN
    and ±inf read "n/a", and the notes count them.
    """
    formats = list(formats) if formats is not None else [""] * len(headers)
    if len(formats) != len(headers):
        raise ValueError(f"markdown_table: {len(formats)} formats for {len(headers)} columns; expected one per column")
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    bad = 0
    for r in rows:
        if len(r) != len(headers):
            raise ValueError(f"markdown_table: a row has {len(r)} cells for {len(headers)} columns: {list(r)!r}")
        cells = []
        for v, spec in zip(r, formats):
            if v is None or (isinstance(v, (float, np.floating)) and not math.isfinite(v)):
                bad += 1
                cells.append("n/a")
            elif spec and isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
                cells.append(format(v, spec))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    notes = [f"{bad} table cell(s) read n/a: the value is missing, NaN or infinite"] if bad else []
    return "\n".join(lines), notes


# ----------------------------------------------------------------------------- Markdown


#: File names of the processing report's figures (in the figures directory).
FIGURES = {"spectrum": "spectrum.png", "error_vs_terms": "error_vs_terms.png", "error_vs_time": "error_vs_time.png",
           "slices": "slices.png", "textures": "textures.png"}


def notes_md(notes: Sequence[str]) -> list[str]:
    return [f"> note: {n}" for n in notes] + ([""] if notes else [])


def fit_lines(fits: Mapping[str, Mapping]) -> list[str]:
    """Markdown bullets of fitted parameters ± 1σ (as ``fits.json`` holds them)."""
    lines = []
    for name, fit in fits.items():
        if "error" in fit:
            lines.append(f"- {name}: failed: {fit['error']}")
            continue
        params = ", ".join(f"{k} = {_rounded(v)} ± {_rounded(fit['uncertainties'].get(k, float('nan')))}"
                           for k, v in fit["params"].items())
        lines.append(f"- {name}: {params} (residual rms {fmt(fit.get('residual_rms'))})")
    return lines or ["- no fits"]


def _rounded(v: npt.ArrayLike) -> str:
    a = np.asarray(v, dtype=np.float64)
    return fmt(a) if a.ndim == 0 else "[" + ", ".join(fmt(x) for x in a.ravel()) + "]"


def write_processing_report(out_dir: str | os.PathLike[str], *, title: str, facts: Sequence[str],
                            spectrum: npt.ArrayLike, runs: Sequence[Run],
                            slices: Sequence[Slice], textures: Mapping[str, Any], fits: Mapping[str, Mapping],
                            chosen_terms: int | None = None, spectrum_label: str = "",
                            reconstructed_label: str = "reconstructed", figures_dir: str = "figures",
                            extra_notes: Sequence[str] = (), sections: Sequence[str] = ()) -> list[str]:
    """Write ``report.md`` and its PNGs into ``out_dir``; return the paths written, relative to it.

    Parameters
    ----------
    out_dir : path-like
        Usually a campaign's ``products/``.
    title : str
    facts : sequence of str
        Summary bullets (samples, cells, the factorization in use).
    spectrum : array_like (K,)
        Singular values [1/sr] for :func:`plot_spectrum`.
    runs : sequence of Run
        The sweep over methods and J (figures and the error-against-time table).
    slices : sequence of Slice
    textures : mapping
        ``g``, ``h`` (N, J) [√(1/sr)], ``sigma`` (J,) [1/sr], ``resolution``,
        ``max_zenith_deg`` [deg] for :func:`plot_textures`, and a ``label``.
    fits : mapping
        Model name -> {"params", "uncertainties", "residual_rms"} or {"error"}.
    chosen_terms : int, optional
        J of the factorization in use (marked in the spectrum).
    figures_dir : str
        Subdirectory of ``out_dir`` for the PNGs (the Markdown links are relative).
    extra_notes : sequence of str
        Notes from building the inputs (e.g. runs that failed), listed under the table.
    sections : sequence of str
        Markdown lines placed after the facts, e.g. the rendered previews
        (:func:`acquisition.products.report.preview_section`, which draws its own figure).
    """
    out = Path(out_dir)
    fig = {k: f"{figures_dir}/{v}" for k, v in FIGURES.items()}
    draw = importlib.util.find_spec("matplotlib") is not None
    if not draw:
        log.warning("matplotlib is not installed (pip install 'gonio[report]'): report.md without figures")
    plots = {
        "spectrum": lambda p: plot_spectrum(spectrum, p, chosen_terms=chosen_terms, label=spectrum_label),
        "error_vs_terms": lambda p: plot_error_vs_terms(runs, p),
        "error_vs_time": lambda p: plot_error_vs_time(runs, p),
        "slices": lambda p: plot_slices(slices, p, reconstructed_label=reconstructed_label),
        "textures": lambda p: plot_textures(textures["g"], textures["h"], textures["sigma"], textures["resolution"], p,
                                            max_zenith_deg=textures.get("max_zenith_deg", 90.0),
                                            axes_of=textures.get("axes_of")),
    }
    notes = {k: plot(out / fig[k]) if draw else [] for k, plot in plots.items()}

    def figure(key: str, alt: str) -> list[str]:
        if not draw:
            return ["> note: figure not drawn: matplotlib is not installed (pip install 'gonio[report]')", ""]
        return [f"![{alt}]({fig[key]})", "", *notes_md(notes[key])]

    ordered = sorted(runs, key=lambda r: (r.group, r.method, r.terms))
    grouped = any(r.group for r in runs)
    table, table_notes = markdown_table((["parametrization"] if grouped else []) + ["method", "J", "wall time [s]",
                                                                                    "relative error"],
                                        [((r.group,) if grouped else ())
                                         + (r.method, r.terms, r.seconds, r.relative_error)
                                         for r in ordered],
                                        ([""] if grouped else []) + ["", "d", ".3g", ".3e"])
    lines = [f"# {title}", "", *[f"- {f}" for f in facts], "", *sections,
             "## Singular value spectrum", "", *figure("spectrum", "singular value spectrum"),
             "## Relative error against J", "",
             "‖M − M̂‖_F / ‖M‖_F over the measured cells, for every method "
             "(methods without a mask see the missing cells as 0; the completion fits the measured cells only).", "",
             *figure("error_vs_terms", "relative error against J"),
             "## Error against run time", "", table, "", *notes_md(list(table_notes) + list(extra_notes)),
             *figure("error_vs_time", "error against run time"),
             "## BRDF slices in the plane of incidence", "",
             "Cell values as measured (open markers: filled from a symmetric cell), the factorization's "
             "reconstruction at the cells, and the fitted models on a fine line.", "",
             *figure("slices", "BRDF slices"),
             "## Textures", "",
             f"{textures.get('label', '')} Image rows are φ, columns θ (the slides' re-sequentialization"
             f"{textures.get('axes_note', '')}).", "",
             *figure("textures", "texture images"),
             "## Fits", "", *fit_lines(fits)]
    write_atomically(out / "report.md", ("\n".join(lines) + "\n").encode())
    n = sum(len(v) for v in notes.values()) + len(table_notes) + len(extra_notes)
    log.info("report: %s with %d figures, %d note(s)", out / "report.md", len(fig) if draw else 0, n)
    return ["report.md", *(fig.values() if draw else ())]
