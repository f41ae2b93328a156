"""The Dynamixel emulator over a real pty, fed raw bytes with pyserial, replies compared byte for byte."""

import pytest
import serial

from simulator.clock import VirtualClock
from simulator.emulators import dynamixel_protocol as p
from simulator.emulators.dynamixel import DynamixelEmulator, SimServo

from ..waiting import REPLY_S
from .dynamixel_wire import NO_REPLY_S, H, ask, silent, status, write


@pytest.fixture
def clock():
    return VirtualClock()


@pytest.fixture
def emu(clock):
    with DynamixelEmulator([SimServo(1, "XM430-W210", firmware=38, position_ticks=166),
                            SimServo(2, "XL430-W250")], clock=clock) as e:
        yield e


@pytest.fixture
def line(emu):
    with serial.Serial(emu.port, 57600, timeout=REPLY_S) as s:  # reads return once the bytes are in
        yield s


# -- the e-manual's byte vectors ---------------------------------------------------------------
def test_ping_reply_is_the_manuals(line):
    assert ask(line, H("FF FF FD 00 01 03 00 01 19 4E"), 14) == H("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")


def test_read_present_position_reply_is_the_manuals(line):
    assert ask(line, H("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"), 15) == \
        H("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0")


def test_write_goal_reply_is_the_plain_status_and_the_goal_is_stored(line, emu):
    assert ask(line, H("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89"), 11) == H("FF FF FD 00 01 04 00 55 00 A1 0C")
    assert emu.peek(1, "Goal Position") == 512


def test_clear_multi_turn_reply_is_the_plain_status(line, emu):
    emu.set_position(1, 4096 * 3 + 100)
    assert ask(line, H("FF FF FD 00 01 08 00 10 01 44 58 4C 22 B1 DC"), 11) == H("FF FF FD 00 01 04 00 55 00 A1 0C")
    assert emu.peek(1, "Present Position") == 100


def test_sync_read_vector_gets_one_status_per_id_in_order(line, emu):
    emu.set_position(2, -5)
    reply = ask(line, H("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA"), 30)
    assert reply == H("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0") + p.build_status(2, 0, (-5).to_bytes(4, "little", signed=True))


def test_sync_write_vector_sets_both_goals_without_reply(line, emu):
    assert silent(emu, line, H("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87"))
    assert (emu.peek(1, "Goal Position"), emu.peek(2, "Goal Position")) == (150, 170)


# -- framing on the wire ----------------------------------------------------------------------
def test_bad_crc_is_dropped_silently_and_the_next_packet_is_answered(line, emu):
    bad = bytearray(H("FF FF FD 00 01 03 00 01 19 4E"))
    bad[-2] ^= 0xFF
    assert silent(emu, line, bytes(bad))
    assert emu.stats()["crc_errors"] == 1
    assert ask(line, H("FF FF FD 00 01 03 00 01 19 4E"), 14)[8] == 0x00


def test_packet_split_across_writes_is_reassembled(line):
    ping = H("FF FF FD 00 01 03 00 01 19 4E")
    line.write(ping[:5])
    line.flush()
    assert ask(line, ping[5:], 14) == H("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")


def test_unstuffed_params_accepted_and_reply_stuffed(line, emu):
    goal = -131073  # little-endian FF FF FD FF: a header inside the parameters
    write(line, 2, 64, b"\x00")
    write(line, 2, 11, b"\x04")  # extended position mode allows this goal
    raw = p.build_packet(2, p.WRITE, b"\x74\x00" + goal.to_bytes(4, "little", signed=True), stuffing=False)
    assert b"\xff\xff\xfd\xff" in raw
    assert ask(line, raw, 11)[8] == 0
    assert emu.peek(2, "Goal Position") == goal
    emu.set_position(2, goal)
    reply = ask(line, p.build_packet(2, p.READ, b"\x84\x00\x04\x00"), 16)
    assert reply == p.build_status(2, 0, goal.to_bytes(4, "little", signed=True))
    assert b"\xff\xff\xfd\xfd" in reply and int.from_bytes(reply[5:7], "little") == 9


def test_baud_mismatch_is_not_heard(emu):
    with serial.Serial(emu.port, 115200, timeout=REPLY_S) as other:
        assert silent(emu, other, H("FF FF FD 00 01 03 00 01 19 4E"))


def test_broadcast_read_gets_no_reply_and_unknown_id_none(line, emu):
    assert silent(emu, line, p.build_packet(0xFE, p.READ, b"\x84\x00\x04\x00"))
    assert silent(emu, line, p.build_packet(9, p.PING))


