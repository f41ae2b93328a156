"""What every line instrument shares (drivers/line_instrument.py): its label, its timeouts, and closing
that makes it safe then closes the port even when that fails; over a real pty."""

from __future__ import annotations

import logging
import time

import pytest

from drivers.errors import HardwareFault, NotConnectedError
from drivers.line_instrument import MIN_LEFT_S, LineInstrument

from ..waiting import REPLY_S
from .line_devices import FarEnd


class Probe(LineInstrument):
    """A minimal instrument: closing sends ``SAFE`` (or fails, when told to)."""

    kind = "probe"

    def __init__(self, port: str, *, fail_safe: bool = False, **kw) -> None:
        self.fail_safe, self.made_safe = fail_safe, 0
        super().__init__(port, name="p1", **kw)

    def _make_safe(self) -> None:
        self.made_safe += 1
        self._line.write_line("SAFE")
        if self.fail_safe:
            raise HardwareFault(self.device, "shutter stuck open")


@pytest.fixture(autouse=True)
def lock_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("GONIO_LOCK_DIR", str(tmp_path / "locks"))


@pytest.fixture
def far():
    with FarEnd() as f:
        yield f


def test_the_label_names_kind_name_and_port(far):
    with Probe(far.port, timeout_s=2) as probe:
        assert probe.device == f"probe p1 ({far.port})" == Probe.label("p1", far.port)
        assert LineInstrument.label("x", "COM3") == "instrument x (COM3)"
        assert repr(probe) == f"Probe({far.port!r}, name='p1')"
        assert probe.timeout_s == 2.0 and isinstance(probe.timeout_s, float)


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), float("inf")])
def test_a_bad_default_timeout_is_refused_before_the_port_opens(far, bad):
    with pytest.raises(ValueError, match=rf"^probe p1 \({far.port}\): timeout_s .* must be a finite number of seconds > 0$"):
        Probe(far.port, timeout_s=bad)
    with Probe(far.port):  # nothing was left holding the port
        pass
    assert far.wait_for(b"SAFE\n") == b"SAFE\n"  # only the second one ever sent anything


def test_a_call_s_timeout_or_the_default_and_the_time_left_before_a_deadline(far):
    with Probe(far.port, timeout_s=3.0) as probe:
        assert probe._timeout(None) == 3.0 and probe._timeout(0.5) == 0.5
        with pytest.raises(ValueError, match="timeout_s -2 must be"):
            probe._timeout(-2)
        before = time.monotonic()
        deadline = probe._deadline(1.0)
        assert before + 1.0 <= deadline <= time.monotonic() + 1.0
        assert 0.0 < probe._left(deadline) <= 1.0
        # a spent budget still hands the line a valid timeout, so it ends in a clean timeout error
        assert probe._left(time.monotonic() - 5.0) == MIN_LEFT_S


def test_closing_makes_it_safe_once_then_closes_the_port(far):
    probe = Probe(far.port, terminator="\r\n")
    probe.close()
    probe.close()  # idempotent: a closed instrument sends nothing
    assert probe.made_safe == 1 and not probe._line.is_open
    assert far.wait_for(b"SAFE\r\n") == b"SAFE\r\n"
    with Probe(far.port) as again:  # the port is free again
        assert again._line.is_open


def test_a_failure_to_make_it_safe_still_closes_the_port_and_is_raised(far):
    probe = Probe(far.port, fail_safe=True)
    with pytest.raises(HardwareFault, match="shutter stuck open"):
        probe.close()
    assert not probe._line.is_open
    probe.close()  # nothing more to do, nothing raised
    assert probe.made_safe == 1


def test_leaving_a_block_on_an_error_closes_and_the_original_error_wins(far, caplog):
    with caplog.at_level(logging.ERROR), pytest.raises(KeyError, match="the run's own error"):
        with Probe(far.port, fail_safe=True) as probe:
            raise KeyError("the run's own error")
    assert probe.made_safe == 1 and not probe._line.is_open
    assert f"probe p1 ({far.port}): could not leave the device safe" in caplog.text


def test_release_closes_the_port_and_leaves_the_instrument_as_it_is(far):
    probe = Probe(far.port)
    probe._line.write_line("MARK")
    far.wait_for(b"MARK\n")
    probe.release()
    probe.release()
    probe.close()  # already closed: not made safe after all
    assert probe.made_safe == 0 and not probe._line.is_open
    assert bytes(far.received) == b"MARK\n"


def test_a_missing_port_is_not_connected_naming_the_instrument(tmp_path):
    with pytest.raises(NotConnectedError, match=r"^probe p1 \(.*ttyUSB-none\): cannot open serial port"):
        Probe(str(tmp_path / "ttyUSB-none"), timeout_s=REPLY_S)
