"""``gonio demo``: the main job, end to end, on the embedded default.

A complete dry run: the simulated two-arm gonio-reflectometer (``defaults/demo_rig.toml``,
a photocell and a shuttered lamp, a Cook–Torrance plastic as the sample) runs the default
campaign (``defaults/demo_campaign.toml``): planned with symmetry and reachability, run
sample by sample into a resumable journal with dark and white references, processed into
BRDF values, the N×N matrix, texture pairs (OpenEXR), model fits and a report — and
checked against the analytic truth the simulator was given.
"""

from __future__ import annotations

import argparse
import tomllib
from importlib import resources
from pathlib import Path

DEFAULTS = resources.files("acquisition") / "defaults"

#: The check's bar: every product's stated (held-out) error within this factor of its true
#: error against the analytic truth, both ways. The demo judges what it writes — the matrix,
#: the textures as a renderer reads them, the fits — not the matrix against its own cells.
HONESTY_FACTOR = 1.5


def add_parsers(sub) -> None:
    p = sub.add_parser("demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("gonio-demo"), metavar="DIR",
                   help="campaign folder (default ./gonio-demo; an existing demo run is resumed)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from drivers.rig import parse_rig
    from simulator.sample import sample_from_table

    from ..campaign import parse_campaign
    from ..folder import run_campaign
    from ..planner import make_plan
    from ..process import ProcessSettings, process_folder
    from .campaign import Progress, hms

    rig_text = (DEFAULTS / "demo_rig.toml").read_text()
    campaign_text = (DEFAULTS / "demo_campaign.toml").read_text()
    rig = parse_rig(tomllib.loads(rig_text), "defaults/demo_rig.toml")
    campaign = parse_campaign(tomllib.loads(campaign_text), "defaults/demo_campaign.toml", campaign_text)
    truth = sample_from_table(rig.sample, rig.path).model
    print("gonio demo: a simulated campaign on the embedded default bench, end to end.")
    print(f"  bench   {rig.name}: {rig.kinematics}, simulated servos, photocell and lamp")
    print(f"  sample  {truth!r}")

    plan = make_plan(campaign, rig)
    e = plan.estimate
    print(f"\n1. plan: {plan.full_grid:,} configurations in the R = {campaign.grid.resolution} grid; "
          + ", ".join(f"{n:,} left out by {k}" for k, n in plan.left_out.items() if n)
          + f"; {len(plan):,} to measure")
    print(f"   estimated hardware time {hms(e['total_s'])} (naive order {hms(e['naive_order_total_s'])}, "
          f"lower bound {hms(e['lower_bound_total_s'])})")

    result = run_campaign(campaign, rig, args.out, simulate=True, progress=Progress(), plan=plan)
    print(f"2. run: {result.samples_done}/{result.samples_planned} samples journalled in {args.out} "
          f"({result.steps_taken} steps this time; {hms(result.hardware_s)} of simulated hardware time)")

    summary = process_folder(args.out, ProcessSettings())
    f = summary["factorization"]
    print(f"3. process: BRDF values -> {summary['resolution']**2}x{summary['resolution']**2} matrix ("
          + ", ".join(f"{v:.0%} {k}" for k, v in summary["cells"].items() if v)
          + f"), J = {f['terms']} texture pairs in the {f['parametrization']} parametrization ({f['domain']}, "
          f"{f['method']})")
    from ..products import describe_error

    print("   each product's error at 20,000 random direction pairs, estimated from data it did not see "
          "[and against the analytic truth]:")
    passed, missed = True, []
    for name, e in summary["products"].items():
        print(f"     {name:<26} {describe_error(e)}")
        held, true = e.get("held_out"), e.get("truth")
        if name == "reference reconstruction":  # the judge's tool, not a product written
            continue
        if held is None or true is None or not (true / HONESTY_FACTOR <= held <= true * HONESTY_FACTOR):
            passed = False
            missed.append(name)
    print(f"4. check: every stated error within a factor {HONESTY_FACTOR:g} of the true one: "
          + ("passed" if passed else f"FAILED for {', '.join(missed)}"))
    ct = summary["fits"].get("CookTorrance", {})
    if "params" in ct:
        fitted = ", ".join(f"{k} {np.round(v, 3).tolist()}" for k, v in ct["params"].items())
        print(f"   Cook–Torrance fit: {fitted}")
    print(f"\nresults: {args.out}/journal.sqlite (samples), {args.out}/products/ (matrix.npz, textures.exr, "
          f"fits.json, report.md with figures/)")
    print(f"next: gonio status {args.out}; gonio export {args.out} --csv samples.csv; see README.md")
    return 0 if passed else 1
