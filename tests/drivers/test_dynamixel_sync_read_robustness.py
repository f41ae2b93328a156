"""Bus robustness: moves of four servos through seeded random reply faults on the emulator.

A Sync Read is sent once, each servo's first attempt; the servos whose reply is missing or
garbled are read alone, with plain Reads, for the rest of the retry policy's attempts
(:data:`drivers.dynamixel.retry.ATTEMPTS` in all).

Motion time is virtual; real time passes only in the SDK's reply windows and in the settles
before retries, each stretched over a pty by :data:`drivers.dynamixel.link.PTY_REPLY_ALLOWANCE_S`
(0.25 s), so that every dropped reply costs about 0.57 s: some 16 s for the nine moves at
20 % + 10 %. The tests that drop many replies shorten the allowance to :data:`ALLOWANCE_S`
(a reply window of about 0.14 s), which a loaded machine can only turn into more lost
replies, never into fewer. None of their assertions rests on the exact sequence of faults
seeded: a late reply means one more read alone and then other draws, and the bus fails a
move at 30 % of replies lost about once in 14 000 (a dozen reads per move, each failing only
if all 10 attempts do, 0.3 ** 10), and at 45 % once in 250. What must be exact
(a Sync Read never sent twice for one bad reply) is checked with single faults at the full
allowance.
"""

import pytest
import serial

from drivers.axis_config import AxisConfig
from drivers.dynamixel import DynamixelBus
from drivers.dynamixel.retry import ATTEMPTS
from drivers.dynamixel.units import angle_to_ticks
from drivers.errors import DeviceTimeoutError
from simulator.clock import VirtualClock
from simulator.emulators import dynamixel_protocol as p
from simulator.emulators.dynamixel import DynamixelEmulator
from simulator.emulators.reply_faults import ReplyFaults

from ..waiting import REPLY_S, wait_until
from . import dynamixel_bench

BAUD = 57600
IDS = (1, 2, 3, 4)
NAMES = {i: f"j{i}" for i in IDS}
# Nine moves of all four axes, each axis to a different place every time.
POSES = [{NAMES[i]: (-1) ** k * (10.0 * i + 3.0 * k) for i in IDS} for k in range(9)]
POSITION, MOTION = 132, 122  # Present Position; Moving..Present Position (the arrival poll)
#: The shortened pty allowance (see the module notes).
ALLOWANCE_S = 0.1


def cfg(dxl_id):
    return AxisConfig(name=NAMES[dxl_id], bus="arm", id=dxl_id, model="XM430-W350", min_deg=-90.0, max_deg=90.0,
                      max_velocity_deg_s=180.0, max_acceleration_deg_s2=1800.0)


@pytest.fixture
def clock():
    return VirtualClock()


@pytest.fixture
def emu(clock):
    with DynamixelEmulator({i: "XM430-W350" for i in IDS}, clock=clock) as e:
        yield e


def open_bus(emu, clock, allowance_s=None):
    return DynamixelBus(emu.port, BAUD, [cfg(i) for i in IDS], clock=clock, reply_allowance_s=allowance_s)


@pytest.fixture
def bus(emu, clock):
    """The bus at the full pty allowance."""
    with open_bus(emu, clock) as b:
        emu.clear_log()
        yield b
        emu.fault_rates(0.0, 0.0)  # let close() talk to every servo
        emu.fault_rates(0.0, 0.0, dxl_id=3)


@pytest.fixture
def quick_bus(emu, clock):
    """The bus at the shortened allowance, :data:`ALLOWANCE_S`."""
    with open_bus(emu, clock, ALLOWANCE_S) as b:
        emu.clear_log()
        yield b
        emu.fault_rates(0.0, 0.0)
        emu.fault_rates(0.0, 0.0, dxl_id=3)


def sync_reads(emu, address):
    return [k for k in emu.received(p.SYNC_READ) if int.from_bytes(k.params[:2], "little") == address]


def reads(emu, dxl_id=None):
    return [k.id for k in emu.received(p.READ) if dxl_id is None or k.id == dxl_id]


def assert_arrived(bus, emu, got, targets):
    assert got == pytest.approx(targets, abs=0.2)
    for i in IDS:  # where the servos really are, not only what the driver read
        assert emu.peek(i, "Present Position") == angle_to_ticks(bus.axes[NAMES[i]].config, targets[NAMES[i]])


