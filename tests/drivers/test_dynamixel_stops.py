"""Moves that cannot arrive fail fast, and an abort stops the servos where they are.

The real driver and SDK against the emulated servos over a pty. Time is a VirtualClock
shared with the emulator, except where a move runs in a thread of its own (real time): the
assertions are on what the servos did (their goals, their positions, the packets received),
never on how long the machine took.
"""

import threading

import pytest

from drivers.clock import SYSTEM_CLOCK
from drivers.dynamixel import DynamixelBus
from drivers.dynamixel.bus import ABORT_POLL_S, STALL_S
from drivers.dynamixel.units import angle_to_ticks, ticks_to_angle
from drivers.errors import MotionStalled, MoveAborted, TorqueOff
from simulator.clock import VirtualClock
from simulator.emulators import dynamixel_protocol as p
from simulator.emulators.dynamixel import DynamixelEmulator

from ..waiting import wait_until
from .dynamixel_bench import BAUD, SERVOS, axis_config, two_servos, zenith_and_azimuth

#: A long move: 900 deg at 120 deg/s, about 8 s of profile.
FAR_DEG, SPEED = 900.0, 120.0


def cfg(name, dxl_id, model="XM430-W350", **kw):
    return axis_config(name, dxl_id, model, **{"min_deg": -1000.0, "max_deg": 1000.0, "max_velocity_deg_s": SPEED,
                                               "max_acceleration_deg_s2": 1200.0, **kw})


class ClockWithAlarm(VirtualClock):
    """A VirtualClock that calls ``alarm()`` once, in the sleeping thread, when its time
    first reaches ``at_s`` (as a signal handler or another program would, mid-wait)."""

    def __init__(self):
        super().__init__()
        self.at_s, self.alarm, self.rang_at = None, None, None

    def sleep(self, seconds):
        super().sleep(seconds)
        if self.alarm is not None and self.now() >= self.at_s:
            alarm, self.alarm, self.rang_at = self.alarm, None, self.now()
            alarm()


@pytest.fixture
def clock():
    return ClockWithAlarm()


@pytest.fixture
def emu(clock):
    with two_servos(clock) as e:
        yield e


@pytest.fixture
def bus(emu, clock):
    with zenith_and_azimuth(emu, clock, cfg) as b:
        emu.clear_log()
        yield b


def come_to_rest(bus, clock):
    """Let the stopped servos come to rest on the virtual clock. A Sync Write has no reply, so
    a read is answered first: the emulator has then applied the stop's goals (it handles
    packets in order) before the clock is moved on."""
    bus.positions_deg()
    clock.sleep(1.0)


def goal_deg(emu, bus, name):
    return ticks_to_angle(bus.axes[name].config, emu.peek(bus.axes[name].id, "Goal Position"))


def test_a_torque_switched_off_mid_move_fails_the_move_at_once_naming_the_axis(bus, emu, clock):
    clock.at_s, clock.alarm = clock.now() + 2.0, lambda: emu.write_register(1, "Torque Enable", 0)
    t0 = clock.now()
    with pytest.raises(TorqueOff, match=r"axis zenith: .*target 900 deg, at .* deg, torque off \(Torque Enable reads 0\)"):
        bus.move({"zenith": FAR_DEG}, timeout_s=300.0)
    # it gave up STALL_S after the servo stopped, long before the ~8 s profile (let alone the timeout) was over
    assert clock.now() - clock.rang_at <= STALL_S + 1.0 + ABORT_POLL_S
    stopped = bus.axes["zenith"].position_deg()
    assert stopped < FAR_DEG / 2
    assert goal_deg(emu, bus, "zenith") == pytest.approx(stopped, abs=0.1)  # its goal is where it stands
    assert clock.now() - t0 < 8.0


def test_a_torque_switched_off_mid_stream_ends_the_stream_at_once(bus, emu, clock):
    """A fly scan's move: start_move, then the positions streamed until arrival."""
    bus.start_move({"zenith": FAR_DEG})
    clock.at_s, clock.alarm = clock.now() + 2.0, lambda: emu.write_register(1, "Torque Enable", 0)
    with pytest.raises(TorqueOff, match="axis zenith: .*torque off"):
        list(bus.stream_positions(["zenith"], interval_s=0.1))
    assert clock.now() - clock.rang_at <= STALL_S + 0.1 + ABORT_POLL_S  # not the stream's margin after the profile
    assert bus.axes["zenith"].position_deg() < FAR_DEG / 2


def test_a_move_with_the_torque_already_off_fails_without_waiting_out_the_profile(bus, emu, clock):
    emu.write_register(2, "Torque Enable", 0)
    t0 = clock.now()
    with pytest.raises(TorqueOff, match="axis azimuth: .*torque off") as err:
        bus.move({"zenith": 30.0, "azimuth": FAR_DEG}, timeout_s=300.0)
    assert "zenith" not in str(err.value)  # the zenith arrived: only the azimuth is named
    assert clock.now() - t0 <= STALL_S + 1.0 + ABORT_POLL_S
    assert bus.axes["zenith"].position_deg() == pytest.approx(30.0, abs=0.1)
    emu.clear_log()  # once found off, the torque is read before the next goal: still off, nothing is sent
    with pytest.raises(TorqueOff, match="axis azimuth: the torque is still off .*no goal was sent"):
        bus.move({"azimuth": 0.0}, timeout_s=300.0)
    assert not emu.received(p.SYNC_WRITE)
    emu.write_register(2, "Torque Enable", 1)  # switched back on: the axis moves again
    assert bus.move({"azimuth": 10.0}, timeout_s=300.0)["azimuth"] == pytest.approx(10.0, abs=0.1)


