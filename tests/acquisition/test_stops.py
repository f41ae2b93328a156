"""Stops that are true: ``gonio run`` in a process of its own against the wire-level emulated
bench (real drivers, the real SDK, ptys, real time), stopped by signals and by a torque
switched off under it. Every stop ends with a line whose claims — the arms' positions, the
light — are checked against what the emulated servos and shutter report, and a resume then
completes the campaign without losing or repeating a sample.

No wall-clock deadline is asserted: each wait is for an event (a journal row, a servo
moving, a line on stderr, the process's exit), and "at once" is checked by its mechanism —
the servo's goal is where it stopped, not the old target; the target was not reached; a
torque found off was not retried.
"""

import re
import signal
import subprocess
import sys
import threading
import tomllib

import pytest

from acquisition.run.journal import Journal
from drivers.dynamixel.units import ticks_to_angle
from drivers.rig import dump_rig, parse_rig
from simulator.emulators.bench import EmulatedBench

from ..drivers.rig_examples import GEOMETRY, RIG
from ..waiting import HANG_S, wait_until
from .test_runner import committed_rows

# four configurations (detector azimuths +-120 deg: moves of a second or two), a dark every two
CAMPAIGN = """
[campaign]
name = "stops"
[grid]
theta_i_deg = [30.0]
phi_i_deg = [0.0]
theta_o_deg = [20.0, 45.0]
phi_o_deg = [120.0, -120.0]
[capture]
exposures_s = [0.02]
[reference]
dark_every = 2
"""


@pytest.fixture
def bench(tmp_path):
    """The emulated bench on real time, its rig file, the campaign file and the run folder."""
    rig = parse_rig(tomllib.loads(RIG + GEOMETRY.replace("albedo = [0.2, 0.5, 0.8]", "albedo = 0.8")), "rig.toml")
    (tmp_path / "c.toml").write_text(CAMPAIGN)
    with EmulatedBench(rig) as b:
        (tmp_path / "bench.toml").write_text(dump_rig(b.rig))
        yield b, ["run", str(tmp_path / "c.toml"), "--rig", str(tmp_path / "bench.toml"), "--out", str(tmp_path / "run")]


def start(args, tmp_path, name):
    err = tmp_path / f"{name}.err"
    with err.open("w") as f:  # the child writes into its own copy of the descriptor
        proc = subprocess.Popen([sys.executable, "-m", "acquisition.cli", *args], stdout=subprocess.DEVNULL, stderr=f)
    return proc, err


def finish(proc) -> int:
    try:
        return proc.wait(HANG_S)  # a safety net only: a stop that hangs is what these tests catch
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise AssertionError("gonio run did not exit") from None


def outcome(err, rc: int, expected: int) -> tuple[str, str]:
    """The run's stderr and its last line, once its exit code is the one expected."""
    text = err.read_text()
    assert rc == expected, text
    return text, text.strip().splitlines()[-1]


def ids(emu_bench):
    return {name: a.id for name, a in emu_bench.source_rig.axes.items()}


def claimed_positions(line: str) -> dict[str, float]:
    """The positions the final line says were read back (``arms NOT at park (name v, ... deg``)."""
    m = re.search(r"arms NOT at park \(([^;)]*) deg", line)
    assert m, line
    return {name: float(v) for name, v in (item.rsplit(" ", 1) for item in m.group(1).split(", "))}


def assert_resumes_without_loss(args, tmp_path):
    proc, err = start(args, tmp_path, "resume")
    assert finish(proc) == 0, err.read_text()
    with Journal.open(tmp_path / "run") as j:
        ordinals = [r.ordinal for r in j.rows("sample")]
        planned = len(j.meta()["plan_order"].strip("[]").split(","))
    assert sorted(ordinals) == list(range(planned))  # every configuration once: none lost, none twice


