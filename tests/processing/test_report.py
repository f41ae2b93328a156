"""The processing report: figures and Markdown for a processed campaign folder,
the method sweep, and the care with numbers (NaN/inf, all-zero and rank-deficient matrices)."""

import argparse
import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.cli.demo import DEFAULTS
from acquisition.cli.report import cmd_report
from acquisition.products.process import ProcessSettings, process_folder
from acquisition.products.report import fitted_models, folder_report, method_sweep, plane_slices
from acquisition.run.staged import run_campaign
from drivers.rig import parse_rig
from processing import models
from processing.matrix import BRDFMatrix, CellState, brdf_matrix
from processing.report import (
    FIGURES,
    Run,
    Slice,
    markdown_table,
    plot_error_vs_time,
    plot_slices,
    plot_spectrum,
    plot_textures,
    write_processing_report,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_ok(path) -> bool:
    data = path.read_bytes()
    return len(data) > 1000 and data.startswith(PNG_SIGNATURE)


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    """The default demo rig and campaign at R = 4, simulated and processed (~ a few s)."""
    rig = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "demo_rig.toml")
    text = (DEFAULTS / "demo_campaign.toml").read_text().replace("resolution = 8", "resolution = 4")
    campaign = parse_campaign(tomllib.loads(text), "campaign.toml", text)
    assert campaign.grid.resolution == 4
    folder = tmp_path_factory.mktemp("campaign") / "r4"
    run_campaign(campaign, rig, folder, simulate=True)
    summary = process_folder(folder, ProcessSettings(terms=4))
    return folder, summary


def test_process_writes_the_full_report_with_every_figure(processed):
    folder, summary = processed
    products = folder / "products"
    md = (products / "report.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    # gonio process renders the previews too (acquisition.products.report.preview_section)
    assert sorted(links) == sorted([*(f"figures/{f}" for f in FIGURES.values()), "figures/preview.png"])
    for link in links:
        assert _png_ok(products / link), link
    for heading in ("Singular value spectrum", "Relative error against J", "Error against run time",
                    "BRDF slices", "Textures", "Fits"):
        assert f"## {heading}" in md
    # the error-against-time table: one row per parametrization, method, domain and J, every one present
    rows = re.findall(r"^\| (\S[^|]*?) \| (\S[^|]*?) \| (\d+) \| ([^|]+) \| ([^|]+) \|$", md, flags=re.M)
    assert {r[0] for r in rows} == {"standard", "half-diff"}
    methods = {r[1] for r in rows if r[0] == "standard"}
    assert {"svd", "randomized", "lanczos"} <= {m.split(" (")[0] for m in methods}
    assert any(m.endswith(" log") for m in methods)  # the log domain, side by side
    assert summary["cells"]["missing"] > 0  # the demo rig cannot measure retro-reflection ...
    assert "als (completion)" in methods  # ... so the masked completion is swept too
    assert "why:" in md and summary["factorization"]["why"] in md  # the choice is explained
    assert not re.search(r"\b(nan|inf)\b", md)  # Python's spelling of a non-finite number never shows
    assert "skipped (fewer measured cells" in md  # the completion's J limit is said, not failed
    # the manifest lists the figures, so a rerun with the same inputs sees them as up to date
    import json

    manifest = json.loads((products / "manifest.json").read_text())
    assert {f"figures/{f}" for f in FIGURES.values()} <= set(manifest["files"])


def test_gonio_report_regenerates_the_report(processed, capsys):
    folder, _ = processed
    products = folder / "products"
    for f in FIGURES.values():
        (products / "figures" / f).unlink()
    assert cmd_report(argparse.Namespace(folder=folder, out=None)) == 0
    assert "report.md" in capsys.readouterr().out
    assert all(_png_ok(products / "figures" / f) for f in FIGURES.values())


def test_the_report_shows_the_previews_the_caller_rendered(processed):
    """acquisition.products.report.preview_section's lines in summary["preview"]: after the facts, the
    figure listed with the files; without them the report is as before."""
    from acquisition.products.report import PREVIEW_FIGURE, preview_section
    from processing.textures import TextureBRDF
    from simulator.sample import sample_from_table

    folder, summary = processed
    products = folder / "products"
    rig = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "demo_rig.toml")
    fits, _ = fitted_models(summary["fits"])
    brdfs = {"textures.exr": TextureBRDF.from_files(products / "textures.exr"), **fits}
    lines = preview_section(products, brdfs, sample_from_table(rig.sample, rig.path).model)
    assert lines[0] == "## Rendered previews" and f"![rendered previews]({PREVIEW_FIGURE})" in lines
    assert _png_ok(products / PREVIEW_FIGURE)
    table = re.findall(r"^\| (?:textures\.exr|CookTorrance|ModifiedPhong) \| \d+\.\d\d% \| \d+\.\d\d% \|$",
                       "\n".join(lines), flags=re.M)
    assert len(table) == len(brdfs)  # one row of relative errors per product
    files = folder_report(folder, {**summary, "preview": lines})
    assert PREVIEW_FIGURE in files
    md = (products / "report.md").read_text()
    assert md.index("## Rendered previews") < md.index("## Singular value spectrum")  # the picture first
    assert all(row in md for row in table)
    without = {k: v for k, v in summary.items() if k != "preview"}  # (gonio process renders its own)
    assert PREVIEW_FIGURE not in folder_report(folder, without)
    assert "## Rendered previews" not in (products / "report.md").read_text()


