"""What every part of a :class:`~drivers.dynamixel.bus.DynamixelBus` shares: its state, its guards, stop and abort.

:class:`BusCore` is the lowest layer of the bus (:class:`~.motion.BusMotion` moves on it,
:class:`~.streaming.BusStreaming` streams, :class:`~drivers.dynamixel.bus.DynamixelBus`
opens and closes): the link and the servos, the bookkeeping of goals, stops and aborts,
the checks made before anything is sent (a closed bus, the soft limits, an abort), the
positions read back, and the two ways of stopping:

- :meth:`BusCore.stop`: every axis where it is (goal := present position, one Sync Write);
- :meth:`BusCore.abort` (a second Ctrl-C) only sets a flag: every wait of a move or a stream
  is sliced to :data:`ABORT_POLL_S` of the bus clock (:meth:`BusCore._sleep`), and the first
  slice that finds the flag stops every axis where it is and raises
  :class:`~drivers.errors.MoveAborted`; no goal is sent after it, and closing does not park.
"""

from __future__ import annotations

import logging
import threading
from typing import Mapping

from ..clock import Clock
from ..errors import DeviceError, LimitError, MoveAborted, NotConnectedError
from .control_table import ERR_ALERT
from .link import SdkLink
from .servo import Recovery, Servo
from .sync_read import read_each, unanswered

log = logging.getLogger(__name__)

#: The longest slice of any wait of a move or stream on the bus clock: abort() is acted on within it.
ABORT_POLL_S = 0.05


