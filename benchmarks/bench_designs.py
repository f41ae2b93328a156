"""Simulating a campaign for a study: the fast path against the simulated runner.

    .venv/bin/python benchmarks/bench_designs.py [--resolution R] [--repeats K]

The demo campaign (``acquisition/defaults``) at grid resolution R on the demo rig, planned
once; then, interleaved, the simulated runner (``run_campaign(..., simulate=True)`` into a
fresh folder, then ``load_samples``: what ``gonio tradeoff`` did) and the fast path
(:func:`simulator.study.simulate_plan`: the same readings, no journal). Samples per second
of each and their ratio (the result; absolute rates drift on shared machines). Both give the
same f_r, which is checked.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import tomllib
from pathlib import Path

import numpy as np
from timing import interleaved

from acquisition.campaign import parse_campaign
from acquisition.cli.demo import DEFAULTS
from acquisition.folder import run_campaign
from acquisition.planner import make_plan
from acquisition.reduce import load_samples
from drivers.rig import parse_rig
from simulator.study import simulate_plan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--resolution", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    rig = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "demo_rig.toml")
    text = (DEFAULTS / "demo_campaign.toml").read_text().replace("resolution = 8", f"resolution = {args.resolution}")
    campaign = parse_campaign(tomllib.loads(text), "demo_campaign.toml", text)
    plan = make_plan(campaign, rig)
    tmp = Path(tempfile.mkdtemp(prefix="bench-designs-"))
    out = {}

    def runner():
        folder = tmp / "run"
        shutil.rmtree(folder, ignore_errors=True)
        run_campaign(campaign, rig, folder, simulate=True, plan=plan)
        out["runner"] = load_samples(folder).brdf.f_r

    def fast():
        out["fast"] = simulate_plan(plan).brdf.f_r

    try:
        times = interleaved({"runner": runner, "fast": fast}, args.repeats)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    same = np.array_equal(out["runner"], out["fast"], equal_nan=True)
    n = len(plan)
    print(f"demo campaign at R = {args.resolution}: {n:,} samples, {campaign.repeats} repeats, best of {args.repeats}")
    print(f"  simulated runner + load_samples   {n / times['runner']:>10,.0f} samples/s")
    print(f"  simulator.study.simulate_plan     {n / times['fast']:>10,.0f} samples/s")
    print(f"  ratio fast / runner               {times['runner'] / times['fast']:>10.1f}x")
    print(f"  f_r equal bit for bit             {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