# -- one bad reply in a Sync Read --------------------------------------------------------------------
def test_a_reply_missing_from_a_sync_read_is_read_alone_not_the_whole_sync_read_again(bus, emu):
    emu.set_position(3, 300)
    emu.drop_replies(1, dxl_id=2)
    got = bus.positions_deg()
    assert got == pytest.approx({"j1": 0.0, "j2": 0.0, "j3": 300 * 360 / 4096, "j4": 0.0})
    assert len(sync_reads(emu, POSITION)) == 1 and reads(emu) == [2]  # j3 and j4 answered after j2's silence
    emu.clear_log()
    emu.corrupt_replies(1, dxl_id=1)
    assert bus.positions_deg() == got
    assert len(sync_reads(emu, POSITION)) == 1 and reads(emu) == [1]


# -- seeded fault rates ----------------------------------------------------------------------------------
def test_every_move_completes_with_a_fifth_of_replies_corrupted_and_a_tenth_dropped(quick_bus, emu):
    bus = quick_bus
    emu.fault_rates(corrupt=0.2, drop=0.1, seed=11)
    for targets in POSES:
        assert_arrived(bus, emu, bus.move(targets, 10.0), targets)
    # the faults were there (about 20 drops and 40 corruptions), met by reads alone
    assert emu.replies_dropped >= 5 and emu.replies_corrupted >= 10
    assert set(reads(emu)) == set(IDS)


def test_a_servo_that_never_answers_fails_the_move_naming_it_amid_faults_on_the_others(quick_bus, emu):
    bus = quick_bus
    emu.fault_rates(corrupt=0.3, drop=0.15, seed=12)
    emu.fault_rates(drop=1.0, dxl_id=3)  # j3 is gone; the others lose 45 % of their replies
    with pytest.raises(DeviceTimeoutError) as info:
        bus.move(POSES[0], 10.0)
    message = str(info.value)
    assert message.startswith(f"axis j3 (id 3 on {emu.port}): sync read 14 byte(s) at {MOTION} from ids [1, 2, 3, 4]: "
                              f"no valid reply, nor alone: read 14 byte(s) at {MOTION}:")
    assert message.endswith(f"There is no status packet! after {ATTEMPTS - 1} attempt(s) at 57600 baud")
    assert not any(name in message for name in ("j1", "j2", "j4"))
    assert len(reads(emu, 3)) == ATTEMPTS - 1  # the Sync Read was its first attempt
    assert not emu.received(p.SYNC_WRITE)  # it failed before any goal was sent: nothing moves
    assert [emu.peek(i, "Goal Position") for i in IDS] == [0, 0, 0, 0]
    emu.set_position(3, 512)
    emu.fault_rates(0.0, 0.0, dxl_id=3)  # j3 back, under the bus-wide faults
    assert bus.positions_deg() == pytest.approx({"j1": 0.0, "j2": 0.0, "j3": 45.0, "j4": 0.0})


def test_stop_stops_the_servos_that_answer_and_names_the_one_that_does_not(quick_bus, emu, clock):
    bus = quick_bus
    with emu._lock:  # all four on their way to 2000 ticks (behind the driver's back)
        for i in IDS:
            emu.servo(i)._start_motion(2000, clock.now())
    clock.advance(0.2)
    emu.fault_rates(drop=1.0, dxl_id=3)  # j3 falls silent mid-move
    with pytest.raises(DeviceTimeoutError, match=rf"^axis j3 \(id 3 on {emu.port}\): sync read 4 byte\(s\) at 132"):
        bus.stop()
    # the stop's Sync Write, to all but j3, reaches the servos
    wait_until(lambda: [k for k in emu.received(p.SYNC_WRITE) if k.params[4::5] == bytes([1, 2, 4])],
               "the stop's sync write to reach the servos")
    held = [emu.peek(i, "Goal Position") for i in (1, 2, 4)]
    assert all(0 < g < 2000 for g in held)  # the three that answer hold where they were
    clock.advance(5.0)
    assert [emu.peek(i, "Present Position") for i in (1, 2, 4)] == held
    assert emu.peek(3, "Present Position") == 2000  # the silent one went on (it still listens)