def test_report_of_missing_folder_or_products_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="no such campaign folder"):
        folder_report(tmp_path / "nowhere")
    with pytest.raises(ValueError, match="run `gonio process"):
        folder_report(tmp_path)


def test_svd_error_against_j_is_non_increasing_and_eckart_young():
    m = brdf_matrix(models.CookTorrance(0.2, 0.6, 0.2, 1.5), 6, max_zenith_deg=80.0)
    runs, notes = method_sweep(m, terms=range(1, 37))
    svd = sorted((r for r in runs if r.method == "svd"), key=lambda r: r.terms)
    assert [r.terms for r in svd] == list(range(1, 37))
    e = np.array([r.relative_error for r in svd])
    assert np.all(np.diff(e) <= 1e-12)
    s = np.linalg.svd(m, compute_uv=False)
    tail = np.sqrt(np.cumsum((s**2)[::-1])[::-1])
    np.testing.assert_allclose(e[:-1], tail[1:36] / np.linalg.norm(m), rtol=1e-8, atol=1e-13)
    assert any("ARPACK" in n for n in notes)  # lanczos stops at N − 1 = 35, and says so
    assert max(r.terms for r in runs if r.method == "lanczos") == 35


def test_sweep_with_missing_cells_scores_the_measured_cells_only():
    m = brdf_matrix(models.ModifiedPhong(0.3, 0.4, 5.0), 4)
    mask = np.ones_like(m, dtype=bool)
    mask[np.arange(16), np.arange(16)] = False
    values = np.where(mask, m, np.nan)  # missing cells may hold NaN
    runs, _ = method_sweep(values, mask, terms=(1, 2, 4))
    labels = {r.method for r in runs}
    assert labels == {"svd (missing = 0)", "randomized (missing = 0)", "lanczos (missing = 0)", "als (completion)"}
    assert all(np.isfinite(r.relative_error) for r in runs)
    als = {r.terms: r.relative_error for r in runs if r.method == "als (completion)"}
    zero = {r.terms: r.relative_error for r in runs if r.method == "svd (missing = 0)"}
    # fitting the measured cells beats pretending the rest are 0: the completion stops at
    # COMPLETION_TOL, where its error moves by ~1e-4 of itself; measured 0.2984 against 0.3254
    # (8 % apart) on every CPU configuration (issue 20)
    assert als[4] < zero[4]


