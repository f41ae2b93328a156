"""White mode "calibration": the white standard measured once on the rig beforehand (the
absolute scale), the lamp followed during the run by re-measuring the white configuration on
the sample itself. Through the real drivers on the wire-level emulated bench (Dynamixel bus,
Keithley 6485, serial shutter) with a drifting lamp, then processing, against the analytic
truth of the photocell."""

import numpy as np
import pytest

from acquisition.reduction.reduce import load_samples
from acquisition.run.journal import Journal
from acquisition.run.staged import run_campaign
from acquisition.run.white import measure_white_level
from calibration.flatfield import WhiteReference, load_white, save_white
from simulator.clock import VirtualClock
from simulator.devices import LampModel
from simulator.emulators.bench import EmulatedBench

from .test_white_reference import GLOSSY, LAMBERT, campaign, rig, truth

MODE = 'white_mode = "calibration"\n'
#: The lamp loses this fraction per hour of (virtual) time: the test campaign lasts half a
#: minute, so its drift is compressed with it, to several per cent over the run.
DRIFT_PER_HOUR = -10.0


def calibrate_then_run(r, c, tmp_path, *, readings=10, drift=DRIFT_PER_HOUR):
    """Mount the standard, measure its level, mount the sample, run: like a lab would."""
    clock = VirtualClock()
    with EmulatedBench(r, clock=clock) as bench:
        world = bench._photocell.world  # what the emulated photocell looks at
        world.lamp = LampModel(drift_per_hour=drift)
        sample = world.sample
        world.sample = world.reference_sample(0.99)
        from acquisition.run.bench import open_bench

        with open_bench(bench.rig, clock=clock) as real:
            level = measure_white_level(real, c, WhiteReference("Spectralon", 0.99), readings)
        cal = save_white(WhiteReference("Spectralon", 0.99, level=level), tmp_path / "white.toml")
        world.sample = sample
        result = run_campaign(c, bench.rig, tmp_path / "run", clock=clock, calibrations=[cal.path])
    return result, cal


@pytest.mark.parametrize("sample", [LAMBERT, GLOSSY], ids=["lambert-0.3", "cook-torrance"])
def test_calibration_white_gives_absolute_brdf_through_the_real_drivers(sample, tmp_path):
    r = rig(sample, changer=False)
    c = campaign(MODE)
    result, cal = calibrate_then_run(r, c, tmp_path)
    assert result.samples_done == result.samples_planned > 5
    with Journal.open(tmp_path / "run") as j:
        rows = list(j.rows())
    drifts = [w for w in rows if w.kind == "drift"]
    assert len(drifts) >= 2 and not any(w.kind == "white" for w in rows)
    assert all(cal.id in w.calibration_ids for w in rows)
    assert (tmp_path / "run" / "calibrations" / f"{cal.id}.toml").is_file()  # a copy, found by id
    span_h = (rows[-1].t_end_s - rows[0].t_start_s) / 3600
    assert abs(DRIFT_PER_HOUR) * span_h > 0.03  # the lamp drifts past the tolerance: following it matters

    s = load_samples(tmp_path / "run", white=load_white(cal.path))
    assert np.all(s.brdf.valid)
    ratio = s.brdf.f_r / truth(r, s)
    assert np.max(np.abs(ratio - 1)) < 0.03, ratio
    if sample == LAMBERT:
        assert abs(np.mean(s.brdf.f_r) * np.pi - 0.3) < 0.03 * 0.3


