"""``gonio export --csv``: what a lab opens in a spreadsheet — the BRDF (as ``gonio process``
reduces it), its uncertainty, the directions in degrees and the time, beside the raw readings as
plain numbers; no JSON in a cell; written whole or not at all."""

import csv
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np

from acquisition.campaign import load_campaign
from acquisition.cli import main
from acquisition.products.export import COLUMNS, export_csv
from acquisition.reduction.reduce import load_samples
from acquisition.run.journal import Journal
from acquisition.run.staged import run_campaign
from drivers.rig import load_rig

from .campaign_examples import CAMPAIGN
from .test_manual import SIM_RIG

DEFAULTS = Path(__file__).resolve().parents[2] / "acquisition" / "defaults"
FLY = (DEFAULTS / "demo_campaign.toml").read_text().replace("resolution = 8", "resolution = 4") \
    + '\n[scan]\nmode = "fly"\n'


def _run(tmp_path, text, rig=SIM_RIG, name="f"):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    folder = tmp_path / name
    run_campaign(load_campaign(path), load_rig(rig), folder, simulate=True)
    return folder


def _read(path):
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return reader.fieldnames, list(reader)


def _number(cell: str) -> float:
    return float(cell) if cell else float("nan")


def _assert_f_r_is_the_reduction(rows, samples):
    """The CSV's sample rows are load_samples' samples, to the last bit, in journal order (the
    reduction lists a fly scan's points before its segments' readings)."""
    got = [r for r in rows if r["kind"] == "sample"]
    order = np.lexsort((samples.reading, samples.seq))
    assert len(got) == len(order)
    b = samples.brdf
    np.testing.assert_array_equal([_number(r["f_r_per_sr"]) for r in got], b.f_r[order])  # repr round-trips a float
    np.testing.assert_array_equal([_number(r["f_r_sigma_per_sr"]) for r in got], b.sigma[order])
    np.testing.assert_array_equal([r["valid"] == "1" for r in got], b.valid[order])
    for key, values in (("theta_i_deg", samples.theta_i), ("phi_i_deg", samples.phi_i),
                        ("theta_o_deg", samples.theta_o), ("phi_o_deg", samples.phi_o), ("clock_s", samples.t_s)):
        np.testing.assert_array_equal([float(r[key]) for r in got], values[order], err_msg=key)
    np.testing.assert_array_equal([int(r["seq"]) for r in got], samples.seq[order])
    return got


def test_the_csv_has_the_brdf_its_uncertainty_directions_time_and_plain_raw_readings(tmp_path, capsys):
    folder = _run(tmp_path, CAMPAIGN)
    out = tmp_path / "paint.csv"
    assert main(["export", str(folder), "--csv", str(out)]) == 0
    assert "BRDF samples" in capsys.readouterr().out
    header, rows = _read(out)
    assert tuple(header[:len(COLUMNS)]) == COLUMNS
    assert header[len(COLUMNS):] == ["exposure_1_s", "reading_1_A", "reading_2_A"]  # the campaign's 2 repeats
    assert not any(cell.startswith(("[", "{")) for r in rows for cell in r.values())  # no JSON in a cell
    samples = load_samples(folder)
    got = _assert_f_r_is_the_reduction(rows, samples)
    assert np.all(np.isfinite([float(r["f_r_per_sr"]) for r in got])) and all(r["valid"] == "1" for r in got)
    with Journal.open(folder) as j:
        journal = {r.seq: r for r in j.rows()}
    assert [int(r["seq"]) for r in rows] == sorted(journal)  # every row, samples and references, in order
    for r in rows:
        row = journal[int(r["seq"])]
        assert r["kind"] == row.kind and int(r["ordinal"]) == row.ordinal
        assert [float(r["reading_1_A"]), float(r["reading_2_A"])] == row.readings[0]  # the raw readings, as numbers
        assert float(r["exposure_1_s"]) == row.exposures_s[0]
        when = datetime.fromisoformat(r["time_utc"])
        assert when.utcoffset() == timedelta(0) and r["time_utc"] == row.wall_utc  # ISO 8601, in UTC
        if row.kind != "sample":  # a reference: its readings, no f_r
            assert r["f_r_per_sr"] == r["f_r_sigma_per_sr"] == r["valid"] == ""
    assert {r["kind"] for r in rows} == {"sample", "dark", "white"}
    assert next(r for r in rows if r["kind"] == "dark")["theta_i_deg"] == ""  # no direction: an empty cell


def test_a_fly_scan_gives_a_row_per_reading_at_its_centroid(tmp_path):
    folder = _run(tmp_path, FLY, rig=DEFAULTS / "demo_rig.toml", name="fly")
    got = export_csv(folder, tmp_path / "fly.csv")
    header, rows = _read(tmp_path / "fly.csv")
    samples = load_samples(folder)
    assert got.samples == len(samples.brdf.f_r) > 0 and got.rows == len(rows) and got.no_f_r is None
    fly = _assert_f_r_is_the_reduction(rows, samples)
    with Journal.open(folder) as j:
        segments = {r.seq: r for r in j.rows("segment")}
    read = [r for r in fly if int(r["seq"]) in segments]
    assert read and all(r["reading_index"] != "" for r in read)
    for r in read:  # each reading's raw value, before desmearing, from its place in the segment's buffer
        assert float(r[header[len(COLUMNS) + 1]]) == segments[int(r["seq"])].readings[0][int(r["reading_index"])]


def test_without_a_white_reference_the_rows_are_exported_and_the_command_says_why_f_r_is_empty(tmp_path, capsys):
    folder = _run(tmp_path, CAMPAIGN.replace("white_every_s = 20", "white_every_s = 0"))
    assert main(["export", str(folder), "--csv", str(tmp_path / "raw.csv")]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "f_r left empty" in err and "no white reference" in err
    _, rows = _read(tmp_path / "raw.csv")
    samples = [r for r in rows if r["kind"] == "sample"]
    assert samples and all(r["f_r_per_sr"] == "" and r["reading_1_A"] for r in samples)


def test_the_file_is_written_whole_or_not_at_all(tmp_path, capsys):
    out = tmp_path / "old.csv"
    out.write_text("the previous export\n")
    (tmp_path / "empty").mkdir()
    assert main(["export", str(tmp_path / "empty"), "--csv", str(out)]) == 2  # no journal: nothing written
    assert out.read_text() == "the previous export\n" and sorted(p.name for p in tmp_path.iterdir()) == ["empty", "old.csv"]
    folder = _run(tmp_path, CAMPAIGN)
    assert main(["export", str(folder), "--csv", str(out)]) == 0
    assert out.read_text().startswith("seq,kind,time_utc,") and not list(tmp_path.glob("*.tmp*"))


def test_export_help_names_the_columns(capsys):
    assert main(["export", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for column in ("time_utc", "theta_i_deg", "phi_o_deg", "f_r_per_sr", "f_r_sigma_per_sr", "valid", "reading_1_A"):
        assert column in text