@pytest.mark.parametrize("kind", ["zeros", "rank1"])
def test_all_zero_and_rank_deficient_matrices_still_give_a_report(tmp_path, kind):
    R = 3
    n = R * R
    if kind == "zeros":
        values = np.zeros((n, n))
    else:
        u = np.linspace(0.1, 1.0, n)
        values = np.outer(u, u)
    state = np.full((n, n), CellState.MEASURED, dtype=np.uint8)
    m = BRDFMatrix(R, 80.0, values, np.ones((n, n), dtype=np.int64), np.full((n, n), np.nan), state)
    from processing.factorize import factorize

    fac = factorize(values, 2)
    runs, notes = method_sweep(values)
    slices = plane_slices(m, fac.reconstruct(), {"Lambert": models.Lambert(0.0)})
    files = write_processing_report(tmp_path, title=kind, facts=["x"], spectrum=np.linalg.svd(values, compute_uv=False),
                                    runs=runs, slices=slices,
                                    textures={"g": fac.g, "h": fac.h, "sigma": fac.singular_values, "resolution": R},
                                    fits={"CookTorrance": {"error": "no positive samples"}}, chosen_terms=2,
                                    extra_notes=notes)
    assert all((tmp_path / f).stat().st_size > 0 for f in files)
    md = (tmp_path / "report.md").read_text()
    assert "CookTorrance: failed: no positive samples" in md
    if kind == "zeros":  # nothing is drawable on the log axes, and the notes say so
        assert "> note: singular values: 9 <= 0 (not on a log axis) of 9 value(s) not drawn" in md
        assert all(r.relative_error == 0.0 for r in runs)  # exact zero factors, drawn on a linear axis


def test_non_finite_numbers_are_masked_and_noted(tmp_path):
    runs = [Run("svd", 1, 0.5, 1e-3), Run("svd", 2, float("nan"), float("nan"), "failed"),
            Run("randomized", 1, float("inf"), 2e-3), Run("randomized", 2, 0.0, 1e-3)]
    notes = plot_error_vs_time(runs, tmp_path / "t.png")
    assert _png_ok(tmp_path / "t.png")
    assert any("svd: 1 of 2" in n for n in notes) and any("randomized: 2 of 2" in n for n in notes)
    assert plot_spectrum([np.nan, np.inf, 0.0], tmp_path / "s.png")[0] == \
        "singular values: 1 NaN, 1 infinite, 1 <= 0 (not on a log axis) of 3 value(s) not drawn"
    assert _png_ok(tmp_path / "s.png")
    x = np.array([-10.0, 10.0])
    s = Slice(10.0, 180.0, x, np.array([np.nan, 1.0]), np.array([np.inf, 0.1]), np.array([False, True]),
              np.array([0.5, np.inf]), {"fit": (x, np.array([1.0, np.nan]))})
    notes = plot_slices([s], tmp_path / "sl.png")
    assert len(notes) == 3 and all("not drawn" in n for n in notes)
    g = np.full((4, 1), np.nan)
    assert plot_textures(g, np.zeros((4, 1)), [np.nan], 2, tmp_path / "tx.png") == \
        ["texture g0: 4 non-finite pixel(s) drawn blank"]


def test_markdown_table_formats_and_counts_missing_numbers():
    table, notes = markdown_table(["a", "b"], [(1, 0.5), (2, float("nan")), (3, None)], ["d", ".2f"])
    assert table.splitlines()[2:] == ["| 1 | 0.50 |", "| 2 | n/a |", "| 3 | n/a |"]
    assert notes == ["2 table cell(s) read n/a: the value is missing, NaN or infinite"]
    with pytest.raises(ValueError, match="a row has 1 cells for 2 columns"):
        markdown_table(["a", "b"], [(1,)])
    with pytest.raises(ValueError, match="1 formats for 2 columns"):
        markdown_table(["a", "b"], [], ["d"])


def test_fitted_models_rebuild_and_report_failures():
    built, notes = fitted_models({"ModifiedPhong": {"params": {"kd": 0.3, "ks": 0.2, "exponent": 10.0}},
                                  "CookTorrance": {"error": "singular"}})
    assert isinstance(built["ModifiedPhong"], models.ModifiedPhong) and "CookTorrance" not in built
    assert notes == ["fit CookTorrance: not drawn (singular)"]


