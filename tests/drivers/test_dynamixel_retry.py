"""The one retry policy (drivers.dynamixel.retry): its loop, and every transaction going through it.

The loop is checked on its own with scripted SDK results; the rest through the real driver and
SDK against the emulator over a pty: the opening's ping and control-table reads get the same
attempts as a move's reads, and a reboot (not idempotent) is never sent twice for one lost status.
"""

import pytest
from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS, COMM_TX_FAIL

from drivers.dynamixel.retry import ATTEMPTS, QUIET_S, WIRE_SETTLE_S, RetryPolicy
from simulator.clock import VirtualClock
from simulator.emulators import dynamixel_protocol as p
from simulator.emulators.dynamixel_servo import OVERLOAD

from .dynamixel_bench import two_servos, zenith_and_azimuth


def scripted(results):
    """An SDK exchange that answers ``results`` in turn; the calls it got."""
    calls = []

    def attempt():
        calls.append(results[len(calls)])
        return "value", calls[-1], 0
    return attempt, calls


# -- the loop --------------------------------------------------------------------------------------
def test_attempts_fail_less_often_than_once_in_100_000_at_30_percent_lost():
    assert 0.3 ** ATTEMPTS < 1e-5 <= 0.3 ** (ATTEMPTS - 1)  # the least such count


def test_the_loop_retries_timeouts_and_garbage_draining_between_and_stops_at_success():
    attempt, calls = scripted([COMM_RX_TIMEOUT, COMM_RX_CORRUPT, COMM_SUCCESS, COMM_SUCCESS])
    drained = []
    value, result, err, n = RetryPolicy().run(attempt, drained.append, what="read")
    assert (value, result, n) == ("value", COMM_SUCCESS, 3) and drained == [COMM_RX_TIMEOUT, COMM_RX_CORRUPT]


def test_the_loop_gives_up_after_its_attempts_and_never_retries_what_is_not_a_reply_fault():
    attempt, calls = scripted([COMM_RX_CORRUPT] * 20)
    *_, result, _, n = RetryPolicy(attempts=4).run(attempt, lambda r: None)
    assert (result, n, len(calls)) == (COMM_RX_CORRUPT, 4, 4)
    attempt, calls = scripted([COMM_RX_TIMEOUT] * 20)
    assert RetryPolicy().run(attempt, lambda r: None, attempts=2)[3] == 2  # a caller's own count
    attempt, calls = scripted([COMM_TX_FAIL, COMM_SUCCESS])
    assert RetryPolicy().run(attempt, lambda r: None)[1:] == (COMM_TX_FAIL, 0, 1)


def test_silence_waits_a_reply_window_before_draining_garbage_only_its_tail():
    policy = RetryPolicy(allowance_s=0.25)
    assert policy.wait_before_drain_s(COMM_RX_TIMEOUT) == policy.settle_s == pytest.approx(WIRE_SETTLE_S + 0.25)
    assert policy.wait_before_drain_s(COMM_RX_CORRUPT) == QUIET_S


def test_retries_and_attempts_are_checked():
    assert RetryPolicy.with_retries(None).attempts == ATTEMPTS and RetryPolicy.with_retries(0).attempts == 1
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="retries"):
            RetryPolicy.with_retries(bad)
    with pytest.raises(ValueError, match="attempts 0 must be an integer >= 1"):
        RetryPolicy(attempts=0)


# -- every transaction through it, opening included ----------------------------------------------------
@pytest.fixture
def clock():
    return VirtualClock()


@pytest.fixture
def emu(clock):
    with two_servos(clock) as e:
        yield e


def spoil(emu, monkeypatch, wanted, fault, count):
    """``fault`` ("drop_replies", "corrupt_replies") the replies to the next ``count`` packets
    for which ``wanted(packet)`` holds (a reply is spoiled as it is made, so the instruction
    itself is carried out); returns the list of the packets met."""
    handle, met = emu._handle, []

    def spoiling(packet, line_baud):
        if wanted(packet) and len(met) < count:
            met.append(packet)
            getattr(emu, fault)(1, dxl_id=packet.id)
        return handle(packet, line_baud)
    monkeypatch.setattr(emu, "_handle", spoiling)
    return met


def test_the_opening_ping_and_control_table_reads_get_the_policy_s_attempts(emu, clock, monkeypatch):
    """The two failures a lab user met at connection time (issue 21), each now met by the
    same attempts as any read: the first ping's replies dropped, and the read of Velocity
    Limit..Shutdown (20 bytes at 44) garbled, ATTEMPTS - 1 times in a row."""
    pings = spoil(emu, monkeypatch, lambda k: k.instruction == p.PING and k.id == 1, "drop_replies", ATTEMPTS - 1)
    with zenith_and_azimuth(emu, clock, reply_allowance_s=0.1) as bus:
        assert len(pings) == ATTEMPTS - 1 and len(emu.received(p.PING)) == ATTEMPTS + 1  # id 2: one ping
        assert bus.move({"zenith": 10.0}, 5.0) == pytest.approx({"zenith": 10.0}, abs=0.2)
    limits = spoil(emu, monkeypatch, lambda k: k.instruction == p.READ and k.params[:2] == (44).to_bytes(2, "little")
                   and k.id == 2, "corrupt_replies", ATTEMPTS - 1)
    emu.clear_log()
    with zenith_and_azimuth(emu, clock, reply_allowance_s=0.1) as bus:
        assert len(limits) == ATTEMPTS - 1
        assert bus.move({"azimuth": -10.0}, 5.0) == pytest.approx({"azimuth": -10.0}, abs=0.2)
    assert emu.replies_dropped == emu.replies_corrupted == ATTEMPTS - 1


def test_a_reboot_whose_status_is_lost_is_not_sent_again(emu, clock, monkeypatch):
    """A reboot is not idempotent: its lost status is not retried (a retry would meet a
    booting servo, or reboot it twice); the ping and the registers read after it show it took."""
    with zenith_and_azimuth(emu, clock) as bus:
        spoil(emu, monkeypatch, lambda k: k.instruction == p.REBOOT, "drop_replies", 1)
        emu.latch_on_next_move(1, OVERLOAD)
        assert bus.move({"zenith": 40.0}, 10.0) == pytest.approx({"zenith": 40.0}, abs=0.2)
        assert len(emu.received(p.REBOOT)) == 1 and [r.axis for r in bus.recoveries] == ["zenith"]


def test_a_reboot_that_never_arrived_is_sent_once_more(emu, clock, monkeypatch):
    """No status and the error still latched after it: the reboot may have been lost on its
    way, so it earns one more (and only then does the error count as persisting)."""
    handle, swallowed = emu._handle, []

    def losing_the_first_reboot(packet, line_baud):
        if packet.instruction == p.REBOOT and not swallowed:
            swallowed.append(packet)
            return []  # as if the packet never reached the servo
        return handle(packet, line_baud)
    with zenith_and_azimuth(emu, clock) as bus:
        monkeypatch.setattr(emu, "_handle", losing_the_first_reboot)
        emu.latch_on_next_move(1, OVERLOAD)
        assert bus.move({"zenith": 40.0}, 10.0) == pytest.approx({"zenith": 40.0}, abs=0.2)
        assert len(swallowed) == 1 and len(emu.received(p.REBOOT)) == 2
        assert emu.peek(1, "Hardware Error Status") == 0
