"""``gonio calibrate camera|pose|zero``: geometric calibrations, each written as a calibration
file with an id (:mod:`calibration.files`), by default into ``calibrations/`` beside the
campaigns.

Registered, like every command module, by its ``add_parsers(sub)`` (:mod:`acquisition.cli`).
Errors are :class:`calibration.files.CalibrationError` or ``ConfigError`` (both ValueError),
which ``gonio`` prints as one line with exit code 2.
"""

from __future__ import annotations

import logging
from pathlib import Path

from acquisition.cli.arguments import integer, number, number_list, positive

log = logging.getLogger(__name__)

#: The near-mirror put on a simulated bench's sample holder for ``calibrate zero``: a
#: Cook–Torrance conductor with an RMS slope of 0.01 (a lobe ~0.8° wide, a few scan steps).
SIMULATED_MIRROR_ROUGHNESS = 0.01


def add_parsers(sub) -> None:
    """Add ``calibrate`` and its subcommands to the ``gonio`` subparsers ``sub``."""
    p = sub.add_parser("calibrate",
                       description="Geometric and radiometric calibrations. Each writes a calibration file with an id "
                                   "(kind, UTC time, content hash), by default into calibrations/ beside the "
                                   "campaigns: camera (intrinsics and distortion from ChArUco images), pose (the "
                                   "sample's pose from a board on the holder), zero (arm zero offsets from a mirror; "
                                   "also writes a corrected rig).")
    cal = p.add_subparsers(dest="calibration", metavar="KIND", required=True)
    from acquisition.cli import calibrate_radiometric

    calibrate_radiometric.add_parsers(cal)

    c = cal.add_parser("camera", help="intrinsics and distortion from ChArUco images",
                       description="Calibrate a camera from views of a ChArUco board (OpenCV 5). Views where the board "
                                   "is not found, or whose reprojection error is far above the others', are rejected "
                                   "and listed with the reason.")
    c.add_argument("images", nargs="+", type=Path, metavar="IMAGE", help="PNG/JPEG/TIFF, .npy, or DNG (with rawpy)")
    _board_args(c, required=True)
    c.add_argument("--model", default="radial2", choices=("radial2", "radial3", "brown"),
                   help="free distortion coefficients: k1,k2 (default) | k1,k2,k3 | k1,k2,p1,p2,k3")
    c.add_argument("--reject-factor", type=number(1, low_open=True), default=3.0, metavar="K",
                   help="reject views whose RMS error exceeds K x the median (default 3)")
    c.add_argument("--min-views", type=integer(3), default=4, metavar="N",
                   help="usable views required (>= 3; default 4)")
    c.add_argument("--out", type=Path, default=None, metavar="CAM.toml|DIR",
                   help="the calibration file, or a folder for <id>.toml (default: calibrations/)")
    c.set_defaults(func=cmd_camera)

    q = cal.add_parser("pose", help="the sample's pose from one image of a board on the sample holder",
                       description="Find the board (= sample) pose relative to the camera with solvePnP and the camera "
                                   "calibration; processing turns it into per-pixel directions.")
    q.add_argument("image", type=Path, metavar="IMAGE")
    q.add_argument("--camera", required=True, type=Path, metavar="CAM.toml")
    _board_args(q, required=False)
    q.add_argument("--detector-phi", type=number(unit="deg"), default=None, metavar="DEG",
                   help="where the detector arm stood when IMAGE was taken: its azimuth φo in the sample's frame, deg, "
                        "as gonio journals it (on a rotating-sample rig detector_azimuth − sample_rotation); on the "
                        "normal it sets the camera's roll (default 0: the nominal pose)")
    q.add_argument("--detector-theta", type=number(0, 90, high_open=True, unit="deg"), default=None, metavar="DEG",
                   help="where the detector arm stood when IMAGE was taken: its zenith θo in [0, 90) deg, reached with "
                        "a positive zenith joint (default 0: the nominal pose, the camera on the sample normal)")
    q.add_argument("--out", type=Path, default=None, metavar="POSE.toml|DIR",
                   help="the calibration file, or a folder for <id>.toml (default: calibrations/)")
    q.set_defaults(func=cmd_pose)

    z = cal.add_parser("zero", help="arm zero offsets from specular peaks on a mirror; writes a corrected rig",
                       description="Scan the detector across the specular peak of a mirror on the sample holder at "
                                   "several light positions, fit the zero offsets of light_zenith, detector_azimuth "
                                   "and detector_zenith (light_azimuth / sample_rotation defines azimuth 0 and is "
                                   "kept) and the mirror's tilt, and write the corrected rig file. On a simulated "
                                   "bench a near-mirror is put on the sample holder.")
    z.add_argument("--rig", required=True, type=Path, metavar="RIG.toml")
    z.add_argument("--out", required=True, type=Path, metavar="CORRECTED.toml", help="the corrected rig file")
    z.add_argument("--record", type=Path, default=None, metavar="ZERO.toml|DIR",
                   help="the zero calibration file, or a folder for <id>.toml (default: calibrations/)")
    z.add_argument("--simulate", action="store_true", help="simulated devices in place of the rig's")
    z.add_argument("--zeniths", type=number_list(5, 90, high_open=True, unit="deg", example="20,40"), default="20,40",
                   metavar="DEG,DEG", help="light zenith angles of the stations (default 20,40)")
    z.add_argument("--window-deg", type=positive("deg"), default=3.0,
                   help="half-width of each scan, deg of arc (default 3)")
    z.add_argument("--step-deg", type=positive("deg"), default=0.2, help="scan step, deg of arc (default 0.2)")
    z.add_argument("--readings", type=integer(1), default=1, metavar="N",
                   help="readings averaged per point (default 1)")
    z.add_argument("--level-mirror", action="store_true",
                   help="take the mirror as level (do not fit its tilt): for rigs without negative zenith joints")
    z.add_argument("--simulate-zero-error", action="append", default=[], metavar="JOINT=DEG",
                   help="simulated bench only: the rig file's zero_offset_deg of JOINT is wrong by DEG (repeatable), "
                        "to rehearse the calibration")
    z.set_defaults(func=cmd_zero)