def test_broadcast_ping_answers_in_id_order(line):
    line.write(p.build_packet(0xFE, p.PING))
    replies = p.PacketParser().feed(line.read(28))
    assert [(k.id, k.params) for k in replies] == [(1, b"\x00\x06\x04\x26"), (2, b"\x00\x24\x04\x2e")]


def test_bulk_read_and_bulk_write(line, emu):
    line.write(p.build_packet(0xFE, p.BULK_WRITE, b"\x01\x41\x00\x01\x00\x01" + b"\x02\x70\x00\x04\x00" + (7).to_bytes(4, "little")))
    line.write(p.build_packet(0xFE, p.BULK_READ, b"\x01\x41\x00\x01\x00" + b"\x02\x70\x00\x04\x00"))
    replies = p.PacketParser().feed(line.read(12 + 15))
    assert [(k.id, k.params) for k in replies] == [(1, b"\x00\x01"), (2, b"\x00\x07\x00\x00\x00")]


def test_reg_write_takes_effect_on_action(line, emu):
    assert status(line, 1, p.REG_WRITE, b"\x41\x00\x01").params == b"\x00"
    assert emu.peek(1, "LED") == 0 and emu.peek(1, "Registered Instruction") == 1
    assert silent(emu, line, p.build_packet(0xFE, p.ACTION))
    assert emu.peek(1, "LED") == 1 and emu.peek(1, "Registered Instruction") == 0


def test_unknown_instruction_answers_instruction_error(line):
    assert status(line, 1, 0x7F).params == bytes([p.ERR_INSTRUCTION])


# -- time: return delay, wire time, motion ---------------------------------------------------------
def test_return_delay_and_wire_time_pass_on_the_virtual_clock(clock):
    with DynamixelEmulator({1: "XM430-W350"}, clock=clock, pace=False) as emu, \
            serial.Serial(emu.port, 57600, timeout=REPLY_S) as line:
        t0 = clock.now()
        ask(line, H("FF FF FD 00 01 03 00 01 19 4E"), 14)
        assert clock.now() - t0 == pytest.approx(250 * 2e-6)
        emu.poke(1, "Return Delay Time", 0)
        t0 = clock.now()
        ask(line, H("FF FF FD 00 01 03 00 01 19 4E"), 14)
        assert clock.now() - t0 == 0
    with DynamixelEmulator({1: "XM430-W350"}, clock=clock) as emu, \
            serial.Serial(emu.port, 57600, timeout=REPLY_S) as line:
        t0 = clock.now()
        ask(line, H("FF FF FD 00 01 03 00 01 19 4E"), 14)
        assert clock.now() - t0 == pytest.approx(500e-6 + (10 + 14) * 10 / 57600)


# -- fault injection and counters ---------------------------------------------------------------------
def test_drop_corrupt_and_delay_replies(line, emu):
    ping = H("FF FF FD 00 01 03 00 01 19 4E")
    emu.drop_replies(1, dxl_id=1)
    assert silent(emu, line, ping)
    emu.corrupt_replies(1)
    bad = ask(line, ping, 14)
    assert len(bad) == 14 and p.crc16(bad[:-2]) != int.from_bytes(bad[-2:], "little")
    emu.delay_replies(10 * NO_REPLY_S)  # far later than the listening: a slow machine only delays it more
    assert silent(emu, line, ping)
    assert line.read(14) == H("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")
    stats = emu.stats()
    assert stats["replies_dropped"] == 1 and stats["packets_in"] == 3 and stats["packets_out"] == 2


def test_counters_count_packets_and_bytes(line, emu):
    ask(line, H("FF FF FD 00 01 03 00 01 19 4E"), 14)
    ask(line, H("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA"), 30)
    assert emu.stats() == {"packets_in": 2, "packets_out": 3, "bytes_in": 26, "bytes_out": 44,
                           "crc_errors": 0, "replies_dropped": 0}
    assert [k.instruction for k in emu.received()] == [p.PING, p.SYNC_READ]
    assert len(emu.sent()) == 3


def test_duplicate_ids_and_bad_baud_rejected(clock):
    with pytest.raises(ValueError, match="duplicate"):
        DynamixelEmulator([SimServo(1), SimServo(1)], clock=clock)
    with pytest.raises(ValueError, match="baud rate 12345"):
        DynamixelEmulator({1: "XM430-W350"}, baudrate=12345, clock=clock)