def test_slices_lie_in_the_plane_of_incidence():
    truth = models.CookTorrance(0.2, 0.5, 0.3, 1.5)
    m4 = brdf_matrix(truth, 4)
    n = 16
    m = BRDFMatrix(4, 90.0, m4, np.ones((n, n), dtype=np.int64), np.zeros((n, n)),
                   np.full((n, n), CellState.MEASURED, dtype=np.uint8))
    slices = plane_slices(m, m4, {"truth": truth})
    assert [s.theta_i_deg for s in slices] == [11.25, 56.25, 78.75]
    for s in slices:
        assert s.delta_phi_deg == 180.0
        # the fitted line through the cell centres equals the matrix there (same model, same directions)
        at_cells = np.interp(s.theta_o_deg, *s.fitted["truth"])
        np.testing.assert_allclose(at_cells, s.measured, rtol=1e-9)


def test_importing_processing_does_not_import_matplotlib():
    code = "import sys, processing, processing.report; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"


def test_report_without_matplotlib_still_writes_markdown(tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a))
    files = write_processing_report(tmp_path, title="t", facts=[], spectrum=[1.0], runs=[Run("svd", 1, 0.1, 1e-3)],
                                    slices=[], textures={"g": np.ones((4, 1)), "h": np.ones((4, 1)), "sigma": [1.0],
                                                         "resolution": 2}, fits={})
    assert files == ["report.md"]
    md = (tmp_path / "report.md").read_text()
    assert "matplotlib is not installed" in md and "| svd | 1 |" in md


@pytest.mark.parametrize("log_domain", [False, True])
def test_the_svd_sweep_is_one_svd_cut_at_every_j(log_domain):
    """method_sweep's "svd" runs come from one full SVD (their time is its time) and equal a
    factorize at each J, to the rounding of the error's sum."""
    from processing.factorize import factorize

    m = brdf_matrix(models.CookTorrance(0.2, 0.6, 0.2, 1.5), 5, max_zenith_deg=80.0)
    runs, _ = method_sweep(m, terms=(1, 2, 4, 8), methods=("svd",), log_domain=log_domain)
    assert [r.terms for r in runs] == [1, 2, 4, 8] and len({r.seconds for r in runs}) == 1
    for r in runs:
        each = factorize(m, r.terms, method="svd", log_domain=log_domain).relative_error
        assert r.relative_error == pytest.approx(each, rel=1e-12)


def test_the_homomorphic_comparison_runs_when_cheap_or_asked(processed, monkeypatch, tmp_path):
    """By default only on a standard matrix of at most HOMOMORPHIC_MAX_CELLS cells; beyond it
    the report says it was skipped and how to ask (gonio report --homomorphic)."""
    from acquisition.cli import main
    from acquisition.products import report

    folder, summary = processed
    assert "homomorphic p·q·p (McCool et al. 2001; positive" in (folder / "products" / "report.md").read_text()  # 256 cells
    monkeypatch.setattr(report, "HOMOMORPHIC_MAX_CELLS", 255)
    out = tmp_path / "elsewhere"  # the fixture's own report stays as it is
    md = out / "report.md"
    folder_report(folder, summary, products=out)
    text = md.read_text()
    assert "homomorphic p·q·p (McCool et al. 2001): not run on the 16×16 standard matrix" in text
    assert "`gonio report DIR --homomorphic`" in text and "| homomorphic" not in text
    assert main(["report", str(folder), "--out", str(out), "--homomorphic"]) == 0
    text = md.read_text()
    assert "homomorphic p·q·p (McCool et al. 2001; positive" in text and "not run on" not in text
    assert "| homomorphic p·q·p |" in text  # in the error-against-time table too
    folder_report(folder, summary, products=out, homomorphic=False)
    assert "homomorphic p·q·p (McCool et al. 2001): not asked for" in md.read_text()


def test_a_spectrum_down_to_denormals_is_drawn_without_overflow(tmp_path):
    """An exactly low-rank matrix (an isotropic reconstruction's, symmetric to the last bit)
    has singular values down to denormals: the log axis spans > 308 decades, which the tick
    tidying measures without dividing (the suite turns the overflow warning into an error)."""
    notes = plot_spectrum(np.array([1.0, 1e-3, 1e-200, 5e-324]), tmp_path / "s.png")
    assert _png_ok(tmp_path / "s.png") and not notes
