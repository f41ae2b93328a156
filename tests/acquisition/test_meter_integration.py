"""A campaign's exposure is the real meters' integration time: set before anything
moves, read back through the wire of the emulated meters, journalled with every row."""

import tomllib

import pytest

from acquisition.campaign import parse_campaign
from acquisition.planner import check_capture
from acquisition.run.journal import Journal
from acquisition.run.staged import run_campaign
from drivers.rig import parse_rig
from simulator.clock import VirtualClock
from simulator.emulators.bench import EmulatedBench

from ..drivers.rig_examples import GEOMETRY, RIG
from ..numerics import EPS64

CAMPAIGN = """
[campaign]
name = "integration"
[grid]
resolution = 2
max_zenith_deg = 70.0
[symmetry]
isotropic = true
reciprocal = true
[capture]
exposures_s = [EXPOSURE]
[reference]
dark_every = 3
"""
LAMBERT = GEOMETRY.replace('model = "Lambert"\nalbedo = [0.2, 0.5, 0.8]', 'model = "Lambert"\nalbedo = 0.8')
KEITHLEY = 'driver = "keithley6485"\nport = "/dev/ttyUSB1"\nbaudrate = 9600\nnplc = 1.0\n'
NEWPORT = 'driver = "newport1830c"\nport = "/dev/ttyUSB1"\nbaudrate = 9600\n'


def rig_with(detector: str):
    assert KEITHLEY in RIG
    return parse_rig(tomllib.loads(RIG.replace(KEITHLEY, detector) + LAMBERT), "rig.toml")


def campaign_with(exposure_s: float):
    text = CAMPAIGN.replace("EXPOSURE", repr(exposure_s))
    return parse_campaign(tomllib.loads(text), "c.toml", text)


def journalled_integration_s(folder) -> list:
    with Journal.open(folder) as j:
        rows = list(j.rows())
    assert {r.kind for r in rows} == {"sample", "dark"}
    return sorted({r.device_state["integration_s"] for r in rows})


@pytest.mark.parametrize("hz, exposure_s, nplc", [(50, 0.1, 5.0), (60, 0.1, 6.0), (50, 0.02, 1.0), (60, 0.5, 30.0)])
def test_keithley_campaign_integrates_over_the_exposure(tmp_path, hz, exposure_s, nplc):
    rig = rig_with(KEITHLEY + f"line_frequency_hz = {hz}\n")
    clock = VirtualClock()
    with EmulatedBench(rig, clock=clock) as bench:
        assert bench.detector.line_frequency_hz == hz
        result = run_campaign(campaign_with(exposure_s), bench.rig, tmp_path / "run", clock=clock)
        assert result.samples_done == result.samples_planned > 0
        assert bench.detector.nplc == pytest.approx(nplc)  # what the instrument was set to, on its side of the wire
        assert "NPLC?" in bench.detector.commands  # and read back
    assert journalled_integration_s(tmp_path / "run") == [pytest.approx(exposure_s)]


@pytest.mark.parametrize("exposure_s, code, window_s", [(0.1, 3, 0.04), (0.2, 2, 0.16), (0.64, 1, 0.64)])
def test_newport_campaign_averages_over_the_exposure(tmp_path, exposure_s, code, window_s):
    clock = VirtualClock()
    with EmulatedBench(rig_with(NEWPORT), clock=clock) as bench:
        result = run_campaign(campaign_with(exposure_s), bench.rig, tmp_path / "run", clock=clock)
        assert result.samples_done == result.samples_planned > 0
        assert bench.detector.filter == code and "F?" in bench.detector.commands
    assert journalled_integration_s(tmp_path / "run") == [pytest.approx(window_s)]


@pytest.mark.parametrize("detector, exposure_s, allowed", [
    (KEITHLEY, 2.0, r"keithley6485 detector's integration time; it takes 0\.0002 \.\.\. 1 s on this rig"),
    (KEITHLEY + "line_frequency_hz = 60\n", 0.0001, r"keithley6485 detector's integration time; it takes 0\.000166667 \.\.\. 1 s"),
    (NEWPORT, 0.02, r"newport1830c detector's integration time; it takes 0\.04 \.\.\. 0\.64 s"),
], ids=["keithley-50Hz-too-long", "keithley-60Hz-too-short", "newport-too-short"])
def test_an_exposure_the_meter_cannot_integrate_is_refused_before_anything_moves(tmp_path, detector, exposure_s, allowed):
    clock = VirtualClock()
    with EmulatedBench(rig_with(detector), clock=clock) as bench:
        before = bench.joints_deg()
        with pytest.raises(ValueError, match=rf"^c\.toml: capture\.exposures_s: {exposure_s:g} s cannot be the {allowed}"):
            run_campaign(campaign_with(exposure_s), bench.rig, tmp_path / "run", clock=clock)
        assert bench.joints_deg() == before  # nothing moved
        assert bench.light.state == "CLOSED"  # the shutter never opened
    assert not (tmp_path / "run").exists()  # refused by the planner, before the folder is written


def test_line_frequency_is_a_validated_rig_option():
    from drivers.config import ConfigError

    assert rig_with(KEITHLEY).detector.options["line_frequency_hz"] == 50  # the default
    with pytest.raises(ConfigError, match=r"detector\.line_frequency_hz: expected 50 or 60 \(Hz, the mains\); got 55"):
        rig_with(KEITHLEY + "line_frequency_hz = 55\n")