def test_without_following_the_lamp_the_same_run_is_off(tmp_path):
    """The drift readings are what makes it right: the level alone, held constant, is off
    by the lamp's drift (so the test above can fail)."""
    from processing.photocell import NO_DARK, ReferenceSeries, photocell_brdf

    r = rig(LAMBERT, changer=False)
    _, cal = calibrate_then_run(r, campaign(MODE), tmp_path)
    white = load_white(cal.path)
    s = load_samples(tmp_path / "run", white=white)
    with Journal.open(tmp_path / "run") as j:
        samples = list(j.rows("sample"))
        darks = list(j.rows("dark"))
    dark = ReferenceSeries.from_repeats([d.t_start_s for d in darks], [np.ravel(d.readings) for d in darks])
    lv = white.level
    held = ReferenceSeries(np.zeros(1), np.array([lv.net]), np.array([lv.net_sem]))
    f = photocell_brdf([np.ravel(x.readings) for x in samples], s.t_s, s.theta_i, whites=held, darks=dark,
                       white_darks=NO_DARK, white_brf=white, white_theta_i_deg=lv.theta_i_deg,
                       white_theta_o_deg=lv.theta_o_deg).f_r
    assert np.max(np.abs(f / truth(r, s) - 1)) > 0.03


def test_gonio_process_finds_the_white_calibration_by_id(tmp_path):
    from acquisition.products.process import ProcessSettings, process_folder

    r = rig(LAMBERT, changer=False)
    _, cal = calibrate_then_run(r, campaign(MODE), tmp_path)
    cal.path.unlink()  # only the run's own copy is left
    summary = process_folder(tmp_path / "run", ProcessSettings(resolution=3, terms=1))
    assert summary["samples"] > 5
    fits = summary["fits"]
    assert fits, fits


def test_calibration_mode_without_a_measured_white_refuses_to_start(tmp_path):
    r = rig(LAMBERT, changer=False)
    c = campaign(MODE)
    plain = save_white(WhiteReference("Spectralon", 0.99), tmp_path / "plain.toml")
    with EmulatedBench(r, clock=VirtualClock()) as bench:
        for given in ([], [plain.path]):
            with pytest.raises(ValueError, match=r"gonio calibrate radiometric white --rig .* --campaign") as exc:
                run_campaign(c, bench.rig, tmp_path / "run", calibrations=given)
            assert "\n" not in str(exc.value)
    assert not (tmp_path / "run").exists()


def test_a_level_measured_with_another_detector_is_refused(tmp_path):
    from dataclasses import replace

    r = rig(LAMBERT, changer=False)
    c = campaign(MODE)
    _, cal = calibrate_then_run(r, c, tmp_path)
    white = load_white(cal.path)
    other = save_white(replace(white, level=replace(white.level, detector="newport1830c wavelength_nm=633")),
                       tmp_path / "other.toml")
    with EmulatedBench(r, clock=VirtualClock()) as bench:
        with pytest.raises(ValueError, match="measured with newport1830c"):
            run_campaign(c, bench.rig, tmp_path / "run2", calibrations=[other.path])
    assert not (tmp_path / "run2").exists()


def test_processing_a_calibration_run_without_its_white_says_what_to_give(tmp_path):
    r = rig(LAMBERT, changer=False)
    calibrate_then_run(r, campaign(MODE), tmp_path)
    with pytest.raises(ValueError, match=r"follows the lamp on the sample.*--white WHITE.toml"):
        load_samples(tmp_path / "run")