def _board_args(p, required: bool) -> None:
    p.add_argument("--board", required=required, default=None, metavar="SQUARES_XxSQUARES_Y",
                   help="chessboard squares, e.g. 7x5"
                        + ("" if required else " (default: the camera calibration's board)"))
    p.add_argument("--square-m", type=positive("m"), required=required, default=None, metavar="S",
                   help="square side, m")
    p.add_argument("--marker-m", type=positive("m"), required=required, default=None, metavar="M",
                   help="marker side, m")
    p.add_argument("--dict", dest="dictionary", default=None, metavar="DICT",
                   help="ArUco dictionary (default DICT_5X5_100)")
    p.add_argument("--legacy", action="store_true", default=None, help="a board printed by OpenCV < 4.6 or calib.io")


def _board(args, fallback=None):
    from calibration.board import BoardSpec

    given = [args.board is not None, args.square_m is not None, args.marker_m is not None]
    if not any(given) and fallback is not None:
        if args.dictionary is not None or args.legacy:
            raise ValueError("--dict/--legacy need --board, --square-m and --marker-m too")
        return fallback
    if not all(given):
        raise ValueError("give --board, --square-m and --marker-m together (the camera calibration names no board)"
                         if fallback is None else "give --board, --square-m and --marker-m together")
    return BoardSpec.parse(args.board, args.square_m, args.marker_m, args.dictionary or "DICT_5X5_100",
                           bool(args.legacy))


def cmd_camera(args) -> int:
    from calibration.camera import calibrate_images, save_camera

    cal = calibrate_images(args.images, _board(args), model=args.model, reject_factor=args.reject_factor,
                           min_views=args.min_views)
    f = save_camera(cal, args.out)
    print(f"camera calibration {f.id}: wrote {f.path}")
    print(f"  fx {cal.fx:.3f} ± {cal.std.get('fx', 0):.3f}  fy {cal.fy:.3f} ± {cal.std.get('fy', 0):.3f}  "
          f"cx {cal.cx:.3f} ± {cal.std.get('cx', 0):.3f}  cy {cal.cy:.3f} ± {cal.std.get('cy', 0):.3f} px")
    print(f"  distortion (k1, k2, p1, p2, k3) {', '.join(f'{v:.5g}' for v in cal.dist)}  [{cal.model}]")
    print(f"  rms {cal.rms_px:.3f} px over {len(cal.views)} views; "
          f"board normals spread {cal.normal_spread_deg:.1f} deg")
    for v in cal.views:
        print(f"    {v.name}: {v.error_px:.3f} px, {v.corners} corners, tilt {v.tilt_deg:.1f} deg")
    for name, reason in cal.rejected:
        print(f"  rejected {name}: {reason}")
    return 0


