"""What ``gonio tradeoff`` writes: the table of a study's rows (:func:`tradeoff_table`) and
``tradeoff.md``, ``tradeoff.png`` and ``tradeoff.json`` (:func:`write_tradeoff`) — the finished
settings, and a line for each that failed. The study itself is :mod:`acquisition.study.tradeoff`."""

from __future__ import annotations

import json
import logging
import math
from dataclasses import asdict
from pathlib import Path
from typing import Sequence

from acquisition.designs import DESIGNS
from acquisition.methods import SCAN_MODES
from acquisition.run.journal import write_file_atomically
from acquisition.study.tradeoff import (
    DEFAULT_VALIDATION_PAIRS,
    DEFAULT_VALIDATION_SEED,
    TradeoffRow,
    finished,
    setting_label,
    setting_value,
)

__all__ = ["TABLE_COLUMNS", "write_tradeoff", "tradeoff_table"]

log = logging.getLogger(__name__)


TABLE_COLUMNS = ("design", "scan", "R / steps / budget", "symmetry", "configurations", "planned [h]", "simulated [h]",
                 "samples", "error (matrix, validation set)", "error (from the samples, validation set)",
                 "error estimated from the data", "error (matrix, reference grid)", "error at the cells", "coverage",
                 "note")


def write_tradeoff(rows: Sequence[TradeoffRow], out_dir: str | Path, *, title: str, reference_resolution: int,
                   validation: int = DEFAULT_VALIDATION_PAIRS) -> list[Path]:
    """``tradeoff.md`` (table, figure, definition), ``tradeoff.png`` and ``tradeoff.json`` in ``out_dir``:
    the finished rows, and a line (a ``failed`` entry) for each setting that failed."""
    import importlib.util

    from processing.report import plot_tradeoff

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    failed = [r for r in rows if r.failed]
    rows = finished(rows)
    dicts = [asdict(r) for r in rows]
    draw = importlib.util.find_spec("matplotlib") is not None
    if draw:
        notes = plot_tradeoff([_figure_row(r, d) for r, d in zip(rows, dicts)], out / "tradeoff.png")
    else:
        log.warning("matplotlib is not installed (pip install 'gonio[report]'): tradeoff.png not drawn")
        notes = ["the plot is not drawn: matplotlib is not installed (pip install 'gonio[report]')"]
    table, table_notes = tradeoff_table(rows)
    lines = [f"# {title}", "",
             "Per setting: the planned hardware time against the error of the simulated measurement, so that "
             "you can choose how long to measure for the error you need.", "",
             f"*Error (validation set)*: the cosine-weighted relative L2 error (Ngan et al. 2005) of the bilinearly "
             f"interpolated measured matrix against the simulator's analytic BRDF at {validation:,} fixed random "
             "direction pairs, uniform in solid angle up to the max zenith and aligned with no grid (weights "
             "cos²θi). *Error (reference grid)*: the same at the "
             f"{reference_resolution}×{reference_resolution}-cell reference grid's direction pairs (weights "
             "Ω_a Ω_b cos²θi; exact for a design on that grid). *Error (from the samples)*: the same on the validation "
             "set for the BRDF reconstructed from the scattered samples themselves (local regression in warped "
             "half/difference coordinates on a fitted prior: `processing/scattered.py`), which every design and scan "
             "has; *estimated from the data*: its leave-one-out estimate, computed without the truth — what a real "
             "run can tell you of its own error. *Error at the cells*: the same metric at the measured "
             "cells alone (the noise level). *Coverage*: weighted fraction of the validation set with an estimate. "
             "Definition in full: `acquisition/study/tradeoff.py`. An error on the validation set far above the error "
             "at the cells means the grid is too coarse for the lobe: measure finer rather than longer.", "",
             table, "", *[f"> note: {n}" for n in table_notes + notes],
             *[f"> failed: {setting_label(r)}: {r.failed}" for r in failed], "",
             *(["![planned hours against reconstruction error](tradeoff.png)", ""] if draw else [])]
    write_file_atomically(out / "tradeoff.md", "\n".join(lines).encode())
    payload = {"reference_resolution": reference_resolution, "validation_pairs": validation,
               "validation_seed": DEFAULT_VALIDATION_SEED,
               "rows": [{k: (v if not (isinstance(v, float) and not math.isfinite(v)) else None) for k, v in d.items()}
                        for d in dicts],  # JSON has no NaN: a value not simulated is null
               "failed": [{"setting": setting_label(r), "design": r.design, "scan": r.scan, "symmetry": r.symmetry,
                           "resolution": r.resolution, "budget_h": r.budget_h if math.isfinite(r.budget_h) else None,
                           "error": r.failed} for r in failed]}
    write_file_atomically(out / "tradeoff.json", (json.dumps(payload, indent=1) + "\n").encode())
    return [out / "tradeoff.md", *([out / "tradeoff.png"] if draw else []), out / "tradeoff.json"]


def _figure_row(row: TradeoffRow, values: dict) -> dict:
    """A row as the figure takes it (processing knows no designs): its point's label ("R=8",
    "N=8" steps of a half-diff design, an adaptive design's "0.5 h" budget), its line (design
    and scan), dotted for a fly scan, and its setting's name for a note."""
    suffix = SCAN_MODES[row.scan].study_suffix  # "" for stop-and-go, whose lines are solid
    return {**values, "label": DESIGNS[row.design].study_point(setting_value(row)), "series": row.design + suffix,
            "dotted": bool(suffix), "setting": setting_label(row)}


def tradeoff_table(rows: Sequence[TradeoffRow]) -> tuple[str, list[str]]:
    """The Markdown table of the finished rows (and its notes on n/a cells)."""
    from processing.report import markdown_table

    rows = finished(rows)
    cells = [(r.design, r.scan, f"{r.budget_h:g} h" if math.isfinite(r.budget_h) else r.resolution, r.symmetry,
              r.configurations, r.hours, r.simulated_hours, r.samples if r.simulated else None,
              100 * r.error, 100 * r.scattered_error, 100 * r.error_estimate, 100 * r.reference_error,
              100 * r.cell_error, 100 * (r.coverage if math.isfinite(r.coverage) else r.scattered_coverage),
              r.note or "")
             for r in rows]
    header = [c + (" [%]" if c.startswith("error") or c == "coverage" else "") for c in TABLE_COLUMNS]
    return markdown_table(header, cells, ["", "", "", "", ",d", ".3g", ".3g", ",d", ".3g", ".3g", ".3g", ".3g", ".3g",
                                          ".1f", ""])
