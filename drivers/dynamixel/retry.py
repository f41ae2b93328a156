"""The one retry policy of every Dynamixel transaction that gets a reply.

Every instruction answered by a status packet goes through :meth:`RetryPolicy.run` (called by
:class:`~drivers.dynamixel.link.SdkLink`): pings, reads and writes, and each servo's share of a
Sync Read (the Sync Read is its first attempt; a servo whose reply was missing or garbled gets
the remaining attempts as plain Reads, :meth:`~drivers.dynamixel.link.SdkLink.read_alone`).
Opening a bus is no exception: the ping and model check, the control-table reads and the
torque, mode and profile writes of :class:`~drivers.dynamixel.bus.DynamixelBus` meet a noisy
bus with the same attempts as a move's polls do.

Retried (docs/hardware.md, "Dynamixel Protocol 2.0 and the Python SDK"): COMM_RX_TIMEOUT
("There is no status packet!": nothing came — a reply dropped, or late), COMM_RX_CORRUPT
("Incorrect status packet!": a bad CRC, a packet cut short, a garbled header or length) and
COMM_RX_FAIL. Not retried: a status carrying an error number (the servo refused; asking again
gets the same answer), port I/O errors and the SDK's own refusals (COMM_PORT_BUSY, TX
failures), which are program errors or a dead port.

Before each retry the input is drained (:meth:`~drivers.dynamixel.link.SdkLink.drain`): after
nothing came, about one reply window is waited out first (:attr:`RetryPolicy.settle_s`), so
that a reply that was merely late lands and is discarded; after something garbled came, the
reply is there and only its tail may still be on its way, so :data:`QUIET_S` is waited; then
input is discarded until the line stays quiet for :data:`QUIET_S`. Protocol 2.0 has no
sequence numbers: a late status of the same servo, or the tail of a garbled one, would
otherwise pass for the answer to the retry (the SDK's own flush before each send only clears
what has already arrived).

How many attempts: :data:`ATTEMPTS` = 10, the least n with 0.3ⁿ < 10⁻⁵. With 30 % of replies
lost independently (20 % corrupted and 10 % dropped, what ``benchmarks/bench_bus.py --faults``
and the tests put on the emulator), a transaction fails once in 170 000, and a ``gonio move``
— opening four servos (about 45 transactions) plus the move (about 12 reads) — once in 3 000.
The price is paid by a servo that is not there (wrong id or baud rate, no power): it is given
up on after ten reply windows and settles, 0.7 s on a wire at 57600 baud, about 5.7 s over a
pseudo-terminal (whose reply allowance stretches both).

Idempotence: a retry sends again an instruction whose first copy may well have been carried
out — only its status was lost. Reads and pings change nothing. A write of register values is
idempotent: writing the same bytes twice leaves the servo as writing them once did. That holds
for Goal Position too: the same goal again is the same target (a real servo re-plans its
profile from where it is to the same place; the emulator restarts it from rest, to the same
place), and the driver writes goals with a status only at rest or to stop. EEPROM items
(Operating Mode, Drive Mode) are written only when they differ, so a retry spends at most one
more of their write cycles. Not idempotent, and so never retried here: Reboot (sent again while
the firmware restarts, it goes unanswered, or reboots the servo a second time and resets its
turn count once more — :meth:`~drivers.dynamixel.servo.Servo.recover` sends it once and judges
it by the ping and the Hardware Error Status that follow), and instructions without a reply
(Sync Write, a write at Status Return Level < 2), which cannot tell a lost packet from one
taken: the bus reads their effect back (goals, profiles) and sends them once more instead.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Callable, TypeVar

from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_FAIL, COMM_RX_TIMEOUT, COMM_SUCCESS

log = logging.getLogger(__name__)

T = TypeVar("T")

#: Attempts per transaction, the first included (module notes: 0.3 ** 10 < 1e-5).
ATTEMPTS = 10
#: SDK results worth another attempt: nothing came, or something garbled.
RETRYABLE = (COMM_RX_TIMEOUT, COMM_RX_CORRUPT, COMM_RX_FAIL)
#: One SDK reply window on a wire (2 x 16 ms latency timer + 2 ms, plus a little), waited
#: after a failed attempt so that a late reply lands before the input is drained.
WIRE_SETTLE_S = 0.035
#: A line counts as drained once no byte has come for this long: longer than an FTDI
#: adapter's latency timer (16 ms), after which it passes on whatever it holds.
QUIET_S = 0.02
#: Bound on the rounds of draining a line that keeps talking (a babbling device).
DRAIN_ROUNDS = 50


@dataclass(frozen=True)
class RetryPolicy:
    """How a Dynamixel transaction is retried (module notes).

    Attributes
    ----------
    attempts : int
        Attempts per transaction, the first included (>= 1).
    allowance_s : float
        Extra real seconds a pseudo-terminal adds to every reply window
        (:data:`~drivers.dynamixel.link.PTY_REPLY_ALLOWANCE_S`; 0 on a wire): the settle
        before a retry is stretched by as much.
    """

    attempts: int = ATTEMPTS
    allowance_s: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.attempts, bool) or not isinstance(self.attempts, int) or self.attempts < 1:
            raise ValueError(f"retry policy: attempts {self.attempts!r} must be an integer >= 1")
        if not self.allowance_s >= 0:
            raise ValueError(f"retry policy: allowance_s {self.allowance_s!r} must be >= 0")

    @classmethod
    def with_retries(cls, retries: int | None, allowance_s: float = 0.0) -> "RetryPolicy":
        """The policy for ``retries`` extra attempts (None: the default :data:`ATTEMPTS`)."""
        if retries is None:
            return cls(ATTEMPTS, allowance_s)
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise ValueError(f"retries {retries!r} must be an integer >= 0")
        return cls(retries + 1, allowance_s)

    @property
    def settle_s(self) -> float:
        """Real seconds waited after a failed attempt before the input is drained."""
        return WIRE_SETTLE_S + self.allowance_s

    def wait_before_drain_s(self, result: int) -> float:
        """Real seconds to wait after a failed attempt before draining: a reply window when
        nothing came (it may be late), else :data:`QUIET_S` (its tail may be on its way)."""
        return self.settle_s if result == COMM_RX_TIMEOUT else QUIET_S

    def budget_s(self, timeout_s: float, attempts: int) -> float:
        """Real seconds a transaction of ``attempts`` may take: the caller's ``timeout_s``, and
        per attempt its settle and the pty allowance of its reply window (what a failed attempt
        costs beyond the caller's reckoning)."""
        return timeout_s + attempts * (self.settle_s + self.allowance_s)

    def run(self, attempt: Callable[[], tuple[T, int, int]], drain: Callable[[int], None], *,
            attempts: int | None = None, timeout_s: float = 1.0,
            what: str = "transaction") -> tuple[T, int, int, int]:
        """Call ``attempt`` (one SDK exchange: value, comm result, status ERR byte) until it
        succeeds, fails in a way not worth retrying, or the attempts or the time run out;
        ``drain(result)`` before every retry, with the failed attempt's result. Returns
        ``(value, result, err, attempts made)``: the caller turns a result other than
        COMM_SUCCESS into its error.

        ``attempts`` overrides :attr:`attempts` (a Sync Read's servos read alone get the ones
        left after the Sync Read); ``timeout_s`` bounds them in real time (:meth:`budget_s`).
        """
        limit = self.attempts if attempts is None else attempts
        if limit < 1:
            raise ValueError(f"{what}: attempts {limit} must be >= 1")
        deadline = time.monotonic() + self.budget_s(timeout_s, limit)
        n = 0
        while True:
            n += 1
            value, result, err = attempt()
            if result == COMM_SUCCESS or result not in RETRYABLE or n >= limit or time.monotonic() >= deadline:
                return value, result, err, n
            log.debug("%s: attempt %d of %d failed (result %d); draining, then again", what, n, limit, result)
            drain(result)
