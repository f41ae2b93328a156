"""Newport 1830-C optical power meter on a pty, speaking its single-letter protocol.

The protocol as modelled (see :mod:`drivers.newport1830c` for the sources and what is
assumed): ASCII lines, LF-terminated, a letter and an argument; set commands get **no
reply**, queries (``?``) get one line. Lower case is accepted, as the manual says.

=========  ===========================================================================
``D?``     the reading, in the present units; watts as ``+.75E-9`` (hardware-observed)
``Q?``     status byte 0 ... 255, decimal: bit 0 parameter error, 1 command error (both
           sticky until ``C``), 2 saturation, 3 over-range (both the present input),
           5 busy (auto-ranging / settling), 7 read done
``C``      clear the status byte
``R0``     auto range; ``R1`` ... ``R8`` fixed ranges; ``R?`` the range in use (1 ... 8)
``W<nm>``  wavelength, whole nm within the detector's limits; ``W?``
``F1/2/3`` filter slow (mean of 16 samples) / medium (4) / fast (none); ``F?``
``Z1/Z0``  zero on (the present reading becomes the zero, subtracted from then on) / off; ``Z?``
``U1..4``  units W / dB / dBm / REL (dB and REL against the reference stored by ``S``); ``U?``
``A0/A1``  attenuator; ``G0/G1`` hold / go; ``B``, ``K``, ``L``, ``E`` are stored only
=========  ===========================================================================

Emulator choices (not documented by Newport as far as we know): range ``n`` has full
scale ``range1_full_scale_w * 10**(n-1)``; above the top range the detector saturates
(bits 2 and 3). An over-range ``D?`` returns the clipped full scale. Power-on state:
auto range, filter medium, zero off, watts, attenuator off, go. ``R``/``W`` changes keep
the meter busy for ``busy_s`` clock seconds.

Sampling: the meter samples on a grid of ``sample_period_s`` on the clock; sample ``k`` is
the input over ``[(k − 1)·P, k·P]`` and a ``D?`` at time ``t`` answers the filter's mean of
the last ``n`` samples completed by ``t`` (fast: the latest one), so the reading changes
once per sample period, as a real meter's does, however often it is asked.

The signal comes from ``reading_source(now_s) -> watts``, like the Keithley emulator's; a
source that takes a window, ``reading_source(end_s, window_s)`` (the EmulatedBench's), gives
each sample's mean over its period, integrated along moving arms, and is asked once per
sample (it may be noisy: asking twice would draw the noise twice); a one-argument source is
read at each sample's end.
"""

from __future__ import annotations

import math
from typing import Callable

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.newport1830c import FILTER_SAMPLES  # the driver's statement of the filters

from .line import LineEmulator, takes_window, window_mean

#: Samples an emulated meter remembers (its slow filter averages 16).
_SAMPLES_KEPT = 64

(ST_PARAM_ERR, ST_CMD_ERR, ST_SATURATED, ST_OVER_RANGE, ST_MAV, ST_BUSY, ST_SRQ,
 ST_READ_DONE) = (1 << i for i in range(8))
N_RANGES = 8


def fmt_watts(x: float) -> str:
    """The meter's watts format: ``7.5e-10`` -> ``+.75E-9`` (4 significant digits)."""
    if x == 0 or not math.isfinite(x):
        return "+.0E0"
    mantissa, exp = f"{abs(x):.3e}".split("e")
    digits = mantissa.replace(".", "").rstrip("0") or "0"
    return f"{'-' if x < 0 else '+'}.{digits}E{int(exp) + 1}"


