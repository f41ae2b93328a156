"""What a stopped run says it read back (acquisition.run.safe_state), on the simulated bench: the
claims are compared with the simulated world itself."""

import signal
import tomllib

import pytest

from acquisition.campaign import load_campaign
from acquisition.cli.campaign import final_line
from acquisition.planner import make_plan
from acquisition.run.bench import open_bench
from acquisition.run.folder import open_folder
from acquisition.run.runner import RunInterrupted, Runner
from acquisition.run.safe_state import SafeState
from acquisition.run.staged import run_campaign
from drivers.rig import load_rig, parse_rig

from .campaign_examples import CAMPAIGN
from .test_manual import SIM_RIG


@pytest.fixture
def campaign_file(tmp_path):
    p = tmp_path / "campaign.toml"
    p.write_text(CAMPAIGN)
    return p


def interrupted_run(campaign_file, tmp_path, rig, signals: int):
    """A simulated run that gets ``signals`` SIGINTs after its third sample; returns the
    RunInterrupted and the bench (closed)."""
    c = load_campaign(campaign_file)
    journal, plan = open_folder(tmp_path / "f", c, rig, make_plan(c, rig), simulate=True)

    def progress(done, total, eta):
        if done == 3:
            for _ in range(signals):
                signal.raise_signal(signal.SIGINT)

    with journal, pytest.raises(RunInterrupted) as stopped:
        with open_bench(rig, simulate=True) as bench:
            Runner(plan, bench, journal, progress=progress).run()
    return stopped.value, bench


def test_a_stop_says_the_arms_are_parked_and_the_light_off_because_it_read_them(campaign_file, tmp_path):
    rig = load_rig(SIM_RIG)
    exc, bench = interrupted_run(campaign_file, tmp_path, rig, 1)
    state = exc.safe_state
    assert state is bench.final_state and state.parked and state.light_on is False
    assert bench.world.joints == {n: a.park_deg for n, a in rig.axes.items()} and not bench.world.light_on
    line = final_line(exc, tmp_path / "f")
    assert line.startswith("gonio run: stopped after sample 2; run again to resume; read back: arms at park and "
                           "light off; journal in ")


def test_an_abort_leaves_the_arms_where_they_were_and_says_where(campaign_file, tmp_path):
    rig = load_rig(SIM_RIG)
    exc, bench = interrupted_run(campaign_file, tmp_path, rig, 2)  # the second Ctrl-C aborts
    assert str(exc).startswith("aborted; the step in flight was abandoned")
    joints = bench.world.joints  # after the bench closed: nothing parked them, on close either
    assert any(abs(v - rig.axes[n].park_deg) > rig.axes[n].tolerance_deg for n, v in joints.items())
    assert exc.safe_state.positions_deg == pytest.approx(joints) and not exc.safe_state.parked
    assert "read back: arms NOT at park (" in final_line(exc, tmp_path / "f")
    assert run_campaign(load_campaign(campaign_file), rig, tmp_path / "f", simulate=True).samples_done == \
        len(make_plan(load_campaign(campaign_file), rig))  # and it resumes


def test_a_lamp_that_cannot_be_switched_off_is_said_to_be_on(campaign_file, tmp_path):
    text = SIM_RIG.read_text()
    assert '[light]\ndriver = "simulated"' in text
    rig = parse_rig(tomllib.loads(text.replace('[light]\ndriver = "simulated"', '[light]\ndriver = "always-on"')), "rig.toml")
    campaign_file.write_text(CAMPAIGN.replace("dark_every = 10", "dark_every = 0"))  # no darks without a shutter
    exc, bench = interrupted_run(campaign_file, tmp_path, rig, 1)
    assert exc.safe_state.light_on is True and bench.world.light_on
    assert "light ON (" in exc.safe_state.light_text() and "cannot be switched off" in exc.safe_state.light_text()


@pytest.mark.parametrize("state, text", [
    (SafeState(None, "axis a: no reply", light_on=False), "arm positions unreadable (axis a: no reply) and light off"),
    (SafeState({"a": 0.0}, torque_off=("a",), light_on=None, light_note="its driver cannot read the state back"),
     "arms at park (torque off on a) and light switched off, its state not verified (its driver cannot read the "
     "state back)"),
    (SafeState({"a": 12.345, "b": -3.0}, off_park=("a",), torque_off=("b",), has_light=False),
     "arms NOT at park (a 12.35, b -3.00 deg; torque off on b) and no light"),
])
def test_the_words_for_each_reading(state, text):
    assert state.describe() == text
