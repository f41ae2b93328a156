"""``gonio process DIR``: a campaign folder -> ``DIR/products/`` (or ``--out OUT``: the
folder is only read, so an archived or read-only one is processed into OUT).

Stages (each skipped when its inputs and settings are unchanged since the last run, which
``products/manifest.json`` records):

1. samples: the journal's photocell readings -> f_r per configuration (dark-corrected,
   white-normalized, drift-corrected; :mod:`acquisition.reduction.reduce`);
2. matrix: the N×N matrix on the campaign's grid, symmetry-filled, with its cell states
   (``matrix.npz``);
3. factors: J texture pairs (SVD family; masked cells by completion), written as OpenEXR
   (``textures.exr``); the RGL ``brdf.bsdf`` for Mitsuba 3 and pbrt-v4 (docs/export.md);
4. fits: modified Phong and Cook–Torrance parameters under the Ngan et al. metric
   (``fits.json``);
5. report: ``report.md`` with figures in ``figures/`` (:mod:`acquisition.products.report`), rendered previews
   (with Mitsuba 3 installed, ``brdf.bsdf`` also as Mitsuba renders it).

Every product's error is stated as its readers will see it: at 20,000 random direction
pairs (uniform in solid angle, cos²θi-weighted), estimated from data the product did not see
(five folds of the configurations; a fly scan's paths whole), beside the format's own floor
and, for a simulated run, the true error (docs/products.md).

Calibrations: by default those in force at run time (the ids the journal records with every
row, ``gonio run --calibration``), found by id in ``DIR/calibrations/`` (where ``gonio run``
keeps a copy), then in the ``calibrations/`` folder beside DIR and in the working directory;
``--camera``, ``--pose``, ``--white``, ``--drift``, ``--dark``, ``--linearity`` override one
kind, ``--no-run-calibrations`` ignores them all. A campaign run with ``white_mode =
"calibration"`` (drift rows, no whites) takes its absolute scale from the white
calibration's measured level, so it needs that one (the run's own copy, by default).
Products are reused when the journal and the calibration files' contents (not their paths)
are unchanged.

The products folder belongs to ``gonio process``: each run builds the new products in a
hidden folder beside it and swaps them in whole, so a run killed at any point leaves the
previous products as they were (the next run removes what it left); files put into it by hand
go with the old products. An ``--out`` that holds other files and no ``manifest.json`` is refused.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from acquisition.cli.arguments import integer, number
from acquisition.products.process import METHODS, ProcessSettings, process_folder
from acquisition.run.journal import Journal


def add_parsers(sub) -> None:
    p = sub.add_parser("process", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", type=Path, metavar="DIR")
    p.add_argument("--out", type=Path, default=None, metavar="OUT",
                   help="where the products go (default DIR/products), replaced whole; DIR itself is only read, so an "
                        "archived or read-only campaign folder is processed with --out; a folder that holds other "
                        "files and no manifest.json is refused")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--terms", type=integer(1), default=None, metavar="J",
                   help="texture pairs (default: the fewest that bring the textures within the target, below)")
    g.add_argument("--target-error", type=number(0, 1, low_open=True, high_open=True), default=None, metavar="E",
                   help="the textures' target (in (0, 1), e.g. 0.02): their error against the reconstruction they are "
                        "made from (a grid campaign: the factorization's against its matrix); default: half the "
                        "measurement's own held-out error. Resolution and J are chosen to reach it; a missed target "
                        "is said")
    p.add_argument("--method", default="svd", choices=METHODS,
                   help="the direct method (also the completion's starting point; default svd)")
    p.add_argument("--parametrization", default="auto", choices=("auto", "standard", "half-diff"),
                   help="rows and columns of the matrix: standard (ωi, ωo, the slides'), half-diff (ωh, ωd: "
                        "specular lobes of low rank), or auto (default): the one that reaches --target-error with "
                        "the fewest terms, or has the lowest error at --terms")
    p.add_argument("--domain", default="auto", choices=("auto", "linear", "log"),
                   help="factorize f_r or log(f_r + ε); auto (default) chooses as --parametrization does")
    p.add_argument("--merl", nargs="?", const="auto", default=None, metavar="NH,ND,NP",
                   help="also write products/brdf.binary (MERL) of an isotropic campaign: from a reconstruction "
                        "tabulated at MERL's own 90,90,180 (default), or the measurements binned in NH x ND x NP "
                        "(θh, θd, φd) bins (a grid campaign's default R,R,R) and resampled to MERL's; bins without "
                        "data are MERL's -1 (from a reconstruction: its fitted prior's value)")
    p.add_argument("--reconstruction", default="auto", choices=("auto", "binned", "scattered"),
                   help="how the matrix and the MERL table come from the samples: binned (averaged in their cells), "
                        "scattered (the BRDF reconstructed from the samples by local regression on a fitted prior, "
                        "evaluated at the cell centres; its leave-one-out error estimate goes into the summary), or "
                        "auto (default): scattered for adaptive designs and fly scans, whose samples sit on no grid")
    p.add_argument("--resolution", type=integer(1, 256), default=None, metavar="R",
                   help="matrix and texture grid (default: the campaign's; from a reconstruction, the first of "
                        "16, 24, 32, 48, 64 that reaches the target)")
    p.add_argument("--pixels", action="store_true",
                   help="camera campaigns: every super-pixel is a BRDF sample with its own directions "
                        "(default: the central ROI)")
    p.add_argument("--stride", type=integer(1), default=4, metavar="N",
                   help="with --pixels: use every N-th super-pixel (default %(default)d)")
    p.add_argument("--camera", default=None, metavar="CAM.toml",
                   help="with --pixels: the camera calibration (default: the one in force at run time)")
    p.add_argument("--pose", default=None, metavar="POSE.toml",
                   help="with --pixels: the sample's pose calibration (default: the one in force at run time, else "
                        "the nominal pose)")
    p.add_argument("--no-run-calibrations", dest="run_calibrations", action="store_false",
                   help="ignore the calibrations in force at run time (the journal's ids); use only those given")
    p.add_argument("--white", default=None, metavar="CAL.toml",
                   help="white-reference calibration (constant or BRF table, and the measured level a "
                        "white_mode = \"calibration\" run needs); default: the one in force at run time")
    p.add_argument("--drift", default=None, metavar="CAL.toml",
                   help="lamp-drift calibration (instead of interpolating whites); "
                        "default: the one in force at run time")
    p.add_argument("--dark", default=None, metavar="CAL.toml",
                   help="camera dark calibration (read noise); default: the one in force at run time")
    p.add_argument("--linearity", default=None, metavar="CAL.toml",
                   help="camera linearity calibration (conversion gain); default: the one in force at run time")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the per-capture work on a Dask distributed scheduler (default: the local cores)")
    p.set_defaults(func=cmd_process)


def merl_shape(text: str | None, folder: Path, resolution: int | None, reconstruction: str = "auto"):
    if text is None:
        return None
    if text == "auto":
        from acquisition.campaign import journal_campaign
        from acquisition.products.judgement import MERL_NATIVE
        from acquisition.products.process import method_of

        with Journal.open(folder, read_only=True) as j:
            campaign = journal_campaign(j.meta(), folder)
        if (method_of(campaign).reconstruction if reconstruction == "auto" else reconstruction) == "scattered":
            return MERL_NATIVE  # a reconstruction is tabulated at MERL's own resolution
        if resolution is None and campaign is not None:
            resolution = method_of(campaign).matrix_resolution(campaign)
        if resolution is None:
            raise ValueError("--merl: the campaign lists explicit angles; give the table's shape, e.g. --merl 16,16,16")
        return (int(resolution),) * 3
    try:
        shape = tuple(int(v) for v in text.split(","))
    except ValueError:
        shape = ()
    if len(shape) != 3 or min(shape) < 1:
        raise ValueError(f"--merl {text!r}: expected three bin counts NH,ND,NP (>= 1), e.g. 16,16,16")
    return shape


def cmd_process(args) -> int:
    terms = args.terms
    settings = ProcessSettings(terms, args.target_error, args.method, args.resolution, args.pixels, args.stride,
                               str(args.camera) if args.camera else None, args.pose, args.white, args.drift, args.dark,
                               args.linearity, run_calibrations=args.run_calibrations,
                               parametrization=None if args.parametrization == "auto" else args.parametrization,
                               domain=None if args.domain == "auto" else args.domain,
                               merl_shape=merl_shape(args.merl, args.folder, args.resolution, args.reconstruction),
                               reconstruction=None if args.reconstruction == "auto" else args.reconstruction)
    summary = process_folder(args.folder, settings, scheduler=args.scheduler, products=args.out)
    for line in product_lines(summary, args.out or args.folder / "products"):
        print(line)
    return 0


def product_lines(summary: dict, where) -> list[str]:
    """What ``gonio process`` (and ``gonio demo``) print: each product with its stated error."""
    f = summary["factorization"]
    t = summary.get("textures", {})
    out = [f"{summary['samples']} samples -> {where}: matrix R = {summary['resolution']}, J = {f['terms']} "
           f"({f.get('parametrization', 'standard')}, {f.get('domain', 'linear')}, {f['method']}); report.md",
           "  errors at 20,000 random direction pairs (uniform in solid angle, cos²θi-weighted), held out from the "
           "products' data:"]
    from acquisition.products.judgement import describe_error

    for name, e in summary.get("products", {}).items():
        out.append(f"    {name:<26} {describe_error(e)}")
    if t.get("target") is not None and not t.get("reached", True):
        out.append(f"  textures: the target {t['target']:.2%} against the reconstruction was not reached "
                   f"({t.get('tried', '')})")
    if f.get("why"):
        out.append(f"  why: {f['why']}")
    r = summary.get("reconstruction", {})
    if r.get("method") == "scattered":
        est = r.get("error_estimate")
        out.append(f"  products from the scattered samples' reconstruction ({r.get('neighbours')} neighbours, prior "
                   f"{r.get('prior')}); its leave-one-out error estimate at the samples "
                   f"{'n/a' if est is None else format(est, '.3%')}")
    return out