class BusCore:
    """The state of a bus of Dynamixel servos on one serial port, and what every part of it needs.

    Sets up the link (not opened yet) and the bookkeeping; :class:`~drivers.dynamixel.bus.DynamixelBus`
    documents the parameters.
    """

    def __init__(self, port: str, baudrate: int, servos: dict[str, Servo], clock: Clock, *, retries: int | None,
                 poll_interval_s: float, reply_allowance_s: float | None) -> None:
        self._servos = servos
        self.port = port
        self.device = f"dynamixel bus {port}"
        self.baudrate = baudrate
        self.clock = clock
        self.poll_interval_s = float(poll_interval_s)
        self.recoveries: list[Recovery] = []
        self._closed = False
        self._configured = False  # every servo configured by configure(): close() then makes them safe
        self._profiled: set[str] = set()  # axes whose profile registers differ from their config
        self._started: dict[str, float] = {}  # axis -> bus clock when its streamed move should end
        self._halted: dict[str, float] = {}  # axis -> where stop() told it to hold, until its next goal
        self._aborted = threading.Event()  # abort(): no further goal, every wait ends
        self._torque_off: set[str] = set()  # axes a move found with the torque off: read again before a goal
        self._link = SdkLink(port, baudrate, retries=retries, names={s.id: s.name for s in servos.values()},
                             reply_allowance_s=reply_allowance_s)

    # -- checks before anything is sent ----------------------------------------------------------
    def check(self, targets_deg: Mapping[str, float]) -> None:
        """Raise for an unknown axis or a target outside its limits; never sends anything."""
        for name, target in targets_deg.items():
            servo = self._servos.get(name)
            if servo is None:
                raise DeviceError(self.device,
                                  f"unknown axis {name!r}; this bus has {', '.join(self._servos)}")
            cfg = servo.cfg
            if not cfg.min_deg <= target <= cfg.max_deg:  # False for NaN too
                raise LimitError(f"axis {name}", "target", target, cfg.min_deg, cfg.max_deg, "deg")

    def _ensure_open(self) -> None:
        if self._closed:
            raise NotConnectedError(self.device, "the bus is closed")
        if not self._configured:
            raise NotConnectedError(self.device, "the bus is open but its servos are not configured (configure())")

    def _refuse_if_aborted(self) -> None:
        if self._aborted.is_set():
            raise MoveAborted(self.device, "the axes were aborted: no goal is sent (open the bus again to move)")

    @staticmethod
    def _names(servos: list[Servo]) -> str:
        return ("axis " if len(servos) == 1 else "axes ") + ", ".join(s.name for s in servos)

    # -- positions -------------------------------------------------------------------------------
    def positions_deg(self, timeout_s: float = 1.0) -> dict[str, float]:
        """Read-back joint positions, degrees, of every axis (one Sync Read of Present Position)."""
        return self._positions(list(self._servos.values()), timeout_s)

    def _positions(self, servos: list[Servo], timeout_s: float = 1.0) -> dict[str, float]:
        out, error = self._read_positions(servos, timeout_s)
        if error is not None:
            raise error
        return out

    def _read_positions(self, servos: list[Servo],
                        timeout_s: float = 1.0) -> tuple[dict[str, float], DeviceError | None]:
        """Positions of the servos that answer, and the error naming those that do not (or None)."""
        self._ensure_open()
        item = servos[0].table["Present Position"]
        with self._link.lock:
            replies, failed = read_each(self._link, self.clock, item.address, item.size, servos, timeout_s)
        out = {}
        for s in servos:
            if s.id not in replies:
                continue
            data, err = replies[s.id]
            out[s.name] = s.observe(s.table.decode(item.address, data)["Present Position"])
            if err & ERR_ALERT:
                log.warning("axis %s: the servo reports a hardware alert (see status())", s.name)
        return out, unanswered(self._link, item.address, item.size, servos, failed) if failed else None

    # -- stop and abort --------------------------------------------------------------------------
    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop every axis where it is (goal := present position, one Sync Write).

        Safe to call from another thread while :meth:`stream_positions` runs (the link lock is
        taken between two samples): the stream then ends with the sample that sees the axes at
        rest at the stop positions (``setpoint_deg`` stays the last target sent).

        A servo that answers neither the Sync Read of the positions nor plain Reads cannot be
        stopped where it is: the others are stopped all the same, then the error names it.
        """
        self._stop(list(self._servos.values()), timeout_s)

    def _stop(self, servos: list[Servo], timeout_s: float = 1.0) -> None:
        with self._link.lock:
            positions, error = self._read_positions(servos, timeout_s)
            answered = [s for s in servos if s.name in positions]
            if answered:
                item = servos[0].table["Goal Position"]
                self._link.sync_write(item.address, item.size,
                                      {s.id: item.to_bytes(s.last_raw) for s in answered})
                for s in answered:
                    # The goal is now where it stood: a position stream that is running ends
                    # once the axes have come to rest there, rather than waiting for the old
                    # target until it times out (setpoint_deg stays the last move's target).
                    self._halted[s.name] = positions[s.name]
                    self._started.pop(s.name, None)
            if error is not None:
                raise error

    def abort(self) -> None:
        """Abort every move and stream on this bus (a second Ctrl-C): each wait ends within
        :data:`ABORT_POLL_S` of the bus clock by stopping every axis where it is and raising
        :class:`~drivers.errors.MoveAborted`; no goal is sent from then on (``move`` and
        ``start_move`` raise it at once), and :meth:`close` stops the axes without parking
        them. Only sets a flag: safe from any thread and from a signal handler. :meth:`stop`
        still works."""
        self._aborted.set()

    @property
    def aborted(self) -> bool:
        """Whether :meth:`abort` was called."""
        return self._aborted.is_set()

    def _sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass on the bus clock in slices of at most :data:`ABORT_POLL_S`;
        after :meth:`abort`, stop every axis where it is and raise MoveAborted instead."""
        end = self.clock.now() + seconds
        while True:
            if self._aborted.is_set():
                try:
                    self._stop(list(self._servos.values()))
                except DeviceError as exc:
                    raise MoveAborted(self.device, f"aborted, but not every axis could be stopped: {exc}") from exc
                raise MoveAborted(self.device, "aborted: every axis stopped where it was")
            left = end - self.clock.now()
            if left <= 0:
                return
            self.clock.sleep(min(left, ABORT_POLL_S))
