"""White references on real benches: through the real drivers on the wire-level emulated
bench (a Dynamixel bus with a sample changer servo, a Keithley 6485, a serial shutter), then
processing, against the analytic truth of the photocell (the aperture integral)."""

import tomllib

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.reduction.reduce import load_samples
from acquisition.run.journal import Journal
from acquisition.run.staged import run_campaign
from drivers.config import ConfigError
from drivers.kinematics import directions
from drivers.rig import dump_rig, parse_rig
from simulator.bench import simulated_world
from simulator.clock import VirtualClock
from simulator.emulators.bench import EmulatedBench
from simulator.photocell import aperture_integral

from ..drivers.rig_examples import GEOMETRY, RIG

CHANGER = """
[axes.sample_changer]
bus = "main"
id = 5
model = "XL430-W250"
min_deg = 0.0
max_deg = 180.0
max_velocity_deg_s = 90.0
max_acceleration_deg_s2 = 180.0
tolerance_deg = 0.2

[changer]
sample_deg = 0.0
white_deg = 90.0
white_reflectance = 0.99
"""

CAMPAIGN = """
[campaign]
name = "white"
[grid]
resolution = 3
max_zenith_deg = 70.0
[symmetry]
isotropic = true
reciprocal = true
[capture]
exposures_s = [0.02]
repeats = 2
[reference]
dark_every = 5
white_every_s = 30
white_reflectance = 0.99
white_config_deg = [0.0, 10.0, 90.0, 30.0]
"""

LAMBERT = 'model = "Lambert"\nalbedo = 0.3\nseed = 3\n'
GLOSSY = 'model = "CookTorrance"\nkd = 0.3\nks = 0.5\nroughness = 0.3\nior = 1.5\nseed = 4\n'


def rig(sample: str, changer: bool = True):
    geometry = GEOMETRY.split("[sample]")[0] + "[sample]\n" + sample
    return parse_rig(tomllib.loads(RIG + (CHANGER if changer else "") + geometry), "rig.toml")


def campaign(extra: str = ""):
    text = CAMPAIGN + extra
    return parse_campaign(tomllib.loads(text), "c.toml", text)


def truth(r, s):
    model = simulated_world(r).sample.model
    g = r.geometry
    return aperture_integral(model, directions(s.phi_i, s.theta_i), directions(s.phi_o, s.theta_o),
                             g.detector_half_angle_rad) / g.detector_solid_angle_sr


def run_emulated(r, c, folder, **kwargs):
    clock = VirtualClock()
    with EmulatedBench(r, clock=clock) as bench:
        result = run_campaign(c, bench.rig, folder, clock=clock, **kwargs)
        parked = bench.joints_deg()
    return result, parked


@pytest.mark.parametrize("sample", [LAMBERT, GLOSSY], ids=["lambert-0.3", "cook-torrance"])
def test_changer_white_gives_absolute_brdf_through_the_real_drivers(sample, tmp_path):
    r = rig(sample)
    result, parked = run_emulated(r, campaign('white_mode = "changer"\n'), tmp_path / "run")
    assert result.samples_done == result.samples_planned > 5
    with Journal.open(tmp_path / "run") as j:
        whites = list(j.rows("white"))
    assert len(whites) >= 2
    for w in whites:  # the changer stood at its white position for every white
        assert abs(w.joints["sample_changer"] - 90.0) <= 0.2
    assert abs(parked["sample_changer"] - 0.0) <= 0.2  # parked with the sample in the beam
    s = load_samples(tmp_path / "run")
    assert np.all(s.brdf.valid)
    ratio = s.brdf.f_r / truth(r, s)
    assert np.max(np.abs(ratio - 1)) < 0.03, ratio
    if sample == LAMBERT:
        assert abs(np.mean(s.brdf.f_r) * np.pi - 0.3) < 0.03 * 0.3


