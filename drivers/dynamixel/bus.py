"""A bus of Dynamixel X-series servos that move together (the :class:`~drivers.roles.AxisGroup` role).

One :class:`DynamixelBus` owns one serial port. It is built in layers, a module each:

- :mod:`.core` (:class:`~.core.BusCore`): the link and the servos, the checks before
  anything is sent, positions, :meth:`~DynamixelBus.stop` and :meth:`~DynamixelBus.abort`
  (a flag every wait looks at within :data:`ABORT_POLL_S` of the bus clock);
- :mod:`.motion` (:class:`~.motion.BusMotion`): :meth:`~DynamixelBus.move` and its wait for
  arrival, fault recovery, and the fast failure of an axis that stands still short of its
  target for :data:`STALL_S`;
- :mod:`.streaming` (:class:`~.streaming.BusStreaming`): streamed moves for fly scans,
  :meth:`~DynamixelBus.start_move` and :meth:`~DynamixelBus.stream_positions`;
- this module: opening (:mod:`.opening`: the configs checked, every servo found and
  configured), health reports (:mod:`.status`) and closing.

Every transaction with a reply, opening included, is retried by the one policy of
:mod:`.retry`; every Sync Read falls back on plain Reads for a servo whose reply was lost
(:mod:`.sync_read`). Only a servo that answers neither way fails the move, and the error
names it; :meth:`DynamixelBus.stop` still stops the servos that do answer.

Protocol facts: ROBOTIS e-manual, Protocol 2.0 and the X-series control tables; the SDK's
behaviour: docs/hardware.md.
"""

from __future__ import annotations

import logging
from typing import Iterable

from ..axis_config import AxisConfig
from ..clock import SYSTEM_CLOCK, Clock
from ..errors import ClosesSafely, NotConnectedError
from .axis import DynamixelAxis
from .core import ABORT_POLL_S
from .motion import STALL_S, WATCH_INTERVAL_S
from .opening import check_unique, configure_servos
from .servo import Servo
from .status import ServoStatus, read_status
from .streaming import STREAM_MARGIN_S, BusStreaming, PositionSample, StartedMove

__all__ = ["ABORT_POLL_S", "DynamixelBus", "PositionSample", "STALL_S", "STREAM_MARGIN_S", "StartedMove",
           "WATCH_INTERVAL_S"]

log = logging.getLogger(__name__)

_CLOSE_MARGIN_S = 2.0  # time allowed beyond the predicted profile when parking on close