def test_a_second_ctrl_c_stops_the_servos_where_they_are_and_the_last_line_says_where(bench, tmp_path):
    emu, args = bench
    bus, servo_ids = emu.buses["main"], ids(emu)
    # Servos that move far slower than their profile says (a Velocity Limit of 3 units):
    # the move to the first sample lasts half a minute, so the signals land in it.
    limits = {i: bus.peek(i, "Velocity Limit") for i in servo_ids.values()}
    for i in servo_ids.values():
        bus.poke(i, "Velocity Limit", 3)
    proc, err = start(args, tmp_path, "abort")
    try:
        wait_until(lambda: committed_rows(tmp_path / "run") >= 1 or proc.poll() is not None, "the first row (a dark)")
        wait_until(lambda: emu.joints_deg()["detector_azimuth"] > 5.0 or proc.poll() is not None,
                   "the move to the first sample to be under way")
        axis = emu.source_rig.axes["detector_azimuth"]
        target = bus.peek(axis.id, "Goal Position")
        assert ticks_to_angle(axis, target) == pytest.approx(120.0, abs=0.1)
        proc.send_signal(signal.SIGINT)
        wait_until(lambda: "stopping after the current step" in err.read_text() or proc.poll() is not None,
                   "the first Ctrl-C to be taken")
        proc.send_signal(signal.SIGINT)
    finally:
        rc = finish(proc)
    text, last = outcome(err, rc, 130)
    assert last.startswith("gonio run: aborted; the step in flight was abandoned") and "and light off" in last
    # what the servos report: at rest where they were stopped, the goal no longer the old target
    wait_until(lambda: not any(bus.peek(i, "Moving") for i in servo_ids.values()), "the servos at rest")
    goal = bus.peek(axis.id, "Goal Position")
    assert goal != target and abs(bus.peek(axis.id, "Present Position") - goal) <= 2
    here = emu.joints_deg()
    assert 5.0 < here["detector_azimuth"] < 120.0 - 1.0  # the move was cut short: neither at park nor at its target
    # the line's claims are what the servos and the shutter report
    claimed = claimed_positions(last)
    assert claimed.keys() == here.keys()
    for name, deg in claimed.items():
        assert deg == pytest.approx(here[name], abs=emu.source_rig.axes[name].tolerance_deg), name
    assert emu.light.state == "CLOSED"
    with Journal.open(tmp_path / "run") as j:
        assert j.runs()[-1]["status"] == "interrupted" and j.count("sample") == 0
    for i, limit in limits.items():  # the servos at full speed again
        bus.poke(i, "Velocity Limit", limit)
    assert_resumes_without_loss(args, tmp_path)


def test_sigterm_stops_after_the_step_parks_and_says_so_as_read_back(bench, tmp_path):
    emu, args = bench
    proc, err = start(args, tmp_path, "term")
    try:
        wait_until(lambda: committed_rows(tmp_path / "run") >= 2 or proc.poll() is not None, "two rows")
        proc.send_signal(signal.SIGTERM)
    finally:
        rc = finish(proc)
    text, last = outcome(err, rc, 130)
    assert re.match(r"gonio run: stopped after (sample|dark) \d+; run again to resume; read back: arms at park and "
                    r"light off; journal in ", last), last
    here = emu.joints_deg()
    for name, a in emu.source_rig.axes.items():  # the claim is true: every servo at its park position
        assert abs(here[name] - a.park_deg) <= a.tolerance_deg, name
    assert emu.light.state == "CLOSED"
    with Journal.open(tmp_path / "run") as j:
        assert j.runs()[-1]["status"] == "interrupted"
    assert_resumes_without_loss(args, tmp_path)


def test_a_torque_switched_off_under_a_run_fails_it_at_once_and_the_last_line_says_where_the_arms_are(bench, tmp_path):
    emu, args = bench
    bus, servo_ids = emu.buses["main"], ids(emu)
    proc, err = start(args, tmp_path, "torque")
    try:
        wait_until(lambda: committed_rows(tmp_path / "run") >= 1 or proc.poll() is not None, "the first row")
        wait_until(lambda: emu.joints_deg()["detector_azimuth"] > 5.0 or proc.poll() is not None,
                   "the move to the first sample to be under way")
        for i in servo_ids.values():  # another program switches every servo's torque off
            bus.write_register(i, "Torque Enable", 0)
    finally:
        rc = finish(proc)  # within HANG_S: the old driver waited 300 s, three times
    text, last = outcome(err, rc, 1)
    assert "torque off (Torque Enable reads 0)" in last and "not retried" in last and "and light off" in last
    assert "could not park" in text  # tried, failed, and not claimed
    claimed = claimed_positions(last)
    here = emu.joints_deg()
    for name, deg in claimed.items():
        assert deg == pytest.approx(here[name], abs=emu.source_rig.axes[name].tolerance_deg), name
    assert re.search(r"torque off on light_azimuth, light_zenith, detector_azimuth, detector_zenith\)", last)
    assert emu.light.state == "CLOSED"
    for name, i in servo_ids.items():  # stopped: no goal left that a torque switched back on would chase
        a = emu.source_rig.axes[name]
        goal, present = (ticks_to_angle(a, bus.peek(i, reg)) for reg in ("Goal Position", "Present Position"))
        assert goal == pytest.approx(present, abs=a.tolerance_deg), name
    with Journal.open(tmp_path / "run") as j:
        run = j.runs()[-1]
        assert run["status"] == "fault" and "not retried" in run["message"]
    assert_resumes_without_loss(args, tmp_path)  # opening the bus again switched the torque back on


