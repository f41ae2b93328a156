"""Hardware roles: one small typed interface per capability (after ophyd's).

Real drivers and simulated devices satisfy these protocols side by side; neither inherits the
other. Every blocking call takes ``timeout_s``. Every device is a context manager whose
``close()`` leaves the hardware safe: servos stopped, then torque off or parked as
configured; the light off.

What a device is, is asked by type: ``isinstance(det, Camera)``, ``isinstance(det, Detector)``
(a meter), ``isinstance(det, Integrating)`` (its integration time can be set),
``isinstance(det, BufferedDetector)`` (it streams timed readings back to back, for fly
scans) — the protocols are runtime-checkable — never by probing for one method or another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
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


def _numpy() -> ModuleType:
    """numpy, imported when buffered readings are made: ``gonio status --rig`` starts without it."""
    import numpy

    return numpy


def _no_status() -> "np.ndarray":
    np = _numpy()
    return np.zeros(0, dtype=np.int64)


@dataclass(frozen=True)
class BufferedReadings:
    """Readings taken back to back at a fixed interval (:meth:`BufferedDetector.read_buffered`).

    The Keithley 6485 takes them on its own arm timer into its buffer, with its own
    timestamps; the Newport 1830-C, which has no buffer, answers one query per reading and
    the driver timestamps each round trip. The fields mean the same for both:

    values : ndarray
        One reading per entry, in ``unit`` (``"A"`` or ``"W"``).
    t_s : ndarray
        Seconds from the first reading (``t_s[0] == 0``): the instrument's timestamps, or
        the driver's estimates of each reading's end (see ``t0_s``).
    unit : str
    status : ndarray of int
        Each reading's status word (the Keithley's) or byte (the Newport's ``Q?``).
    interval_s : float
        The requested interval between readings.
    host_time_s : float
        The driver's clock when the run started (the Keithley's ``INIT``, the Newport's
        first query).
    t0_s : float or None
        The driver's clock at ``t_s == 0``, i.e. the *end* of the first reading's
        integration window, as well as the driver knows it (None: unknown, take
        ``host_time_s``). Reading ``k`` integrated over ``[t0_s + t_s[k] - integration_s,
        t0_s + t_s[k]]``; this is what a fly scan matches against the streamed positions.
    integration_s : float
        The window each reading averages the input over [s] (0: unknown).
    time_uncertainty_s : float
        Half-width of the interval that holds each window's end, on the driver's clock
        (the Keithley: the ``INIT``'s transfer; the Newport: a sample period and a round trip).
    suspect : ndarray of bool, optional
        Readings the instrument itself flagged as not to be trusted (the Newport's *busy*:
        auto-ranging or powering up while it sampled); None: none flagged. A fly scan's
        reduction leaves them out.
    meta : dict
        Anything else the instrument reports (range, NPLC, filter ...).
    """

    values: "np.ndarray"
    t_s: "np.ndarray"
    unit: str = "A"
    status: "np.ndarray" = field(default_factory=_no_status)
    interval_s: float = 0.0
    host_time_s: float = 0.0
    meta: dict = field(default_factory=dict)
    t0_s: float | None = None
    integration_s: float = 0.0
    time_uncertainty_s: float = 0.0
    suspect: "np.ndarray | None" = None

    def __len__(self) -> int:
        return len(self.values)

    def end_times_s(self) -> "np.ndarray":
        """Each reading's window end on the driver's clock: ``t0_s + t_s``."""
        t0 = self.host_time_s if self.t0_s is None else self.t0_s
        return t0 + _numpy().asarray(self.t_s, dtype=float)


#: A real meter's buffered reading interval over its integration window [s], before rounding
#: up to whole milliseconds: the Keithley's arm timer must not be shorter than the integration.
BUFFERED_MARGIN_S = 0.001


@dataclass(frozen=True)
class DetectorTiming:
    """How long a detector's captures take, known from the rig file alone (no device opened):
    what the planner estimates a capture with and a fly scan paces its readings by.

    Each driver class describes its own (``Keithley6485.timing(options)``, ...); the one
    lookup by driver name is :func:`drivers.detector_timing.detector_timing`. A meter whose
    integration is not simply the exposure subclasses this (the Newport's averaging filter).

    readout_s : float
        Seconds each capture costs beyond the time it integrates over (the reply's transfer,
        a camera's readout and download).
    trigger_latency_s : float
        From the host's start of a buffered run to the start of the first integration: the
        Keithley's ``INIT`` on the wire (0: none, or not known).
    readback_s_per_reading : float
        Wire time of one buffered reading read back after its run (the Keithley sends its
        buffer with ``TRAC:DATA?``); 0 where readings come back as they are taken.
    streams_buffered : bool
        It takes timed readings back to back (:class:`BufferedDetector`): a fly scan can use it.
    camera : bool
        It takes images (frames or raw files), not readings.
    back_to_back : bool
        Its captures follow each other with no timer, each integration + readout (the
        simulated detectors, on the world's clock); otherwise a meter's timer paces its
        buffered readings (:meth:`reading_interval_s`).
    """

    readout_s: float = 0.0
    trigger_latency_s: float = 0.0
    readback_s_per_reading: float = 0.0
    streams_buffered: bool = False
    camera: bool = False
    back_to_back: bool = False

    def integration_s(self, exposure_s: float) -> float:
        """The seconds really integrated over for an exposure of ``exposure_s``: the exposure."""
        return float(exposure_s)

    def integration_limits_s(self) -> tuple[float, float] | None:
        """The integration times [s] the meter can be set to (None: not a real meter)."""
        return None

    def reading_interval_s(self, exposure_s: float) -> float:
        """The interval [s] of back-to-back buffered readings: integration + readout when
        :attr:`back_to_back`; else the integration window plus :data:`BUFFERED_MARGIN_S`, in
        whole ms (what a meter's timer is set to). Only a detector that :attr:`streams_buffered`
        takes such readings; a fly scan refuses the others before it asks."""
        window = self.integration_s(exposure_s)
        if self.back_to_back:
            return window + self.readout_s
        return math.ceil((window + BUFFERED_MARGIN_S) * 1000.0 - 1e-9) / 1000.0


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
class BufferedDetector(Protocol):
    """A meter that streams readings back to back at a fixed interval, timestamped: what a
    fly scan reads while the arms move (the Keithley 6485 on its arm timer into its buffer,
    the Newport 1830-C by host-timed queries at its fastest rate)."""

    def read_buffered(self, count: int, interval_s: float, timeout_s: float | None = None) -> BufferedReadings:
        """``count`` readings ``interval_s`` apart (:class:`BufferedReadings`). Limits
        (count, an interval shorter than a reading can be made) are refused before anything
        is sent; on a failure the meter's settings are put back before the error is raised."""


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
