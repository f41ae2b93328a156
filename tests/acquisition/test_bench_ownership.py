"""One owner per bench and per folder, on `gonio emulate`'s wire-level bench: real `gonio`
processes, real ptys, the real drivers — what a second process may not do, and what the
arms may do without the instruments."""

import hashlib
import os
import signal
import sqlite3
import tomllib
from pathlib import Path

import pytest

from acquisition.cli import main
from acquisition.run.bench import open_bench
from acquisition.run.folder_lock import hold_folder
from drivers.errors import DeviceTimeoutError, NotConnectedError
from drivers.ownership import Busy
from drivers.rig import dump_rig, parse_rig
from simulator.emulators.bench import EmulatedBench

from ..drivers.rig_examples import GEOMETRY, RIG
from ..holders import finish, gonio, holding
from ..waiting import wait_until
from .test_emulated_campaign import CAMPAIGN

LAMBERT = GEOMETRY.replace('model = "Lambert"\nalbedo = [0.2, 0.5, 0.8]', 'model = "Lambert"\nalbedo = 0.8')
IDS = (1, 2, 3, 4)


@pytest.fixture
def bench(tmp_path, monkeypatch):
    monkeypatch.setenv("GONIO_LOCK_DIR", str(tmp_path / "locks"))  # inherited by the processes started here
    rig = parse_rig(tomllib.loads(RIG + LAMBERT), "rig.toml")
    with EmulatedBench(rig) as b:  # real time: real processes drive real serial ports
        path = tmp_path / "emulated.toml"
        path.write_text(dump_rig(b.rig))
        yield b, path


def device_state(emu) -> dict:
    """What a process could have changed: the servos' torque, goals and positions, the
    packets and commands the emulators received, the shutter."""
    bus = emu.buses["main"]
    return {"torque": {i: bus.peek(i, "Torque Enable") for i in IDS}, "goal": {i: bus.peek(i, "Goal Position") for i in IDS},
            "position": {i: bus.peek(i, "Present Position") for i in IDS}, "packets": bus.stats()["packets_in"],
            "meter": len(emu.detector.exchanges), "shutter": (len(emu.light.exchanges), emu.light.state)}


def samples_in(folder) -> int:
    """Samples journalled so far, read without writing anything (0 before the journal exists)."""
    path = folder / "journal.sqlite"
    if not path.exists():
        return 0
    conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return conn.execute("SELECT count(*) FROM samples WHERE kind = 'sample'").fetchone()[0]
    except sqlite3.OperationalError:  # not created yet, or a moment's lock
        return 0
    finally:
        conn.close()