def test_changer_run_resumes_after_a_fault_mid_white(tmp_path):
    """A meter that goes silent while the standard is in the beam: the run stops, the
    changer turns the sample back; after repair the run resumes and processes as if whole."""
    from acquisition.run.runner import RunFault

    r = rig(LAMBERT)
    c = campaign('white_mode = "changer"\n')
    clock = VirtualClock()
    with EmulatedBench(r, clock=clock) as bench:
        state = {"whites": 0, "white": False}
        original = bench.detector.reading_source

        def reading(now_s):
            white = bench.joints_deg()["sample_changer"] > 45.0
            if white and not state["white"]:
                state["whites"] += 1
                if state["whites"] == 2:  # the second white: the meter goes silent
                    bench.detector.drop_next_reply(1000)
            state["white"] = white
            return original(now_s)

        bench.detector.reading_source = reading
        with pytest.raises(RunFault):
            run_campaign(c, bench.rig, tmp_path / "run", clock=clock, retries=0)
        assert abs(bench.joints_deg()["sample_changer"] - 0.0) <= 0.2  # the sample is back (park = 0)
        bench.detector.clear_faults()
        with Journal.open(tmp_path / "run") as j:
            assert j.count("white") == 1 and j.runs()[-1]["status"] == "fault"
        result = run_campaign(c, bench.rig, tmp_path / "run", clock=clock)
        assert result.samples_done == result.samples_planned
    with Journal.open(tmp_path / "run") as j:
        assert j.count("white") >= 2
    s = load_samples(tmp_path / "run")
    assert np.max(np.abs(s.brdf.f_r * np.pi / 0.3 - 1)) < 0.03


def test_a_real_bench_without_a_white_mode_refuses_to_start(tmp_path):
    r = rig(LAMBERT)
    with EmulatedBench(r, clock=VirtualClock()) as bench:
        with pytest.raises(ValueError, match=r'white_mode.*"changer".*"operator".*"calibration"') as exc:
            run_campaign(campaign(), bench.rig, tmp_path / "run")
    assert "\n" not in str(exc.value)
    assert not (tmp_path / "run").exists()  # nothing written


