"""``gonio run --monitor``: the page beside a run, in a process of its own, gone with it."""

import socket

from acquisition.cli import main

from .monitoring import make_campaign
from .test_manual import SIM_RIG


def _refused(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) != 0


def test_a_run_with_its_monitor(tmp_path, capsys):
    out = tmp_path / "runs" / "grey"
    campaign = make_campaign(tmp_path)
    assert main(["run", str(campaign), "--rig", str(SIM_RIG), "--out", str(out), "--simulate", "--monitor", "0"]) == 0
    printed = capsys.readouterr().out
    line = next(x for x in printed.splitlines() if x.startswith("monitor: "))
    assert line.startswith("monitor: http://127.0.0.1:")
    port = int(line.split("://")[1].split("/")[0].rsplit(":", 1)[1])
    assert port > 0 and _refused(port)  # the page stopped with the run
    assert (out / "journal.sqlite").exists()


def test_a_refused_run_leaves_no_folder_behind_its_monitor(tmp_path, capsys):
    out = tmp_path / "runs" / "bad"
    out.parent.mkdir()
    campaign = make_campaign(tmp_path)
    bad = tmp_path / "bad.toml"  # refused inside the run, once the monitor is up: no white calibration given
    bad.write_text(campaign.read_text() + 'white_mode = "calibration"\n')
    assert main(["run", str(bad), "--rig", str(SIM_RIG), "--out", str(out), "--simulate", "--monitor", "0"]) == 2
    assert "gonio calibrate radiometric white" in capsys.readouterr().err
    assert not out.exists()  # the folder made for the page is gone again
    assert main(["run", str(campaign), "--rig", str(SIM_RIG), "--out", str(out), "--monitor", "70000"]) == 2
    assert "--monitor: expected an integer in [0, 65535], got 70000" in capsys.readouterr().err and not out.exists()


def test_a_step_that_succeeded_after_a_retry_is_journalled_and_shown(tmp_path):
    """A lost meter reply: the runner retries the sample; its row says what failed, and the
    page lists it under retries."""
    import tomllib

    from acquisition.campaign import parse_campaign
    from acquisition.run.journal import Journal
    from acquisition.run.staged import run_campaign
    from drivers.rig import parse_rig
    from simulator.clock import VirtualClock
    from simulator.emulators.bench import EmulatedBench

    from ..drivers.rig_examples import GEOMETRY, RIG
    from .monitoring import port_of, serving, state
    from .test_emulated_campaign import CAMPAIGN

    rig = parse_rig(tomllib.loads(RIG + GEOMETRY), "rig.toml")
    clock = VirtualClock()
    with EmulatedBench(rig, clock=clock) as bench:
        def progress(done, total, eta_s):
            if done == 3:
                bench.detector.drop_next_reply()  # the next READ? goes unanswered once

        run_campaign(parse_campaign(tomllib.loads(CAMPAIGN), "c.toml", CAMPAIGN), bench.rig, tmp_path / "run",
                     clock=clock, progress=progress)
    with Journal.open(tmp_path / "run") as j:
        retried = [r for r in j.rows() if r.device_state.get("failed_attempts")]
    assert len(retried) == 1 and retried[0].kind == "sample" and retried[0].ordinal == 3
    with serving(tmp_path / "run") as url:
        shown = state(port_of(url))["retries"]
    assert [(r["kind"], r["ordinal"]) for r in shown] == [("sample", 3)] and shown[0]["failed"]