def test_gonio_run_refuses_the_exposure_with_exit_2(tmp_path, capsys):
    from acquisition.cli import main
    from drivers.rig import dump_rig

    campaign_file = tmp_path / "c.toml"
    campaign_file.write_text(CAMPAIGN.replace("EXPOSURE", "2.0"))
    with EmulatedBench(rig_with(KEITHLEY)) as bench:
        (tmp_path / "bench.toml").write_text(dump_rig(bench.rig))
        assert main(["run", str(campaign_file), "--rig", str(tmp_path / "bench.toml"), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "capture.exposures_s: 2 s cannot be the keithley6485 detector's integration time" in err
    assert "0.0002 ... 1 s" in err and err.count("\n") == 1


@pytest.mark.parametrize("driver,exposure,limits", [("keithley6485", "2.0", "0.0002 ... 1 s"),
                                                    ("newport1830c", "0.01", "0.04 ... 0.64 s")])
def test_gonio_plan_refuses_an_exposure_the_meter_cannot_take(tmp_path, capsys, driver, exposure, limits):
    from acquisition.cli import main

    from ..drivers.rig_examples import GEOMETRY, RIG

    rig = tmp_path / "rig.toml"
    rig.write_text((RIG + GEOMETRY).replace('driver = "keithley6485"', f'driver = "{driver}"').replace(
        "nplc = 1.0\n", "" if driver == "newport1830c" else "nplc = 1.0\n"))
    campaign = tmp_path / "c.toml"
    campaign.write_text(f'[campaign]\nname = "x"\n[grid]\nresolution = 2\n[capture]\nexposures_s = [{exposure}]\n')
    assert main(["plan", str(campaign), "--rig", str(rig)]) == 2
    err = capsys.readouterr().err
    assert "capture.exposures_s" in err and limits in err and err.count("\n") == 1


@pytest.mark.parametrize("detector, exposure_s, window_s", [
    (KEITHLEY, 0.1, 0.1),  # NPLC = exposure × mains frequency: the exposure itself
    (NEWPORT, 0.5, 0.16),  # the medium filter: 4 samples fit in 0.5 s, 16 do not
    (NEWPORT, 0.1, 0.04),
    (NEWPORT, 0.64, 0.64),
    (NEWPORT + "sample_period_s = 0.1\n", 1.0, 0.4),
], ids=["keithley", "newport-0.5s", "newport-0.1s", "newport-0.64s", "newport-period-0.1s"])
def test_the_plan_estimates_a_capture_by_the_window_the_meter_integrates_over(detector, exposure_s, window_s):
    from acquisition.planner import capture_time_s, make_plan
    from drivers.detector_timing import detector_timing

    rig, campaign = rig_with(detector), campaign_with(exposure_s)
    timing = detector_timing(rig.detector)
    assert timing.integration_s(exposure_s) == window_s  # samples × period, × a power of two: exact
    per = capture_time_s(campaign, rig)
    assert per == window_s + {"keithley6485": 0.01, "newport1830c": 0.1}[rig.detector.driver]
    plan = make_plan(campaign, rig)
    assert len(plan) > 0
    assert plan.estimate["capture_s"] == pytest.approx(len(plan) * per, rel=EPS64)  # one product


def test_the_rig_sample_period_sets_the_limits_the_plan_checks():
    rig = rig_with(NEWPORT + "sample_period_s = 0.1\n")
    with pytest.raises(ValueError, match=r"0\.05 s cannot be the newport1830c detector's integration time; "
                                         r"it takes 0\.1 \.\.\. 1\.6 s on this rig"):
        check_capture(campaign_with(0.05), rig)
    check_capture(campaign_with(1.6), rig)  # longer than the default period's 0.64 s, and fine


@pytest.mark.parametrize("period_s", [0.04, 0.1, 0.025])
def test_the_planner_and_the_driver_agree_on_the_window(period_s):
    """The bench opens the meter on the rig's sample period; what it sets is what the plan estimated."""
    from acquisition.run.bench import open_bench
    from drivers.detector_timing import detector_timing

    rig = rig_with(NEWPORT + f"sample_period_s = {period_s!r}\n")
    lo, hi = period_s, 16 * period_s
    exposures = [lo, hi, 4 * period_s] + [lo + (hi - lo) * k / 23 for k in range(1, 23)]
    clock = VirtualClock()
    with EmulatedBench(rig, clock=clock, physics=False) as emulated, \
            open_bench(emulated.rig, clock=clock, axes=False) as bench:
        assert bench.detector.sample_period_s == emulated.detector.sample_period_s == period_s
        for exposure_s in exposures:
            assert bench.detector.set_integration_s(exposure_s) == detector_timing(rig.detector).integration_s(exposure_s), exposure_s


def test_a_newport_campaign_on_a_longer_sample_period_journals_its_window(tmp_path):
    clock = VirtualClock()
    rig = rig_with(NEWPORT + "sample_period_s = 0.1\n")
    with EmulatedBench(rig, clock=clock) as bench:
        assert bench.detector.sample_period_s == 0.1  # the emulator averages samples 0.1 s apart
        result = run_campaign(campaign_with(1.0), bench.rig, tmp_path / "run", clock=clock)
        assert result.samples_done == result.samples_planned > 0
        assert bench.detector.filter == 2  # medium: 4 × 0.1 s fit in 1 s, 16 do not
    assert journalled_integration_s(tmp_path / "run") == [0.4]
