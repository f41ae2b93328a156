"""Sampling designs compared: planned hours against the error, on two materials.

    .venv/bin/python benchmarks/bench_designs.py [--resolutions 4,6,8,12,16,24,32]
        [--half-diff-steps 4,8,16,24,32] [--adaptive-budgets 0.1,0.25,0.5,1] [--no-fly]
        [--material demo|merl|both] [--validation-pairs M]
    .venv/bin/python benchmarks/bench_designs.py --speed [--resolution R] [--repeats K]

The demo rig and campaign (``acquisition/defaults``; isotropic + reciprocal) through
:func:`acquisition.study.tradeoff.tradeoff_study`, measuring two materials in turn: the demo's
Cook–Torrance sample, and one outside every analytic family given to the simulator as a
MERL file (:mod:`materials`: two lobes of different roughness + a retro-reflective peak).
Designs: the uniform [grid] at each R, the half-diff design at each N (θh = θd = φd = N),
the adaptive design at each budget, and (unless ``--no-fly``) every setting as a fly scan
(the adaptive design as stages of sweeps). Per setting: configurations, planned hours (the plan's estimate) and
the error on the validation set (:mod:`acquisition.study.tradeoff`) of the matrix (uniform,
half-diff) and of the reconstruction from the scattered samples (every design), with the
error the data estimate for themselves.

A setting's *error* below is its best reconstruction's (the smaller of the two). Then:

- **hours at equal error**, uniform against the best other design: each design's (planned
  hours, error) points, in order of hours, with the error made non-increasing (more hours
  never buy a worse result), joined piecewise linearly in (log error, log hours); at an
  error both curves reach the ratio is hours_uniform(e) / hours_design(e); where the uniform
  curve never gets down to e, it is bounded below by (the uniform curve's largest hours) /
  hours_design(e), printed as such (bar: >= 10x);
- **fly scans**: planned time per sample (reading) against stop-and-go's per configuration
  on the same design (bar: >= 20x lower);
- the bars "error <= 2 % within <= 1 planned hour" (demo) and "<= 5 % within 1 h" (MERL).

``--speed``: the fast path (:func:`acquisition.study.fast_study.simulate_plan`) against the simulated
runner (``run_campaign(..., simulate=True)`` then ``load_samples``), interleaved; samples per
second of each, their ratio, and whether f_r is equal bit for bit (bar: >= 20x).
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
import time
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
from timing import interleaved

from acquisition.campaign import parse_campaign
from acquisition.cli.demo import DEFAULTS
from acquisition.study.tradeoff import parse_budgets, parse_half_diff_steps, parse_resolutions, tradeoff_study
from drivers.rig import parse_rig

#: The bars the comparison is held to: the demo's error, the MERL material's, within the hours.
BAR_ERROR, BAR_ERROR_MERL, BAR_HOURS = 0.02, 0.05, 1.0


def _demo(resolution: int | None = None):
    rig = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "demo_rig.toml")
    text = (DEFAULTS / "demo_campaign.toml").read_text()
    if resolution is not None:
        text = text.replace("resolution = 8", f"resolution = {resolution}")
    return parse_campaign(tomllib.loads(text), "demo_campaign.toml", text), rig


def best_error(r) -> float:
    """A row's error: its best reconstruction's (matrix or scattered samples)."""
    errors = [e for e in (r.error, r.scattered_error) if math.isfinite(e)]
    return min(errors) if errors else math.nan


def _curve(rows):
    """(hours, error) of the simulated rows in order of hours, error made non-increasing."""
    pts = sorted((r.hours, best_error(r)) for r in rows if r.simulated and math.isfinite(best_error(r))
                 and best_error(r) > 0)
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


def _name(r) -> str:
    what = f"{r.budget_h:g} h" if r.design == "adaptive" else str(r.resolution)
    return f"{r.design}{' fly' if r.scan == 'fly' else ''} {what}"


def _pct(x: float, width: int = 9) -> str:
    return f"{100 * x:{width}.2f}" if math.isfinite(x) else f"{'n/a':>{width}}"


def _table(rows) -> None:
    print(f"  {'design':<22} {'configs':>8} {'samples':>9} {'planned [h]':>11} {'matrix [%]':>10} {'samples [%]':>11} "
          f"{'estimate [%]':>12}")
    for r in rows:
        tail = "" if r.simulated else "   (planned only: over the simulation budget)"
        print(f"  {_name(r):<22} {r.configurations:>8,} {r.samples:>9,} {r.hours:>11.3f} {_pct(r.error, 10)} "
              f"{_pct(r.scattered_error, 11)} {_pct(r.error_estimate, 12)}{tail}")


def _ratios(rows) -> list[float]:
    """Print uniform / design hours at equal error for each other design; the ratios found."""
    hu, eu = _curve([r for r in rows if r.design == "uniform" and r.scan == "stop-and-go"])
    found = []
    groups = dict.fromkeys((r.design, r.scan) for r in rows if (r.design, r.scan) != ("uniform", "stop-and-go"))
    for design, scan in groups:
        sel = [r for r in rows if (r.design, r.scan) == (design, scan) and r.simulated]
        hd, ed = _curve(sel)
        for r in sorted(sel, key=lambda r: r.hours):
            e = best_error(r)
            h_d, h_u = hours_at(hd, ed, e), hours_at(hu, eu, e)
            if not math.isfinite(h_d):
                continue  # a point the design's own running minimum passes by
            if math.isfinite(h_u):
                print(f"  {_name(r):<22} at {100 * e:6.2f} %: uniform {h_u:.3f} h, this {h_d:.3f} h "
                      f"-> {h_u / h_d:.1f}x")
                found.append(h_u / h_d)
            elif len(eu) and e < eu.min():
                print(f"  {_name(r):<22} at {100 * e:6.2f} %: the uniform grid never gets there (best "
                      f"{100 * eu.min():.2f} % at {hu.max():.3f} h) -> > {hu.max() / h_d:.1f}x")
                found.append(hu.max() / h_d)
    return found


def _fly_ratios(rows) -> None:
    """Planned time per sample, stop-and-go over fly, per design setting simulated both ways."""
    def setting(r):
        return r.design, r.resolution, r.budget_h if r.design == "adaptive" else None

    key = {setting(r): r for r in rows if r.scan == "stop-and-go" and r.simulated}
    for r in rows:
        s = key.get(setting(r))
        if r.scan != "fly" or s is None or not r.samples or not s.samples:
            continue
        per_fly, per_sg = 3600 * r.hours / r.samples, 3600 * s.hours / s.samples
        print(f"  {_name(r):<22} {per_fly:.4f} s per sample against {per_sg:.3f} s stop-and-go -> "
              f"{per_sg / per_fly:.1f}x lower")


def compare(args) -> None:
    import tempfile as _tempfile

    from materials import merl_sample

    campaign, rig = _demo()
    resolutions = parse_resolutions(args.resolutions) if args.resolutions.strip() else ()
    steps = (parse_half_diff_steps(args.half_diff_steps, reciprocal=campaign.reciprocal)
             if args.half_diff_steps.strip() else ())
    budgets = parse_budgets(args.adaptive_budgets) if args.adaptive_budgets.strip() else ()
    materials = {"demo": None, "merl": "merl"}
    chosen = list(materials) if args.material == "both" else [args.material]
    with _tempfile.TemporaryDirectory(prefix="bench-designs-") as tmp:
        for material in chosen:
            r_ig = (rig if material == "demo"
                    else replace(rig, sample=merl_sample(tmp), path=str(Path(tmp) / "rig.toml")))
            bar = BAR_ERROR if material == "demo" else BAR_ERROR_MERL
            t0 = time.perf_counter()
            rows = tradeoff_study(campaign, r_ig, resolutions, symmetry="declared", half_diff_steps=steps,
                                  adaptive_budgets_h=budgets, fly=not args.no_fly, max_samples=args.max_samples,
                                  validation=args.validation_pairs)
            wall = time.perf_counter() - t0
            sym = rows[0].symmetry if rows else "?"
            label = "the demo's Cook–Torrance" if material == "demo" else "a MERL file: two lobes + retro-reflection"
            print(f"\n== {label}: demo campaign on the demo rig, symmetry {sym}, {args.validation_pairs:,} validation "
                  f"pairs; study {wall:.1f} s")
            _table(rows)
            print("hours of the uniform grid over each design's at equal error (best reconstruction of each; curves "
                  "piecewise linear in log error, log hours; bar >= 10x):")
            ratios = _ratios(rows)
            if not ratios:
                print("  no error level both curves reach")
            if not args.no_fly:
                print("fly scans: planned time per sample (bar >= 20x lower than stop-and-go):")
                _fly_ratios(rows)
            within = [r for r in rows if r.simulated and r.hours <= BAR_HOURS and math.isfinite(best_error(r))]
            met = [r for r in within if best_error(r) <= bar]
            best = min(within, key=best_error, default=None)
            verdict = "MET by " + ", ".join(f"{_name(r)} ({100 * best_error(r):.2f} %, {r.hours:.3f} h)" for r in met) \
                if met else "NOT met"
            print(f"bar <= {100 * bar:g} % error within <= {BAR_HOURS:g} planned hour: {verdict}"
                  + (f"; the best within {BAR_HOURS:g} h: {_name(best)} at {100 * best_error(best):.2f} % "
                     f"({best.hours:.3f} h)" if best else ""))


def speed(args) -> None:
    from acquisition.planner import make_plan
    from acquisition.reduction.reduce import load_samples
    from acquisition.run.staged import run_campaign
    from acquisition.study.fast_study import simulate_plan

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
    print(f"  acquisition.study.fast_study.simulate_plan     {n / times['fast']:>10,.0f} samples/s")
    print(f"  ratio fast / runner               {times['runner'] / times['fast']:>10.1f}x")
    print(f"  f_r equal bit for bit             {'yes' if same else 'NO'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--resolutions", default="4,6,8,12,16,24,32")
    ap.add_argument("--half-diff-steps", default="4,8,16,24,32")
    ap.add_argument("--adaptive-budgets", default="0.1,0.25,0.5,1")
    ap.add_argument("--no-fly", action="store_true", help="stop-and-go designs only")
    ap.add_argument("--material", default="both", choices=("demo", "merl", "both"))
    ap.add_argument("--validation-pairs", type=int, default=20_000)
    ap.add_argument("--max-samples", type=int, default=40_000)
    ap.add_argument("--speed", action="store_true", help="the fast path against the simulated runner instead")
    ap.add_argument("--resolution", type=int, default=6, help="--speed: the grid resolution")
    ap.add_argument("--repeats", type=int, default=3, help="--speed: interleaved repeats")
    args = ap.parse_args()
    (speed if args.speed else compare)(args)


if __name__ == "__main__":
    main()
