"""An abort stops the servos where they are (drivers/dynamixel/core.py, BusCore.abort): every wait
of a move or a stream sees the flag within ABORT_POLL_S, no goal is sent after it, and closing
does not park.

The real driver and SDK against the emulated servos over a pty. Time is a VirtualClock
shared with the emulator, except where a move runs in a thread of its own (real time): the
assertions are on what the servos did (their goals, their positions, the packets received),
never on how long the machine took.
"""

import threading

import pytest

from drivers.clock import SYSTEM_CLOCK
from drivers.dynamixel import DynamixelBus
from drivers.dynamixel.bus import ABORT_POLL_S
from drivers.dynamixel.units import angle_to_ticks, ticks_to_angle
from drivers.errors import MoveAborted
from simulator.emulators import dynamixel_protocol as p
from simulator.emulators.dynamixel import DynamixelEmulator

from ..waiting import wait_until
from .dynamixel_bench import (
    BAUD,
    FAR_DEG,
    SERVOS,
    ClockWithAlarm,
    axis_config,
    far_axis_config,
    goal_deg,
    two_servos,
    zenith_and_azimuth,
)


@pytest.fixture
def clock():
    return ClockWithAlarm()


@pytest.fixture
def emu(clock):
    with two_servos(clock) as e:
        yield e


@pytest.fixture
def bus(emu, clock):
    with zenith_and_azimuth(emu, clock, far_axis_config) as b:
        emu.clear_log()
        yield b


def come_to_rest(bus, clock):
    """Let the stopped servos come to rest on the virtual clock. A Sync Write has no reply, so
    a read is answered first: the emulator has then applied the stop's goals (it handles
    packets in order) before the clock is moved on."""
    bus.positions_deg()
    clock.sleep(1.0)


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
    park = lambda name, i, model="XM430-W350", **kw: far_axis_config(name, i, model, park_deg=0.0, on_close="park", **kw)  # noqa: E731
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
    from acquisition.run.bench import CombinedAxes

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
