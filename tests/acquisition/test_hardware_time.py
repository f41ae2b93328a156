"""A run's hardware time is a duration — this session's, and the campaign's in all — whatever
the origin of the clock that stamps the journal (a real bench's is the epoch)."""

import re
import time
import tomllib

import pytest

from acquisition.campaign import load_campaign
from acquisition.cli import main
from acquisition.run.folder import hardware_times
from acquisition.run.journal import Journal
from acquisition.run.runner import RunInterrupted
from acquisition.run.staged import run_campaign
from drivers.rig import dump_rig, load_rig, parse_rig
from simulator.emulators.bench import EmulatedBench

from ..drivers.rig_examples import GEOMETRY, RIG
from ..numerics import EPS64, assert_within
from .campaign_examples import CAMPAIGN
from .test_manual import SIM_RIG

# two configurations, no references: a real-time run through the emulators stays short
TWO_POINTS = """
[campaign]
name = "two-points"
[grid]
theta_i_deg = [30.0]
phi_i_deg = [0.0]
theta_o_deg = [20.0, 40.0]
phi_o_deg = [90.0]
[capture]
exposures_s = [0.02]
"""


def _printed_hms(text: str) -> list[int]:
    """The seconds of every H:MM:SS after "hardware time" in ``text``."""
    tail = text.split("hardware time", 1)[1]
    return [int(h) * 3600 + int(m) * 60 + int(s) for h, m, s in re.findall(r"(\d+):(\d\d):(\d\d)", tail)]


def test_a_real_run_prints_its_hardware_time_as_a_duration_not_the_epoch_clock(tmp_path, capsys):
    rig = parse_rig(tomllib.loads(RIG + GEOMETRY.replace('albedo = [0.2, 0.5, 0.8]', 'albedo = 0.8')), "rig.toml")
    (tmp_path / "c.toml").write_text(TWO_POINTS)
    out = tmp_path / "run"
    with EmulatedBench(rig) as bench:  # the system clock: the runner stamps epoch seconds (a real bench)
        (tmp_path / "bench.toml").write_text(dump_rig(bench.rig))
        run = ["run", str(tmp_path / "c.toml"), "--rig", str(tmp_path / "bench.toml"), "--out", str(out)]
        t0 = time.monotonic()
        assert main(run) == 0
        wall_s = time.monotonic() - t0
        first = capsys.readouterr().out
        assert main(run) == 0  # finished: this session measures nothing
        again = capsys.readouterr().out
    with Journal.open(out) as j:
        rows = list(j.rows())
        assert rows[0].t_start_s > 1e9  # the clock really is the epoch's
        span = rows[-1].t_end_s - rows[0].t_start_s
        assert hardware_times(j) == (span, span)  # one run: its span, the same subtraction
    assert "2/2 samples" in first
    (printed,) = _printed_hms(first)
    assert 0 < span <= wall_s and printed == round(span)  # a duration within the run, not 499461:58:11
    assert _printed_hms(again) == [0, round(span)] and "this run" in again and "in all" in again


def test_a_resumed_session_has_its_own_hardware_time_and_the_campaign_its_total(tmp_path):
    c, rig = load_campaign(_campaign(tmp_path)), load_rig(SIM_RIG)
    whole = run_campaign(c, rig, tmp_path / "whole", simulate=True)
    assert whole.hardware_s == whole.campaign_hardware_s > 0

    def stop_at_half(done, total, eta_s):
        if done == total // 2:
            raise KeyboardInterrupt  # Ctrl-C: the journal stays resumable

    with pytest.raises(RunInterrupted):
        run_campaign(c, rig, tmp_path / "resumed", simulate=True, progress=stop_at_half)
    with Journal.open(tmp_path / "resumed") as j:
        before, _ = hardware_times(j)
    rest = run_campaign(c, rig, tmp_path / "resumed", simulate=True)
    with Journal.open(tmp_path / "resumed") as j:
        end_s = j.last().t_end_s
    assert rest.samples_done == whole.samples_done
    assert 0 < rest.hardware_s < rest.campaign_hardware_s
    assert rest.campaign_hardware_s == before + rest.hardware_s  # two spans, summed
    # the simulated clock continues where the journal stops: the sessions add up to the whole run
    # (three subtractions and a sum of clock readings up to end_s apart from the whole run's one)
    assert_within(rest.campaign_hardware_s, whole.campaign_hardware_s, 4 * EPS64 * end_s, "hardware time")


def _campaign(tmp_path):
    path = tmp_path / "campaign.toml"
    path.write_text(CAMPAIGN)
    return path


def test_the_time_left_is_paced_by_the_runs_spans_not_the_night_between_them(tmp_path):
    """Status and the monitor page pace the time left by the hardware time (the runs' spans),
    as gonio run reports it: a resume the next morning does not make the campaign look slow."""
    import json
    import sqlite3

    from acquisition.monitor.state import Monitor
    from acquisition.run.folder import folder_status

    c, rig = load_campaign(_campaign(tmp_path)), load_rig(SIM_RIG)
    folder = tmp_path / "f"
    for stop in (4, 8):  # two sessions, each stopped by Ctrl-C
        def stop_at(done, total, eta_s, stop=stop):
            if done == stop:
                raise KeyboardInterrupt

        with pytest.raises(RunInterrupted):
            run_campaign(c, rig, folder, simulate=True, progress=stop_at)
    with sqlite3.connect(folder / "journal.sqlite") as db:  # the second session a night later
        db.execute("UPDATE samples SET t_start_s = t_start_s + 86400, t_end_s = t_end_s + 86400 "
                   "WHERE run_id = (SELECT max(run_id) FROM samples)")
    with Journal.open(folder, read_only=True) as j:
        hardware_s = hardware_times(j)[1]
    s = folder_status(folder)
    assert 0 < hardware_s < 3600 and s["done"] == 8
    assert s["estimated_left_s"] == pytest.approx(hardware_s / 8 * (s["planned"] - 8), rel=1e-12)
    page = json.loads(Monitor(folder, refresh_s=0, heavy_s=0, heavy_share=0).state_json())
    assert page["per_sample_s_hardware"] == pytest.approx(hardware_s / 8, rel=1e-12)
