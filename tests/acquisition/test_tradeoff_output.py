"""acquisition.study.tradeoff_output on rows made here (fast; a study's own rows: test_tradeoff.py):
the table of the finished settings in percent with n/a where nothing was simulated, the
figure's points and lines by design and scan, and the three files — JSON with null for what was
not simulated, a line for every setting that failed, and none of them written half-way."""

from __future__ import annotations

import json
import math
import re
from dataclasses import asdict

from acquisition.study.tradeoff import TradeoffRow
from acquisition.study.tradeoff_output import TABLE_COLUMNS, _figure_row, tradeoff_table, write_tradeoff

UNIFORM = TradeoffRow(4, "isotropic+reciprocal", 120, 0.5, True, samples=118, simulated_hours=0.52, error=0.031,
                      cell_error=0.002, coverage=1.0, reference_error=0.02, scattered_error=0.03,
                      scattered_coverage=0.99, error_estimate=0.04)
PLANNED_ONLY = TradeoffRow(8, "none", 4000, 12.0, False, note="over the simulation budget")
HALF_DIFF = TradeoffRow(8, "isotropic+reciprocal", 900, 1.5, True, samples=880, simulated_hours=1.6, error=0.012,
                        cell_error=0.001, coverage=0.97, reference_error=0.01, design="half-diff")
ADAPTIVE_FLY = TradeoffRow(0, "isotropic+reciprocal", 300, 0.25, True, samples=2000, simulated_hours=0.24,
                           design="adaptive", scan="fly", budget_h=0.25, scattered_error=0.02,
                           scattered_coverage=0.98, error_estimate=0.03)
FAILED = TradeoffRow(0, "isotropic+reciprocal", 0, math.nan, False, design="adaptive", budget_h=0.01, note="failed",
                     failed="design.budget_h: 0.01 h is less than the pilot", failed_on_input=True)
ROWS = [UNIFORM, PLANNED_ONLY, HALF_DIFF, ADAPTIVE_FLY, FAILED]


def cells(table: str) -> list[list[str]]:
    return [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()]


def test_the_table_holds_the_finished_settings_in_percent():
    table, notes = tradeoff_table(ROWS)
    header, rule, *body = cells(table)
    assert header == [c + (" [%]" if c.startswith("error") or c == "coverage" else "") for c in TABLE_COLUMNS]
    assert set(rule) == {"---"} and len(body) == 4  # the failed setting is not a row
    by = {(r[0], r[1], r[2]): dict(zip(TABLE_COLUMNS, r)) for r in body}
    u = by["uniform", "stop-and-go", "4"]
    assert (u["configurations"], u["samples"], u["error (matrix, validation set)"], u["error at the cells"]) == \
        ("120", "118", "3.1", "0.2")
    assert u["coverage"] == "100.0"
    planned = by["uniform", "stop-and-go", "8"]
    assert planned["configurations"] == "4,000" and planned["samples"] == "n/a" and planned["note"] == PLANNED_ONLY.note
    assert planned["error (matrix, validation set)"] == planned["simulated [h]"] == "n/a"
    a = by["adaptive", "fly", "0.25 h"]  # a budget, not a resolution
    assert a["error (matrix, validation set)"] == "n/a" and a["error (from the samples, validation set)"] == "2"
    assert a["coverage"] == "98.0"  # no matrix of its own: the reconstruction's coverage
    assert ("half-diff", "stop-and-go", "8") in by
    assert len(notes) == 1 and re.fullmatch(r"\d+ table cell\(s\) read n/a: .*", notes[0])
    assert tradeoff_table([FAILED])[0].count("\n") == 1  # the header and its rule only


