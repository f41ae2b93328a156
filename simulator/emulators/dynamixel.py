"""A bus of Dynamixel X-series servos behind a pty, speaking Protocol 2.0 byte for byte.

:class:`DynamixelEmulator` answers ping, read, write, sync read/write, bulk read/write,
reboot and clear multi-turn for several ids, each a :class:`SimServo` with the control
table of its model (:mod:`drivers.dynamixel.control_table`, shared with the driver) and
trapezoidal motion in time from Profile Velocity/Acceleration. Time comes from an injected
clock: with a :class:`~simulator.clock.VirtualClock` shared with the driver, the servos move
when the driver sleeps. Wire time (bytes x 10 / baud) and the Return Delay Time are passed
on ``wire_clock`` (the motion clock by default): really slept on a SystemClock, advanced on
a virtual one.

Servo behaviour emulated (ROBOTIS e-manual, X-series): EEPROM writes refused with the torque
on (ERR 0x07, access error); Status Return Level (ping only / +read / all); servos listen
only at their Baud Rate (the pty's line speed is read back); a reboot or a change to Position
Control Mode resets Present Position to one turn; a latched hardware error turns the torque
off, sets the alert bit (0x80) in every status and makes goal writes be ignored until a
reboot; Profile Velocity is capped at Velocity Limit; packets with a bad CRC are dropped
silently. Simplification: a new goal during a motion restarts the profile from rest.

Fault injection (thread-safe, from the test): :meth:`DynamixelEmulator.drop_replies`,
:meth:`~DynamixelEmulator.corrupt_replies`, :meth:`~DynamixelEmulator.delay_replies`,
:meth:`~DynamixelEmulator.fault_rates` (each reply dropped, corrupted in one random byte or cut
short at random, from a seed: :class:`~simulator.emulators.reply_faults.ReplyFaults`, which the
``faults`` argument puts in force from the very first reply, the driver's opening included),
:meth:`~DynamixelEmulator.latch_error`, :meth:`~DynamixelEmulator.latch_on_next_move`,
:meth:`~DynamixelEmulator.set_temperature`, :meth:`~DynamixelEmulator.set_voltage`,
:meth:`~DynamixelEmulator.peek` / :meth:`~DynamixelEmulator.poke`, and
:meth:`~DynamixelEmulator.write_register` (another program's Write, e.g. the torque off).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Iterable, Mapping

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.dynamixel.control_table import BAUD_RATES

from . import dynamixel_protocol as p
from .dynamixel_servo import OVERLOAD, SimServo  # SimServo is part of this module's API
from .pty import PtyEmulator
from .reply_faults import FaultDraws, ReplyFaults

log = logging.getLogger(__name__)


#: Packets kept in the emulator's log (for tests and diagnostics).
LOG_PACKETS = 100_000
# A partial packet older than this is discarded (servos time out too). Generous: the sender is
# a program on a possibly loaded machine, which the scheduler can stop half-way through a
# packet written in pieces for hundreds of milliseconds.
_STALE_PARTIAL_S = 1.0


@dataclass(frozen=True)
class LoggedPacket:
    """A packet on the wire: ``direction`` "in" (to the servos) or "out"; ``time_s`` wall clock."""

    direction: str
    raw: bytes
    time_s: float


class DynamixelEmulator(PtyEmulator):
    """Several X-series servos on one emulated bus; open :attr:`port` with the SDK.

    Parameters
    ----------
    servos : mapping of int to str, or iterable of SimServo
        ``{id: model}`` (servos then start at the default registers and Present Position 0,
        listening at ``baudrate``), or ready-made :class:`SimServo` objects.
    baudrate : int
        The servos' Baud Rate when given as a mapping, bits per second.
    clock : Clock
        Motion time (share a VirtualClock with the driver so tests never sleep).
    wire_clock : Clock, optional
        Where wire time and return delays pass; defaults to ``clock``.
    boot_time_s : float
        Seconds (on ``clock``) during which a rebooted servo ignores the bus.
    pace : bool
        Pass the wire time (bytes x 10 / baud) of each packet and reply on ``wire_clock``
        before replying, as a real half-duplex bus would. The Return Delay Time is always
        honoured.
    faults : ReplyFaults, optional
        Reply faults on the whole bus from the first reply on (as :meth:`fault_rates` would
        set them, but before any packet can arrive: the driver's opening meets them too).
    """

    name = "dynamixel"

    def __init__(self, servos: Mapping[int, str] | Iterable[SimServo], *, baudrate: int = 57600,
                 clock: Clock = SYSTEM_CLOCK, wire_clock: Clock | None = None, boot_time_s: float = 0.1,
                 pace: bool = True, faults: ReplyFaults | None = None):
        codes = {bps: code for code, bps in BAUD_RATES.items()}
        if isinstance(servos, Mapping):
            if baudrate not in codes:
                raise ValueError(f"dynamixel emulator: baud rate {baudrate} is not a Dynamixel setting {sorted(codes)}")
            servos = [SimServo(i, m, registers={"Baud Rate": codes[baudrate]}) for i, m in servos.items()]
        self._servos = list(servos)
        ids = [s.id for s in self._servos]
        if len(set(ids)) != len(ids):
            raise ValueError(f"dynamixel emulator: duplicate servo ids in {ids}")
        self.baudrate = baudrate
        self.clock = clock
        self.wire_clock = wire_clock or clock
        self.boot_time_s = boot_time_s
        self.pace = pace
        self._lock = threading.RLock()
        self._parser = p.PacketParser()
        self._last_rx_s = 0.0
        self._faults: dict[str, dict[int | None, list]] = {"drop": {}, "corrupt": {}, "delay": {}}
        self._rates: dict[int | None, FaultDraws] = {}
        if faults is not None and faults.active:  # in force before the reader thread starts
            self._rates[None] = faults.draws()
        # bounded: a `gonio emulate` left running for days must not grow without limit
        self.log: deque[LoggedPacket] = deque(maxlen=LOG_PACKETS)
        self.packets_in = self.packets_out = self.replies_dropped = self._bytes_out = 0
        #: Replies sent with a wrong CRC (counted and random), not part of :meth:`stats`.
        self.replies_corrupted = 0
        #: Replies cut short at random (:class:`ReplyFaults` ``truncate``).
        self.replies_truncated = 0
        super().__init__()

    # -- inspection ---------------------------------------------------------------------------
    def servo(self, dxl_id: int) -> SimServo:
        """The emulated servo with this id (KeyError naming the ids present)."""
        for s in self._servos:
            if s.id == dxl_id:
                return s
        raise KeyError(f"dynamixel emulator: no servo with id {dxl_id}; ids {[s.id for s in self._servos]}")

    def received(self, instruction: int | None = None) -> list[p.Packet]:
        """Instruction packets received so far (optionally of one instruction), de-stuffed."""
        with self._lock:
            raws = [e.raw for e in self.log if e.direction == "in"]
        packets = [p.PacketParser().feed(raw)[0] for raw in raws]
        return [k for k in packets if instruction is None or k.instruction == instruction]

    def sent(self) -> list[bytes]:
        """Status packets sent so far, raw."""
        with self._lock:
            return [e.raw for e in self.log if e.direction == "out"]

    def stats(self) -> dict[str, int]:
        """Counters: packets and bytes in and out, CRC errors, dropped replies."""
        with self._lock:
            return {"packets_in": self.packets_in, "packets_out": self.packets_out, "bytes_in": self.bytes_in,
                    "bytes_out": self._bytes_out, "crc_errors": self._parser.crc_errors,
                    "replies_dropped": self.replies_dropped}

    def clear_log(self) -> None:
        """Forget the packet log (the counters keep counting)."""
        with self._lock:
            self.log.clear()

    def peek(self, dxl_id: int, name: str) -> int:
        """A register's current value (measured registers brought up to date first)."""
        with self._lock:
            s = self.servo(dxl_id)
            s.update(self.clock.now())
            return s.get(name)

    def positions_at(self, dxl_id: int, times_s) -> list[float]:
        """Present Position [ticks, unrounded: the shaft] at each clock time of ``times_s``
        in the recent past (or now): what a meter integrating while the arms move sees.
        Faults due by now are fired first, so a servo that latched stops where it did."""
        with self._lock:
            s = self.servo(dxl_id)
            s.update(self.clock.now())
            offset = s.get("Homing Offset") - s.count_base
            return [s.shaft_at(float(t)) + offset for t in times_s]

    def poke(self, dxl_id: int, name: str, value: int) -> None:
        """Set a register behind the protocol's back (no access or range checks)."""
        with self._lock:
            self.servo(dxl_id)._set(name, value)

    def write_register(self, dxl_id: int, name: str, value: int) -> None:
        """A Write of one register from another program on the bus (or a hand on the servo):
        applied as the servo applies a Write instruction — Torque Enable 0 stops the shaft —
        with its access and range checks (ValueError if it refuses)."""
        with self._lock:
            s = self.servo(dxl_id)
            item = s.table[name]
            err = s.write(item.address, item.to_bytes(int(value)), self.clock.now())
        if err:
            raise ValueError(f"dynamixel emulator: servo {dxl_id} refused {name} = {value} (error {err})")

    # -- physical world and faults ----------------------------------------------------------------
    def set_position(self, dxl_id: int, ticks: int) -> None:
        """Put the shaft where Present Position reads ``ticks`` (as if turned by hand); stops it."""
        with self._lock:
            s = self.servo(dxl_id)
            s.profile = None
            s.shaft = float(ticks + s.count_base - s.get("Homing Offset"))
            s._mark(self.clock.now())
            s.update(self.clock.now())

    def set_temperature(self, dxl_id: int, celsius: float) -> None:
        """Present Temperature, °C; above Temperature Limit it latches an overheating error."""
        self.poke(dxl_id, "Present Temperature", round(celsius))

    def set_voltage(self, dxl_id: int, volts: float) -> None:
        """Present Input Voltage, V; outside the voltage limits it flags an input-voltage error."""
        self.poke(dxl_id, "Present Input Voltage", round(volts * 10))

    def latch_error(self, dxl_id: int, bits: int = OVERLOAD) -> None:
        """Latch a hardware error now (default overload): torque off until a reboot."""
        with self._lock:
            self.servo(dxl_id).latch(bits, self.clock.now())

    def latch_on_next_move(self, dxl_id: int, bits: int = OVERLOAD, count: int = 1) -> None:
        """Latch ``bits`` halfway through each of the servo's next ``count`` motions."""
        with self._lock:
            self.servo(dxl_id).faults_on_move.extend([bits] * count)

    def drop_replies(self, count: int = 1, dxl_id: int | None = None) -> None:
        """Send nothing for the next ``count`` replies (of ``dxl_id``, or of anyone)."""
        self._arm("drop", dxl_id, [count])

    def corrupt_replies(self, count: int = 1, dxl_id: int | None = None) -> None:
        """Send the next ``count`` replies with a wrong CRC."""
        self._arm("corrupt", dxl_id, [count])

    def delay_replies(self, delay_s: float, count: int = 1, dxl_id: int | None = None) -> None:
        """Hold the next ``count`` replies back by ``delay_s`` seconds of *real* time.

        Real time, because the SDK's reply timeout (bytes x 10 / baud + 34 ms, plus the
        driver's allowance over a pty, :data:`drivers.dynamixel.link.PTY_REPLY_ALLOWANCE_S`)
        is real time.
        """
        self._arm("delay", dxl_id, [count, delay_s])

    def fault_rates(self, corrupt: float = 0.0, drop: float = 0.0, *, truncate: float = 0.0,
                    seed: int | None = 0, dxl_id: int | None = None) -> None:
        """From now on drop each reply (of ``dxl_id``, or of anyone) with probability ``drop``,
        send it with one random byte changed (its CRC then fails) with probability ``corrupt``,
        and cut it short with probability ``truncate``; all 0 switches it off
        (:class:`~simulator.emulators.reply_faults.ReplyFaults`).

        The draws come from ``random.Random(seed)``, in the order the replies are made, so a
        driver that asks the same questions meets the same faults. A servo's own rates replace
        the bus-wide ones for it; the counted faults (:meth:`drop_replies`,
        :meth:`corrupt_replies`) are taken first.
        """
        model = ReplyFaults(corrupt, drop, truncate, seed)
        with self._lock:
            if not model.active:
                self._rates.pop(dxl_id, None)
            else:
                self._rates[dxl_id] = model.draws()

    def _draws(self, dxl_id: int) -> FaultDraws | None:
        """The fault draws in force for the replies of ``dxl_id`` (:meth:`fault_rates`), if any."""
        return self._rates.get(dxl_id) or self._rates.get(None)

    def _arm(self, kind: str, dxl_id: int | None, entry: list) -> None:
        with self._lock:
            self._faults[kind][dxl_id] = entry

    def _take(self, kind: str, dxl_id: int) -> list | None:
        for key in (dxl_id, None):
            entry = self._faults[kind].get(key)
            if entry and entry[0] > 0:
                entry[0] -= 1
                return entry
        return None

    # -- the wire ------------------------------------------------------------------------------------
    def on_bytes(self, data: bytes) -> None:
        with self._lock:
            wall = time.monotonic()
            if self._parser.pending and wall - self._last_rx_s > _STALE_PARTIAL_S:
                self._parser.reset()
            self._last_rx_s = wall
            packets = self._parser.feed(data)
            line_baud = self.line_baud()
        bit_s = 10.0 / (line_baud or self.baudrate)  # 8N1: ten bits per byte
        for packet in packets:
            if self.pace:  # the servo acts once the last byte has arrived
                self.wire_clock.sleep(len(packet.raw) * bit_s)
            with self._lock:
                self.packets_in += 1
                self.log.append(LoggedPacket("in", packet.raw, time.monotonic()))
                replies = self._handle(packet, line_baud)
            for servo, raw, extra_s in replies:
                self.wire_clock.sleep(servo.return_delay_s + (len(raw) * bit_s if self.pace else 0.0))
                if extra_s > 0:
                    time.sleep(extra_s)
                if raw:
                    with self._lock:  # logged first: whoever got the reply finds it logged
                        self.packets_out += 1
                        self._bytes_out += len(raw)
                        self.log.append(LoggedPacket("out", raw, time.monotonic()))
                    self.send(raw)

    def _reply(self, servo: SimServo, err: int, params: bytes = b"") -> tuple[SimServo, bytes, float]:
        raw = p.build_status(servo.id, err | servo.err(), params)
        delay = self._take("delay", servo.id)
        if self._take("drop", servo.id):
            self.replies_dropped += 1
            raw = b""
        elif self._take("corrupt", servo.id):
            self.replies_corrupted += 1
            raw = raw[:-1] + bytes([raw[-1] ^ 0xFF])  # counted: exactly a wrong CRC
        else:
            draws = self._draws(servo.id)
            fault = draws.kind() if draws is not None else None
            if draws is not None and fault is not None:
                raw = draws.apply(fault, raw)
                if fault == "drop":
                    self.replies_dropped += 1
                elif fault == "corrupt":
                    self.replies_corrupted += 1
                else:
                    self.replies_truncated += 1
        return servo, raw, delay[1] if delay else 0.0

    def _handle(self, packet: p.Packet, line_baud: int | None) -> list[tuple[SimServo, bytes, float]]:
        now = self.clock.now()
        listening = {s.id: s for s in self._servos
                     if (line_baud is None or s.baudrate == line_baud) and now >= s.boot_until}
        inst, params = packet.instruction, packet.params
        if packet.id == p.BROADCAST_ID:
            return self._broadcast(inst, params, listening, now)
        servo = listening.get(packet.id)
        if servo is None:
            return []
        level = servo.get("Status Return Level")
        if inst == p.PING:
            return [self._reply(servo, 0, servo.get("Model Number").to_bytes(2, "little")
                                + bytes([servo.get("Firmware Version")]))]
        if inst == p.READ:
            if len(params) != 4:
                return [self._reply(servo, p.ERR_DATA_LENGTH)] if level >= 1 else []
            err, data = servo.read(int.from_bytes(params[:2], "little"), int.from_bytes(params[2:], "little"), now)
            return [self._reply(servo, err, data)] if level >= 1 else []
        if inst in (p.WRITE, p.REG_WRITE):
            if len(params) < 3:
                err = p.ERR_DATA_LENGTH
            elif inst == p.WRITE:
                err = servo.write(int.from_bytes(params[:2], "little"), params[2:], now)
            else:
                servo.registered = params
                servo._set("Registered Instruction", 1)
                err = 0
        elif inst == p.ACTION:
            err = self._action(servo, now)
        elif inst == p.REBOOT:
            reply = [self._reply(servo, 0)] if level >= 2 else []
            servo.reboot(now, self.boot_time_s)
            return reply
        elif inst == p.CLEAR:
            err = servo.clear_multi_turn(now) if params == p.CLEAR_MULTI_TURN_PARAMS else p.ERR_DATA_RANGE
        else:
            err = p.ERR_INSTRUCTION
        return [self._reply(servo, err)] if level >= 2 else []

    @staticmethod
    def _action(servo: SimServo, now: float) -> int:
        registered = servo.registered
        if not registered:
            return 0
        servo.registered = None
        servo._set("Registered Instruction", 0)
        return servo.write(int.from_bytes(registered[:2], "little"), registered[2:], now)

    def _broadcast(self, inst: int, params: bytes, listening: dict[int, SimServo],
                   now: float) -> list[tuple[SimServo, bytes, float]]:
        replies = []
        if inst == p.PING:
            for i in sorted(listening):
                servo = listening[i]
                replies.append(self._reply(servo, 0, servo.get("Model Number").to_bytes(2, "little")
                                           + bytes([servo.get("Firmware Version")])))
        elif inst in (p.SYNC_READ, p.SYNC_WRITE) and len(params) >= 4:
            address, length = int.from_bytes(params[:2], "little"), int.from_bytes(params[2:4], "little")
            if inst == p.SYNC_READ:
                for i in params[4:]:
                    s = listening.get(i)
                    if s is not None and s.get("Status Return Level") >= 1:
                        err, data = s.read(address, length, now)
                        replies.append(self._reply(s, err, data))
            else:
                step = 1 + length
                for k in range(4, len(params) - step + 1, step):
                    s = listening.get(params[k])
                    if s is not None:
                        s.write(address, params[k + 1:k + step], now)
        elif inst in (p.BULK_READ, p.BULK_WRITE):
            k = 0
            while k + 5 <= len(params):
                s = listening.get(params[k])
                address = int.from_bytes(params[k + 1:k + 3], "little")
                length = int.from_bytes(params[k + 3:k + 5], "little")
                if inst == p.BULK_READ:
                    if s is not None and s.get("Status Return Level") >= 1:
                        err, data = s.read(address, length, now)
                        replies.append(self._reply(s, err, data))
                    k += 5
                else:
                    if s is not None:
                        s.write(address, params[k + 5:k + 5 + length], now)
                    k += 5 + length
        elif inst == p.WRITE and len(params) >= 3:
            for s in listening.values():
                s.write(int.from_bytes(params[:2], "little"), params[2:], now)
        elif inst == p.ACTION:
            for s in listening.values():
                self._action(s, now)
        elif inst == p.REBOOT:
            for s in listening.values():
                s.reboot(now, self.boot_time_s)
        return replies
