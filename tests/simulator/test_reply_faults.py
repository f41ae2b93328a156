"""Reply faults (simulator/emulators/reply_faults.py): the seeded model on its own, its draws replayed
byte for byte against the Dynamixel emulator over a real pty, and the --faults text it is parsed from."""

import re

import pytest
import serial

from simulator.clock import VirtualClock
from simulator.emulators import dynamixel_protocol as p
from simulator.emulators.dynamixel import DynamixelEmulator, SimServo
from simulator.emulators.reply_faults import KINDS, FaultDraws, ReplyFaults, parse_faults

from ..waiting import REPLY_S
from .dynamixel_wire import NO_REPLY_S

#: A status packet of the length a ping's reply has (14 bytes).
REPLY = p.build_status(1, 0, bytes([0x26, 0x04, 0x2E]))


@pytest.fixture
def clock():
    return VirtualClock()


def test_reply_faults_act_from_the_first_reply_on_each_byte_and_as_the_seeded_model_says(clock):
    """With ``faults`` the very first reply is already subject to them, and each reply is
    what the model's own seeded draws make of it: dropped, one byte anywhere changed (so its
    CRC fails), or cut short. Replaying the model's draws predicts every byte the emulator
    sends: the faults know nothing of who asks or why."""
    faults = ReplyFaults(corrupt=0.3, drop=0.1, truncate=0.1, seed=4)
    model = faults.draws()
    with DynamixelEmulator([SimServo(1, "XM430-W350")], clock=clock, faults=faults) as emu, \
            serial.Serial(emu.port, 57600, timeout=REPLY_S) as line:
        good = p.build_status(1, 0, emu.servo(1).get("Model Number").to_bytes(2, "little")
                              + bytes([emu.servo(1).get("Firmware Version")]))
        kinds, where = [], set()
        for _ in range(80):
            kind = model.kind()
            expected = model.apply(kind, good) if kind else good
            line.write(p.build_packet(1, p.PING))
            assert line.read(len(expected)) == expected
            if len(expected) < len(good):  # dropped or cut short: nothing more comes
                line.timeout = NO_REPLY_S
                assert line.read(1) == b""
                line.timeout = REPLY_S
            if kind == "corrupt":
                diff = [k for k in range(len(good)) if expected[k] != good[k]]
                assert len(diff) == 1 and p.crc16(expected[:-2]) != int.from_bytes(expected[-2:], "little")
                where.add(diff[0])
            if kind == "truncate":
                assert 0 < len(expected) < len(good) and good.startswith(expected)
            kinds.append(kind)
        assert kinds[0] is not None  # this seed spoils the very first reply: the model was in force
        assert emu.replies_dropped == kinds.count("drop") > 0
        assert emu.replies_corrupted == kinds.count("corrupt") > 10
        assert emu.replies_truncated == kinds.count("truncate") > 0
        assert min(where) < len(good) - 2  # not only the CRC: headers, ids, lengths, parameters
        emu.fault_rates(0.0, 0.0)  # fault_rates switches the bus-wide model off, as it sets one
        line.write(p.build_packet(1, p.PING))
        assert line.read(len(good)) == good


def test_reply_faults_are_checked_and_parsed_as_gonio_emulate_takes_them():
    assert parse_faults("corrupt=0.2,drop=0.1") == ReplyFaults(corrupt=0.2, drop=0.1, seed=0)
    assert parse_faults(" drop=0.5 , truncate=0.25, seed=7") == ReplyFaults(drop=0.5, truncate=0.25, seed=7)
    assert parse_faults("corrupt=0.2,drop=0.1").describe() == "corrupt=0.2,drop=0.1,seed=0"
    for text, why in (("corrupt=2", "corrupt must be a probability between 0 and 1, got '2'"),
                      ("corrupt=0.7,drop=0.4", "must be probabilities adding up to at most 1"),
                      ("noise=0.1", "KEY one of corrupt, drop, truncate, seed"),
                      ("drop", "expected KEY=VALUE pairs"),
                      ("drop=0.1,drop=0.2", "drop is given twice"),
                      ("seed=x", "seed must be an integer"),
                      ("drop=nan", "drop must be a probability")):
        with pytest.raises(ValueError, match=r"^--faults '.*': .*" + re.escape(why)):
            parse_faults(text)
    with pytest.raises(ValueError, match="must be probabilities"):
        ReplyFaults(corrupt=-0.1)