def test_a_servo_that_does_not_follow_its_goal_is_a_stall_with_the_torque_on(bus, emu, clock, monkeypatch):
    servo = emu.servo(1)
    real = servo.write

    def deaf(address, data, now):  # takes the goal into its register, does not move
        if address == servo.table["Goal Position"].address:
            servo._set("Goal Position", int.from_bytes(data, "little", signed=True))
            return 0
        return real(address, data, now)

    monkeypatch.setattr(servo, "write", deaf)
    with pytest.raises(MotionStalled, match="axis zenith: .*not moving, torque on") as err:
        bus.move({"zenith": 45.0}, timeout_s=300.0)
    assert not isinstance(err.value, TorqueOff)  # another attempt may help: the runner retries this one


def test_abort_mid_move_stops_every_servo_where_it_is_and_refuses_further_moves(bus, emu, clock):
    clock.at_s, clock.alarm = clock.now() + 3.0, bus.abort
    with pytest.raises(MoveAborted, match="aborted: every axis stopped where it was"):
        bus.move({"zenith": FAR_DEG, "azimuth": -FAR_DEG}, timeout_s=300.0)
    assert clock.now() - clock.rang_at <= ABORT_POLL_S  # the next slice of the wait saw it
    come_to_rest(bus, clock)
    for name, target in (("zenith", FAR_DEG), ("azimuth", -FAR_DEG)):
        here = bus.axes[name].position_deg()
        assert abs(here) < abs(target) / 2  # the move did not go on to its target
        assert goal_deg(emu, bus, name) == pytest.approx(here, abs=0.1)
    emu.clear_log()
    with pytest.raises(MoveAborted, match="no goal is sent"):
        bus.move({"zenith": 0.0}, timeout_s=300.0)
    with pytest.raises(MoveAborted):
        bus.start_move({"zenith": 0.0})
    assert not emu.received(p.SYNC_WRITE) and not emu.received(p.WRITE)
    bus.stop()  # stop still works
    assert bus.aborted


def test_abort_mid_stream_stops_the_streamed_move(bus, emu, clock):
    bus.start_move({"zenith": FAR_DEG})
    clock.at_s, clock.alarm = clock.now() + 2.0, bus.abort
    with pytest.raises(MoveAborted):
        list(bus.stream_positions(["zenith"], interval_s=0.1))
    come_to_rest(bus, clock)
    here = bus.axes["zenith"].position_deg()
    assert here < FAR_DEG / 2 and goal_deg(emu, bus, "zenith") == pytest.approx(here, abs=0.1)


def test_an_aborted_bus_is_not_parked_on_close(emu, clock):
    park = lambda name, i, model="XM430-W350", **kw: cfg(name, i, model, park_deg=0.0, on_close="park", **kw)  # noqa: E731
    bus = zenith_and_azimuth(emu, clock, park)
    clock.at_s, clock.alarm = clock.now() + 2.0, bus.abort
    with pytest.raises(MoveAborted):
        bus.move({"zenith": FAR_DEG}, timeout_s=300.0)
    come_to_rest(bus, clock)
    stopped = bus.axes["zenith"].position_deg()
    bus.close()
    assert ticks_to_angle(bus.axes["zenith"].config, emu.peek(1, "Present Position")) == pytest.approx(stopped, abs=0.1)
    assert stopped > 10.0  # far from its park position, and left there


def test_abort_from_another_thread_ends_moves_on_two_buses_in_their_own_threads():
    """Real time: each bus's move runs in a thread of its own (as CombinedAxes runs them),
    holding its port's lock; abort() from here ends both, the servos stopped short."""
    from acquisition.bench import CombinedAxes

    slow = dict(max_velocity_deg_s=10.0, max_acceleration_deg_s2=100.0)  # 170 deg: about 17 s
    with DynamixelEmulator({1: SERVOS[1]}, clock=SYSTEM_CLOCK) as e1, \
            DynamixelEmulator({2: SERVOS[2]}, clock=SYSTEM_CLOCK) as e2, \
            DynamixelBus(e1.port, BAUD, [axis_config("a", 1, bus="one", **slow)]) as b1, \
            DynamixelBus(e2.port, BAUD, [axis_config("b", 2, SERVOS[2], bus="two", **slow)]) as b2:
        axes = CombinedAxes([b1, b2])
        failed = []

        def run():
            try:
                axes.move({"a": 170.0, "b": -170.0}, timeout_s=300.0)
            except Exception as exc:
                failed.append(exc)

        mover = threading.Thread(target=run)
        mover.start()
        wait_until(lambda: e1.peek(1, "Moving") and e2.peek(2, "Moving"), "both servos to move")
        axes.abort()
        mover.join()  # ends: no wait blocks on the old target
        assert len(failed) == 1 and isinstance(failed[0], MoveAborted)
        for emu, dxl_id, bus, name, target in ((e1, 1, b1, "a", 170.0), (e2, 2, b2, "b", -170.0)):
            wait_until(lambda: not emu.peek(dxl_id, "Moving"), f"servo {dxl_id} to come to rest")
            goal = emu.peek(dxl_id, "Goal Position")
            assert goal != angle_to_ticks(bus.axes[name].config, target)  # not the old target any more
            assert abs(emu.peek(dxl_id, "Present Position") - goal) <= 2  # at rest where it was stopped
            assert abs(ticks_to_angle(bus.axes[name].config, goal)) < 170.0 - 1.0
