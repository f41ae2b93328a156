"""acquisition.cli.calibrate: ``gonio calibrate zero`` on a simulated bench finds the zero errors
it was told to rehearse and writes the corrected rig and its record; what the command module
decides itself — the board flags together or the camera's board, the JOINT=DEG errors, the
near-mirror put on a simulated bench, the errors refused on a real one, the kinds listed.
(The camera and pose calibrations through ``gonio``: tests/calibration/test_camera.py, test_pose.py.)"""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

import pytest

from acquisition.cli import main
from acquisition.cli.calibrate import SIMULATED_MIRROR_ROUGHNESS, _board, _parse_errors, simulated_mirror
from drivers.rig import dump_rig, load_rig, parse_rig
from processing.charuco import BoardSpec
from processing.models import CookTorrance
from simulator.bench import simulated_world
from simulator.emulators.bench import EmulatedBench

from ..drivers.rig_examples import GEOMETRY, RIG

DEMO_RIG = Path(__file__).resolve().parents[2] / "acquisition" / "defaults" / "demo_rig.toml"


def board_args(**given) -> argparse.Namespace:
    values = {"board": None, "square_m": None, "marker_m": None, "dictionary": None, "legacy": None}
    return argparse.Namespace(**(values | given))


def test_the_board_is_given_whole_or_taken_from_the_camera_calibration():
    full = board_args(board="7x5", square_m=0.03, marker_m=0.022)
    assert _board(full) == BoardSpec(7, 5, 0.03, 0.022, "DICT_5X5_100", False)
    assert _board(board_args(board="7x5", square_m=0.03, marker_m=0.022, dictionary="DICT_4X4_50", legacy=True)) == \
        BoardSpec(7, 5, 0.03, 0.022, "DICT_4X4_50", True)
    camera_board = BoardSpec(9, 6, 0.02, 0.015)
    assert _board(board_args(), camera_board) is camera_board
    assert _board(full, camera_board) == _board(full)  # given: it wins over the calibration's
    with pytest.raises(ValueError, match=r"^give --board, --square-m and --marker-m together$"):
        _board(board_args(board="7x5"), camera_board)
    with pytest.raises(ValueError, match=r"together \(the camera calibration names no board\)$"):
        _board(board_args(square_m=0.03))
    with pytest.raises(ValueError, match=r"^--dict/--legacy need --board, --square-m and --marker-m too$"):
        _board(board_args(legacy=True), camera_board)


def test_rehearsed_zero_errors_are_joint_deg_pairs_of_the_rigs_axes():
    rig = load_rig(DEMO_RIG)
    assert _parse_errors(["detector_zenith=0.3", "light_zenith=-0.2"], rig) == {"detector_zenith": 0.3, "light_zenith": -0.2}
    assert _parse_errors([], rig) == {}
    with pytest.raises(ValueError) as e:
        _parse_errors(["elbow=1"], rig)
    assert str(e.value) == f"--simulate-zero-error 'elbow=1': expected JOINT=DEG with JOINT one of {', '.join(rig.axes)}"
    with pytest.raises(ValueError, match=r"^--simulate-zero-error 'light_zenith': expected JOINT=DEG"):
        _parse_errors(["light_zenith"], rig)
    with pytest.raises(ValueError, match=r"^--simulate-zero-error 'light_zenith=a bit': 'a bit' is not a number of degrees$"):
        _parse_errors(["light_zenith=a bit"], rig)


def test_a_simulated_bench_gets_a_near_mirror():
    world = simulated_world(load_rig(DEMO_RIG))
    seed = world.sample.seed
    simulated_mirror(world)
    m = world.sample.model
    assert isinstance(m, CookTorrance) and m.fresnel == "conductor"
    assert "kd=0.0," in repr(m) and f"roughness={SIMULATED_MIRROR_ROUGHNESS}," in repr(m)  # no diffuse part: a mirror
    assert world.sample.seed == seed and f"roughness {SIMULATED_MIRROR_ROUGHNESS:g}" in world.sample.description


def test_gonio_calibrate_zero_finds_the_rehearsed_errors_and_writes_the_corrected_rig(tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    rig.write_text(DEMO_RIG.read_text())
    out, record = tmp_path / "corrected.toml", tmp_path / "calibrations"
    record.mkdir()
    assert main(["calibrate", "zero", "--rig", str(rig), "--out", str(out), "--record", str(record), "--simulate",
                 "--simulate-zero-error", "detector_zenith=0.3", "--simulate-zero-error", "light_zenith=-0.2"]) == 0
    printed = capsys.readouterr().out
    (saved,) = record.glob("zero-*.toml")
    assert printed.startswith(f"zero calibration {saved.stem}: wrote {saved}; corrected rig {out}")
    assert "light_azimuth     kept +0.0000 deg (defines azimuth 0)" in printed and "warning" not in printed
    before, after = load_rig(rig), load_rig(out)
    found = {j: after.axes[j].zero_offset_deg - before.axes[j].zero_offset_deg for j in before.axes}
    # the rig file's offsets were wrong by the errors: the corrected ones take them back
    assert found["detector_zenith"] == pytest.approx(-0.3, abs=0.02) and found["light_zenith"] == pytest.approx(0.2, abs=0.02)
    assert found["light_azimuth"] == 0.0 and found["detector_azimuth"] == pytest.approx(0.0, abs=0.02)
    assert rig.read_text() == DEMO_RIG.read_text()  # the rig given is only read


def test_rehearsed_errors_are_refused_on_a_real_bench(tmp_path, capsys):
    with EmulatedBench(parse_rig(tomllib.loads(RIG + GEOMETRY), "rig.toml")) as bench:
        rig = tmp_path / "emulated.toml"
        rig.write_text(dump_rig(bench.rig))
        code = main(["calibrate", "zero", "--rig", str(rig), "--out", str(tmp_path / "corrected.toml"),
                     "--simulate-zero-error", "detector_zenith=0.3"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "--simulate-zero-error needs a simulated bench (--simulate, or a rig whose bus is simulated)" in err
    assert not (tmp_path / "corrected.toml").exists()


def test_the_kinds_are_listed_and_one_is_required(capsys):
    assert main(["calibrate"]) == 2
    assert "the following arguments are required: KIND" in capsys.readouterr().err
    assert main(["calibrate", "--help"]) == 0
    listed = capsys.readouterr().out
    for kind in ("radiometric", "camera", "pose", "zero"):
        assert f"    {kind}" in listed, kind