def test_the_command_line_sequence_on_the_emulated_bench(tmp_path, capsys):
    """What a lab types: a dry run with a simulated white calibration, then the standard
    measured, the real run with that calibration, processing (real time, the real drivers on
    the emulators' ptys, as `gonio emulate` serves them)."""
    import json

    from acquisition.cli import main
    from drivers.rig import dump_rig

    from .test_white_reference import CAMPAIGN

    text = CAMPAIGN.replace("resolution = 3", "resolution = 2") + MODE
    campaign_file = tmp_path / "paint.toml"
    campaign_file.write_text(text)
    out = tmp_path / "runs" / "paint"
    with EmulatedBench(rig(LAMBERT, changer=False)) as bench:
        bench_file = tmp_path / "bench.toml"
        bench_file.write_text(dump_rig(bench.rig))
        run = ["run", str(campaign_file), "--rig", str(bench_file), "--out", str(out)]
        assert main(run) == 2  # no white calibration: refused, naming the command to measure one
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "gonio calibrate radiometric white --rig" in err and not out.exists()

        white = ["calibrate", "radiometric", "white", "--reflectance", "0.99", "--rig", str(bench_file),
                 "--campaign", str(campaign_file)]
        assert main(white + ["--simulate", "--out", str(tmp_path / "dry-white.toml")]) == 0
        assert main(run + ["--simulate", "--calibration", str(tmp_path / "dry-white.toml")]) == 0  # the dry run
        world = bench._photocell.world
        sample, world.sample = world.sample, world.reference_sample(0.99)  # the standard mounted
        assert main(white + ["--out", str(tmp_path / "white.toml")]) == 0
        assert "gonio run --calibration" in capsys.readouterr().out
        world.sample = sample  # the sample mounted
        assert main(run + ["--simulate", "--calibration", str(tmp_path / "white.toml")]) == 2  # the dry run's scale
        assert "measured against white calibration white-" in capsys.readouterr().err
        other = ["run", str(campaign_file), "--rig", str(bench_file), "--out", str(tmp_path / "other"), "--simulate",
                 "--calibration", str(tmp_path / "white.toml")]
        assert main(other) == 2  # a real detector's level is no simulated run's scale
        assert "measured with keithley6485" in capsys.readouterr().err and not (tmp_path / "other").exists()
        assert main(run + ["--calibration", str(tmp_path / "white.toml")]) == 0  # the real run
    assert main(["process", str(out), "--terms", "1"]) == 0
    assert main(["process", str(out / "dry-run"), "--terms", "1"]) == 0
    for folder in (out, out / "dry-run"):  # each processed with the white calibration of its own run
        assert json.loads((folder / "products" / "manifest.json").read_text())["summary"]["samples"] > 0
        (copy,) = (folder / "calibrations").glob("white-*.toml")
        s = load_samples(folder, white=load_white(copy))
        assert np.max(np.abs(s.brdf.f_r * np.pi / 0.3 - 1)) < 0.03, (folder, s.brdf.f_r * np.pi)


def test_a_calibration_run_resumes_on_the_scale_it_started_with(tmp_path):
    """Interrupted, then resumed without --calibration (the run's copy is used): every sample
    once, every row under the one white calibration; another one on resume is refused."""
    from dataclasses import replace

    from acquisition.run.runner import RunInterrupted

    r = rig(LAMBERT, changer=False)
    c = campaign(MODE)
    clock = VirtualClock()
    with EmulatedBench(r, clock=clock) as bench:
        world = bench._photocell.world
        world.lamp = LampModel(drift_per_hour=DRIFT_PER_HOUR)
        sample, world.sample = world.sample, world.reference_sample(0.99)
        from acquisition.run.bench import open_bench

        with open_bench(bench.rig, clock=clock) as real:
            level = measure_white_level(real, c, WhiteReference("Spectralon", 0.99))
        cal = save_white(WhiteReference("Spectralon", 0.99, level=level), tmp_path / "white.toml")
        world.sample = sample

        def stop_at_4(done, total, eta_s):
            if done == 4:
                raise KeyboardInterrupt

        with pytest.raises(RunInterrupted):
            run_campaign(c, bench.rig, tmp_path / "run", clock=clock, calibrations=[cal.path], progress=stop_at_4)
        other = save_white(replace(load_white(cal.path), level=replace(level, reading=2 * level.reading)),
                           tmp_path / "other.toml")
        with pytest.raises(ValueError, match=f"measured against white calibration {cal.id}"):
            run_campaign(c, bench.rig, tmp_path / "run", clock=clock, calibrations=[other.path])
        result = run_campaign(c, bench.rig, tmp_path / "run", clock=clock)  # the copy carries on
    assert result.samples_done == result.samples_planned
    with Journal.open(tmp_path / "run") as j:
        rows = list(j.rows())
        runs = j.runs()
    assert [x["status"] for x in runs] == ["interrupted", "complete"]
    assert sorted(x.ordinal for x in rows if x.kind == "sample") == list(range(result.samples_planned))
    assert all(cal.id in x.calibration_ids for x in rows)
    s = load_samples(tmp_path / "run", white=load_white(tmp_path / "run" / "calibrations" / f"{cal.id}.toml"))
    assert np.max(np.abs(s.brdf.f_r / truth(r, s) - 1)) < 0.03