class DynamixelBus(BusStreaming, ClosesSafely):
    """Dynamixel servos on one serial port, moving together.

    Opens the port and configures every servo on construction (ping and model check,
    Status Return Level 2, torque off, Extended Position mode, profile velocity and
    acceleration from the config, goal := present, torque on).

    Parameters
    ----------
    port : str
        Serial device, e.g. ``"/dev/ttyUSB0"`` (or a pty of the emulator).
    baudrate : int
        Bits per second, as set in the servos' Baud Rate (8): 57600 from the factory.
    axes : iterable of AxisConfig
        The axes on this bus; names and ids must be unique and all share one ``bus`` name.
    clock : Clock
        Time for profile waits, polls and timeouts (a shared VirtualClock in simulations).
    retries : int, optional
        Extra attempts after a missing or corrupt reply, for every transaction (opening
        included); by default the policy's (:data:`.retry.ATTEMPTS` attempts in all).
    poll_interval_s : float
        Seconds between arrival polls once the predicted profile time has passed.
    reply_allowance_s : float, optional
        Extra real seconds for every reply window and retry settle
        (:class:`~drivers.dynamixel.link.SdkLink`); by default the link's own choice, which
        allows for the scheduler over a pseudo-terminal and nothing on a wire.
    configure : bool
        False opens (and holds) the port only, sending nothing: the servos are left as they
        are until :meth:`configure`, and :meth:`release` lets go of the port without touching
        them (a bench whose other devices failed to open changes nothing here).

    Raises
    ------
    AxisConfigError
        A config the servo cannot honour (unknown model, limits beyond ±256 turns,
        a velocity below one register unit), or duplicate names or ids; nothing is sent.
    NotConnectedError
        The port cannot be opened, a servo does not answer, or its model differs.
    HardwareFault
        A servo's latched hardware error survives a reboot.
    """

    def __init__(self, port: str, baudrate: int, axes: Iterable[AxisConfig], clock: Clock = SYSTEM_CLOCK,
                 retries: int | None = None, *, poll_interval_s: float = 0.02, reply_allowance_s: float | None = None,
                 configure: bool = True) -> None:
        configs = list(axes)
        if not configs:
            raise ValueError(f"dynamixel bus {port}: no axes given")
        if poll_interval_s <= 0:
            raise ValueError(f"dynamixel bus {port}: poll_interval_s {poll_interval_s:g} must be > 0")
        check_unique(port, configs)
        super().__init__(port, baudrate, {cfg.name: Servo(cfg) for cfg in configs}, clock, retries=retries,
                         poll_interval_s=poll_interval_s, reply_allowance_s=reply_allowance_s)
        self.axes: dict[str, DynamixelAxis] = {name: DynamixelAxis(self, s) for name, s in self._servos.items()}
        self._link.open()
        if configure:
            self.configure()

    def configure(self) -> None:
        """Ping every servo and check its model (nothing changes yet), then configure each
        (class notes). On a failure the port is closed, the servos left as they are then."""
        try:
            configure_servos(self._link, self.clock, list(self._servos.values()), self.recoveries)
        except BaseException:
            self.release()
            raise
        self._configured = True

    def status(self, timeout_s: float = 1.0) -> dict[str, ServoStatus]:
        """Per-axis model, firmware, position, temperature, voltage and hardware errors.

        ``timeout_s`` bounds the retries of each transaction (real time).
        """
        self._ensure_open()
        with self._link.lock:
            return {name: read_status(self._link, s, timeout_s) for name, s in self._servos.items()}

    # -- life cycle ----------------------------------------------------------------------------
    def close_axes(self, names: Iterable[str]) -> None:
        """Leave the named axes safe: stop, then park or torque off as configured. Never raises."""
        servos = [self._servos[n] for n in names]
        if self._closed or not servos:
            return
        with self._link.lock:
            try:
                self._stop(servos)
            except NotConnectedError as exc:
                log.warning("dynamixel bus %s: cannot stop axes on close: %s", self.port, exc)
                return
            except Exception as exc:  # a dead servo must not keep the others from being made safe
                log.warning("dynamixel bus %s: stopping on close failed: %s", self.port, exc)
            parking = [s for s in servos if s.cfg.on_close == "park"]
            if parking and self._aborted.is_set():  # aborted: the axes stay where they were stopped
                log.info("dynamixel bus %s: aborted, so %s not parked on close", self.port,
                         ", ".join(s.name for s in parking))
                parking = []
            if parking:
                targets = {s.name: s.cfg.park_deg for s in parking}
                try:
                    timeout = max(self._predict(s, targets[s.name]) for s in parking) + _CLOSE_MARGIN_S
                    self.move(targets, timeout)
                except Exception as exc:
                    log.warning("dynamixel bus %s: parking %s on close failed: %s", self.port,
                                ", ".join(targets), exc)
            for s in servos:
                if s.cfg.on_close == "torque-off":
                    try:
                        s.write(self._link, "Torque Enable", 0)
                    except NotConnectedError as exc:
                        log.warning("dynamixel bus %s: cannot release axes on close: %s", self.port, exc)
                        return
                    except Exception as exc:
                        log.warning("axis %s: torque off on close failed: %s", s.name, exc)

    def close(self) -> None:
        """Stop every axis, then park or torque off each as configured, and close the port.

        Never raises: failures on a broken port or a dead servo are logged.
        """
        if self._closed:
            return
        if not self._configured:  # nothing was changed here: nothing to undo
            self.release()
            return
        try:
            self.close_axes(list(self._servos))
        finally:
            self._closed = True
            self._link.close()

    def release(self) -> None:
        """Close the port and leave every servo as it is (no stop, no torque off): for a bench
        whose opening failed elsewhere, which must change nothing here. Never raises."""
        self._closed = True
        self._link.close()

    def __repr__(self) -> str:
        return f"DynamixelBus({self.port!r}, {self.baudrate}, axes={list(self._servos)})"
