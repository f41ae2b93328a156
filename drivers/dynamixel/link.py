"""One serial port driven through the ROBOTIS SDK (dynamixel_sdk 4.1.0, Protocol 2.0).

Everything that touches the SDK goes through :class:`SdkLink`, which adds what the SDK lacks
(docs/hardware.md, "Dynamixel Protocol 2.0 and the Python SDK"):

- one re-entrant lock per port, since the SDK is not thread-safe;
- the SDK's ``port.is_using`` flag reset before every transaction: an exception between
  send and receive leaves it True, after which every call answers COMM_PORT_BUSY;
- every transaction with a reply retried by the one policy of :mod:`.retry` (opening
  included), draining the input before each retry, then an error naming the port, the servo
  id, the instruction and the SDK's result text;
- status-packet ERR bytes surfaced instead of dropped (``GroupSyncRead.rxPacket`` discards
  them, so sync-read replies are received here packet by packet, to see each servo's alert
  bit and to keep the replies that came when one did not);
- signed values and whole-block reads decoded through :mod:`.control_table`;
- over a pseudo-terminal (an emulator on this machine, not a wire), every reply window
  stretched by :data:`PTY_REPLY_ALLOWANCE_S`: the SDK's window is a UART's (bytes x 10 /
  baud + 2 x 16 ms latency timer + 2 ms), but an emulator's reply waits for the OS
  scheduler, which on a loaded machine can take a couple of hundred milliseconds.

The SDK waits for replies by busy-polling the port, so this module never polls for motion:
that is :mod:`.motion`'s job, which sleeps on the injected clock between polls.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from typing import Callable, Mapping, Sequence, TypeVar

import serial
from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_RX_FAIL,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)
from dynamixel_sdk.protocol2_packet_handler import PKT_ERROR, PKT_ID, PKT_PARAMETER0

from ..errors import DeviceTimeoutError, NotConnectedError, ProtocolError
from ..ownership import Hold, hold_port
from .control_table import decode_status_error
from .retry import DRAIN_ROUNDS, QUIET_S, RetryPolicy

log = logging.getLogger(__name__)

T = TypeVar("T")

#: Added to every reply window (and to the settle before a retry) when the port is a
#: pseudo-terminal. Its far end is then a program on this machine — an emulator — whose
#: replies come when the scheduler runs it: on a loaded machine that can take a couple of
#: hundred milliseconds, far beyond the 35 ms a wire allows. Costs nothing while replies
#: come; a reply that never comes (an absent id, an injected drop) is waited for this much
#: longer, and so is the settle before its retry.
PTY_REPLY_ALLOWANCE_S = 0.25

try:  # pyserial's POSIX backend lets termios.error (not an OSError) escape, e.g. from tcflush
    import termios
    _IO_ERRORS: tuple[type[BaseException], ...] = (serial.SerialException, OSError, termios.error)
except ImportError:  # pragma: no cover - not POSIX
    _IO_ERRORS = (serial.SerialException, OSError)


def is_pseudo_terminal(port: str) -> bool:
    """Whether ``port`` is a pty slave (``/dev/pts/N`` on Linux): an emulator, not a wire."""
    try:
        st = os.stat(port)
    except OSError:
        return False
    # Linux: Unix98 pty slaves have majors 136-143; elsewhere fall back on the path.
    return 136 <= os.major(st.st_rdev) <= 143 or os.path.realpath(port).startswith("/dev/pts/")


class _PortHandler(PortHandler):
    """The SDK's port handler with ``allowance_ms`` added to every reply window."""

    def __init__(self, port_name: str, allowance_ms: float) -> None:
        super().__init__(port_name)
        self.allowance_ms = allowance_ms

    def setPacketTimeout(self, packet_length: int) -> None:  # the SDK's name
        super().setPacketTimeout(packet_length)
        self.packet_timeout += self.allowance_ms

    def setPacketTimeoutMillis(self, msec: float) -> None:  # the SDK's name
        super().setPacketTimeoutMillis(msec + self.allowance_ms)


