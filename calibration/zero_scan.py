"""Running the zero-offset scans on an open bench (real, emulated or simulated) and recording
the result: a ``zero`` calibration file and the corrected rig file.

The bench needs ``axes`` (an AxisGroup) and a point ``detector`` with ``read()`` (photocell or
power meter) looking at a mirror on the sample holder; the model and the conventions are in
:mod:`calibration.zero`.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from drivers.rig import RigConfig, dump_rig
from drivers.roles import Detector

from .files import CalibrationError, CalibrationFile, write_calibration, write_text_atomically
from .peaks import PeakError, fit_peak
from .zero import (
    FIXED_BY_CONVENTION,
    PeakMeasurement,
    Station,
    ZeroFit,
    ZeroSettings,
    azimuth_scale,
    corrected_rig,
    fit_offsets,
    plan_stations,
    scan_points,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class ZeroCalibration:
    """The outcome of :func:`calibrate_zero`: the fit, the peaks it came from, and both rigs."""

    rig: RigConfig
    corrected: RigConfig
    fit: ZeroFit
    measurements: tuple[PeakMeasurement, ...]
    settings: ZeroSettings

    def to_body(self) -> dict:
        fixed = FIXED_BY_CONVENTION[self.fit.kinematics]
        joints = list(self.fit.offsets_deg)
        body = {
            "rig_name": self.rig.name, "rig_file": str(self.rig.path), "kinematics": self.fit.kinematics,
            "fixed_by_convention": fixed,
            "convention": f"{fixed} keeps its zero offset: it defines azimuth 0; zeniths are referred to the azimuth "
                          "axis; offsets are physical minus commanded joint angle",
            "fit_tilt": self.fit.fit_tilt,
            "residual_rms_deg": self.fit.residual_rms_deg,
            "mirror_tilt_deg": list(self.fit.mirror_tilt_deg),
            "offsets_deg": dict(self.fit.offsets_deg),
            "std_deg": _finite(self.fit.std_deg),
            "previous_zero_offset_deg": {j: self.rig.axes[j].zero_offset_deg for j in joints},
            "zero_offset_deg": {j: self.corrected.axes[j].zero_offset_deg for j in joints},
            "mirror_tilt_std_deg": _finite(dict(zip(("x", "y"), self.fit.mirror_tilt_std_deg))),
            "settings": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self.settings).items()},
            "peaks": [{"station": m.station.label, "scanned": m.scanned, "held_deg": m.held_deg, "peak_deg": m.peak_deg,
                       "width_deg": m.width_deg, "residual_deg": float(r)}
                      for m, r in zip(self.measurements, self.fit.residuals_deg)],
        }
        if not self.fit.fit_tilt:
            del body["mirror_tilt_deg"], body["mirror_tilt_std_deg"]
        return body


def _finite(d: Mapping[str, float]) -> dict[str, float]:
    return {k: float(v) for k, v in d.items() if np.isfinite(v)}


def _read(bench, settings: ZeroSettings) -> float:
    return float(np.mean([bench.detector.read(settings.read_timeout_s).value for _ in range(settings.readings)]))


def _scan(bench, station: Station, scanned: str, held_joint: str, held_deg: float, centre: float,
          half: float, step: float, settings: ZeroSettings) -> PeakMeasurement:
    """Scan ``scanned`` around ``centre`` (joint deg), re-centring while the peak lies beyond."""
    last = None
    for attempt in range(settings.max_recentre + 1):
        points = scan_points(centre, half, step)
        start = {**station.held, held_joint: held_deg, scanned: points[0] - settings.approach_deg}
        bench.axes.check(start)  # the whole scan, before it starts
        bench.axes.check({scanned: float(points[-1])})
        bench.axes.move(start, settings.move_timeout_s)
        there = bench.axes.positions_deg(settings.read_timeout_s)
        readings, reached, held = np.empty(points.size), np.empty(points.size), np.empty(points.size)
        for k, p in enumerate(points):  # one move and one reading per point: hardware I/O, not numerics
            # the read-back positions, not the targets: a servo stops on its nearest tick
            # (0.088° for a Dynamixel), within its tolerance
            at = bench.axes.move({scanned: float(p)}, settings.move_timeout_s)
            reached[k], held[k] = at.get(scanned, p), at.get(held_joint, held_deg)
            readings[k] = _read(bench, settings)
        try:
            peak = fit_peak(reached, readings, settings.fraction)
        except PeakError as exc:
            last = exc
            if exc.unbracketed and attempt < settings.max_recentre:
                # on the maximum: the window moves by up to half its width towards the peak
                centre = float(points[np.argmax(readings)])
                log.info("zero calibration: %s: %s; re-centring the %s scan on %.3f deg",
                         station.label, exc, scanned, centre)
                continue
            break
        log.debug("zero calibration: %s: %s peak at %.4f deg (width %.3f deg, %d points)", station.label, scanned,
                  peak.position, peak.sigma, peak.points)
        return PeakMeasurement(station, scanned, float(np.mean(held)), peak.position, peak.sigma, reached, readings,
                               {n: float(there[n]) for n in station.held})
    assert last is not None  # the loop runs at least once and ends only with a return or on a PeakError
    hint = " (is the mirror on the holder, the light on and the detector connected?)" if last.unbracketed == 0 else ""
    raise CalibrationError(f"zero calibration: station {station.label}: {scanned} scan around {centre:.3f} deg: "
                           f"{last}{hint}")


def measure_peaks(bench, stations: list[Station], settings: ZeroSettings) -> list[PeakMeasurement]:
    """Both scans of every station: detector_zenith, then detector_azimuth at that peak."""
    out = []
    for st in stations:
        z = _scan(bench, st, "detector_zenith", "detector_azimuth", st.detector_azimuth_deg, st.detector_zenith_deg,
                  settings.window_deg, settings.step_deg, settings)
        out.append(z)
        if "detector_azimuth" in st.scans:
            scale = azimuth_scale(z.peak_deg)
            out.append(_scan(bench, st, "detector_azimuth", "detector_zenith", z.peak_deg, st.detector_azimuth_deg,
                             settings.window_deg * scale, settings.step_deg * scale, settings))
    return out


def calibrate_zero(bench, settings: ZeroSettings = ZeroSettings()) -> ZeroCalibration:
    """Plan, scan and fit the zero offsets of ``bench`` (see :mod:`calibration.zero`).

    Raises
    ------
    CalibrationError
        A detector without ``read()``, stations that cannot determine the offsets, a scan
        without a peak.
    drivers.errors.DeviceError
        The hardware failed.
    """
    rig = bench.rig
    if bench.axes is None:
        raise CalibrationError(f"zero calibration: rig {rig.name!r}: the bench was opened without its axes")
    if not isinstance(bench.detector, Detector):
        kind = "none" if bench.detector is None else type(bench.detector).__name__
        raise CalibrationError(f"zero calibration: rig {rig.name!r} needs a point detector with read() (a photocell or "
                               f"power meter) behind the mirror; its detector is {kind}")
    stations = plan_stations(rig, settings)
    log.info("zero calibration: %d stations on rig %s", len(stations), rig.name)
    if bench.light is not None:
        bench.light.on(settings.read_timeout_s)
    measurements = measure_peaks(bench, stations, settings)
    fit = fit_offsets(rig.kinematics, measurements, settings.fit_tilt)
    return ZeroCalibration(rig, corrected_rig(rig, fit), fit, tuple(measurements), settings)


def save_zero(result: ZeroCalibration, corrected_out: str | Path,
              record_out: str | Path | None = None) -> CalibrationFile:
    """Write the ``zero`` calibration file (``record_out``, as in :func:`write_calibration`) and
    the corrected rig file (``corrected_out``), which names the calibration's id."""
    cal = write_calibration("zero", result.to_body(), record_out)
    deltas = ", ".join(f"{j} {d:+.4f}" for j, d in result.fit.offsets_deg.items() if j != result.fit.fixed_joint)
    header = (f"# Zero offsets corrected by gonio calibrate zero: calibration {cal.id} ({cal.created_utc}).\n"
              f"# Added to zero_offset_deg [deg]: {deltas}; {result.fit.fixed_joint} unchanged (defines azimuth 0).\n")
    write_text_atomically(corrected_out, header + dump_rig(result.corrected))
    log.info("wrote corrected rig %s", corrected_out)
    return cal
