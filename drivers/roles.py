"""Hardware roles: one small typed interface per capability (after ophyd's).

Real drivers and simulated devices satisfy these protocols side by side; neither inherits the
other. Every blocking call takes ``timeout_s``. Every device is a context manager whose
``close()`` leaves the hardware safe: servos stopped, then torque off or parked as
configured; the light off.

What a device is, is asked by type: ``isinstance(det, Camera)``, ``isinstance(det, Detector)``
(a meter), ``isinstance(det, Integrating)`` (its integration time can be set) — the
protocols are runtime-checkable — never by probing for one method or another.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Protocol, runtime_checkable

if TYPE_CHECKING:  # annotations only: a photocell bench never needs numpy here
    import numpy as np


@dataclass(frozen=True)
class Reading:
    """One detector reading.

    value: the reading in ``unit`` (``"A"`` for a picoammeter, ``"W"`` for a power meter).
    time_s: host monotonic (or virtual) time at which the reading completed.
    meta: anything else the device reports (range, NPLC, device timestamp, status).
    """

    value: float
    unit: str
    time_s: float
    meta: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Frame:
    """A linear image from a camera: ``data`` (H, W) or (H, W, C), float, proportional to exposure."""

    data: np.ndarray
    exposure_s: float
    gain: float
    time_s: float
    meta: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class RawCapture:
    """A raw file written by a camera; decoding belongs to ``processing``."""

    path: Path
    exposure_s: float
    time_s: float
    meta: Mapping[str, Any] = field(default_factory=dict)


@runtime_checkable
class Axis(Protocol):
    """One rotary joint, in degrees at the joint (after gear ratio and zero offset)."""

    name: str
    min_deg: float
    max_deg: float

    def check(self, target_deg: float) -> None:
        """Raise :class:`~drivers.errors.LimitError` if ``target_deg`` is not allowed; never moves."""

    def position_deg(self, timeout_s: float = 1.0) -> float:
        """The read-back position."""

    def setpoint_deg(self) -> float | None:
        """The last commanded target, or None before the first move."""

    def move_to(self, target_deg: float, timeout_s: float) -> float:
        """Move, wait for arrival, verify; return the read-back position."""

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop where it is (goal := present position)."""

    def close(self) -> None: ...
    def __enter__(self) -> "Axis": ...
    def __exit__(self, *exc: object) -> None: ...


@runtime_checkable
class AxisGroup(Protocol):
    """Several axes that move together (one bus, or a simulated gantry)."""

    axes: Mapping[str, Axis]

    def check(self, targets_deg: Mapping[str, float]) -> None:
        """Raise for an unknown axis or a target outside its limits; never moves."""

    def move(self, targets_deg: Mapping[str, float], timeout_s: float) -> dict[str, float]:
        """Move the named axes simultaneously; return their read-back positions."""

    def positions_deg(self, timeout_s: float = 1.0) -> dict[str, float]: ...
    def stop(self, timeout_s: float = 1.0) -> None: ...
    def park(self, timeout_s: float) -> dict[str, float]: ...
    def close(self) -> None: ...
    def __enter__(self) -> "AxisGroup": ...
    def __exit__(self, *exc: object) -> None: ...


@runtime_checkable
class ReportsServoStatus(Protocol):
    """Axes that report each servo's state (the Dynamixel bus): ``temperature_C`` among the
    attributes of each entry; the runner journals the temperatures with every row."""

    def status(self, timeout_s: float = 1.0) -> Mapping[str, Any]: ...


@runtime_checkable
class Detector(Protocol):
    """A photocell behind a meter (picoammeter, power meter)."""

    name: str

    def identify(self, timeout_s: float = 1.0) -> str: ...

    def read(self, timeout_s: float) -> Reading:
        """One reading; raises :class:`~drivers.errors.OverRangeError` when over range."""

    def close(self) -> None: ...
    def __enter__(self) -> "Detector": ...
    def __exit__(self, *exc: object) -> None: ...


@runtime_checkable
class Integrating(Protocol):
    """A detector whose integration time can be set: the campaign's exposure on a meter.

    The Keithley 6485 (NPLC), the Newport 1830-C (its averaging filter) and the simulated
    photocell have it; the runner sets it before anything moves and journals what was set.
    """

    def set_integration_s(self, seconds: float) -> float | None:
        """Set the integration time of the following readings [s]; return the time actually
        set, as read back (None: exactly ``seconds``). Outside the meter's range:
        :class:`~drivers.errors.LimitError`, naming the allowed range; nothing is sent."""


@runtime_checkable
class Camera(Protocol):
    """A camera delivering linear frames (``Frame``) or raw files (``RawCapture``)."""

    name: str

    def set_exposure(self, exposure_s: float, gain: float, timeout_s: float) -> tuple[float, float]:
        """Set and read back exposure and gain; raise when the device ignores them."""

    def capture(self, exposure_s: float, timeout_s: float, frames: int = 1) -> Frame | RawCapture: ...

    def close(self) -> None: ...
    def __enter__(self) -> "Camera": ...
    def __exit__(self, *exc: object) -> None: ...


@runtime_checkable
class LightSource(Protocol):
    """The lamp, possibly behind a shutter; ``off`` is what dark measurements need."""

    name: str

    def on(self, timeout_s: float = 1.0) -> None: ...
    def off(self, timeout_s: float = 1.0) -> None: ...
    def is_on(self, timeout_s: float = 1.0) -> bool: ...
    def close(self) -> None: ...
    def __enter__(self) -> "LightSource": ...
    def __exit__(self, *exc: object) -> None: ...
