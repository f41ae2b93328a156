"""A serial shutter on a pty, speaking the line protocol of :mod:`drivers.light`.

``OPEN`` / ``CLOSE`` answer ``OK`` once the move is done (``move_s`` clock seconds),
``STATE?`` answers ``OPEN`` or ``CLOSED``; anything else answers ``ERR unknown command``.
Power-on state: CLOSED.

Faults: :attr:`ShutterEmulator.stuck` (the blade no longer moves: the commands are
acknowledged with ``OK`` but the state stays where it is, so a stuck-open shutter reports
OPEN after CLOSE — what a driver must notice), :meth:`ShutterEmulator.error_next`
(the next command answers ``ERR <text>``), plus the line faults of
:class:`~simulator.emulators.line.LineEmulator`.
"""

from __future__ import annotations

from drivers.clock import SYSTEM_CLOCK, Clock

from .line import LineEmulator


class ShutterEmulator(LineEmulator):
    """An emulated serial shutter.

    Parameters
    ----------
    clock : Clock
        Time for the blade's travel.
    move_s : float
        Seconds a move takes before ``OK``.
    stuck : bool
        Start with the blade stuck.
    """

    name = "shutter-emulator"

    def __init__(self, *, clock: Clock = SYSTEM_CLOCK, move_s: float = 0.0, stuck: bool = False) -> None:
        self.clock = clock
        self.move_s = float(move_s)
        self.stuck = stuck
        self.state = "CLOSED"
        self.moves = 0
        self._errors: list[str] = []
        super().__init__(terminator=b"\n", reply_terminator=b"\n")

    def error_next(self, text: str = "jammed") -> None:
        """Make the next command answer ``ERR <text>`` (and not move)."""
        with self._state_lock:
            self._errors.append(text)

    @property
    def is_open(self) -> bool:
        return self.state == "OPEN"

    def execute(self, command: str) -> str | None:
        if self._errors:
            return f"ERR {self._errors.pop(0)}"
        if command in ("OPEN", "CLOSE"):
            self.clock.sleep(self.move_s)
            if not self.stuck:
                self.state = "OPEN" if command == "OPEN" else "CLOSED"
                self.moves += 1
            return "OK"
        if command == "STATE?":
            return self.state
        return "ERR unknown command"