def cmd_pose(args) -> int:
    from dataclasses import replace

    from calibration.camera import load_camera
    from calibration.pose import pose_from_image, save_pose

    detector = (args.detector_phi or 0.0, args.detector_theta or 0.0)  # checked when parsed; None: the nominal pose
    camera = load_camera(args.camera)
    pose = replace(pose_from_image(args.image, camera, _board(args, camera.board)), detector_deg=detector)
    f = save_pose(pose, args.out)
    c = pose.position_m
    dist = float((c @ c) ** 0.5)
    import numpy as np

    zenith = float(np.degrees(np.arccos(c[2] / dist)))
    print(f"pose calibration {f.id}: wrote {f.path} (camera {camera.id})")
    print(f"  camera at ({c[0]:.4f}, {c[1]:.4f}, {c[2]:.4f}) m in the sample frame: {dist:.4f} m away, "
          f"{zenith:.2f} deg from the normal; {pose.corners} corners, rms {pose.rms_px:.3f} px")
    print(f"  taken with the detector at φo {detector[0]:g}, θo {detector[1]:g} deg (the nominal camera it is compared "
          "with)")
    return 0


def _parse_errors(items, rig) -> dict[str, float]:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in rig.axes:
            raise ValueError(f"--simulate-zero-error {item!r}: expected JOINT=DEG with JOINT one of "
                             f"{', '.join(rig.axes)}")
        try:
            out[name] = float(value)
        except ValueError:
            raise ValueError(f"--simulate-zero-error {item!r}: {value!r} is not a number of degrees") from None
    return out


def simulated_mirror(world, roughness: float = SIMULATED_MIRROR_ROUGHNESS) -> None:
    """Put a near-mirror (aluminium-like conductor) on a simulated world's sample holder."""
    from processing.models import CookTorrance

    model = CookTorrance(kd=0.0, ks=1.0, roughness=roughness, ior=complex(1.2, 7.0), fresnel="conductor",
                         geometry="smith")
    world.mount(model, f"mirror for the zero calibration (roughness {roughness:g})")
    log.info("simulated bench: a mirror (roughness %g) on the sample holder", roughness)


def cmd_zero(args) -> int:
    from acquisition.run.bench import open_bench
    from calibration.zero import MAX_RESIDUAL_DEG, ZeroSettings
    from calibration.zero_scan import calibrate_zero, save_zero
    from drivers.rig import load_rig

    rig = load_rig(args.rig)
    settings = ZeroSettings(zeniths_deg=args.zeniths, window_deg=args.window_deg, step_deg=args.step_deg,
                            readings=args.readings, fit_tilt=not args.level_mirror)
    errors = _parse_errors(args.simulate_zero_error, rig)
    with open_bench(rig, simulate=args.simulate) as bench:
        if bench.world is not None:
            simulated_mirror(bench.world)
            bench.world.misalign_zeros(errors)
        elif errors:
            raise ValueError("--simulate-zero-error needs a simulated bench "
                             "(--simulate, or a rig whose bus is simulated)")
        result = calibrate_zero(bench, settings)
    cal = save_zero(result, args.out, args.record)
    fit = result.fit
    print(f"zero calibration {cal.id}: wrote {cal.path}; corrected rig {args.out}")
    print(f"  {len(result.measurements)} peaks from {len({m.station.label for m in result.measurements})} stations, "
          f"residual rms {fit.residual_rms_deg:.4f} deg")
    for joint, delta in fit.offsets_deg.items():
        old, new = rig.axes[joint].zero_offset_deg, result.corrected.axes[joint].zero_offset_deg
        if joint == fit.fixed_joint:
            print(f"  {joint:<17} kept {old:+.4f} deg (defines azimuth 0)")
        else:
            print(f"  {joint:<17} {delta:+.4f} ± {fit.std_deg[joint]:.4f} deg: "
                  f"zero_offset_deg {old:+.4f} -> {new:+.4f}")
    if fit.fit_tilt:
        tx, ty = fit.mirror_tilt_deg
        print(f"  mirror tilt from the azimuth axis: x {tx:+.4f}, y {ty:+.4f} deg")
    if fit.residual_rms_deg > MAX_RESIDUAL_DEG:
        print(f"  warning: residual rms above {MAX_RESIDUAL_DEG} deg: the rig does not follow the model "
              "(arms not aimed at the centre, axes not coincident?)")
    return 0
