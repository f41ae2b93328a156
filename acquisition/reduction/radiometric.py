"""Radiometric calibration measurements, live on an open bench or from a campaign journal:
what ``gonio calibrate radiometric`` (:mod:`acquisition.cli.calibrate_radiometric`) fits
and writes as calibration files.

Live: :func:`capture_dark` (a camera) and :func:`read_dark` (a meter) switch the light off
for their frames or readings (:meth:`acquisition.run.bench.Bench.light_off`), and back on;
:func:`capture_lit` captures exposure series of whatever is in front of the camera, the
white reference on the sample holder of a simulated bench. A simulated camera's raw files
are removed once decoded. From a journal: its dark rows (:func:`journal_rows`,
:func:`row_files`, :func:`row_temperature`) and its white references, or the drift readings
of a ``white_mode = "calibration"`` campaign (:func:`journal_whites`).
"""

from __future__ import annotations

import logging
from contextlib import contextmanager
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

#: Reflectance of the white reference a simulated bench puts on the sample holder.
SIMULATED_WHITE = 0.99


# -- live, on an open bench -----------------------------------------------------------------------
def capture_dark(bench, exposures_s, frames: int) -> list:
    """Light off, ``frames`` camera frames at each exposure, light back on: the Planes."""
    from calibration.radiometric import capture_frames

    with _light_off(bench):
        return _drop_scratch(bench, capture_frames(bench.detector, exposures_s, frames))


def read_dark(bench, readings: int, integration_s=None, timeout_s: float = 30.0) -> dict:
    """Light off, ``readings`` meter readings at each integration time, light back on.
    Returns arrays ``readings``, ``integration_s``, ``t_s`` and the ``unit``."""
    from drivers.roles import Integrating

    det = bench.detector
    settings = list(integration_s) if integration_s else [None]
    if settings != [None] and not isinstance(det, Integrating):
        raise ValueError(f"detector {det.name}: integration times cannot be set on it; leave out --integration")
    values, its, times, unit = [], [], [], "A"
    with _light_off(bench):
        for it in settings:
            if it is not None:
                det.set_integration_s(it)
            for _ in range(int(readings)):
                r = det.read(timeout_s)
                values.append(r.value)
                times.append(r.time_s)
                its.append(r.meta.get("integration_s", np.nan) if it is None else it)
                unit = r.unit
    return {"readings": np.array(values), "integration_s": np.array(its, dtype=float), "t_s": np.array(times),
            "unit": unit}


def capture_lit(bench, exposures_s, frames: int) -> list:
    """Light on, ``frames`` frames at each exposure of the target in front of the camera (a
    simulated bench gets its white reference on the sample holder)."""
    from calibration.radiometric import capture_frames

    if bench.world is not None:
        log.info("simulated bench: the white reference (%.2f) on the sample holder", SIMULATED_WHITE)
    with bench.white_in_place(SIMULATED_WHITE):
        bench.light.on()
        return _drop_scratch(bench, capture_frames(bench.detector, exposures_s, frames))


def _drop_scratch(bench, planes: list) -> list:
    """A simulated camera's raw files are scratch (a temporary folder): gone once decoded."""
    bench.discard_scratch(*(p.name for p in planes))
    return planes


@contextmanager
def _light_off(bench):
    """:meth:`Bench.light_off`; a lamp that cannot be switched off is a CalibrationError
    saying what to do instead."""
    from calibration.files import CalibrationError
    from drivers.errors import DeviceError

    entered = False
    try:
        with bench.light_off():
            entered = True
            yield
    except DeviceError as exc:
        if entered:  # the measurement failed, not the switch
            raise
        raise CalibrationError(f"{exc}; cap the lens (or cover the detector) "
                               "and calibrate from files instead") from None


def is_camera(bench) -> bool:
    """Whether the bench's detector is a camera (:class:`drivers.roles.Camera`)."""
    from drivers.roles import Camera

    return isinstance(bench.detector, Camera)


# -- from a campaign journal -----------------------------------------------------------------------
def journal_rows(folder: Path, kind: str):
    from acquisition.run.journal import Journal

    with Journal.open(folder, read_only=True) as j:
        rows = list(j.rows(kind))
    if not rows:
        raise ValueError(f"{folder}: the journal holds no {kind} references")
    return rows


def row_files(folder: Path, row) -> list[tuple[Path, float]]:
    """(file, exposure) of a camera row; files are exposure-major (e·repeats + r)."""
    repeats = max(1, len(row.files) // max(1, len(row.exposures_s)))
    return [(folder / f, float(row.exposures_s[k // repeats])) for k, f in enumerate(row.files)]


def row_temperature(row, key):
    if key is None:
        return None
    if key not in row.temperatures:
        raise ValueError(f"{row.kind} #{row.seq}: no temperature {key!r} in the journal "
                         f"(has: {', '.join(row.temperatures) or 'none'})")
    return float(row.temperatures[key])


def journal_whites(folder: Path, roi_fraction: float = 0.25) -> dict:
    """A campaign's white references (or, with ``white_mode = "calibration"``, its drift
    readings on the sample): times ``t_s``, ``readings`` (n, repeats) — photocell readings, or
    camera captures reduced to ROI rates — ``names``, ``unit``, and the geometry
    ``theta_i_deg``, ``theta_o_deg``. A capture that cannot be used is an error."""
    from acquisition.run.journal import Journal
    from calibration.files import CalibrationError
    from processing.captures import CaptureSettings, capture_rate

    folder = Path(folder)
    with Journal.open(folder, read_only=True) as j:  # white_mode = "calibration": the lamp followed on the sample
        kind = "white" if j.count("white") or not j.count("drift") else "drift"
    rows = journal_rows(folder, kind)
    names = [f"{kind} #{r.ordinal} (seq {r.seq})" for r in rows]
    if rows[0].files:
        settings = CaptureSettings(roi_fraction=roi_fraction)
        readings = []
        for r, name in zip(rows, names):
            repeats = max(1, len(r.files) // max(1, len(r.exposures_s)))
            res = capture_rate([str(folder / f) for f in r.files], r.exposures_s, repeats, settings)
            if res.problems or not np.all(np.isfinite(res.rates)):
                raise CalibrationError(f"{folder}: {name}: {'; '.join(res.problems) or 'no usable rate'}: the white "
                                       "reference is saturated or unreadable; use shorter exposures")
            readings.append(res.rates)
        unit = "normalized/s"
    else:
        readings = [np.ravel(r.readings) for r in rows]
        unit = "A"
    return {"t_s": np.array([r.t_start_s for r in rows]), "readings": np.array(readings, dtype=float), "names": names,
            "unit": unit, "theta_i_deg": rows[0].theta_i, "theta_o_deg": rows[0].theta_o}
