"""The white standard's reading measured beforehand: the absolute scale of a campaign that
follows the lamp on the sample itself (``[reference] white_mode = "calibration"``).

With the standard mounted, ``gonio calibrate radiometric white --rig RIG`` reads the detector
at one configuration (the campaign's ``white_config_deg``): the mean reading W_cal, and with
the light off (when the rig can switch it and the detector does not subtract its own dark)
the dark D_cal. The level W_cal − D_cal is stored with the white calibration
(:class:`calibration.flatfield.WhiteReference`, table ``[white.measured]``) together with
where, with what and when it was measured. During the campaign the runner re-measures that
configuration *on the sample* at the white cadence (``drift`` rows, S(t)); processing takes
the white at time t as

    W(t) − D(t) = (W_cal − D_cal) · (S(t) − D(t)) / (S(t₀) − D(t₀)),

t₀ the first drift reading: the lamp is assumed unchanged between the calibration and t₀
(measure the calibration right before the run, the lamp warmed up), and followed from then
on by the sample's own reading. Units: the detector's (A for a meter; normalized units per
second, an ROI rate of :mod:`processing.captures`, for a camera).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from drivers.config import Table

from .files import CalibrationError


@dataclass(frozen=True)
class WhiteLevel:
    """A white standard's measured reading.

    Attributes
    ----------
    config_deg : (φi, θi, φo, θo) [deg]
        Where it was measured.
    reading, reading_sem : float
        Mean raw reading (dark included) and its standard error, in ``unit``.
    dark, dark_sem : float
        Dark reading (light off) and its standard error; 0 when none was taken.
    unit : str
    detector : str
        The detector it was measured with (:func:`detector_identity`): a campaign on
        another detector refuses it.
    exposures_s : tuple of float
        The exposures it was read at (a meter: its integration time; a camera: the bracket).
    readings : int
        Readings averaged.
    measured_utc : str
        When, ISO 8601 UTC.
    """

    config_deg: tuple[float, float, float, float]
    reading: float
    reading_sem: float
    dark: float
    dark_sem: float
    unit: str
    detector: str
    exposures_s: tuple[float, ...]
    readings: int
    measured_utc: str

    def __post_init__(self) -> None:
        for key in ("reading", "reading_sem", "dark", "dark_sem"):
            if not math.isfinite(getattr(self, key)):
                raise CalibrationError(f"white level: {key} {getattr(self, key)!r} is not finite")
        if not self.net > 0:
            raise CalibrationError(f"white level: the standard reads {self.reading:.6g} {self.unit}, "
                                   f"no more than the dark {self.dark:.6g} {self.unit}: "
                                   "is the lamp on, the standard mounted, the detector saturated?")

    @property
    def net(self) -> float:
        """W_cal − D_cal."""
        return self.reading - self.dark

    @property
    def net_sem(self) -> float:
        return math.hypot(self.reading_sem, self.dark_sem)

    @property
    def theta_i_deg(self) -> float:
        return self.config_deg[1]

    @property
    def theta_o_deg(self) -> float:
        return self.config_deg[3]

    def to_body(self) -> dict[str, Any]:
        return {"config_deg": [float(v) for v in self.config_deg], "reading": float(self.reading),
                "reading_sem": float(self.reading_sem), "dark": float(self.dark), "dark_sem": float(self.dark_sem),
                "unit": self.unit, "detector": self.detector, "exposures_s": [float(e) for e in self.exposures_s],
                "readings": int(self.readings), "measured_utc": self.measured_utc}

    @classmethod
    def from_table(cls, t: Table) -> "WhiteLevel":
        """From the ``[white.measured]`` table of a white calibration file."""
        cfg = t.get("config_deg", list)
        if len(cfg) != 4 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in cfg):
            raise t.error("config_deg", f"expected [phi_i, theta_i, phi_o, theta_o] in degrees; got {cfg!r}")
        phi_i, theta_i, phi_o, theta_o = (float(v) for v in cfg)
        level = cls((phi_i, theta_i, phi_o, theta_o), t.get("reading", float), t.get("reading_sem", float),
                    t.get("dark", float), t.get("dark_sem", float), t.get("unit", str), t.get("detector", str),
                    tuple(float(e) for e in t.get("exposures_s", list)), t.get("readings", int),
                    t.get("measured_utc", str))
        t.finish()
        return level


#: ``[detector]`` options that say how to reach the instrument, not what it measures.
CONNECTION_OPTIONS = ("port", "baudrate", "timeout_s", "device", "backend", "folder", "destination", "mode")


def detector_identity(detector, simulated: bool) -> str:
    """What makes two ``[detector]`` tables the same detector for a white level: the driver
    and its measuring options (a port or a device path changes; the instrument does not),
    and whether it was the simulated twin (``--simulate``)."""
    options = {k: v for k, v in sorted(detector.options.items()) if k not in CONNECTION_OPTIONS}
    return (detector.driver + "".join(f" {k}={v!r}" for k, v in options.items())
            + (" (simulated)" if simulated and not detector.driver.startswith("simulated") else ""))
