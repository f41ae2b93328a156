"""``gonio export --csv``: a campaign folder as one CSV a spreadsheet opens — the BRDF, its
uncertainty, the directions in degrees and each sample's time, beside the raw readings.

One row per BRDF sample and per reference, in journal order (``seq``); a fly scan's segment
gives one row per reading the reduction keeps. f_r comes from the reduction ``gonio process``
uses (:func:`acquisition.reduction.reduce.load_samples`, with the calibrations in force at run time):
dark-corrected, white-normalized, drift-corrected, a fly reading desmeared and at its
window's centroid. Columns (:data:`COLUMNS`, then the raw ones); an empty cell is no value:

``seq``
    The journal row (a fly reading: its segment's).
``kind``
    ``sample``, or the reference ``dark``, ``white``, ``drift`` (the white configuration on the
    sample, ``white_mode = "calibration"``).
``time_utc``
    When the row was committed (the end of its step), ISO 8601 in UTC.
``theta_i_deg``, ``phi_i_deg``, ``theta_o_deg``, ``phi_o_deg``
    The directions to the light and to the detector in the sample's frame [deg] (a fly
    reading's at its centroid; a dark has none).
``f_r_per_sr``, ``f_r_sigma_per_sr``
    The BRDF [1/sr] and its standard uncertainty (of the mean of the repeats; a fly reading's
    from its segment's scatter); empty for references, or when the journal cannot be reduced
    yet (no white reference so far: the command says why).
``valid``
    1 when f_r is a measurement, 0 when it is not (saturated, unusable); empty for references.
``ordinal``
    The sample's position in the plan (a reference: of the sample it precedes).
``reading_index``
    A fly reading's place in its segment's buffer (empty in stop-and-go).
``clock_s``
    The time on the journal's clock [s]: a real bench's epoch seconds, a dry run's simulated
    seconds; a fly reading's window centre on the bench clock. Drift corrections use it.
``exposure_1_s`` … ``exposure_N_s``
    The row's exposures (a meter's integration time).
``reading_1_<unit>`` … ``reading_M_<unit>``
    The raw readings, exposure by exposure and repeat by repeat (``A`` for a picoammeter, ``W``
    for a power meter; a fly reading: that one reading, before desmearing).
``file_1`` … ``file_M``
    A camera's capture files, relative to the folder, in place of readings.

The file is written whole or not at all (a temporary file renamed).
"""

from __future__ import annotations

import csv
import io
import logging
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from acquisition.run.journal import Journal, write_file_atomically

log = logging.getLogger(__name__)

#: The fixed columns of the CSV, before the raw ones (module notes).
COLUMNS = ("seq", "kind", "time_utc", "theta_i_deg", "phi_i_deg", "theta_o_deg", "phi_o_deg", "f_r_per_sr",
           "f_r_sigma_per_sr", "valid", "ordinal", "reading_index", "clock_s")


@dataclass(frozen=True)
class Exported:
    """What :func:`export_csv` wrote: rows, BRDF samples among them, and why f_r is empty
    (None: it is not)."""

    rows: int
    samples: int
    no_f_r: str | None = None


def _number(v) -> str:
    """A cell: the float at full precision, empty for no value (None, NaN)."""
    if v is None:
        return ""
    v = float(v)
    return repr(v) if math.isfinite(v) else ""


def _unit(meta: dict) -> str:
    """The unit of the detector's readings (from the rig as run)."""
    from acquisition.monitor.state import DETECTOR_UNITS

    rig = tomllib.loads(meta.get("rig_text", "") or "")
    return DETECTOR_UNITS.get(rig.get("detector", {}).get("driver"), "")


def _reduced(folder: Path):
    """(the folder's BRDF samples, None), or (None, why they cannot be computed yet)."""
    from acquisition.products.process import run_time_calibrations
    from acquisition.reduction.reduce import load_samples

    try:
        return load_samples(folder, **run_time_calibrations(folder)), None
    except ValueError as exc:  # e.g. no white reference yet: the raw rows are exported all the same
        return None, str(exc)


def export_csv(folder: str | Path, out: str | Path) -> Exported:
    """Write the folder's samples and references to ``out`` as CSV (module notes)."""
    folder = Path(folder)
    with Journal.open(folder, read_only=True) as j:
        meta = j.meta()
        rows = list(j.rows())
    samples, why = _reduced(folder)
    unit = _unit(meta)
    by_row: dict[int, list[int]] = {}  # journal seq -> its samples' positions in ``samples``
    if samples is not None:
        for k, seq in enumerate(samples.seq):
            by_row.setdefault(int(seq), []).append(k)
    n_exposures = max((len(r.exposures_s) for r in rows), default=0)
    n_values = max((1 if r.kind == "segment" else sum(len(v) for v in r.readings) for r in rows), default=0)
    camera = any(isinstance(v, str) for r in rows for vals in r.readings for v in vals)
    raw = [f"file_{k + 1}" if camera else f"reading_{k + 1}_{unit or 'value'}" for k in range(n_values)]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*COLUMNS, *(f"exposure_{k + 1}_s" for k in range(n_exposures)), *raw])
    n = n_samples = 0
    for r in rows:
        head = [r.seq, "sample" if r.kind == "segment" else r.kind, r.wall_utc]
        tail = [_number(e) for e in r.exposures_s] + [""] * (n_exposures - len(r.exposures_s))
        values = [v for vals in r.readings for v in vals]
        if r.kind not in ("sample", "segment"):  # a reference: its raw readings, no f_r
            w.writerow([*head, *map(_number, (r.theta_i, r.phi_i, r.theta_o, r.phi_o)), "", "", "", r.ordinal, "",
                        _number(r.t_start_s), *tail, *_cells(values, n_values)])
            n += 1
        elif samples is None:  # not reducible (yet): the raw readings, no f_r
            for index in range(len(values)) if r.kind == "segment" else [None]:
                if index is None:
                    angles, clock = (r.theta_i, r.phi_i, r.theta_o, r.phi_o), r.t_start_s
                else:  # a fly reading: where on the path is the reduction's to say; its window's centre
                    fly = r.device_state["fly"]
                    angles, clock = (None,) * 4, fly["window_start_s"][index] + 0.5 * fly["integration_s"]
                w.writerow([*head, *map(_number, angles), "", "", "", r.ordinal, "" if index is None else index,
                            _number(clock), *tail, *_cells(values if index is None else [values[index]], n_values)])
                n += 1
        else:
            for k in by_row.get(r.seq, []):  # a fly reading the reduction dropped has none
                index = int(samples.reading[k])
                angles = (samples.theta_i[k], samples.phi_i[k], samples.theta_o[k], samples.phi_o[k])
                w.writerow([*head, *map(_number, angles), _number(samples.brdf.f_r[k]), _number(samples.brdf.sigma[k]),
                            int(bool(samples.brdf.valid[k])), r.ordinal, index if index >= 0 else "",
                            _number(samples.t_s[k]), *tail,
                            *_cells(values if index < 0 else [values[index]], n_values)])
                n += 1
                n_samples += 1
    write_file_atomically(Path(out), buf.getvalue().encode())
    return Exported(n, n_samples, why)


def _cells(values, width: int) -> list[str]:
    """Raw readings (numbers, or a camera's file names) as ``width`` cells."""
    cells = [v if isinstance(v, str) else _number(v) for v in values]
    return cells + [""] * (width - len(cells))
