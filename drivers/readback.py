"""How long a meter's buffered readings may take: one deadline, derived, never a fixed slack.

A fly scan's readings come back in one burst after its segment (the Keithley 6485's
``TRAC:DATA?``, ~43 bytes a reading) or one query at a time (the Newport 1830-C's ``D?`` and
``Q?``), and the buffer fills at the meter's own pace first (``TRAC:POIN:ACT?`` is answered
when the run ends). How long that takes grows with the count and shrinks with the baud rate:
290 readings at 9600 baud are 12.5 kB, 13 s on the wire, where a fixed second of slack after
the nominal time is nothing, and on a loaded host the far end (an emulator on the same
machine, a USB adapter's latency timer, this process's own reader) runs late in proportion to
the work. :func:`readback_deadline_s` is the one place that turns counts, bytes, baud rate
and the meter's timing into a wall-clock bound; the drivers' buffered reads and the fly
runner take theirs from it.
"""

from __future__ import annotations

import math

#: Bits on the wire per byte: 8N1 (start bit, 8 data bits, stop bit).
BITS_PER_BYTE = 10
#: The nominal time is multiplied by this for a loaded host. Why 2: the nominal is what a
#: quiet wire and an idle meter take; what stretches it scales with it (a reader thread
#: descheduled between chunks, an emulator's meter computing each reading on a busy machine)
#: and has been seen at 1.17x (290 readings, 7.11 s against 6.09 s, on a machine shared by
#: eight people). Twice the nominal covers a host running the exchange at half speed, and
#: costs only when the meter is really gone — then it is declared so after twice the time
#: the exchange needs, not after a fixed second beyond it.
LOADED_HOST_FACTOR = 2.0


def readback_deadline_s(count: int, *, floor_s: float, bytes_per_reading: float = 0.0,
                        overhead_bytes: float = 0.0, baudrate: float | None = None,
                        per_reading_s: float = 0.0, fixed_s: float = 0.0) -> float:
    """Wall-clock seconds to allow for ``count`` readings to be taken and/or sent back.

    ``LOADED_HOST_FACTOR × (wire + meter) + floor_s``, where

    - wire = (count × ``bytes_per_reading`` + ``overhead_bytes``) × 10 bits / ``baudrate``:
      the bytes of the exchange, commands and replies, at 8N1;
    - meter = count × ``per_reading_s`` + ``fixed_s``: the meter's own timing, e.g. the arm
      timer's interval per reading plus one integration (the Keithley's run), or a move's
      duration (a fly segment);
    - ``floor_s``: the fixed latencies that do not scale with the count (the meter's reply
      timeout: its parse-and-answer, a USB adapter's latency timer, the scheduler's wake-up);
      and never less than that.

    Parameters
    ----------
    count : int
        Readings (>= 0).
    floor_s : float
        Added once, > 0 (the instrument's reply timeout).
    bytes_per_reading, overhead_bytes : float
        Bytes on the wire per reading and once per exchange (both directions).
    baudrate : float, optional
        Bits per second; required when there are bytes.
    per_reading_s, fixed_s : float
        The meter's time per reading and once [s].

    Raises
    ------
    ValueError
        A negative or non-finite input, a floor <= 0, bytes without a baud rate.
    """
    values = {"count": count, "floor_s": floor_s, "bytes_per_reading": bytes_per_reading,
              "overhead_bytes": overhead_bytes, "per_reading_s": per_reading_s, "fixed_s": fixed_s}
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ValueError(f"readback deadline: {name} {value!r} must be a finite number >= 0")
    if floor_s <= 0:
        raise ValueError(f"readback deadline: floor_s {floor_s!r} must be > 0")
    wire_bytes = count * bytes_per_reading + overhead_bytes
    wire_s = 0.0
    if wire_bytes:
        if not (baudrate and math.isfinite(baudrate) and baudrate > 0):
            raise ValueError(f"readback deadline: {wire_bytes:g} bytes need a baud rate > 0, got {baudrate!r}")
        wire_s = wire_bytes * BITS_PER_BYTE / baudrate
    meter_s = count * per_reading_s + fixed_s
    return LOADED_HOST_FACTOR * (wire_s + meter_s) + floor_s