# -- faults from the first reply: opening included ---------------------------------------------------
def test_nine_gonio_moves_each_opening_the_bus_anew_on_a_bus_noisy_from_its_first_reply(clock):
    """What ``gonio move`` does nine times against ``gonio emulate --faults corrupt=0.2,drop=0.1``:
    open the bus (ping, model check, the control-table reads, the torque, mode and profile
    writes), move, read the positions back, close — every reply, from the very first ping on,
    corrupted in one random byte with probability 0.2 or dropped with probability 0.1. With
    the four attempts the link had before the one retry policy, an opening read failed about
    one move in three; with the policy's ten a move fails once in 5 000 (module notes), so
    9/9 does not rest on the seeded sequence."""
    poses = [{"zenith": (-1) ** k * (20.0 + 7.0 * k), "azimuth": (-1) ** k * (35.0 - 4.0 * k)} for k in range(9)]
    faults = ReplyFaults(corrupt=0.2, drop=0.1, seed=1)
    opening_faults = 0
    with dynamixel_bench.two_servos(clock, faults=faults) as emu:
        for targets in poses:
            before = emu.replies_dropped + emu.replies_corrupted
            with dynamixel_bench.zenith_and_azimuth(emu, clock, reply_allowance_s=ALLOWANCE_S) as bus:
                opening_faults += emu.replies_dropped + emu.replies_corrupted - before
                got = bus.move(targets, 10.0)
                assert got == pytest.approx(targets, abs=0.2)
                assert bus.positions_deg() == pytest.approx(targets, abs=0.2)  # verified, as gonio move prints it
                for name, dxl_id in (("zenith", 1), ("azimuth", 2)):  # where the servos really are
                    assert emu.peek(dxl_id, "Present Position") == angle_to_ticks(bus.axes[name].config, targets[name])
        made = emu.packets_out + emu.replies_dropped
        assert emu.replies_dropped > 0.05 * made and emu.replies_corrupted > 0.1 * made  # the faults were there
    # ... and met every opening: some 0.3 x 20 replies of each were spoiled
    assert opening_faults >= 9 * 2


# -- the emulator's fault rates ------------------------------------------------------------------------
def test_fault_rates_are_seeded_and_checked(clock):
    def crc_errors(seed):
        """Which of 60 pings came back with a bad CRC (corruption only: every reply comes)."""
        with DynamixelEmulator({1: "XM430-W350"}, clock=clock) as emu, \
                serial.Serial(emu.port, BAUD, timeout=REPLY_S) as line:
            emu.fault_rates(corrupt=0.5, seed=seed)
            pattern = []
            for _ in range(60):
                line.write(p.build_packet(1, p.PING))
                reply = line.read(14)
                assert len(reply) == 14
                pattern.append(p.crc16(reply[:-2]) != int.from_bytes(reply[-2:], "little"))
            assert sum(pattern) == emu.replies_corrupted
            return pattern
    first = crc_errors(5)
    assert crc_errors(5) == first and 10 < sum(first) < 50
    assert crc_errors(6) != first
    with DynamixelEmulator({1: "XM430-W350"}, clock=clock) as emu:
        for corrupt, drop in ((0.7, 0.4), (-0.1, 0.0), (0.0, float("nan"))):
            with pytest.raises(ValueError, match="must be probabilities"):
                emu.fault_rates(corrupt, drop)


@pytest.mark.parametrize("fault", ["drop", "corrupt"])
def test_ping_all_reads_a_servo_whose_status_reply_was_lost_alone(emu, fault):
    from drivers.dynamixel import ping_all

    emu.set_position(3, 1024)
    (emu.drop_replies if fault == "drop" else emu.corrupt_replies)(1, dxl_id=3)  # in the first Sync Read
    found = ping_all(emu.port, emu.baudrate, IDS)
    assert [s.id for s in found] == list(IDS)  # every servo reported, none taken for absent
    assert all(s.model == "XM430-W350" and s.firmware == 46 for s in found)
    assert next(s for s in found if s.id == 3).position_deg == 90.0
    # one Sync Read per register block, never resent; the servo that missed one read alone
    assert len(emu.received(p.SYNC_READ)) == 3
    assert [k.id for k in emu.received(p.READ)] == [3] and not emu.received(p.PING)
