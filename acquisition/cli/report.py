"""``gonio report DIR`` and ``gonio tradeoff CAMPAIGN --rig RIG``.

``gonio report DIR`` (also the last stage of ``gonio process``) turns ``DIR/products/``
(``matrix.npz`` and the matrices of the other parametrizations, ``matrix-half-diff.npz``;
the summary in ``manifest.json``, ``fits.json``) into ``report.md`` with PNG figures in
``products/figures/``: the factorization in use (parametrization, domain, method) and why
it was chosen, every candidate's error; the singular value spectrum; the relative error
against J for every parametrization × method × domain (svd, randomized, lanczos, and the
masked completion when cells are MISSING or structurally EMPTY; linear and log), one
panel per parametrization side by side; error against wall time likewise (one table, one
plot), with McCool et al.'s homomorphic factorization beside them when the standard matrix
has at most 256×256 cells (``--homomorphic``: also beyond); f_r in the plane of incidence at
up to three θi — measured, reconstructed by the factorization in use, and the fitted models;
the texture images of the one in use. With
``--out OUT`` the report goes there instead (DIR is only read: an archived, read-only one).

``gonio tradeoff CAMPAIGN --rig RIG`` simulates the campaign at several resolutions, with
and without its symmetry reduction — and, with ``--half-diff-steps N,N,...``, the half-diff
design ([design] kind = "half-diff", θh = θd = φd steps = N) with the campaign's symmetry —
with ``--adaptive-budgets H,H,...`` the adaptive design
([design] kind = "adaptive", budget_h = H: a pilot, a fit, then stages placed where the data
say the error is largest), with ``--random-counts N,N,...`` the random design ([design] kind =
"random", count = N: both directions uniform in solid angle, the baseline), and with ``--fly``
every setting also as a continuous (fly) scan (the adaptive design as stages of sweeps) — and
tabulates planned hardware hours against the reconstruction error on a fixed validation set
of random direction pairs (defined in
:mod:`acquisition.study.tradeoff`; simulated by the fast paths :mod:`acquisition.study.fast_study` and
:mod:`acquisition.run.runner` for fly scans): the bilinear matrix of the uniform and half-diff designs, and
the reconstruction from the scattered samples that every design has, with its error
estimated from the data alone beside it. ``tradeoff.md``, ``tradeoff.png`` and
``tradeoff.json`` in ``--out``. A setting that fails does not lose the others: they are
written, each failed one is a line with its error, and the exit code is 1 (2 when every
failure is a setting that cannot be, e.g. a budget below the pilot).

The figures and tables come from :mod:`acquisition.products.report` (which logs; the commands here
print what they wrote).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from acquisition.cli.arguments import integer
from acquisition.products.report import folder_report

#: Each command's own description: the paragraph of the notes above that starts with its usage.
_PARAGRAPHS = (__doc__ or "").strip().split("\n\n")
REPORT_DESCRIPTION = next(p for p in _PARAGRAPHS if p.startswith("``gonio report DIR`` ("))
TRADEOFF_DESCRIPTION = next(p for p in _PARAGRAPHS if p.startswith("``gonio tradeoff CAMPAIGN --rig RIG`` simulates"))


def add_parsers(sub) -> None:
    """Register ``report`` and ``tradeoff`` on the ``gonio`` subparsers."""
    p = sub.add_parser("report", description=REPORT_DESCRIPTION + "\n\nExample: gonio report runs/paint",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", type=Path, metavar="DIR")
    p.add_argument("--out", type=Path, default=None, metavar="OUT",
                   help="where report.md and figures/ go (default DIR/products), reporting on the products there "
                        "(gonio process --out OUT) or else on DIR/products; a read-only DIR needs it")
    p.add_argument("--homomorphic", action="store_true",
                   help="also McCool et al.'s homomorphic factorization p(ωi)·q(ωh)·p(ωo) for comparison on a "
                        "standard matrix larger than 256×256 cells (R > 16), where it is not run by default "
                        "(~15 s at R = 32)")
    p.set_defaults(func=cmd_report)

    from acquisition.study.tradeoff import (
        DEFAULT_MAX_SAMPLES,
        DEFAULT_REFERENCE_RESOLUTION,
        DEFAULT_RESOLUTIONS,
        DEFAULT_VALIDATION_PAIRS,
        SYMMETRY_CHOICES,
    )

    p = sub.add_parser("tradeoff", description=TRADEOFF_DESCRIPTION + "\n\nExample: gonio tradeoff paint.toml --rig "
                                                                     "bench.toml --half-diff-steps 8,16 --fly",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("campaign", type=Path, metavar="CAMPAIGN.toml")
    p.add_argument("--rig", required=True, type=Path, metavar="RIG.toml",
                   help="the bench; its [sample] is the truth (or --sample)")
    p.add_argument("--sample", type=Path, metavar="SAMPLE.toml",
                   help="a file with a [sample] table (the rig's keys: model and its parameters, or MERL), "
                        "used as the truth in place of the rig's")
    p.add_argument("--resolutions", default=",".join(map(str, DEFAULT_RESOLUTIONS)), metavar="R,R,...",
                   help=f"grid resolutions (default {','.join(map(str, DEFAULT_RESOLUTIONS))}; "
                        "an empty string for none, to study other designs alone)")
    p.add_argument("--half-diff-steps", default="", metavar="N,N,...",
                   help="also the half-diff design ([design] kind = \"half-diff\") at these step counts, "
                        "theta_h = theta_d = phi_d steps = N, with the campaign's symmetry (e.g. 4,6,8,12; "
                        "default: none)")
    p.add_argument("--adaptive-budgets", default="", metavar="H,H,...",
                   help="also the adaptive design ([design] kind = \"adaptive\") at these budgets in planned "
                        "hours, e.g. 0.25,0.5,1 (default: none)")
    p.add_argument("--random-counts", default="", metavar="N,N,...",
                   help="also the random design ([design] kind = \"random\": N configurations, the light's and the "
                        "detector's directions each uniform in solid angle, the Monte-Carlo baseline) at these counts, "
                        "e.g. 500,2000 (default: none)")
    p.add_argument("--fly", action="store_true",
                   help="also every setting as a fly scan ([scan] mode = \"fly\"; the adaptive design as stages of "
                        "sweeps)")
    p.add_argument("--no-scattered", action="store_true",
                   help="skip the reconstruction from the scattered samples (faster; the matrix errors only)")
    p.add_argument("--symmetry", default="both", choices=SYMMETRY_CHOICES,
                   help="the campaign's declared symmetry reduction, none, or both (default)")
    p.add_argument("--reference-resolution", type=integer(2), default=DEFAULT_REFERENCE_RESOLUTION, metavar="R",
                   help=f"fine reference grid of the second error column (default {DEFAULT_REFERENCE_RESOLUTION})")
    p.add_argument("--validation-pairs", type=integer(100), default=DEFAULT_VALIDATION_PAIRS, metavar="M",
                   help=f"random direction pairs the error is judged at (default {DEFAULT_VALIDATION_PAIRS:,}; "
                        "a fixed seed: the same pairs for every setting)")
    p.add_argument("--max-samples", type=integer(1), default=DEFAULT_MAX_SAMPLES, metavar="N",
                   help=f"plan but do not simulate settings with more configurations (default {DEFAULT_MAX_SAMPLES})")
    p.add_argument("--out", type=Path, default=Path("gonio-tradeoff"), metavar="DIR",
                   help="where tradeoff.md, tradeoff.png and tradeoff.json go (default ./gonio-tradeoff)")
    p.set_defaults(func=cmd_tradeoff)


def cmd_report(args) -> int:
    files = folder_report(args.folder, products=args.out,
                          homomorphic=True if getattr(args, "homomorphic", False) else None)
    out = args.out or args.folder / "products"
    print(f"wrote {out / 'report.md'} and {len(files) - 1} figures in {out / 'figures'}")
    return 0


def _with_truth(rig, rig_path: Path, sample_path: Path | None):
    """The rig with the sample the study takes as the truth: ``--sample``'s, else the rig's own."""
    import dataclasses

    from drivers.config import load_toml
    from simulator.sample import sample_from_table

    if sample_path is not None:
        table = load_toml(sample_path).get("sample")
        if not isinstance(table, dict):
            raise ValueError(f"{sample_path}: no [sample] table "
                             "(expected e.g. [sample] model = \"Lambert\" albedo = 0.5)")
        rig = dataclasses.replace(rig, sample=table, path=str(sample_path))
    elif rig.sample is None:
        raise ValueError(f"{rig_path}: no [sample] table: the trade-off needs the material it simulates as the truth; "
                         "add a [sample] to the rig or pass --sample SAMPLE.toml")
    sample_from_table(rig.sample, rig.path)  # a bad table is refused before anything runs
    return rig


def cmd_tradeoff(args) -> int:
    from acquisition.campaign import load_campaign
    from acquisition.study.tradeoff import (
        parse_budgets,
        parse_counts,
        parse_half_diff_steps,
        parse_resolutions,
        setting_label,
        tradeoff_study,
    )
    from acquisition.study.tradeoff_output import tradeoff_table, write_tradeoff
    from drivers.rig import load_rig

    resolutions = parse_resolutions(args.resolutions) if args.resolutions.strip() else ()
    budgets = parse_budgets(args.adaptive_budgets) if args.adaptive_budgets.strip() else ()
    half_diff = parse_half_diff_steps(args.half_diff_steps) if args.half_diff_steps.strip() else ()
    counts = parse_counts(args.random_counts) if args.random_counts.strip() else ()
    if args.reference_resolution < 2:
        raise ValueError(f"--reference-resolution {args.reference_resolution}: expected an integer >= 2")
    if args.validation_pairs < 100:
        raise ValueError(f"--validation-pairs {args.validation_pairs}: expected an integer >= 100")
    if args.campaign.is_dir() or not args.campaign.exists():
        raise ValueError(f"{args.campaign}: no such campaign file")
    campaign, rig = load_campaign(args.campaign), load_rig(args.rig)
    if half_diff:
        parse_half_diff_steps(args.half_diff_steps, reciprocal=campaign.reciprocal)  # odd steps, reciprocal campaign
    rig = _with_truth(rig, args.rig, args.sample)
    rows = tradeoff_study(campaign, rig, resolutions, symmetry=args.symmetry, half_diff_steps=half_diff,
                          adaptive_budgets_h=budgets, random_counts=counts, fly=args.fly,
                          scattered=not args.no_scattered, reference_resolution=args.reference_resolution,
                          max_samples=args.max_samples, validation=args.validation_pairs,
                          progress=lambda line: print(line, file=sys.stderr, flush=True))
    files = write_tradeoff(rows, args.out, title=f"{campaign.name} on {rig.name}: measurement time against error",
                           reference_resolution=args.reference_resolution, validation=args.validation_pairs)
    print(tradeoff_table(rows)[0])
    print(f"wrote {', '.join(str(f) for f in files)}")
    failed = [r for r in rows if r.failed]
    for r in failed:  # the finished settings are written above; these are not
        print(f"gonio tradeoff: {setting_label(r)}: failed: {r.failed}", file=sys.stderr)
    if failed:
        print(f"gonio tradeoff: {len(failed)} of {len(rows)} settings failed; the others are in {args.out}",
              file=sys.stderr)
    return 0 if not failed else 2 if all(r.failed_on_input for r in failed) else 1