def test_a_drift_model_of_the_drift_readings_replaces_their_interpolation(tmp_path, capsys):
    from acquisition.cli import main
    from calibration.drift import load_drift

    r = rig(LAMBERT, changer=False)
    _, cal = calibrate_then_run(r, campaign(MODE), tmp_path)
    assert main(["calibrate", "radiometric", "drift", str(tmp_path / "run"), "--out", str(tmp_path / "drift.toml")]) == 0
    assert "drift" in capsys.readouterr().out
    model = load_drift(tmp_path / "drift.toml")
    assert model.drift_percent_per_h < 0  # the lamp dims, as the emulated one does
    s = load_samples(tmp_path / "run", white=load_white(cal.path), drift=model)
    assert np.max(np.abs(s.brdf.f_r / truth(r, s) - 1)) < 0.03


def test_a_camera_campaign_in_calibration_mode(tmp_path):
    """The level of a camera is an ROI rate of its exposure bracket; the drift rows are
    captures of the sample, reduced the same way (a simulated camera, a dry run)."""
    import tomllib

    from acquisition.campaign import parse_campaign
    from acquisition.run.bench import open_bench
    from drivers.rig import parse_rig

    from .test_camera_campaign import CAMPAIGN as CAMERA_CAMPAIGN
    from .test_manual import SIM_RIG

    text = SIM_RIG.read_text().replace('[detector]\ndriver = "simulated"',
                                       '[detector]\ndriver = "simulated-camera"\nwidth = 64\nheight = 48')
    r = parse_rig(tomllib.loads(text + '\n[sample]\nmodel = "Lambert"\nalbedo = 0.4\nseed = 3\n'), "rig.toml")
    ctext = CAMERA_CAMPAIGN + "white_config_deg = [0.0, 30.0, 180.0, 20.0]\n" + MODE
    c = parse_campaign(tomllib.loads(ctext), "c.toml", ctext)
    white = WhiteReference("Spectralon", 0.99)
    with open_bench(r, simulate=True) as bench:
        level = measure_white_level(bench, c, white, readings=2)
    assert level.unit == "normalized/s" and level.exposures_s == c.exposures_s
    cal = save_white(WhiteReference("Spectralon", 0.99, level=level), tmp_path / "white.toml")
    run_campaign(c, r, tmp_path / "f", simulate=True, calibrations=[cal.path])
    with Journal.open(tmp_path / "f") as j:
        drifts = list(j.rows("drift"))
    assert len(drifts) == 2 and all(len(d.files) == 2 for d in drifts)
    s = load_samples(tmp_path / "f", white=load_white(cal.path))
    assert np.all(s.brdf.valid)
    assert np.allclose(s.brdf.f_r, 0.4 / np.pi, rtol=0.03)
    from acquisition.reduction.reduce_pixels import load_pixel_samples

    with pytest.raises(ValueError, match="followed the lamp on the sample"):
        load_pixel_samples(tmp_path / "f")


def test_measuring_the_level_for_a_campaign_of_another_mode_is_refused(tmp_path, capsys):
    from acquisition.cli import main

    from .test_manual import SIM_RIG

    c = tmp_path / "c.toml"
    for extra, says in (('white_mode = "changer"\n', "'changer'"), ("", "None")):
        from .test_white_reference import CAMPAIGN

        c.write_text(CAMPAIGN + extra)
        assert main(["calibrate", "radiometric", "white", "--reflectance", "0.99", "--rig", str(SIM_RIG), "--simulate",
                     "--campaign", str(c), "--out", str(tmp_path / "w.toml")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and says in err and 'white_mode = "calibration"' in err
    assert not (tmp_path / "w.toml").exists()
    assert main(["calibrate", "radiometric", "white", "--reflectance", "0.99", "--rig", str(SIM_RIG)]) == 2
    assert "--campaign" in capsys.readouterr().err