def test_the_draws_are_the_seed_s_and_their_kinds_come_at_the_rates_asked():
    model = ReplyFaults(corrupt=0.2, drop=0.1, truncate=0.05, seed=3)
    n = 20_000
    kinds = [model.draws().kind() for _ in range(3)]
    assert kinds[0] == kinds[1] == kinds[2]  # a fresh stream of one seed starts alike
    draws = model.draws()
    seq = [draws.kind() for _ in range(n)]
    again = model.draws()
    assert [again.kind() for _ in range(n)] == seq
    for kind, rate in (("corrupt", 0.2), ("drop", 0.1), ("truncate", 0.05), (None, 0.65)):
        # binomial: within 6 standard deviations (a false failure once in 10^9)
        assert abs(seq.count(kind) - n * rate) <= 6 * (n * rate * (1 - rate)) ** 0.5, kind
    other = ReplyFaults(corrupt=0.2, drop=0.1, truncate=0.05, seed=4).draws()
    assert [other.kind() for _ in range(200)] != seq[:200]


def test_a_model_without_faults_never_draws_one():
    draws = ReplyFaults().draws()
    assert not ReplyFaults().active and ReplyFaults().describe() == "none"
    assert all(draws.kind() is None for _ in range(1000))


def test_corruption_changes_exactly_one_byte_anywhere_and_truncation_keeps_a_proper_prefix():
    draws = FaultDraws(ReplyFaults(corrupt=1.0, seed=8), seed=8)
    where = set()
    for _ in range(500):
        out = draws.apply("corrupt", REPLY)
        diff = [k for k in range(len(REPLY)) if out[k] != REPLY[k]]
        assert len(out) == len(REPLY) and len(diff) == 1
        where.add(diff[0])
    assert where == set(range(len(REPLY)))  # header, id, length, error, parameters and CRC alike
    lengths = set()
    for _ in range(500):
        out = draws.apply("truncate", REPLY)
        assert 1 <= len(out) < len(REPLY) and REPLY.startswith(out)
        lengths.add(len(out))
    assert lengths == set(range(1, len(REPLY)))


@pytest.mark.parametrize("kind", KINDS)
def test_a_dropped_reply_and_any_fault_of_nothing_or_of_one_byte_put_at_most_that_on_the_wire(kind):
    draws = ReplyFaults(seed=1).draws()
    assert draws.apply(kind, b"") == b""
    one = draws.apply(kind, b"\x55")
    if kind == "corrupt":
        assert len(one) == 1 and one != b"\x55"  # another value, never the same one
    else:
        assert one == b""  # a one-byte reply cut short leaves nothing
    if kind == "drop":
        assert draws.apply(kind, REPLY) == b""


def test_an_unknown_kind_and_bad_models_are_refused_naming_what_is_wrong():
    with pytest.raises(ValueError, match=r"unknown fault kind 'flip'; expected one of \('drop', 'corrupt', 'truncate'\)"):
        ReplyFaults(seed=1).draws().apply("flip", REPLY)
    with pytest.raises(ValueError, match="seed True must be an integer"):
        ReplyFaults(drop=0.1, seed=True)
    with pytest.raises(ValueError, match="seed 1.5 must be an integer"):
        ReplyFaults(drop=0.1, seed=1.5)
    for rates in ({"drop": float("nan")}, {"truncate": 1.5}, {"corrupt": True}, {"corrupt": 0.5, "drop": 0.3, "truncate": 0.3}):
        with pytest.raises(ValueError, match="must be probabilities adding up to at most 1"):
            ReplyFaults(**rates)
    assert ReplyFaults(corrupt=0.5, drop=0.25, truncate=0.25).active  # exactly 1 is allowed
