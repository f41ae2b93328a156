"""Sampling designs compared: planned hours against the error, uniform grid vs half-diff.

    .venv/bin/python benchmarks/bench_designs.py [--resolutions 4,6,8,12,16,24,32]
                                                 [--half-diff-steps 4,6,8,12,16,24,32] [--validation-pairs M]
    .venv/bin/python benchmarks/bench_designs.py --speed [--resolution R] [--repeats K]

The demo rig and campaign (``acquisition/defaults``: its Cook–Torrance sample is the truth;
isotropic + reciprocal) through :func:`acquisition.tradeoff.tradeoff_study`: the uniform
[grid] at each R and the half-diff design at each N (θh = θd = φd = N), each with the
campaign's symmetry. Per design: configurations, planned hours (the planner's estimate) and
the error on the validation set (the definition in :mod:`acquisition.tradeoff`).

Then the **hours ratio at equal error**: each design's (planned hours, error) points, in
order of hours, with the error made non-increasing (a running minimum: more hours never buy
a worse result, one may always measure the finer design), are joined piecewise linearly
in (log error, log hours); at an error e both curves reach, the ratio is
hours_uniform(e) / hours_half-diff(e). It is printed at each half-diff point's error that
the uniform curve also reaches; where the uniform curve never gets down to that error the
ratio is only bounded below by (the uniform curve's largest hours) / hours_half-diff(e), and
printed as such. Last, whether any design meets the bar "error <= 2 % within <= 1 planned
hour" (it may not).

``--speed``: the former benchmark — the fast path (:func:`simulator.study.simulate_plan`)
against the simulated runner (``run_campaign(..., simulate=True)`` then ``load_samples``),
interleaved; samples per second of each, their ratio, and whether f_r is equal bit for bit.
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np
from timing import interleaved

from acquisition.campaign import parse_campaign
from acquisition.cli.demo import DEFAULTS
from acquisition.tradeoff import parse_half_diff_steps, parse_resolutions, tradeoff_study
from drivers.rig import parse_rig

#: The bar the comparison is held to.
BAR_ERROR, BAR_HOURS = 0.02, 1.0


def _demo(resolution: int | None = None):
    rig = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "demo_rig.toml")
    text = (DEFAULTS / "demo_campaign.toml").read_text()
    if resolution is not None:
        text = text.replace("resolution = 8", f"resolution = {resolution}")
    return parse_campaign(tomllib.loads(text), "demo_campaign.toml", text), rig


def _curve(rows):
    """(hours, error) of the simulated rows in order of hours, error made non-increasing."""
    pts = sorted((r.hours, r.error) for r in rows if r.simulated and math.isfinite(r.error) and r.error > 0)
    h = np.array([p[0] for p in pts])
    e = np.minimum.accumulate(np.array([p[1] for p in pts])) if pts else np.zeros(0)
    return h, e


def hours_at(h, e, error: float) -> float:
    """Planned hours at which the curve (h, e) reaches ``error``: piecewise linear in
    (log error, log hours); NaN outside the curve's error range."""
    if len(h) == 0 or not (e.min() <= error <= e.max()):
        return math.nan
    if len(h) == 1:
        return float(h[0])
    # e is non-increasing in h: interpolate log h against log e on the strictly falling part
    le, lh = np.log(e), np.log(h)
    for k in range(len(h) - 1):
        lo, hi = le[k + 1], le[k]
        if lo <= math.log(error) <= hi:
            if hi == lo:
                return float(h[k])
            t = (hi - math.log(error)) / (hi - lo)
            return float(math.exp(lh[k] + t * (lh[k + 1] - lh[k])))
    return math.nan