def test_a_failed_attempt_is_not_retried_once_a_stop_was_asked(tmp_path):
    """In process, on a virtual clock: the meter goes silent and Ctrl-C comes; the step's
    failed attempt ends the run (interrupted, resumable), with no second attempt."""
    from acquisition.campaign import parse_campaign
    from acquisition.run.runner import RunInterrupted
    from acquisition.run.staged import run_campaign
    from simulator.clock import VirtualClock

    rig = parse_rig(tomllib.loads(RIG + GEOMETRY.replace("albedo = [0.2, 0.5, 0.8]", "albedo = 0.8")), "rig.toml")
    campaign = parse_campaign(tomllib.loads(CAMPAIGN), "c.toml", CAMPAIGN)
    clock = VirtualClock()
    with EmulatedBench(rig, clock=clock) as bench:
        def ctrl_c_once_the_meter_is_asked(asked_before):
            wait_until(lambda: len(bench.detector.exchanges) > asked_before, "the next step's reading asked for")
            signal.raise_signal(signal.SIGINT)  # the operator asks to stop while the attempt waits

        operator = []

        def progress(done, total, eta_s):
            if done == 1:
                bench.detector.drop_next_reply(1000)  # the meter goes silent
                operator.append(threading.Thread(target=ctrl_c_once_the_meter_is_asked,
                                                 args=(len(bench.detector.exchanges),)))
                operator[0].start()

        with pytest.raises(RunInterrupted, match=r"stopped at (sample|dark) \d+, whose attempt failed \(.*no reply.*\); "
                                                 r"not retried, a stop was asked") as stopped:
            run_campaign(campaign, bench.rig, tmp_path / "run", clock=clock, progress=progress, retries=2)
        operator[0].join()
        assert stopped.value.safe_state.parked and bench.light.state == "CLOSED"
        with Journal.open(tmp_path / "run") as j:
            assert j.runs()[-1]["status"] == "interrupted" and j.count("sample") == 1
        bench.detector.clear_faults()
        assert run_campaign(campaign, bench.rig, tmp_path / "run", clock=clock).samples_done == 4


def test_ctrl_c_in_gonio_move_stops_the_arms_where_they_are_and_parks_nothing(bench, tmp_path):
    emu, args = bench
    bus, servo_ids = emu.buses["main"], ids(emu)
    rig = args[args.index("--rig") + 1]
    for i in servo_ids.values():  # a slow move: the signal lands in it
        bus.poke(i, "Velocity Limit", 3)
    # light_zenith parks (to 10 deg) when a bench closes normally: an interrupted move must not
    proc, err = start(["move", "--rig", rig, "detector_azimuth=120", "light_zenith=60"], tmp_path, "move")
    try:
        wait_until(lambda: (emu.joints_deg()["detector_azimuth"] > 5.0 and emu.joints_deg()["light_zenith"] > 12.0)
                   or proc.poll() is not None, "the move to be under way")
        axis = emu.source_rig.axes["detector_azimuth"]
        target = bus.peek(axis.id, "Goal Position")
        proc.send_signal(signal.SIGINT)
    finally:
        rc = finish(proc)
    text, last = outcome(err, rc, 130)
    assert last.startswith("gonio: interrupted; read back: arms NOT at park") and "Traceback" not in text
    wait_until(lambda: not any(bus.peek(i, "Moving") for i in servo_ids.values()), "the servos at rest")
    goal = bus.peek(axis.id, "Goal Position")
    assert goal != target and abs(bus.peek(axis.id, "Present Position") - goal) <= 2  # stopped, not parked
    here = emu.joints_deg()
    assert 5.0 < here["detector_azimuth"] < 120.0 - 1.0
    assert 12.0 <= here["light_zenith"] < 60.0 - 1.0  # left where it stopped: not parked back to 10 deg
    for name, deg in claimed_positions(last).items():
        assert deg == pytest.approx(here[name], abs=emu.source_rig.axes[name].tolerance_deg), name