def test_each_point_is_labelled_and_drawn_by_its_design_and_scan():
    def point(row):
        return {k: v for k, v in _figure_row(row, asdict(row)).items() if k in ("label", "series", "dotted")}

    assert point(UNIFORM) == {"label": "R=4", "series": "uniform", "dotted": False}
    assert point(HALF_DIFF)["label"] == "N=8" and point(HALF_DIFF)["series"] == "half-diff"
    fly = point(ADAPTIVE_FLY)
    assert fly["label"] == "0.25 h" and fly["dotted"] and fly["series"].startswith("adaptive, fly")
    assert _figure_row(UNIFORM, asdict(UNIFORM))["error"] == UNIFORM.error  # the values go with it


def test_the_files_say_every_setting_and_never_nan(tmp_path):
    files = write_tradeoff(ROWS, tmp_path / "out", title="Paint, planned against error", reference_resolution=24,
                           validation=1000)
    assert [f.name for f in files] == ["tradeoff.md", "tradeoff.png", "tradeoff.json"]
    assert all(f.parent == tmp_path / "out" for f in files)
    assert files[1].read_bytes().startswith(b"\x89PNG")
    md = files[0].read_text()
    assert md.startswith("# Paint, planned against error\n") and "1,000 fixed random direction pairs" in md
    assert "24×24-cell reference grid" in md and "![planned hours against reconstruction error](tradeoff.png)" in md
    assert "> failed: adaptive, budget 0.01 h, symmetry isotropic+reciprocal: design.budget_h: 0.01 h is less " \
           "than the pilot" in md
    assert "> note: R = 8, symmetry none: not drawn" in md  # planned only: said, not plotted
    assert not re.search(r"\b(nan|inf)\b", md)  # (the note on n/a cells names NaN)
    text = files[2].read_text()
    assert "NaN" not in text and "Infinity" not in text
    doc = json.loads(text)
    assert (doc["reference_resolution"], doc["validation_pairs"]) == (24, 1000) and isinstance(doc["validation_seed"], int)
    assert [(r["design"], r["scan"], r["resolution"]) for r in doc["rows"]] == \
        [("uniform", "stop-and-go", 4), ("uniform", "stop-and-go", 8), ("half-diff", "stop-and-go", 8),
         ("adaptive", "fly", 0)]
    assert doc["rows"][0]["error"] == UNIFORM.error and doc["rows"][1]["error"] is None  # JSON null: not simulated
    assert doc["rows"][3]["budget_h"] == 0.25 and doc["rows"][0]["budget_h"] is None
    assert doc["failed"] == [{"setting": "adaptive, budget 0.01 h, symmetry isotropic+reciprocal", "design": "adaptive",
                              "scan": "stop-and-go", "symmetry": "isotropic+reciprocal", "resolution": 0, "budget_h": 0.01,
                              "error": FAILED.failed}]


def test_a_study_of_failures_only_still_writes_its_lines(tmp_path):
    boom = TradeoffRow(8, "none", 0, math.nan, False, design="half-diff", note="failed", failed="RuntimeError: boom")
    files = write_tradeoff([FAILED, boom], tmp_path, title="t", reference_resolution=24)
    md = files[0].read_text()
    assert "> failed: half-diff 8 steps, symmetry none: RuntimeError: boom" in md and md.count("> failed: ") == 2
    doc = json.loads(files[-1].read_text())
    assert doc["rows"] == [] and [f["design"] for f in doc["failed"]] == ["adaptive", "half-diff"]
    assert doc["failed"][1]["budget_h"] is None and doc["failed"][1]["resolution"] == 8


def test_the_folder_is_made_and_holds_the_files_alone(tmp_path):
    out = tmp_path / "studies" / "paint"
    write_tradeoff([UNIFORM], out, title="t", reference_resolution=24)
    write_tradeoff([UNIFORM, HALF_DIFF], out, title="t", reference_resolution=24)  # again: replaced whole
    assert sorted(p.name for p in out.iterdir()) == ["tradeoff.json", "tradeoff.md", "tradeoff.png"]  # no temporaries
    assert len(json.loads((out / "tradeoff.json").read_text())["rows"]) == 2