class StatusRefused(ProtocolError):
    """A servo answered with an error number in its status (e.g. access error); not retried."""

    def __init__(self, device: str, message: str, err: int) -> None:
        self.err = err
        super().__init__(device, message)


class SdkLink:
    """A serial port with Dynamixel servos on it, driven through the SDK.

    Parameters
    ----------
    port : str
        Serial device path (``/dev/ttyUSB0``, or a pty slave such as ``/dev/pts/7``).
    baudrate : int
        Bits per second; must equal the servos' Baud Rate (8) setting.
    retries : int, optional
        Extra attempts after a missing or corrupt reply (total attempts = retries + 1); by
        default the policy's (:data:`.retry.ATTEMPTS` attempts).
    names : mapping of int to str
        Axis name per servo id, used in error messages.
    reply_allowance_s : float, optional
        Extra seconds added to every reply window and to the settle before a retry
        (:attr:`reply_window_extra_s`); default :data:`PTY_REPLY_ALLOWANCE_S` on a
        pseudo-terminal, 0 on a real port.

    Attributes
    ----------
    policy : RetryPolicy
        How every transaction is retried (:mod:`.retry`).
    """

    def __init__(self, port: str, baudrate: int, *, retries: int | None = None,
                 names: Mapping[int, str] | None = None, reply_allowance_s: float | None = None) -> None:
        if reply_allowance_s is None:
            reply_allowance_s = PTY_REPLY_ALLOWANCE_S if is_pseudo_terminal(port) else 0.0
        if not reply_allowance_s >= 0:
            raise ValueError(f"dynamixel bus {port}: reply_allowance_s {reply_allowance_s} must be >= 0")
        try:
            self.policy = RetryPolicy.with_retries(retries, float(reply_allowance_s))
        except ValueError as exc:
            raise ValueError(f"dynamixel bus {port}: {exc}") from None
        self.port_name = port
        self.baudrate = baudrate
        self.names = dict(names or {})
        self.lock = threading.RLock()
        self.reply_window_extra_s = float(reply_allowance_s)
        #: Real seconds waited after a failed attempt before the input is drained and the
        #: instruction sent again: about one reply window, so that a reply that was merely
        #: late lands (and is discarded) before the retry, not after it.
        self.settle_s = self.policy.settle_s
        self.port = _PortHandler(port, 1000.0 * self.reply_window_extra_s)
        self.packets = PacketHandler(2.0)
        self.transactions = 0  # instruction packets sent, for diagnostics and benchmarks
        self._hold = Hold(None)  # this process's hold of the port (drivers.ownership) while open

    # -- life cycle ---------------------------------------------------------------------------
    def open(self) -> None:
        """Open the port at ``baudrate`` (the SDK's own default is 1 Mbps, not the servos' 57600).

        The port is held first (:mod:`drivers.ownership`): when another process has it,
        :class:`~drivers.ownership.Busy` names that process and nothing is sent.
        """
        with self.lock:
            self._hold = hold_port(self.port_name, f"dynamixel bus {self.port_name}")
            try:
                # setBaudRate opens the port (openPort would first open it at 1 Mbps).
                ok = self.port.setBaudRate(self.baudrate)
            except (serial.SerialException, OSError, ValueError) as exc:
                self._hold.release()
                raise NotConnectedError(f"dynamixel bus {self.port_name}",
                                        f"cannot open the port at {self.baudrate} baud: {exc}") from exc
            if not ok:
                self.close()
                raise NotConnectedError(f"dynamixel bus {self.port_name}",
                                        f"baud rate {self.baudrate} is not one the SDK supports")

    def close(self) -> None:
        """Close the port; never raises (a broken port is logged)."""
        with self.lock:
            if self.port.ser is None:
                self._hold.release()
                return
            try:
                self.port.closePort()
            except Exception as exc:  # closing a dead port must not mask the original error
                log.warning("dynamixel bus %s: closing the port failed: %s", self.port_name, exc)
            self.port.is_open = False
            self._hold.release()

    @property
    def is_open(self) -> bool:
        return bool(self.port.is_open and self.port.ser is not None and self.port.ser.is_open)

    @property
    def retries(self) -> int:
        """Extra attempts per transaction after the first (the policy's)."""
        return self.policy.attempts - 1

    def device(self, dxl_id: int | None) -> str:
        """How errors name a servo: its axis, id and port."""
        if dxl_id is None:
            return f"dynamixel bus {self.port_name}"
        name = self.names.get(dxl_id)
        where = f"id {dxl_id} on {self.port_name}"
        return f"axis {name} ({where})" if name else f"dynamixel {where}"

    # -- the transaction loop -----------------------------------------------------------------
    def _transact(self, what: str, dxl_id: int | None, attempt: Callable[[], tuple[T, int, int]],
                  timeout_s: float, retry: bool = True, attempts: int | None = None) -> tuple[T, int]:
        """Run ``attempt`` (one SDK call returning value, comm result, ERR) under :attr:`policy`.

        Returns the value and the status ERR byte (whose bit 7 is the hardware alert).
        ``retry=False``: one attempt (instructions that get no reply, or are not idempotent:
        :mod:`.retry`); ``attempts`` overrides the policy's count. ``timeout_s`` bounds the
        retries in real time: the SDK's own reply timeout is real time (bytes x 10 / baud +
        34 ms) whatever clock the caller uses; a pseudo-terminal's reply allowance stretches
        each attempt's window and settle, and so the bound as well.
        """
        def locked_attempt() -> tuple[T, int, int]:
            with self.lock:
                if not self.is_open:
                    raise NotConnectedError(self.device(dxl_id), f"{what}: the port {self.port_name} is closed")
                # A previous exception between send and receive leaves the flag set forever.
                self.port.is_using = False
                self.transactions += 1
                try:
                    return attempt()
                except _IO_ERRORS as exc:
                    raise NotConnectedError(self.device(dxl_id),
                                            f"{what}: serial I/O on {self.port_name} failed: {exc}") from exc
                finally:
                    self.port.is_using = False

        value, result, err, n = self.policy.run(locked_attempt, lambda result: self.drain(what, dxl_id, result),
                                                attempts=1 if not retry else attempts, timeout_s=timeout_s,
                                                what=f"{self.device(dxl_id)}: {what}")
        if result == COMM_SUCCESS:
            if err & 0x7F:
                raise StatusRefused(self.device(dxl_id),
                                    f"{what} refused: {decode_status_error(err)} (ERR 0x{err:02X})", err)
            return value, err
        text = self.packets.getTxRxResult(result) or f"result {result}"
        message = f"{what}: {text} after {n} attempt(s) at {self.baudrate} baud"
        if result == COMM_RX_TIMEOUT:
            raise DeviceTimeoutError(self.device(dxl_id), message)
        if result in (COMM_RX_CORRUPT, COMM_RX_FAIL):
            raise ProtocolError(self.device(dxl_id), message)
        raise NotConnectedError(self.device(dxl_id), message)

    def drain(self, what: str, dxl_id: int | None, result: int = COMM_RX_TIMEOUT) -> None:
        """Before a retry: wait out a reply that may merely be late (:attr:`settle_s`, after
        ``result`` COMM_RX_TIMEOUT: nothing came) or the tail of a garbled one
        (:data:`.retry.QUIET_S`, after anything else), then discard input until the line has
        been quiet for :data:`.retry.QUIET_S`, so that neither answers the retry."""
        # wire time, hence real time whatever the caller's clock
        time.sleep(self.settle_s if result == COMM_RX_TIMEOUT else self.policy.wait_before_drain_s(result))
        with self.lock:
            try:
                for _ in range(DRAIN_ROUNDS):
                    if not self.port.getBytesAvailable():
                        break
                    self.port.clearPort()
                    time.sleep(QUIET_S)
                self.port.clearPort()
            except _IO_ERRORS as exc:
                raise NotConnectedError(self.device(dxl_id), f"{what}: serial I/O on "
                                        f"{self.port_name} failed: {exc}") from exc

    # -- instructions ---------------------------------------------------------------------------
    def ping(self, dxl_id: int, timeout_s: float = 1.0) -> tuple[int, int]:
        """Ping one servo; returns its model number and the status ERR byte."""
        return self._transact("ping", dxl_id, lambda: self.packets.ping(self.port, dxl_id), timeout_s)

    def broadcast_ping(self) -> dict[int, tuple[int, int]]:
        """Ping every id at once; returns {id: (model number, firmware version)}.

        The SDK waits its whole window (about 0.8 s at 1 Mbps, 1.4 s at 57600 baud).
        """
        def attempt() -> tuple[dict[int, tuple[int, int]], int, int]:
            found, result = self.packets.broadcastPing(self.port)
            return {i: (m, fw) for i, (m, fw) in found.items()}, result, 0
        try:
            found, _ = self._transact("broadcast ping", None, attempt, 0.0, retry=False)
        except DeviceTimeoutError:
            return {}
        return found

    def read(self, dxl_id: int, address: int, length: int, timeout_s: float = 1.0, *,
             attempts: int | None = None) -> tuple[bytes, int]:
        """Read ``length`` bytes from ``address``; returns the bytes and the ERR byte.

        ``attempts``: instead of the policy's count (:meth:`read_alone`)."""
        def attempt() -> tuple[bytes, int, int]:
            data, result, err = self.packets.readTxRx(self.port, dxl_id, address, length)
            if result == COMM_SUCCESS and len(data) != length and not err & 0x7F:
                # A stale status (e.g. a late reply to an earlier write) answered the read.
                result = COMM_RX_CORRUPT
            return bytes(data), result, err
        return self._transact(f"read {length} byte(s) at {address}", dxl_id, attempt, timeout_s, attempts=attempts)

    def read_alone(self, dxl_id: int, address: int, length: int, timeout_s: float = 1.0) -> tuple[bytes, int]:
        """The plain Reads of a servo whose reply to a Sync Read was missing or garbled: the
        Sync Read was its first attempt, these are the rest of the policy's (:mod:`.retry`).

        Raises as :meth:`read`; with a policy of one attempt, DeviceTimeoutError at once."""
        left = self.policy.attempts - 1
        if left < 1:
            raise DeviceTimeoutError(self.device(dxl_id), f"read {length} byte(s) at {address}: no valid reply to "
                                     f"the sync read after 1 attempt(s) at {self.baudrate} baud")
        return self.read(dxl_id, address, length, timeout_s, attempts=left)

    def write(self, dxl_id: int, address: int, data: bytes, timeout_s: float = 1.0) -> int:
        """Write bytes at ``address`` and wait for the status; returns the ERR byte.

        Retried like every transaction: a write of register values is idempotent (the same
        bytes written twice leave the servo as once did; Goal Position included, the same goal
        being the same target), so sending it again after a lost status is safe (:mod:`.retry`)."""
        def attempt() -> tuple[None, int, int]:
            result, err = self.packets.writeTxRx(self.port, dxl_id, address, len(data), list(data))
            return None, result, err
        return self._transact(f"write {data.hex(' ')} at {address}", dxl_id, attempt, timeout_s)[1]

    def write_no_reply(self, dxl_id: int, address: int, data: bytes) -> None:
        """Write without waiting for a status (for servos whose Status Return Level is < 2)."""
        def attempt() -> tuple[None, int, int]:
            return None, self.packets.writeTxOnly(self.port, dxl_id, address, len(data), list(data)), 0
        self._transact(f"write {data.hex(' ')} at {address} (no reply)", dxl_id, attempt, 0.0, retry=False)

    def reboot(self, dxl_id: int, timeout_s: float = 1.0) -> int | None:
        """Reboot instruction (0x08); clears latched hardware errors. Returns the ERR byte, or
        None when no valid status came back (it may or may not have rebooted).

        Sent once, never retried: a reboot is not idempotent (sent again while the firmware
        restarts, it goes unanswered, or reboots the servo twice; :mod:`.retry`). Whether it
        took is for the ping and register reads that follow to tell (``Servo.recover``).
        """
        def attempt() -> tuple[None, int, int]:
            result, err = self.packets.reboot(self.port, dxl_id)
            return None, result, err
        try:
            return self._transact("reboot", dxl_id, attempt, timeout_s, retry=False)[1]
        except StatusRefused:
            raise
        except (DeviceTimeoutError, ProtocolError) as exc:
            log.info("%s: no valid status to the reboot (%s); the ping after it will tell", self.device(dxl_id), exc)
            self.drain("reboot", dxl_id)
            return None

    def sync_write(self, address: int, length: int, data: Mapping[int, bytes]) -> None:
        """One Sync Write (0x83) packet of ``length`` bytes per servo; no replies."""
        group = GroupSyncWrite(self.port, self.packets, address, length)
        for dxl_id, payload in data.items():
            if len(payload) != length or not group.addParam(dxl_id, list(payload)):
                raise ValueError(f"sync write at {address}: bad payload {payload!r} for id {dxl_id}")

        def attempt() -> tuple[None, int, int]:
            return None, group.txPacket(), 0
        ids = ", ".join(map(str, data))
        self._transact(f"sync write at {address} to ids {ids}", None, attempt, 0.0, retry=False)

    def sync_read_answers(self, address: int, length: int,
                          ids: Sequence[int]) -> tuple[dict[int, tuple[bytes, int]], list[int]]:
        """One Sync Read (0x82), not retried: the replies that came, and the ids that gave none.

        Returns ``({id: (bytes, ERR byte)}, [ids without a valid reply])``. A missing or
        corrupt reply does not end the receiving: the replies
        after it are still taken (by id), so that only the servos that failed need asking
        again, on their own. Every reply accounted for (valid or garbled), it returns at
        once; if the reply window ran out instead (a servo silent), it settles and flushes
        as before a retry, so a reply that was merely late cannot answer the next instruction.
        """
        group = GroupSyncRead(self.port, self.packets, address, length)
        for dxl_id in ids:
            group.addParam(dxl_id)
        wanted = set(ids)
        what = f"sync read {length} byte(s) at {address} from ids {list(ids)}"
        ran_out = [False]

        def attempt() -> tuple[tuple[dict[int, tuple[bytes, int]], list[int]], int, int]:
            result = group.txPacket()
            if result != COMM_SUCCESS:
                return ({}, []), result, 0
            replies: dict[int, tuple[bytes, int]] = {}
            heard = 0  # the servos' status packets received, valid or garbled: one each
            while heard < len(wanted):
                rx, result = self.packets.rxPacket(self.port, False)
                if result == COMM_SUCCESS:
                    dxl_id, err = rx[PKT_ID], rx[PKT_ERROR]
                    data = bytes(rx[PKT_PARAMETER0 + 1:PKT_PARAMETER0 + 1 + length])
                    if dxl_id in wanted and dxl_id not in replies and err & 0x7F:
                        heard += 1  # a refusal: no answer; its sender is asked again alone, to raise it
                    elif dxl_id in wanted and dxl_id not in replies and len(data) == length:
                        replies[dxl_id] = (data, err)
                        heard += 1
                    elif self.port.isPacketTimeout():  # a stale status, and the window is over
                        ran_out[0] = True
                        break
                    # else a stale status (a late reply to an earlier instruction): keep listening
                elif result == COMM_RX_CORRUPT and not self.port.isPacketTimeout():
                    heard += 1  # a whole packet with a bad CRC: its sender is asked again alone
                else:  # the window ran out, perhaps in the middle of a packet
                    ran_out[0] = True
                    break
            return (replies, [i for i in ids if i not in replies]), COMM_SUCCESS, 0
        (replies, missing), _ = self._transact(what, None, attempt, 0.0, retry=False)
        if ran_out[0]:
            self.drain(what, None)
        return replies, missing