def snapshot(folder) -> dict:
    """Every file under ``folder``: size, modification time and content."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
            for p in sorted(folder.rglob("*")) if p.is_file()}


def freeze(proc) -> None:
    """SIGSTOP ``proc`` and wait until it is stopped (the signal is delivered asynchronously)."""
    os.kill(proc.pid, signal.SIGSTOP)
    stat = Path(f"/proc/{proc.pid}/stat")
    wait_until(lambda: stat.read_text().rsplit(")", 1)[1].split()[0] == "T", f"process {proc.pid} to stop")


def refused(capsys, *words) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for word in words:
        assert word in err, err
    return err


def test_a_second_process_wanting_the_bench_is_refused_before_it_sends_anything(bench, capsys):
    emu, rig = bench
    with holding(f"from acquisition.run.bench import open_bench\nfrom drivers.rig import load_rig\n"
                 f"b = open_bench(load_rig({str(rig)!r}))") as holder:  # servos configured, meter set up
        before = device_state(emu)
        assert before["torque"] == {i: 1 for i in IDS}
        assert main(["move", "--rig", str(rig), "light_zenith=12", "detector_zenith=3"]) == 1
        refused(capsys, f"dynamixel bus {emu.buses['main'].port}: in use by PID {holder.pid} (", " since ",
                "nothing was sent")
        assert main(["park", "--rig", str(rig)]) == 1
        refused(capsys, f"PID {holder.pid}")
        assert main(["read", "--rig", str(rig), "--n", "1"]) == 1  # the meter's port: held too
        refused(capsys, f"keithley6485 detector ({emu.detector.port}): in use by PID {holder.pid}")
        assert main(["status", "--rig", str(rig)]) == 1  # each part says who holds it; nothing fails whole
        out = capsys.readouterr().out
        assert out.count(f"in use by PID {holder.pid}") == 3 and "not reachable" in out
        assert device_state(emu) == before  # read back: nothing sent, nothing changed


def test_a_bench_that_cannot_open_its_meter_changes_nothing_on_the_servos(bench, tmp_path):
    emu, rig = bench
    before = device_state(emu)
    # held by another process: refused before any port is opened
    with holding(f"from drivers.keithley6485 import Keithley6485\nm = Keithley6485({emu.detector.port!r})"):
        with pytest.raises(Busy):
            open_bench(parse_rig(tomllib.loads(rig.read_text()), str(rig)))
    assert device_state(emu) == before
    # unplugged: every port is opened before anything is sent
    gone = tmp_path / "gone.toml"
    gone.write_text(rig.read_text().replace(emu.detector.port, str(tmp_path / "ttyUSB7")))
    with pytest.raises(NotConnectedError, match="ttyUSB7"):
        open_bench(parse_rig(tomllib.loads(gone.read_text()), str(gone)))
    assert device_state(emu) == before
    # switched off (the port opens, nothing answers): the meter is set up before the servos are touched
    emu.detector.drop_next_reply(1000)
    with pytest.raises(DeviceTimeoutError, match="keithley6485 detector"):
        open_bench(parse_rig(tomllib.loads(rig.read_text()), str(rig)))
    after = device_state(emu)
    assert {k: after[k] for k in ("torque", "goal", "position", "packets", "shutter")} == \
           {k: before[k] for k in ("torque", "goal", "position", "packets", "shutter")}


def test_the_arms_move_and_park_with_the_meter_and_the_shutter_unplugged(bench, tmp_path, capsys):
    emu, rig = bench
    gone = tmp_path / "unplugged.toml"
    gone.write_text(rig.read_text().replace(emu.detector.port, str(tmp_path / "ttyUSB7"))
                    .replace(emu.light.port, str(tmp_path / "ttyUSB8")))
    assert main(["move", "--rig", str(gone), "detector_zenith=3"]) == 0
    assert "NOT ARRIVED" not in capsys.readouterr().out
    assert abs(emu.joints_deg()["detector_zenith"] - 3.0) < 0.2
    assert main(["park", "--rig", str(gone)]) == 0
    assert abs(emu.joints_deg()["detector_zenith"] - 0.0) < 0.2
    assert main(["status", "--rig", str(gone)]) == 1  # the arms reported whole, the instruments said missing
    out = capsys.readouterr().out
    assert out.count("XM430-W350") == 2 and out.count("XL430-W250") == 2
    assert "detector keithley6485: not reachable (" in out and "ttyUSB7" in out
    assert "light serial-shutter: not reachable (" in out and "ttyUSB8" in out


def test_status_looks_at_the_meter_and_the_light_without_changing_them(bench, capsys):
    emu, rig = bench
    before = len(emu.detector.exchanges)
    assert main(["status", "--rig", str(rig)]) == 0
    out = capsys.readouterr().out
    assert "MODEL 6485" in out and "light serial-shutter: off" in out
    asked = [x.command for x in emu.detector.exchanges[before:]]
    assert asked and all(c.endswith("?") for c in asked), asked  # queries only: no setting sent
    assert [x.command for x in emu.light.exchanges] == ["STATE?"]  # not closed on the way out


def test_a_run_owns_its_bench_and_its_folder_until_it_is_killed(bench, tmp_path, capsys):
    emu, rig = bench
    campaign = tmp_path / "c.toml"
    campaign.write_text(CAMPAIGN)
    out = tmp_path / "run"
    command = ["run", str(campaign), "--rig", str(rig), "--out", str(out)]
    run = gonio(*command)
    try:
        wait_until(lambda: samples_in(out) >= 1 or run.poll() is not None, "the run's first sample")
        assert run.poll() is None, finish(run)
        freeze(run)  # mid-campaign: it holds the bench and the folder, and writes nothing now
        files = snapshot(out)
        assert main(["move", "--rig", str(rig), "light_zenith=12"]) == 1
        refused(capsys, f"in use by PID {run.pid} (gonio run {campaign}", "nothing was sent")
        assert main(command) == 1  # a second run into the same folder
        refused(capsys, f"campaign folder {out}: in use by PID {run.pid} (gonio run ", "nothing was written or sent")
        assert snapshot(out) == files
        assert device_state(emu)["torque"] == {i: 1 for i in IDS}  # the refused move released no servo
        assert main(["status", str(out)]) == 0
        assert f"running now: PID {run.pid} (gonio run " in capsys.readouterr().out
        done = samples_in(out)
        os.kill(run.pid, signal.SIGCONT)  # the run carries on, unaffected
        wait_until(lambda: samples_in(out) > done or run.poll() is not None, "the run's next sample")
        assert run.poll() is None, finish(run)
        os.kill(run.pid, signal.SIGKILL)  # no cleanup of any kind
        run.wait()
        assert main(["status", str(out)]) == 0
        status = capsys.readouterr().out
        assert "running" not in status and "interrupted" in status and "resumable" in status
        assert f"PID {run.pid} (gonio run " in status  # who was cut short
        import json

        from acquisition.monitor.state import Monitor

        page = json.loads(Monitor(out, refresh_s=0, heavy_s=0, heavy_share=0).state_json())
        assert page["runs"][-1]["status"] == "running" and page["running"] is False  # the journal's word alone is not taken
        assert main(["move", "--rig", str(rig), "detector_zenith=2"]) == 0  # its locks died with it
        with hold_folder(out):  # the folder's too: the same command resumes
            pass
    finally:
        if run.poll() is None:
            run.kill()
        finish(run)


def test_a_simulated_run_holds_its_folder_but_no_port(bench, tmp_path, capsys):
    emu, rig = bench
    campaign = tmp_path / "c.toml"
    campaign.write_text(CAMPAIGN)
    out = tmp_path / "dry"
    command = ["run", str(campaign), "--rig", str(rig), "--out", str(out), "--simulate"]
    run = gonio(*command, "--speed", "1")  # in real time: long enough to be caught running
    try:
        wait_until(lambda: samples_in(out) >= 1 or run.poll() is not None, "the dry run's first sample")
        assert run.poll() is None, finish(run)
        freeze(run)
        files = snapshot(out)
        assert main(command) == 1
        refused(capsys, f"campaign folder {out}: in use by PID {run.pid}")
        assert snapshot(out) == files
        assert main(["move", "--rig", str(rig), "detector_zenith=2"]) == 0  # the ports are free
    finally:
        run.kill()
        finish(run)