def compare(args) -> None:
    campaign, rig = _demo()
    resolutions = parse_resolutions(args.resolutions)
    steps = parse_half_diff_steps(args.half_diff_steps, reciprocal=campaign.reciprocal)
    t0 = time.perf_counter()
    rows = tradeoff_study(campaign, rig, resolutions, symmetry="declared", half_diff_steps=steps,
                          max_samples=args.max_samples, validation=args.validation_pairs)
    wall = time.perf_counter() - t0
    sym = rows[0].symmetry if rows else "?"
    print(f"demo campaign on the demo rig (truth: {rig.sample.get('model')}), symmetry {sym}, "
          f"{args.validation_pairs:,} validation pairs; study {wall:.1f} s")
    print(f"  {'design':<10} {'R/N':>4} {'configs':>8} {'planned [h]':>12} {'error [%]':>10} {'coverage [%]':>13}")
    for r in rows:
        err = f"{100 * r.error:10.2f}" if r.simulated else f"{'n/a':>10}"
        cov = f"{100 * r.coverage:13.1f}" if r.simulated else f"{'n/a':>13}"
        print(f"  {r.design:<10} {r.resolution:>4} {r.configurations:>8,} {r.hours:>12.3f} {err} {cov}"
              + ("" if r.simulated else "   (planned only: over the simulation budget)"))
    hu, eu = _curve([r for r in rows if r.design == "uniform"])
    hh, eh = _curve([r for r in rows if r.design == "half-diff"])
    print("hours ratio uniform / half-diff at equal error (curves piecewise linear in log error, log hours; "
          "error made non-increasing in hours):")
    any_ratio = False
    for r in sorted((r for r in rows if r.design == "half-diff" and r.simulated), key=lambda r: r.hours):
        e = r.error
        h_hd = hours_at(hh, eh, e)
        h_u = hours_at(hu, eu, e)
        if math.isfinite(h_u) and math.isfinite(h_hd):
            print(f"  at error {100 * e:6.2f} % (half-diff N = {r.resolution}): uniform {h_u:.3f} h, half-diff "
                  f"{h_hd:.3f} h -> ratio {h_u / h_hd:.2f}x")
            any_ratio = True
        elif len(eu) and e < eu.min() and math.isfinite(h_hd):
            print(f"  at error {100 * e:6.2f} % (half-diff N = {r.resolution}): the uniform grid never gets there "
                  f"(best {100 * eu.min():.2f} % at {hu.max():.3f} h) -> ratio > {hu.max() / h_hd:.2f}x")
            any_ratio = True
        else:
            print(f"  at error {100 * e:6.2f} % (half-diff N = {r.resolution}): outside the uniform curve's range "
                  f"({100 * eu.min():.2f}–{100 * eu.max():.2f} %)" if len(eu) else "  no uniform point simulated")
    if not any_ratio:
        print("  no error level both curves reach")
    met = [r for r in rows if r.simulated and r.error <= BAR_ERROR and r.hours <= BAR_HOURS]
    best = min((r for r in rows if r.simulated and r.hours <= BAR_HOURS), key=lambda r: r.error, default=None)
    if met:
        print(f"bar <= {100 * BAR_ERROR:g} % error within <= {BAR_HOURS:g} planned hour: MET by "
              + ", ".join(f"{r.design} {r.resolution} ({100 * r.error:.2f} %, {r.hours:.3f} h)" for r in met))
    else:
        print(f"bar <= {100 * BAR_ERROR:g} % error within <= {BAR_HOURS:g} planned hour: NOT met by any design"
              + (f"; the best within {BAR_HOURS:g} h is {best.design} {best.resolution} at {100 * best.error:.2f} % "
                 f"({best.hours:.3f} h)" if best else ""))


def speed(args) -> None:
    from acquisition.folder import run_campaign
    from acquisition.planner import make_plan
    from acquisition.reduce import load_samples
    from simulator.study import simulate_plan

    campaign, rig = _demo(args.resolution)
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--resolutions", default="4,6,8,12,16,24,32")
    ap.add_argument("--half-diff-steps", default="4,6,8,12,16,24,32")
    ap.add_argument("--validation-pairs", type=int, default=20_000)
    ap.add_argument("--max-samples", type=int, default=40_000)
    ap.add_argument("--speed", action="store_true", help="the fast path against the simulated runner instead")
    ap.add_argument("--resolution", type=int, default=6, help="--speed: the grid resolution")
    ap.add_argument("--repeats", type=int, default=3, help="--speed: interleaved repeats")
    args = ap.parse_args()
    (speed if args.speed else compare)(args)


if __name__ == "__main__":
    main()