class Newport1830CEmulator(LineEmulator):
    """An emulated Newport 1830-C.

    Parameters
    ----------
    reading_source : callable(now_s) -> float
        Optical power on the detector in watts at clock time ``now_s``.
    clock : Clock
        Time for filtering, settling and the reading source.
    wavelength_nm : int
        Power-on wavelength setting.
    wavelength_limits_nm : (int, int)
        The detector's calibrated span; ``W`` outside it is a parameter error.
    range1_full_scale_w : float
        Full scale of range 1 in watts; each range is a decade above the previous.
    sample_period_s : float
        Interval between the meter's internal samples, over which the filter averages.
    busy_s : float
        Clock seconds the meter stays busy after a range or wavelength change.
    """

    name = "newport1830c-emulator"

    def __init__(
        self,
        reading_source: Callable[[float], float] = lambda now_s: 0.0,
        *,
        clock: Clock = SYSTEM_CLOCK,
        wavelength_nm: int = 633,
        wavelength_limits_nm: tuple[int, int] = (400, 1100),
        range1_full_scale_w: float = 2e-9,
        sample_period_s: float = 0.04,
        busy_s: float = 0.0,
    ) -> None:
        self.reading_source = reading_source
        self.clock = clock
        self.wavelength_limits_nm = wavelength_limits_nm
        self.range1_full_scale_w = float(range1_full_scale_w)
        self.sample_period_s = float(sample_period_s)
        self.busy_s = float(busy_s)
        self.wavelength_nm = int(wavelength_nm)
        self.range = 0  # 0 = auto
        self.active_range = 1
        self.filter = 2
        self.zero_on = False
        self.zero_w = 0.0
        self.units = 1
        self.reference_w = 1e-3
        self.settings = {"A": 0, "B": 1, "G": 1, "K": 1, "L": 0, "E": 0}
        self.sticky = 0
        self.busy_until = -math.inf
        self.held: str | None = None
        self._samples: dict[int, float] = {}
        super().__init__(terminator=b"\n", reply_terminator=b"\n")

    # -- the measurement ------------------------------------------------------------------
    @property
    def reading_source(self):
        return self._source

    @reading_source.setter
    def reading_source(self, source) -> None:
        self._source = source
        self._windowed = takes_window(source)
        self._samples = {}

    def _sample_w(self, k: int) -> float:
        """Sample ``k``: the input over ``[(k − 1)·P, k·P]`` (a windowed source's, asked once)."""
        end = k * self.sample_period_s
        if not self._windowed:
            return float(self._source(end))
        value = self._samples.get(k)
        if value is None:
            value = self._samples[k] = window_mean(self._source, end, self.sample_period_s)
            if len(self._samples) > _SAMPLES_KEPT:
                del self._samples[min(self._samples)]
        return value

    def full_scale_w(self, rng: int) -> float:
        return self.range1_full_scale_w * 10.0 ** (rng - 1)

    def _power_w(self) -> float:
        """Filtered optical power now (before zero), in watts: the mean of the filter's last
        samples completed by now (module notes)."""
        last = math.floor(self.clock.now() / self.sample_period_s + 1e-9)
        n = FILTER_SAMPLES[self.filter]
        return sum(self._sample_w(last - j) for j in range(n)) / n

    def _evaluate(self) -> tuple[float, int]:
        """(displayed power in W, condition bits) for the input as it is now."""
        p = self._power_w()
        bits = 0
        if self.range == 0:
            fits = [r for r in range(1, N_RANGES + 1) if abs(p) <= self.full_scale_w(r)]
            self.active_range = fits[0] if fits else N_RANGES
        else:
            self.active_range = self.range
        top = self.full_scale_w(N_RANGES)
        fs = self.full_scale_w(self.active_range)
        if abs(p) > top:
            bits |= ST_SATURATED | ST_OVER_RANGE
        elif abs(p) > fs:
            bits |= ST_OVER_RANGE
        if bits:
            p = math.copysign(fs, p)
        return p - (self.zero_w if self.zero_on else 0.0), bits

    def _format(self, p: float) -> str:
        if self.units == 1:
            return fmt_watts(p)
        ref = 1e-3 if self.units == 3 else self.reference_w
        if self.units == 4:
            return f"{p / ref:.4f}"
        return f"{10 * math.log10(max(p, 1e-30) / ref):.2f}"

    # -- command dispatch -----------------------------------------------------------------------
    def execute(self, command: str) -> str | None:
        letter, arg = command[0].upper(), command[1:].strip()
        if arg == "?":
            return self._query(letter)
        self._set(letter, arg)
        return None

    def _bad_param(self) -> None:
        self.sticky |= ST_PARAM_ERR

    def _query(self, letter: str) -> str | None:
        if letter == "D":
            if self.settings["G"] == 0 and self.held is not None:
                return self.held
            p, _ = self._evaluate()
            self.held = self._format(p)
            return self.held
        if letter == "Q":
            _, bits = self._evaluate()
            busy = ST_BUSY if self.clock.now() < self.busy_until else 0
            return str(self.sticky | bits | busy | ST_READ_DONE)
        if letter == "R":
            self._evaluate()
            return str(self.active_range)
        if letter == "W":
            return str(self.wavelength_nm)
        if letter == "F":
            return str(self.filter)
        if letter == "Z":
            return "1" if self.zero_on else "0"
        if letter == "U":
            return str(self.units)
        if letter in self.settings:
            return str(self.settings[letter])
        self.sticky |= ST_CMD_ERR
        return None

    def _set(self, letter: str, arg: str) -> None:
        if letter == "C" and not arg:
            self.sticky = 0
            return
        if letter == "S" and not arg:
            self.reference_w = self._power_w()
            return
        if letter not in "RWFZUABGKLE":
            self.sticky |= ST_CMD_ERR
            return
        if not arg.isdigit():
            self._bad_param()
            return
        n = int(arg)
        if letter == "R":
            if n > N_RANGES:
                return self._bad_param()
            self.range = n
            self.busy_until = self.clock.now() + self.busy_s
        elif letter == "W":
            lo, hi = self.wavelength_limits_nm
            if not lo <= n <= hi:
                return self._bad_param()
            self.wavelength_nm = n
            self.busy_until = self.clock.now() + self.busy_s
        elif letter == "F":
            if n not in FILTER_SAMPLES:
                return self._bad_param()
            self.filter = n
        elif letter == "Z":
            if n not in (0, 1):
                return self._bad_param()
            self.zero_on = False
            if n == 1:
                self.zero_w, _ = self._evaluate()
            self.zero_on = n == 1
        elif letter == "U":
            if not 1 <= n <= 4:
                return self._bad_param()
            self.units = n
        else:
            if n not in ((0, 1, 2) if letter == "K" else (0, 1)):
                return self._bad_param()
            self.settings[letter] = n
            if letter == "G" and n == 1:
                self.held = None
