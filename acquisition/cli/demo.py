"""``gonio demo``: the main job, end to end, on the embedded default.

A complete dry run: the simulated two-arm gonio-reflectometer (``defaults/demo_rig.toml``,
a photocell and a shuttered lamp, a Cook–Torrance plastic as the sample) runs the default
campaign (``defaults/demo_adaptive.toml``): the adaptive design — a pilot over the
hemisphere, then stages decided from the data within a quarter of an hour of hardware time —
sample by sample into a resumable journal with dark and white references; processed into the
scattered reconstruction and the products a lab takes away (the matrices, OpenEXR texture
pairs, a MERL table, an RGL ``.bsdf`` for Mitsuba 3 and pbrt-v4, model fits, a report with
rendered previews); each product's error stated as its readers will see it, estimated from
data it did not see, and checked against the analytic truth the simulator was given.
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

    from acquisition.campaign import parse_campaign
    from acquisition.cli.campaign import Progress, hms
    from acquisition.designs import AdaptiveDesign
    from acquisition.planner import make_plan
    from acquisition.products.process import ProcessSettings, process_folder
    from acquisition.run.staged import run_campaign
    from drivers.rig import parse_rig
    from simulator.sample import sample_from_table

    rig_text = (DEFAULTS / "demo_rig.toml").read_text()
    campaign_text = (DEFAULTS / "demo_adaptive.toml").read_text()
    rig = parse_rig(tomllib.loads(rig_text), "defaults/demo_rig.toml")
    campaign = parse_campaign(tomllib.loads(campaign_text), "defaults/demo_adaptive.toml", campaign_text)
    truth = sample_from_table(rig.sample, rig.path).model
    print("gonio demo: a simulated campaign on the embedded default bench, end to end.")
    print(f"  bench   {rig.name}: {rig.kinematics}, simulated servos, photocell and lamp")
    print(f"  sample  {truth!r}")

    plan = make_plan(campaign, rig)
    design = campaign.design
    assert isinstance(design, AdaptiveDesign)  # the embedded campaign's
    print(f"\n1. plan: the adaptive design, {design.budget_h:g} h of hardware time: a pilot of {len(plan):,} "
          f"configurations (estimated {hms(plan.estimate['total_s'])}), then stages decided from the data")

    result = run_campaign(campaign, rig, args.out, simulate=True, progress=Progress())
    print(f"2. run: {result.samples_done}/{result.samples_planned} samples journalled in {args.out} "
          f"({result.steps_taken} steps this time; {hms(result.hardware_s)} of simulated hardware time)")

    from acquisition.products.judgement import MERL_NATIVE

    summary = process_folder(args.out, ProcessSettings(merl_shape=MERL_NATIVE))
    f = summary["factorization"]
    print(f"3. process: {summary['samples']:,} BRDF values -> their scattered reconstruction -> J = {f['terms']} "
          f"texture pairs at R = {summary['resolution']} in the {f['parametrization']} parametrization ({f['domain']}, "
          f"{f['method']}), MERL, RGL .bsdf, fits")
    from acquisition.products.judgement import describe_error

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
    print(f"\nresults: {args.out}/journal.sqlite (samples), {args.out}/products/ (matrix-half-diff.npz, textures.exr, "
          f"brdf.binary, brdf.bsdf, fits.json, report.md with figures/)")
    print(f"next: gonio status {args.out}; gonio export {args.out} --csv samples.csv; see README.md")
    return 0 if passed else 1
