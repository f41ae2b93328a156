"""Light sources: the :class:`~drivers.roles.LightSource` role.

``on`` means light reaches the sample; ``off`` means it does not, which is what dark
measurements (detector offset, camera dark frames) need. A rig whose lamp cannot be
blocked says so loudly rather than pretending:

- :class:`AlwaysOnLight` — a lamp with no shutter. ``off()`` raises
  :class:`~drivers.errors.DeviceError`: dark measurements are impossible, and the caller
  must know instead of recording a "dark" frame that is lit.
- :class:`SerialShutter` — a shutter (solenoid, servo flag, ...) in front of the lamp,
  driven by a microcontroller on a serial port with the line protocol below. Every move
  is verified by reading the state back; :meth:`SerialShutter.close` closes the shutter
  (light off) before closing the port.

Serial shutter protocol (for building the firmware side, e.g. on an Arduino)
----------------------------------------------------------------------------
- RS-232 / USB-serial, 9600 baud, 8N1, no handshake. ASCII, one command per line,
  terminated by LF (``\\n``); a CR before the LF must be ignored. Commands are upper case.
- Commands and replies (one reply line per command, LF-terminated):

  ============  ================================================================
  ``OPEN``      open the shutter; reply ``OK`` **after** the blade has arrived
  ``CLOSE``     close the shutter; reply ``OK`` after it has arrived
  ``STATE?``    reply ``OPEN`` or ``CLOSED`` — the state as sensed if there is a
                position switch, else as last commanded
  ============  ================================================================

- Errors: reply ``ERR <text>`` (e.g. ``ERR unknown command``, ``ERR jammed``), never
  silence. Unknown commands get ``ERR unknown command``; lines longer than 32 characters
  may be discarded with ``ERR line too long``.
- Power-on state: CLOSED. The firmware sends nothing unsolicited.
- A move must finish within the host's timeout (1 s by default here).
- Many Arduino boards reset when the port is opened (DTR): pass ``settle_s`` (about 2 s)
  so that the driver waits before its first command.

A minimal Arduino sketch (servo flag on pin 9, no position switch)::

    #include <Servo.h>
    Servo flag; String line; bool isOpen = false;
    void setup() { flag.attach(9); flag.write(0); Serial.begin(9600); }
    void loop() {
      while (Serial.available()) {
        char c = Serial.read();
        if (c == '\\r') continue;
        if (c != '\\n') { if (line.length() < 32) line += c; continue; }
        if (line == "OPEN")        { flag.write(90); delay(300); isOpen = true;  Serial.print("OK\\n"); }
        else if (line == "CLOSE")  { flag.write(0);  delay(300); isOpen = false; Serial.print("OK\\n"); }
        else if (line == "STATE?") { Serial.print(isOpen ? "OPEN\\n" : "CLOSED\\n"); }
        else                       { Serial.print("ERR unknown command\\n"); }
        line = "";
      }
    }
"""

from __future__ import annotations

import logging

from .clock import SYSTEM_CLOCK, Clock
from .errors import ClosesSafely, DeviceError, HardwareFault, check_timeout
from .line_instrument import LineInstrument

log = logging.getLogger(__name__)


class AlwaysOnLight(ClosesSafely):
    """A lamp without a shutter: always on, and ``off()`` says it cannot be switched off.

    Parameters
    ----------
    name : str
        The light's name in the rig.
    """

    def __init__(self, name: str = "lamp") -> None:
        self.name = name
        self.device = f"light {name}"

    def on(self, timeout_s: float = 1.0) -> None:
        """Nothing to do: the lamp is always on."""
        check_timeout(self.device, timeout_s)

    def off(self, timeout_s: float = 1.0) -> None:
        """Always raises: this light has no shutter.

        Raises
        ------
        DeviceError
            Dark measurements are impossible with this light; add a shutter
            (:class:`SerialShutter`) or block the beam by hand.
        """
        check_timeout(self.device, timeout_s)
        raise DeviceError(self.device, "this light cannot be switched off (always on, no shutter): "
                          "dark measurements are impossible; "
                          "add a shutter or take dark readings with the beam blocked by hand")

    def is_on(self, timeout_s: float = 1.0) -> bool:
        check_timeout(self.device, timeout_s)
        return True

    def close(self) -> None:
        """Nothing to close; the lamp stays on (it cannot be switched off from here)."""

    def __repr__(self) -> str:
        return f"AlwaysOnLight({self.name!r})"


class SerialShutter(LineInstrument):
    """A shutter on a serial port speaking the protocol in the module docstring.

    Parameters
    ----------
    port, baudrate, timeout_s, terminator, clock, name
        As :class:`~drivers.line_instrument.LineInstrument`'s: ``timeout_s``, the default
        per command, must cover the blade's travel; the clock times ``settle_s``.
    settle_s : float
        Seconds to wait after opening the port before the first command (Arduino reset).

    Raises
    ------
    NotConnectedError
        If the port cannot be opened.
    """

    kind = "shutter"

    def __init__(
        self,
        port: str,
        baudrate: int = 9600,
        timeout_s: float = 1.0,
        terminator: str = "\n",
        clock: Clock = SYSTEM_CLOCK,
        *,
        settle_s: float = 0.0,
        name: str = "shutter",
    ) -> None:
        super().__init__(port, name=name, baudrate=baudrate, timeout_s=timeout_s, terminator=terminator,
                         read_terminator="\n", clock=clock)
        if settle_s > 0:
            clock.sleep(settle_s)

    def _ask(self, command: str, timeout_s: float) -> str:
        reply = self._line.query(command, timeout_s).strip()
        if reply.startswith("ERR"):
            text = reply[3:].strip() or "(no text)"
            raise HardwareFault(self.device, f"{command!r} failed: {text}")
        return reply

    def _state(self, timeout_s: float) -> str:
        reply = self._ask("STATE?", timeout_s)
        if reply not in ("OPEN", "CLOSED"):
            raise self._unexpected_reply("STATE?", reply, "'OPEN' or 'CLOSED'")
        return reply

    def _move(self, command: str, want: str, timeout_s: float | None) -> None:
        t = self._timeout(timeout_s)
        deadline = self._deadline(t)
        with self._lock:
            reply = self._ask(command, t)
            if reply != "OK":
                raise self._unexpected_reply(command, reply, "'OK'")
            state = self._state(self._left(deadline))
            if state != want:
                raise HardwareFault(self.device, f"shutter reports {state} after {command} (expected {want}): stuck?")
        log.debug("%s: %s", self.device, want)

    def on(self, timeout_s: float | None = None) -> None:
        """Open the shutter and verify it reports OPEN."""
        self._move("OPEN", "OPEN", timeout_s)

    def off(self, timeout_s: float | None = None) -> None:
        """Close the shutter and verify it reports CLOSED.

        Raises
        ------
        HardwareFault
            If the shutter answers ``ERR ...`` or still reports OPEN (stuck).
        """
        self._move("CLOSE", "CLOSED", timeout_s)

    def is_on(self, timeout_s: float | None = None) -> bool:
        """True if the shutter reports OPEN (light on the sample)."""
        with self._lock:
            return self._state(self._timeout(timeout_s)) == "OPEN"

    def _make_safe(self) -> None:
        """On :meth:`close`: close the shutter (light off) before the port closes.

        If the shutter cannot be confirmed closed, the port is closed anyway and the error
        is raised, so the caller knows the light may still be on.
        """
        self.off()
