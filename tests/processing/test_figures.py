"""processing/figures.py: the trade-off figure takes what it draws as explicit values (a point's
label, its series, dotted or not, its setting's name), never a design kind. The report's other
figures are exercised through the report in test_report.py."""

import math

import pytest

from processing.figures import plot_tradeoff

pytest.importorskip("matplotlib")


def _row(hours: float, error: float, **extra: object) -> dict:
    return {"hours": hours, "error": error, "cell_error": error / 2, "symmetry": "none", **extra}


def test_a_point_not_drawn_is_noted_by_its_setting_or_else_its_label(tmp_path):
    rows = [_row(0.5, 0.1, label="P1", series="a"), _row(1.0, math.nan, label="P2", series="a"),
            _row(2.0, math.nan, label="P3", series="b", setting="the third setting")]
    notes = plot_tradeoff(rows, tmp_path / "t.png")
    assert notes == ["P2, symmetry none: not drawn (error n/a, 1 h planned)",
                     "the third setting: not drawn (error n/a, 2 h planned)"]
    assert (tmp_path / "t.png").read_bytes().startswith(b"\x89PNG")


def test_the_label_defaults_to_the_resolution(tmp_path):
    notes = plot_tradeoff([_row(1.0, math.inf, resolution=6)], tmp_path / "t.png")
    assert notes == ["6, symmetry none: not drawn (error n/a, 1 h planned)"]


def test_series_are_any_names_and_dotted_is_drawn_differently(tmp_path):
    rows = [_row(h, 0.1 / h, label=f"x{h}", series=s) for s in ("first", "second") for h in (0.5, 1.0, 2.0)]
    solid = tmp_path / "solid.png"
    again = tmp_path / "again.png"
    dotted = tmp_path / "dotted.png"
    assert plot_tradeoff(rows, solid) == [] and plot_tradeoff(rows, again) == []
    plot_tradeoff([{**r, "dotted": r["series"] == "second"} for r in rows], dotted)
    assert solid.read_bytes() == again.read_bytes()  # the same rows draw the same image
    assert dotted.read_bytes() != solid.read_bytes()  # so the dotted series is what differs
