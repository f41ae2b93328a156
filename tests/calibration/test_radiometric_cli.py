"""``gonio calibrate radiometric dark|linearity|flat|white|drift`` offline (files, journals)
and live on simulated rigs, through ``gonio``'s own main (errors: one line, exit code 2)."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rawpy")

from acquisition.reduction.radiometric import capture_dark, read_dark
from acquisition.run.bench import open_bench
from acquisition.run.staged import run_campaign
from calibration.dark import CameraDark, MeterDark, load_dark
from calibration.drift import load_drift
from calibration.flatfield import load_flat, load_white
from calibration.linearity import load_linearity
from drivers.rig import parse_rig

from ..acquisition.test_manual import SIM_RIG
from .radiometric_frames import SENSOR, dark_files, hot_map, uniform_target_camera, write_frames
from .test_radiometric_references import campaign, rig_with


def only_toml(folder):
    files = list(folder.glob("*.toml"))
    assert len(files) == 1, files
    return files[0]


def camera_rig_file(tmp_path):
    text = SIM_RIG.read_text().replace('[detector]\ndriver = "simulated"',
                                       '[detector]\ndriver = "simulated-camera"\nwidth = 96\nheight = 64')
    path = tmp_path / "camera_rig.toml"
    path.write_text(text)
    return path


# -- dark -----------------------------------------------------------------------------------------
def test_dark_from_files_writes_the_calibration_and_its_maps(gonio, tmp_path, capsys):
    paths = dark_files(tmp_path / "frames", hot=hot_map(3), frames=2)
    assert gonio(["calibrate", "radiometric", "dark", *map(str, paths), "--out", str(tmp_path / "cal")]) == 0
    out = capsys.readouterr().out
    assert "hot pixels: 3 above" in out and "read noise" in out
    toml = only_toml(tmp_path / "cal")
    assert sorted(p.name for p in (tmp_path / "cal").glob("*.npy")) == sorted(
        f"{toml.stem}.{m}.npy" for m in ("hot", "offset_dn", "rate_dn_per_s"))
    dark = load_dark(toml)
    assert isinstance(dark, CameraDark) and dark.median_rate_dn_per_s * 1.5 == pytest.approx(60.0, rel=0.03)


def test_meter_dark_from_a_csv(gonio, tmp_path, capsys):
    t = np.arange(50) * 60.0
    rows = [f"{2e-13 + 1e-14 * (k % 3):.4e},{v:g},{25 + 0.5 * (k % 7):.2f}" for k, v in enumerate(t)]
    (tmp_path / "dark.csv").write_text("# Keithley 6485, light off\nreading,t_s,temperature_c\n" + "\n".join(rows) + "\n")
    assert gonio(["calibrate", "radiometric", "dark", str(tmp_path / "dark.csv"), "--out", str(tmp_path / "d.toml")]) == 0
    dark = load_dark(tmp_path / "d.toml")
    assert isinstance(dark, MeterDark) and dark.readings == 50 and dark.dark == pytest.approx(2.1e-13, rel=0.01)
    assert "drift" in capsys.readouterr().out
    (tmp_path / "bad.csv").write_text("reading,current\n1e-13,2\n")
    assert gonio(["calibrate", "radiometric", "dark", str(tmp_path / "bad.csv")]) == 2
    assert "unknown 'current'" in capsys.readouterr().err


def test_cli_errors_are_one_line_with_exit_code_2(gonio, tmp_path, capsys):
    paths = dark_files(tmp_path / "frames", frames=1)
    lit = write_frames(tmp_path / "lit", SENSOR, lambda t: np.full((120, 160), 12000.0), [1.0], 1, "lit")[0]
    cases = [
        (["dark"], "give exactly one source"),
        (["dark", str(paths[0]), "--rig", str(SIM_RIG)], "got FILE, --rig"),
        (["dark", *map(str, paths), str(lit)], f"{lit.name} (1 s): median signal"),
        (["dark", str(tmp_path / "missing.dng")], "no such file"),
        (["linearity", *map(str, paths[:3])], "distinct exposure"),
        (["white", "--reflectance", "1.3"], "expected a number in (0, 1]"),
        (["linearity", "--rig", str(SIM_RIG), "--simulate", "--exposures", "0.01,0.1,1,2"], "needs known stimuli"),
    ]
    for argv, message in cases:
        assert gonio(["calibrate", "radiometric", *argv, "--out", str(tmp_path / "cal")]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err, (argv, err)
    assert not (tmp_path / "cal").exists()  # nothing written by a failed calibration


def test_live_camera_dark_on_a_simulated_rig(gonio, tmp_path, capsys):
    rig = camera_rig_file(tmp_path)
    assert gonio(["calibrate", "radiometric", "dark", "--rig", str(rig), "--simulate", "--exposures", "0.01,0.5,1",
                  "--frames", "3", "--out", str(tmp_path / "cal")]) == 0
    dark = load_dark(only_toml(tmp_path / "cal"))
    # the simulated sensor: 3 e- read noise at 1.5 e-/DN, no dark current
    assert dark.read_noise_dn == pytest.approx(2.0, rel=0.05)
    assert abs(dark.median_rate_dn_per_s) < 0.3 and dark.exposures_s == (0.01, 0.5, 1.0)


def test_live_dark_switches_the_light_off_and_back_on(tmp_path):
    rig = parse_rig(tomllib.loads(camera_rig_file(tmp_path).read_text()), "rig.toml")
    with open_bench(rig, simulate=True, axes=False) as bench:
        bench.light.on()
        planes = capture_dark(bench, [0.2], 2)
        assert bench.light.is_on()
        assert max(abs(float(np.median(p.dn))) for p in planes) < 1.0  # dark: the light was off
        assert not any(Path(p.name).exists() for p in planes)  # a simulated camera's scratch files are removed


def test_live_meter_dark_on_a_simulated_photocell(gonio, tmp_path, capsys):
    assert gonio(["calibrate", "radiometric", "dark", "--rig", str(SIM_RIG), "--simulate", "--readings", "300",
                  "--integration", "0.02,0.2", "--out", str(tmp_path / "cal")]) == 0
    dark = load_dark(only_toml(tmp_path / "cal"))
    assert isinstance(dark, MeterDark) and dark.unit == "A"
    # simulator.photocell.PhotocellModel: 0.2 pA dark current, 20 fA read noise (+ 1.3 fA shot noise at 20 ms)
    assert dark.dark == pytest.approx(2e-13, rel=0.02)
    short = next(s for s in dark.settings if s["integration_s"] == 0.02)
    assert short["noise"] == pytest.approx(np.hypot(2e-14, np.sqrt(1.602e-19 * 2e-13 / 0.02)), rel=0.15)
    assert "meter dark" in capsys.readouterr().out


def test_read_dark_refuses_integration_times_a_meter_cannot_set():
    class Meter:  # a meter without set_integration_s (integration fixed by its front panel)
        name = "fixed"

    class Light:
        def is_on(self, timeout_s=1.0):
            return True

    bench = type("Bench", (), {"detector": Meter(), "light": Light()})()
    with pytest.raises(ValueError, match="detector fixed: integration times cannot be set"):
        read_dark(bench, 3, [0.1])


# -- linearity, flat, white -----------------------------------------------------------------------
def test_meter_linearity_from_a_csv(gonio, tmp_path, capsys):
    x = np.linspace(0.1, 1.6, 16)
    rows = [f"{v:g},{1.5e-7 * v:.6e}" if 1.5e-7 * v <= 2e-7 else f"{v:g},9.9E37" for v in x]
    (tmp_path / "nd.csv").write_text("stimulus,reading\n" + "\n".join(rows) + "\n")
    assert gonio(["calibrate", "radiometric", "linearity", "--csv", str(tmp_path / "nd.csv"),
                  "--out", str(tmp_path / "c")]) == 0
    lin = load_linearity(only_toml(tmp_path / "c"))
    assert lin.detector == "meter" and lin.fits[0].saturation_x == pytest.approx(1.4)
    assert "meter: linear within 1 %" in capsys.readouterr().out


def test_live_camera_linearity_on_a_simulated_rig(gonio, tmp_path, capsys):
    rig = camera_rig_file(tmp_path)
    exposures = ",".join(f"{v:.6g}" for v in np.geomspace(1e-4, 0.1, 14))
    assert gonio(["calibrate", "radiometric", "linearity", "--rig", str(rig), "--simulate", "--exposures", exposures,
                  "--out", str(tmp_path / "cal")]) == 0
    lin = load_linearity(only_toml(tmp_path / "cal"))
    assert lin.e_per_dn == pytest.approx(1.5, rel=0.03)
    # the lit white is not uniform across the ROI: its mean bends below the white level (15871 DN)
    assert 0.6 * 15871 < lin.linear_max <= 15871 * 1.01
    assert "conversion gain" in capsys.readouterr().out


def test_flat_from_files_with_a_dark(gonio, tmp_path, capsys):
    dark_paths = dark_files(tmp_path / "darks", frames=2)
    assert gonio(["calibrate", "radiometric", "dark", *map(str, dark_paths), "--out", str(tmp_path / "dark.toml")]) == 0
    cam = uniform_target_camera(tmp_path / "flats")
    flats = [str(cam.capture(0.01, 10.0).path) for _ in range(4)]
    assert gonio(["calibrate", "radiometric", "flat", *flats, "--dark", str(tmp_path / "dark.toml"),
                  "--out", str(tmp_path / "flat.toml")]) == 0
    flat = load_flat(tmp_path / "flat.toml")
    assert flat.dark_id == load_dark(tmp_path / "dark.toml").id
    assert 40 < flat.corner_falloff_percent < 46  # cos^4 and the -0.15 rho^2 term: 43 %
    assert "vignetting: corners" in capsys.readouterr().out


def test_white_from_a_constant_and_from_a_table(gonio, tmp_path):
    assert gonio(["calibrate", "radiometric", "white", "--reflectance", "0.99", "--name", "SRS-99 #1",
                  "--out", str(tmp_path / "w1.toml")]) == 0
    assert load_white(tmp_path / "w1.toml")(45.0, 0.0) == 0.99
    (tmp_path / "brf.csv").write_text("theta_i_deg,theta_o_deg,brf\n0,0,0.98\n0,60,1.00\n60,60,1.02\n")
    assert gonio(["calibrate", "radiometric", "white", "--table", str(tmp_path / "brf.csv"),
                  "--out", str(tmp_path / "w2.toml")]) == 0
    w = load_white(tmp_path / "w2.toml")
    assert w(60.0, 0.0) == pytest.approx(1.00) and w(30.0, 30.0) == pytest.approx(1.0)


# -- drift, and dark from a journal ---------------------------------------------------------------
def test_drift_and_dark_from_a_campaign_journal_go_beside_the_campaign(gonio, tmp_path, capsys):
    rig = rig_with('model = "Lambert"\nalbedo = 0.5\nseed = 2\n', 'driver = "simulated"\ndrift_per_hour = 0.2')
    run_campaign(campaign(), rig, tmp_path / "campaigns" / "c1", simulate=True)
    folder = tmp_path / "campaigns" / "c1"
    assert gonio(["calibrate", "radiometric", "drift", str(folder)]) == 0
    out = capsys.readouterr().out
    drift = load_drift(only_toml(tmp_path / "campaigns" / "calibrations"))
    assert drift.drift_percent_per_h == pytest.approx(20.0, rel=0.05) and "lamp drift (linear)" in out
    assert gonio(["calibrate", "radiometric", "dark", "--journal", str(folder), "--out", str(tmp_path / "d.toml")]) == 0
    dark = load_dark(tmp_path / "d.toml")
    assert isinstance(dark, MeterDark) and dark.dark == pytest.approx(2e-13, rel=0.05) and dark.drift_per_h is not None
