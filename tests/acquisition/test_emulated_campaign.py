"""A campaign through the real drivers, the real SDK and real serial framing, against the
wire-level emulators of a simulated world — with faults injected on the way."""

import tomllib

import numpy as np

from acquisition.campaign import parse_campaign
from acquisition.planner import make_plan
from acquisition.run.journal import Journal
from acquisition.run.staged import run_campaign
from drivers.rig import parse_rig
from simulator.clock import VirtualClock
from simulator.emulators.bench import EmulatedBench

from ..drivers.rig_examples import GEOMETRY, RIG

#: The example geometry with a grey Lambertian sample (one albedo for every band).
GREY_GEOMETRY = GEOMETRY.replace('model = "Lambert"\nalbedo = [0.2, 0.5, 0.8]', 'model = "Lambert"\nalbedo = 0.8')

CAMPAIGN = """
[campaign]
name = "emulated"
[grid]
resolution = 3
max_zenith_deg = 70.0
[symmetry]
isotropic = true
reciprocal = true
[capture]
exposures_s = [0.02]
[reference]
dark_every = 5
"""


def test_campaign_through_the_emulators_with_faults_completes(tmp_path):
    rig = parse_rig(tomllib.loads(RIG + GREY_GEOMETRY), "rig.toml")
    campaign = parse_campaign(tomllib.loads(CAMPAIGN), "c.toml", CAMPAIGN)
    clock = VirtualClock()
    with EmulatedBench(rig, clock=clock) as bench:
        bus = bench.buses["main"]
        bus.drop_replies(2)                      # two lost status packets: the SDK link retries
        bus.corrupt_replies(1)                   # a CRC error: retried too
        bus.latch_on_next_move(2)                # an overload on light_zenith mid-move: reboot, recover

        def progress(done, total, eta_s):
            if done == 3:
                bench.detector.drop_next_reply()  # a lost READ? reply: the runner retries the sample

        plan = make_plan(campaign, bench.rig)
        result = run_campaign(campaign, bench.rig, tmp_path / "run", clock=clock, progress=progress, plan=plan)
        assert result.samples_done == result.samples_planned > 5
        assert bench.light.state == "CLOSED"     # the light is off after the run
        assert bus.stats()["replies_dropped"] >= 2
    with Journal.open(tmp_path / "run") as j:
        samples = list(j.rows("sample"))
        darks = list(j.rows("dark"))
    values = np.array([r.readings[0][0] for r in samples])
    dark = np.array([r.readings[0][0] for r in darks])
    # the emulated photocell saw the lit Lambertian sample: far above the dark readings
    assert np.all(values > 20 * np.abs(dark).max())
    # the recorded joints are where the servos really went: the plan's targets within tolerance
    for r in samples:
        for name, target in plan.targets(r.ordinal).items():
            assert abs(r.joints[name] - target) <= rig.axes[name].tolerance_deg


def test_a_persistent_fault_stops_the_run_safely_and_it_resumes_after_repair(tmp_path):
    import pytest

    from acquisition.run.runner import RunFault

    rig = parse_rig(tomllib.loads(RIG + GREY_GEOMETRY), "rig.toml")
    campaign = parse_campaign(tomllib.loads(CAMPAIGN), "c.toml", CAMPAIGN)
    clock = VirtualClock()
    with EmulatedBench(rig, clock=clock) as bench:
        def progress(done, total, eta_s):
            if done == 4:
                bench.detector.drop_next_reply(1000)  # the meter goes silent

        plan = make_plan(campaign, bench.rig)
        with pytest.raises(RunFault, match=r"keithley6485 detector .*no reply.*after 3 attempts"):
            run_campaign(campaign, bench.rig, tmp_path / "run", clock=clock, progress=progress, plan=plan, retries=2)
        assert bench.light.state == "CLOSED"  # light off
        parked = bench.joints_deg()
        for name, a in bench.rig.axes.items():  # arms parked
            assert abs(parked[name] - a.park_deg) <= a.tolerance_deg
        with Journal.open(tmp_path / "run") as j:
            assert j.count("sample") == 4 and j.runs()[-1]["status"] == "fault"
        bench.detector.clear_faults()  # repaired
        result = run_campaign(campaign, bench.rig, tmp_path / "run", clock=clock, plan=plan)
        assert result.samples_done == result.samples_planned


def test_the_runner_opens_the_shutter_even_without_darks(tmp_path):
    rig = parse_rig(tomllib.loads(RIG + GREY_GEOMETRY), "rig.toml")
    text = CAMPAIGN.replace("dark_every = 5", "dark_every = 0")
    campaign = parse_campaign(tomllib.loads(text), "c.toml", text)
    clock = VirtualClock()
    with EmulatedBench(rig, clock=clock) as bench:
        run_campaign(campaign, bench.rig, tmp_path / "run", clock=clock)
        assert bench.light.state == "CLOSED"  # closed again at the end
    with Journal.open(tmp_path / "run") as j:
        values = np.array([r.readings[0][0] for r in j.rows("sample")])
    assert np.all(values > 1e-10)  # lit (a dark reading is ~2e-13 A)


def test_readme_dry_run_then_the_real_run_into_the_same_folder(tmp_path, capsys):
    """The README's sequence: ``gonio run ... --simulate`` then ``gonio run ...`` into one DIR."""
    from acquisition.cli import main
    from drivers.rig import dump_rig

    from .test_white_reference import CHANGER

    rig = parse_rig(tomllib.loads(RIG + CHANGER + GREY_GEOMETRY), "rig.toml")
    text = CAMPAIGN.replace("resolution = 3", "resolution = 2") + \
        'white_every_s = 600\nwhite_config_deg = [0.0, 10.0, 90.0, 30.0]\nwhite_mode = "changer"\n'
    campaign_file = tmp_path / "paint.toml"
    campaign_file.write_text(text)
    out = tmp_path / "runs" / "paint"
    with EmulatedBench(rig) as bench:
        bench_file = tmp_path / "bench.toml"
        bench_file.write_text(dump_rig(bench.rig))
        run = ["run", str(campaign_file), "--rig", str(bench_file), "--out", str(out)]
        assert main(run + ["--simulate"]) == 0                  # the dry run first
        assert main(["process", str(out), "--terms", "1"]) == 0
        assert main(run) == 0                                   # then the real one, same folder
        assert main(run) == 0                                   # resumes: nothing left
        assert "(0 steps this run" in capsys.readouterr().out
        assert main(run + ["--simulate"]) == 2                  # a dry run never mixes with real rows
        assert "holds a real run" in capsys.readouterr().err
    with Journal.open(out) as real, Journal.open(out / "dry-run") as dry:
        assert real.meta()["simulated"] == "False" and dry.meta()["simulated"] == "True"
        assert real.count("sample") == dry.count("sample") > 0
    assert (out / "dry-run" / "products").is_dir() and not (out / "products").exists()  # its products went with it
