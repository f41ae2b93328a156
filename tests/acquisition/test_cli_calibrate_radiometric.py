"""acquisition.cli.calibrate_radiometric: what the command module decides before a measurement —
exactly one source of the ones each kind offers, ``--simulate`` only with ``--rig``, where the
file goes (beside the campaign for a journal's), what a meter's rig or dark is refused — each
one line, exit code 2, nothing written. (The measurements through ``gonio``:
tests/calibration/test_radiometric_cli.py.)"""

from __future__ import annotations

from pathlib import Path

import pytest

from acquisition.cli import build_parser, main
from acquisition.cli.calibrate_radiometric import _default_out, _one_source

from .test_manual import SIM_RIG

#: A meter's dark readings, as a CSV file of the Keithley's readings with the light off.
DARK_CSV = "reading,t_s\n" + "\n".join(f"{2e-13 + 1e-15 * (k % 3):.4e},{k}" for k in range(12)) + "\n"


def args_of(*argv: str):
    return build_parser(["calibrate"]).parse_args(["calibrate", "radiometric", *argv])


@pytest.mark.parametrize("kind, offered", [("dark", "FILE | --journal | --rig"), ("linearity", "FILE | --rig | --csv"),
                                           ("flat", "FILE | --rig")])
def test_exactly_one_source_of_those_the_kind_offers(kind, offered):
    with pytest.raises(ValueError, match=rf"^give exactly one source \({offered}\); got none$"):
        _one_source(args_of(kind), csv_ok=kind == "linearity")
    with pytest.raises(ValueError, match=rf"^give exactly one source \({offered}\); got FILE, --rig$"):
        _one_source(args_of(kind, "a.npy", "--rig", "rig.toml"), csv_ok=kind == "linearity")
    assert _one_source(args_of(kind, "a.npy")) == "FILE"
    assert _one_source(args_of(kind, "--rig", "rig.toml", "--simulate")) == "--rig"
    with pytest.raises(ValueError, match=r"^--simulate needs --rig$"):
        _one_source(args_of(kind, "a.npy", "--simulate"))


def test_a_journals_calibration_goes_beside_the_campaign_unless_out_says(tmp_path):
    run = tmp_path / "runs" / "paint"
    assert _default_out(args_of("dark", "--journal", str(run)), run) == tmp_path / "runs" / "calibrations"
    assert _default_out(args_of("dark", "--journal", str(run), "--out", "x.toml"), run) == Path("x.toml")
    assert _default_out(args_of("dark", "a.csv"), None) is None  # the library's default: calibrations/ here


def refused(capsys, argv, *says):
    assert main(["calibrate", "radiometric", *argv]) == 2, argv
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for s in says:
        assert s in err, (s, err)


def test_a_meter_rig_is_refused_what_needs_a_camera_or_known_stimuli(tmp_path, capsys):
    out = tmp_path / "cal"
    refused(capsys, ["flat", "--rig", str(SIM_RIG), "--simulate", "--exposure", "0.1", "--out", str(out)],
            f"{SIM_RIG}: the detector is not a camera; a flat field is per pixel")
    refused(capsys, ["linearity", "--rig", str(SIM_RIG), "--simulate", "--out", str(out)],
            "--rig: give --exposures (at least 4, up to saturation)")
    refused(capsys, ["flat", "--rig", str(SIM_RIG), "--simulate", "--out", str(out)], "--rig: give --exposure S (> 0)")
    assert not out.exists()


def test_a_meters_dark_is_no_dark_for_a_flat_field(tmp_path, capsys):
    (tmp_path / "dark.csv").write_text(DARK_CSV)
    assert main(["calibrate", "radiometric", "dark", str(tmp_path / "dark.csv"), "--out", str(tmp_path / "dark.toml")]) == 0
    assert "meter dark" in capsys.readouterr().out
    refused(capsys, ["flat", str(tmp_path / "f.npy"), "--dark", str(tmp_path / "dark.toml"), "--out", str(tmp_path / "flat")],
            f"--dark {tmp_path / 'dark.toml'}: a meter's dark calibration; the flat field needs a camera's")
    assert not (tmp_path / "flat").exists()


def test_dark_csv_files_need_the_same_columns(tmp_path, capsys):
    (tmp_path / "a.csv").write_text(DARK_CSV)
    (tmp_path / "b.csv").write_text("reading\n2e-13\n2.1e-13\n2e-13\n")
    refused(capsys, ["dark", str(tmp_path / "a.csv"), str(tmp_path / "b.csv"), "--out", str(tmp_path / "d.toml")],
            "dark CSV files: give every file the same columns")
    assert not (tmp_path / "d.toml").exists()


def test_a_white_standard_without_a_rig_is_its_reflectance_alone(tmp_path, capsys):
    refused(capsys, ["white", "--reflectance", "0.99", "--simulate", "--out", str(tmp_path / "w.toml")],
            "--simulate needs --rig")
    assert not (tmp_path / "w.toml").exists()
    assert main(["calibrate", "radiometric", "white", "--reflectance", "0.99", "--name", "SRS-99 #1",
                 "--out", str(tmp_path / "w.toml")]) == 0
    out = capsys.readouterr().out
    assert "SRS-99 #1: constant reflectance factor 0.99" in out and "measured at" not in out  # no level: no rig
    assert (tmp_path / "w.toml").is_file()
    # (a level for a campaign of another white mode is refused: test_white_calibration_mode.py)


def test_the_kinds_are_listed(capsys):
    assert main(["calibrate", "radiometric", "--help"]) == 0
    listed = capsys.readouterr().out
    for kind in ("dark", "linearity", "flat", "white", "drift"):
        assert f"    {kind}" in listed, kind
    assert main(["calibrate", "radiometric"]) == 2
    assert "the following arguments are required: KIND" in capsys.readouterr().err
