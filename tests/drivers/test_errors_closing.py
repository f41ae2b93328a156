"""Every device leaves a ``with`` block the same way: ClosesSafely, around its own close()."""

from __future__ import annotations

import logging

import pytest

from drivers.errors import ClosesSafely, HardwareFault


def device_classes():
    from drivers.cameras.gphoto2 import GPhoto2Camera
    from drivers.cameras.opencv import OpenCVCamera
    from drivers.cameras.raw_folder import RawFolderCamera
    from drivers.dynamixel.axis import DynamixelAxis
    from drivers.dynamixel.bus import DynamixelBus
    from drivers.keithley6485 import Keithley6485
    from drivers.light import AlwaysOnLight, SerialShutter
    from drivers.newport1830c import Newport1830C

    return [Keithley6485, Newport1830C, SerialShutter, AlwaysOnLight, OpenCVCamera, GPhoto2Camera,
            RawFolderCamera, DynamixelBus, DynamixelAxis]


@pytest.mark.parametrize("cls", device_classes(), ids=lambda c: c.__name__)
def test_every_device_closes_through_closes_safely(cls):
    assert issubclass(cls, ClosesSafely)
    assert cls.__exit__ is ClosesSafely.__exit__  # no device writes its own
    assert cls.close is not ClosesSafely.close  # each keeps its own close actions


class Failing(ClosesSafely):
    device = "fake device"

    def __init__(self, error: Exception | None = None):
        self.error, self.closed = error, 0

    def close(self) -> None:
        self.closed += 1
        if self.error is not None:
            raise self.error


def test_a_clean_block_closes_and_a_closing_error_is_raised():
    with Failing() as d:
        pass
    assert d.closed == 1
    with pytest.raises(HardwareFault, match="stuck"):
        with Failing(HardwareFault("fake device", "stuck")):
            pass


def test_the_original_error_wins_and_the_closing_error_is_logged(caplog):
    d = Failing(HardwareFault("fake device", "stuck"))
    with caplog.at_level(logging.ERROR), pytest.raises(KeyError, match="original"):
        with d:
            raise KeyError("original")
    assert d.closed == 1
    assert "fake device: could not leave the device safe" in caplog.text and "stuck" in caplog.text


def test_a_closing_error_that_is_no_device_error_is_not_hidden():
    with pytest.raises(RuntimeError, match="bug") as info:
        with Failing(RuntimeError("bug")):
            raise KeyError("original")
    assert isinstance(info.value.__context__, KeyError)