def test_gonio_run_on_a_real_bench_without_a_white_mode_exits_2_in_one_line(tmp_path, capsys):
    from acquisition.cli import main

    campaign_file = tmp_path / "c.toml"
    campaign_file.write_text(CAMPAIGN)
    with EmulatedBench(rig(LAMBERT)) as bench:
        rig_file = tmp_path / "bench.toml"
        rig_file.write_text(dump_rig(bench.rig))
        assert main(["run", str(campaign_file), "--rig", str(rig_file), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "white_mode" in err and "Traceback" not in err
    assert not (tmp_path / "run").exists()


def test_changer_mode_needs_a_changer_in_the_rig(tmp_path):
    r = rig(LAMBERT, changer=False)
    with EmulatedBench(r, clock=VirtualClock()) as bench:
        with pytest.raises(ValueError, match=r"sample changer.*\[axes.sample_changer\]"):
            run_campaign(campaign('white_mode = "changer"\n'), bench.rig, tmp_path / "run")


def test_the_simulated_bench_keeps_its_swap_by_default(tmp_path):
    r = rig(LAMBERT, changer=False)
    run_campaign(campaign(), r, tmp_path / "run", simulate=True)
    s = load_samples(tmp_path / "run")
    assert np.max(np.abs(s.brdf.f_r * np.pi / 0.3 - 1)) < 0.03


def test_the_simulated_bench_models_the_changer(tmp_path):
    r = rig(LAMBERT)
    c = campaign('white_mode = "changer"\n')
    run_campaign(c, r, tmp_path / "run", simulate=True)
    s = load_samples(tmp_path / "run")
    assert np.max(np.abs(s.brdf.f_r * np.pi / 0.3 - 1)) < 0.03
    with Journal.open(tmp_path / "run") as j:
        assert all(abs(w.joints["sample_changer"] - 90.0) <= 0.2 for w in j.rows("white"))


@pytest.mark.parametrize("changer, message", [
    ("", "axes.sample_changer: needs a [changer] table"),
    ("[changer]\nsample_deg = 0.0\nwhite_deg = 200.0\n", "changer.white_deg: must lie inside the limits"),
    ("[changer]\nsample_deg = 0.0\nwhite_deg = 0.3\n", "changer.white_deg: 0.3 deg is not apart"),
    ("[changer]\nsample_deg = 0.0\nwhite_deg = 90.0\nspeed = 3\n", "changer.speed"),
])
def test_the_changer_is_validated_on_load(changer, message):
    axis = CHANGER.split("[changer]")[0]
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace(".", r"\.")):
        parse_rig(tomllib.loads(RIG + axis + changer + GEOMETRY), "rig.toml")


def test_a_changer_without_its_axis_is_refused():
    with pytest.raises(ConfigError, match=r"changer: needs an \[axes.sample_changer\]"):
        parse_rig(tomllib.loads(RIG + "[changer]\nsample_deg = 0.0\nwhite_deg = 90.0\n" + GEOMETRY), "rig.toml")


def test_the_changer_round_trips_through_the_rig_file():
    r = rig(LAMBERT)
    assert parse_rig(tomllib.loads(dump_rig(r)), "rig.toml") == r


# -- operator mode ------------------------------------------------------------------------------

class Operator:
    """The operator at the emulated bench: mounts what is asked for in the emulated world;
    ``fail_at`` (a prompt number, 1-based) raises instead, as a kill at that prompt would."""

    def __init__(self, bench, fail_at=None):
        self.world = bench._photocell.world  # the emulated world the photocell looks at
        self.sample, self.standard = self.world.sample, self.world.reference_sample(0.99)
        self.asked, self.fail_at = [], fail_at

    def __call__(self, action, message):
        self.asked.append(action)
        if len(self.asked) == self.fail_at:
            raise KeyboardInterrupt(f"killed at prompt {len(self.asked)} ({action})")
        self.world.sample = self.standard if action == "standard" else self.sample


@pytest.mark.parametrize("sample", [LAMBERT, GLOSSY], ids=["lambert-0.3", "cook-torrance"])
def test_operator_white_gives_absolute_brdf_through_the_real_drivers(sample, tmp_path):
    r = rig(sample, changer=False)
    clock = VirtualClock()
    with EmulatedBench(r, clock=clock) as bench:
        operator = Operator(bench)
        result = run_campaign(campaign('white_mode = "operator"\n'), bench.rig, tmp_path / "run", clock=clock,
                              prompt=operator)
    assert result.samples_done == result.samples_planned > 5
    with Journal.open(tmp_path / "run") as j:
        n_white = j.count("white")
        assert j.meta()["white_standard"] == "sample"
    assert n_white >= 2 and operator.asked == ["standard", "sample"] * n_white
    s = load_samples(tmp_path / "run")
    ratio = s.brdf.f_r / truth(r, s)
    assert np.max(np.abs(ratio - 1)) < 0.03, ratio


def test_operator_mode_without_a_terminal_refuses_to_start(tmp_path, monkeypatch):
    import io

    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # not a TTY
    r = rig(LAMBERT, changer=False)
    with EmulatedBench(r, clock=VirtualClock()) as bench:
        with pytest.raises(ValueError, match=r'stdin is not a terminal.*"changer".*"calibration"') as exc:
            run_campaign(campaign('white_mode = "operator"\n'), bench.rig, tmp_path / "run")
    assert "\n" not in str(exc.value)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("fail_at, first_after", [(1, "standard"), (2, "sample"), (4, "sample")],
                         ids=["killed-at-mount", "killed-at-remount", "killed-at-second-remount"])
def test_operator_run_killed_at_a_prompt_resumes_at_the_right_prompt(fail_at, first_after, tmp_path):
    r = rig(LAMBERT, changer=False)
    c = campaign('white_mode = "operator"\n')
    clock = VirtualClock()
    with EmulatedBench(r, clock=clock) as bench:
        killed = Operator(bench, fail_at=fail_at)
        from acquisition.run.runner import RunInterrupted

        with pytest.raises(RunInterrupted):  # Ctrl-C at the prompt
            run_campaign(c, bench.rig, tmp_path / "run", clock=clock, prompt=killed)
        with Journal.open(tmp_path / "run") as j:
            whites_before = j.count("white")
        operator = Operator(bench)
        operator.sample = killed.sample
        result = run_campaign(c, bench.rig, tmp_path / "run", clock=clock, prompt=operator)
    assert result.samples_done == result.samples_planned
    assert operator.asked[0] == first_after  # resumed at the prompt it was killed at
    assert whites_before == fail_at // 2      # a white is committed before its remount prompt
    with Journal.open(tmp_path / "run") as j:
        rows = list(j.rows())
        assert j.meta()["white_standard"] == "sample"
    # every sample measured once, every white with the standard mounted (the values say so)
    assert sorted(r.ordinal for r in rows if r.kind == "sample") == list(range(result.samples_planned))
    s = load_samples(tmp_path / "run")
    assert np.max(np.abs(s.brdf.f_r * np.pi / 0.3 - 1)) < 0.03
