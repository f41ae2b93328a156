"""``gonio calibrate radiometric dark|linearity|flat|white|drift``: the radiometric
calibrations, each written as a calibration file with an id
(:mod:`calibration.files`) — by default into ``calibrations/`` in the working directory, or
beside the campaign for one made from a campaign's journal.

Sources. Each measurement works offline, on files (raw/DNG or ``.npy`` frames; CSV for a
meter) or on a campaign folder's journal (``--journal``), or live on a rig (``--rig RIG
[--simulate]``): ``dark`` switches the light off and captures N frames at several exposures
(a meter: N readings at each integration time), then switches it back on; ``linearity`` and
``flat`` capture exposure series of whatever is in front of the camera (on a simulated bench
the white reference is put on the sample holder). A meter's linearity needs known stimuli
(calibrated attenuators), so it is offline only; ``drift`` reads a campaign's white
references.

Registered by ``add_parsers(calibrate_sub)``, ``calibrate_sub`` the subparsers of ``gonio
calibrate`` (:mod:`acquisition.cli.calibrate`). The measurements themselves are
:mod:`acquisition.reduction.radiometric`. Errors are :class:`calibration.files.CalibrationError` or
``ConfigError`` (both ValueError), which ``gonio`` prints as one line with exit code 2.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from acquisition.cli.arguments import integer, number, number_list, positive
from acquisition.reduction.radiometric import (
    capture_dark,
    capture_lit,
    is_camera,
    journal_rows,
    journal_whites,
    read_dark,
    row_files,
    row_temperature,
)

#: An exposure or integration series [s]: every value finite and > 0.
_seconds = number_list(0, low_open=True, unit="s", example="0.01,0.1,1")

log = logging.getLogger(__name__)

def add_parsers(calibrate_sub) -> None:
    """Add ``radiometric`` and its subcommands to the ``gonio calibrate`` subparsers."""
    p = calibrate_sub.add_parser("radiometric", help="dark, linearity, flat field, white reference, lamp drift",
                                 description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="radiometric", metavar="KIND", required=True)

    d = sub.add_parser("dark", help="dark signal against exposure, read noise, hot pixels (camera) or a meter's dark",
                       description="Fit offset + rate x exposure per pixel (camera) or the dark reading's mean, noise "
                                   "and drift (meter); flag hot pixels. FILES: raw/DNG frames, or CSV of meter "
                                   "readings (columns reading[, integration_s, t_s, temperature_c]).")
    _sources(d)
    d.add_argument("--exposures", type=_seconds, default="0.01,0.5,1,2", metavar="S,S,...",
                   help="live camera: exposures, s (default 0.01,0.5,1,2)")
    d.add_argument("--frames", type=integer(1), default=4, metavar="N",
                   help="live camera: frames per exposure (default 4)")
    d.add_argument("--integration", type=_seconds, default=None, metavar="S,S,...",
                   help="live meter: integration times, s (default: as set)")
    d.add_argument("--readings", type=integer(3), default=50, metavar="N",
                   help="live meter: readings per integration time (default 50)")
    d.add_argument("--hot-sigma", type=positive(), default=6.0, metavar="K",
                   help="hot: rate > median + K robust sigma (default 6)")
    d.add_argument("--max-level", type=number(0, 1, low_open=True), default=0.02, metavar="F",
                   help="refuse a dark frame whose median exceeds F of full scale (default 0.02)")
    d.add_argument("--temperature-key", default=None, metavar="KEY",
                   help="--journal: the temperatures entry to fit against")
    d.set_defaults(func=cmd_dark)

    li = sub.add_parser("linearity", help="response against exposure, usable linear range, saturation, conversion gain",
                        description="Camera: ROI means per colour against exposure (two frames or more per exposure "
                                    "also give the photon transfer curve and the conversion gain in e-/DN). Meter: "
                                    "--csv with columns stimulus, reading (a known relative input, e.g. calibrated "
                                    "attenuators).")
    _sources(li, journal=False)
    li.add_argument("--csv", type=Path, default=None, metavar="FILE", help="meter readings against known stimuli")
    li.add_argument("--exposures", type=_seconds, default=None, metavar="S,S,...",
                    help="live: exposures, s (at least 4)")
    li.add_argument("--frames", type=integer(1), default=2, metavar="N", help="live: frames per exposure (default 2)")
    li.add_argument("--tolerance", type=number(0, 1, low_open=True, high_open=True), default=0.01,
                    help="largest deviation from linear in the range (default 0.01)")
    li.add_argument("--roi-fraction", type=number(0, 1, low_open=True), default=0.25,
                    help="central ROI side / shorter image side (default 0.25)")
    li.add_argument("--unit", default="A", help="--csv: the readings' unit (default A)")
    li.set_defaults(func=cmd_linearity)

    f = sub.add_parser("flat", help="flat field (per-pixel gain, vignetting) from a uniformly lit target",
                       description="Average frames of a uniform Lambertian target, less the dark, into a gain map of "
                                   "mean 1 per CFA position and a smooth vignetting model; processing divides by it.")
    _sources(f, journal=False)
    f.add_argument("--dark", type=Path, default=None, metavar="DARK.toml", help="a dark calibration to subtract")
    f.add_argument("--exposure", type=positive("s"), default=None, metavar="S", help="live: exposure, s")
    f.add_argument("--frames", type=integer(1), default=8, metavar="N", help="live: frames (default 8)")
    f.add_argument("--degree", type=integer(0, 16), default=8,
                   help="total degree of the vignetting polynomial (default 8)")
    f.set_defaults(func=cmd_flat)

    w = sub.add_parser("white", help="the white standard's reflectance (a constant or a BRF table), and its reading on "
                                     "the rig for white_mode = \"calibration\"",
                       description="Record the white reference (Spectralon): --reflectance R, or --table of BRF "
                                   "against angle (CSV or TOML: theta_i_deg, theta_o_deg, brf), interpolated in "
                                   "processing. With --rig RIG --campaign CAMPAIGN.toml and the standard mounted in "
                                   "the sample's place, also measure it: the arms go to the campaign's "
                                   "white_config_deg, the detector takes --readings readings at the campaign's "
                                   "exposure (and as many with the light off when the campaign takes darks), the arms "
                                   "park. That level is the absolute scale of a campaign with white_mode = "
                                   "\"calibration\" (gonio run --calibration WHITE.toml), which follows the lamp on "
                                   "the sample itself: measure it right before the run, the lamp warmed up.")
    g = w.add_mutually_exclusive_group(required=True)
    g.add_argument("--reflectance", type=number(0, 1, low_open=True), metavar="R",
                   help="constant reflectance factor in (0, 1]")
    g.add_argument("--table", type=Path, metavar="BRF.csv|BRF.toml", help="BRF against (theta_i, theta_o)")
    w.add_argument("--name", default="", help="what the standard is, e.g. 'Spectralon SRS-99 #1234'")
    w.add_argument("--rig", type=Path, default=None, metavar="RIG.toml",
                   help="measure the mounted standard on this rig")
    w.add_argument("--simulate", action="store_true",
                   help="with --rig: simulated devices (for a dry run's calibration)")
    w.add_argument("--campaign", type=Path, default=None, metavar="CAMPAIGN.toml",
                   help="with --rig: the campaign whose white_config_deg, exposure and darks the measurement follows")
    w.add_argument("--readings", type=integer(1), default=10, metavar="N",
                   help="with --rig: readings (a camera: capture sets) of the standard (default 10)")
    w.add_argument("--out", type=Path, default=None, metavar="WHITE.toml|DIR")
    w.set_defaults(func=cmd_white)

    r = sub.add_parser("drift", help="lamp drift from a campaign's periodic white references",
                       description="Fit a line or a smoothing spline to the white references of a campaign journal "
                                   "(with white_mode = \"calibration\": its drift readings on the sample); report the "
                                   "drift (%%/h, peak-to-peak, residual); processing may use it instead of "
                                   "interpolating.")
    r.add_argument("folder", type=Path, metavar="CAMPAIGN_DIR")
    r.add_argument("--model", default="linear", choices=("linear", "spline"))
    r.add_argument("--roi-fraction", type=number(0, 1, low_open=True), default=0.25,
                   help="camera captures: ROI side fraction (default 0.25)")
    r.add_argument("--out", type=Path, default=None, metavar="DRIFT.toml|DIR",
                   help="default: calibrations/ beside the campaign folder")
    r.set_defaults(func=cmd_drift)


def _sources(p, journal: bool = True) -> None:
    p.add_argument("files", nargs="*", type=Path, metavar="FILE")
    if journal:
        p.add_argument("--journal", type=Path, default=None, metavar="CAMPAIGN_DIR",
                       help="a campaign's dark references")
    p.add_argument("--rig", type=Path, default=None, metavar="RIG.toml", help="measure live on this rig")
    p.add_argument("--simulate", action="store_true", help="with --rig: simulated devices in place of the rig's")
    p.add_argument("--out", type=Path, default=None, metavar="FILE.toml|DIR",
                   help="the calibration file, or a folder for <id>.toml (default: calibrations/)")


def _one_source(args, *, csv_ok: bool = False) -> str:
    given = {"FILE": bool(args.files), "--journal": getattr(args, "journal", None) is not None,
             "--rig": args.rig is not None, "--csv": csv_ok and getattr(args, "csv", None) is not None}
    chosen = [k for k, v in given.items() if v]
    if len(chosen) != 1:
        offered = " | ".join(k for k in given if k != "--csv" or csv_ok)
        raise ValueError(f"give exactly one source ({offered}); got {', '.join(chosen) or 'none'}")
    if args.simulate and args.rig is None:
        raise ValueError("--simulate needs --rig")
    return chosen[0]


def _bench(args):
    from acquisition.run.bench import open_bench
    from drivers.rig import load_rig

    return open_bench(load_rig(args.rig), simulate=args.simulate, axes=False)


# -- offline inputs -------------------------------------------------------------------------------
def _default_out(args, folder: Path | None):
    from calibration.files import calibrations_folder

    if args.out is not None or folder is None:
        return args.out
    return calibrations_folder(Path(folder).resolve().parent)


# -- commands -------------------------------------------------------------------------------------
def cmd_dark(args) -> int:
    from calibration.dark import camera_dark, meter_dark, save_camera_dark, save_meter_dark
    from calibration.files import read_csv_columns
    from calibration.radiometric import Plane, read_plane, stack_frames

    source = _one_source(args)
    planes: Iterable[Plane] | None = None
    meter = None
    if source == "FILE":
        if all(p.suffix.lower() == ".csv" for p in args.files):
            per_file: dict[str, list[np.ndarray]] = {}
            for path in args.files:
                for c, v in read_csv_columns(path, ("reading",), ("integration_s", "t_s", "temperature_c")).items():
                    per_file.setdefault(c, []).append(v)
            cols = {c: np.concatenate(v) for c, v in per_file.items()}
            if any(len(v) != len(cols["reading"]) for v in cols.values()):
                raise ValueError("dark CSV files: give every file the same columns")
            meter = meter_dark(cols["reading"], integration_s=cols.get("integration_s"), t_s=cols.get("t_s"),
                               temperature_c=cols.get("temperature_c"), name=", ".join(map(str, args.files)))
        else:
            planes = (read_plane(p) for p in args.files)
    elif source == "--journal":
        rows = journal_rows(args.journal, "dark")
        if rows[0].files:
            planes = (read_plane(f, t, row_temperature(r, args.temperature_key))
                      for r in rows for f, t in row_files(args.journal, r))
        else:
            vals = [(v, float(r.exposures_s[e]), r.t_start_s, row_temperature(r, args.temperature_key))
                    for r in rows for e, rep in enumerate(r.readings) for v in rep]
            v, it, t, temp = zip(*vals)
            meter = meter_dark(v, integration_s=it, t_s=t, temperature_c=None if args.temperature_key is None else temp,
                               name=f"{args.journal} dark references")
    else:
        with _bench(args) as bench:
            if is_camera(bench):
                planes = capture_dark(bench, args.exposures, args.frames)
            else:
                its = args.integration
                got = read_dark(bench, args.readings, its)
                meter = meter_dark(got["readings"], integration_s=got["integration_s"], t_s=got["t_s"],
                                   unit=got["unit"], name=f"{args.rig} (live)")
    out = _default_out(args, getattr(args, "journal", None))
    if meter is not None:
        f = save_meter_dark(meter, out)
        print(f"dark calibration {f.id}: wrote {f.path}")
        print(f"  meter dark {meter.dark:.5g} ± {meter.dark_sem:.2g} {meter.unit}, "
              f"noise {meter.noise:.3g} {meter.unit} RMS over {meter.readings} readings")
        if meter.drift_per_h is not None:
            print(f"  drift {meter.drift_per_h:+.3g} ± {meter.drift_sem_per_h:.2g} {meter.unit}/h")
        if meter.temperature_coefficient_per_k is not None:
            print(f"  temperature coefficient {meter.temperature_coefficient_per_k:+.3g} ± "
                  f"{meter.temperature_coefficient_sem_per_k:.2g} {meter.unit}/K")
        for s in meter.settings:
            print(f"    {s['integration_s']:g} s: mean {s['mean']:.5g}, noise {s['noise']:.3g} "
                  f"({s['readings']} readings)")
        return 0
    assert planes is not None  # every source above gives a meter's readings or a camera's planes
    dark = camera_dark(stack_frames(planes, "dark frames"), hot_sigma=args.hot_sigma, max_level=args.max_level)
    f = save_camera_dark(dark, out)
    read = "not measured (one frame per exposure)" if dark.read_noise_dn is None else f"{dark.read_noise_dn:.3f} DN RMS"
    print(f"dark calibration {f.id}: wrote {f.path} (+ maps beside it)")
    print(f"  exposures {', '.join(f'{t:g}' for t in dark.exposures_s)} s x {', '.join(map(str, dark.frames))} frames")
    print(f"  dark rate {dark.median_rate_dn_per_s:.4g} DN/s (median), offset {dark.median_offset_dn:+.3f} DN, "
          f"read noise {read}")
    print(f"  hot pixels: {int(dark.hot.sum())} above {dark.hot_threshold_dn_per_s:.4g} DN/s")
    if dark.rate_temperature_coefficient_per_k is not None:
        print(f"  dark rate temperature coefficient {100 * dark.rate_temperature_coefficient_per_k:+.2f} %/K")
    return 0


def cmd_linearity(args) -> int:
    from calibration.files import read_csv_columns
    from calibration.linearity import camera_linearity, meter_linearity, save_linearity
    from calibration.radiometric import Plane, read_plane, stack_frames

    source = _one_source(args, csv_ok=True)
    if source == "--csv":
        cols = read_csv_columns(args.csv, ("stimulus", "reading"))
        x = np.unique(cols["stimulus"])
        # repeated stimuli averaged; one over-range reading makes the point over range
        y = np.array([np.mean(cols["reading"][cols["stimulus"] == v]) for v in x])
        lin = meter_linearity(x, y, tolerance=args.tolerance, unit=args.unit, name=str(args.csv))
    else:
        planes: Iterable[Plane]
        if source == "FILE":
            planes = (read_plane(p) for p in args.files)
        else:
            if args.exposures is None:
                raise ValueError("--rig: give --exposures (at least 4, up to saturation), "
                                 "e.g. 0.001,0.003,0.01,0.03,0.1")
            with _bench(args) as bench:
                if not is_camera(bench):
                    raise ValueError(f"{args.rig}: a meter's linearity needs known stimuli (calibrated attenuators); "
                                     "measure them and pass --csv FILE (columns stimulus, reading)")
                planes = capture_lit(bench, args.exposures, args.frames)
        lin = camera_linearity(stack_frames(planes, "linearity frames"), roi_fraction=args.roi_fraction,
                               tolerance=args.tolerance)
    f = save_linearity(lin, args.out)
    print(f"linearity calibration {f.id}: wrote {f.path}")
    for fit in lin.fits:
        sat = "not reached" if fit.saturation_x is None else f"from {fit.saturation_x:g}"
        print(f"  {fit.channel}: linear within {100 * fit.tolerance:g} % from {fit.linear_min:.5g} "
              f"to {fit.linear_max:.5g} {lin.unit} (stimulus {fit.linear_max_x:.4g}); "
              f"saturation {sat}; worst deviation inside "
              f"{100 * np.abs(fit.deviation[(fit.y >= fit.linear_min) & (fit.y <= fit.linear_max)]).max():.2f} %")
    if lin.e_per_dn is not None:
        print(f"  conversion gain {lin.e_per_dn:.4f} ± {lin.e_per_dn_sem:.4f} e-/DN (photon transfer); "
              f"linear range top {lin.full_well_e:.0f} e-")
    return 0


def cmd_flat(args) -> int:
    from calibration.dark import CameraDark, load_dark
    from calibration.flatfield import flat_field, save_flat
    from calibration.radiometric import Plane, read_plane, stack_frames

    source = _one_source(args)
    dark = load_dark(args.dark) if args.dark is not None else None
    if dark is not None and not isinstance(dark, CameraDark):
        raise ValueError(f"--dark {args.dark}: a meter's dark calibration; the flat field needs a camera's")
    planes: Iterable[Plane]
    if source == "FILE":
        planes = (read_plane(p) for p in args.files)
    else:
        if args.exposure is None or not args.exposure > 0:
            raise ValueError("--rig: give --exposure S (> 0), bright but below saturation")
        with _bench(args) as bench:
            if not is_camera(bench):
                raise ValueError(f"{args.rig}: the detector is not a camera; a flat field is per pixel")
            planes = capture_lit(bench, [args.exposure], args.frames)
    flat = flat_field(stack_frames(planes, "flat frames"), dark=dark, degree=args.degree)
    f = save_flat(flat, args.out)
    print(f"flat calibration {f.id}: wrote {f.path} (+ maps beside it)")
    print(f"  level {100 * flat.level:.1f} % of full scale; vignetting: corners {flat.corner_falloff_percent:.2f} % "
          f"below the centre; PRNU {flat.prnu_percent:.3f} % RMS; {int(flat.bad.sum())} pixels flagged"
          + (f"; dark {flat.dark_id} subtracted" if flat.dark_id else "; no dark subtracted"))
    return 0


def cmd_white(args) -> int:
    from calibration.flatfield import WhiteReference, save_white, white_from_table

    if (args.rig is None) != (args.campaign is None):
        raise ValueError("measuring the white standard needs both --rig RIG.toml and --campaign CAMPAIGN.toml")
    if args.simulate and args.rig is None:
        raise ValueError("--simulate needs --rig")
    if args.table is not None:
        white = white_from_table(args.table, args.name or None)
    else:
        white = WhiteReference(args.name, args.reflectance)
    if args.rig is not None:
        from dataclasses import replace

        from acquisition.campaign import load_campaign
        from acquisition.planner import check_run
        from acquisition.run.bench import open_bench
        from acquisition.run.white import measure_white_level
        from drivers.rig import load_rig

        campaign, rig = load_campaign(args.campaign), load_rig(args.rig)
        if campaign.white_mode != "calibration" or not campaign.white_every_s:
            raise ValueError(f"{args.campaign}: reference.white_mode: a measured white level is the scale of a "
                             "campaign with white_mode = \"calibration\" and white_every_s > 0 (its drift cadence); "
                             f"this one has white_mode = {campaign.white_mode!r}, "
                             f"white_every_s = {campaign.white_every_s:g}")
        check_run(campaign, rig)  # the white configuration reachable, the exposure one the detector takes
        white(campaign.white_config_deg[1], campaign.white_config_deg[3])  # a table must cover the geometry
        with open_bench(rig, simulate=args.simulate) as bench:
            level = measure_white_level(bench, campaign, white, args.readings)
        white = replace(white, level=level)
    f = save_white(white, args.out)
    print(f"white calibration {f.id}: wrote {f.path}")
    if white.level is not None:
        lv = white.level
        print(f"  measured at (phi_i, theta_i, phi_o, theta_o) = {tuple(lv.config_deg)} deg with {lv.detector}: "
              f"{lv.reading:.6g} ± {lv.reading_sem:.2g} {lv.unit}, dark {lv.dark:.4g} {lv.unit} "
              f"({lv.readings} readings); for white_mode = \"calibration\": gonio run --calibration {f.path}")
    if white.reflectance is not None:
        print(f"  {white.name or 'white standard'}: constant reflectance factor {white.reflectance:g}")
    else:
        # WhiteReference has a reflectance or a whole table (its __post_init__ refuses anything else)
        assert white.brf is not None and white.theta_i_deg is not None and white.theta_o_deg is not None
        print(f"  {white.name}: BRF table of {len(white.brf)} points, theta_i {white.theta_i_deg.min():g}-"
              f"{white.theta_i_deg.max():g} deg, theta_o {white.theta_o_deg.min():g}-{white.theta_o_deg.max():g} deg, "
              f"BRF {white.brf.min():.4f}-{white.brf.max():.4f}")
    return 0

def cmd_drift(args) -> int:
    from calibration.drift import fit_drift, save_drift

    w = journal_whites(args.folder, args.roi_fraction)
    drift = fit_drift(w["t_s"], w["readings"], model=args.model, names=w["names"], unit=w["unit"],
                      where=f"{args.folder} white references")
    f = save_drift(drift, _default_out(args, args.folder))
    print(f"drift calibration {f.id}: wrote {f.path}")
    print(f"  lamp drift ({drift.model}) {drift.drift_percent_per_h:+.3f} %/h, "
          f"peak-to-peak {drift.peak_to_peak_percent:.3f} % over {drift.span_s / 3600:.2f} h "
          f"from {len(drift.t_s)} white references")
    print(f"  residual {drift.residual_rms_percent:.3f} % RMS" +
          (f" (chi2/dof {drift.chi2_red:.2f})" if drift.chi2_red > 0 else ""))
    return 0
