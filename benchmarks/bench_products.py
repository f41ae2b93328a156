"""``gonio process --merl`` on simulated campaigns: every product's stated error against its true one.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_products.py [--cases all|NAME,...] [--budget-h H]

Each case is a campaign folder measured on the demo rig (``acquisition/defaults/demo_rig.toml``)
by ``gonio run --simulate``'s own :func:`acquisition.run.staged.run_campaign`, built once and kept
in ``benchmarks/.cache/`` (ignored by git; delete it to rebuild), keyed by the campaign's and
the rig's text:

- ``demo-adaptive``: the demo's Cook–Torrance sample, the adaptive design (the campaign of
  ``bench_process.py``: isotropic + reciprocal, θ up to 80°) with a 0.25 h budget;
- ``merl-adaptive``: the same with the out-of-family material of :mod:`materials` (two
  lobes + a retro-reflective peak, given to the simulator as a MERL file; a copy of the demo
  rig with that ``[sample]``), 1 h;
- ``demo-uniform-8``, ``demo-uniform-16``, ``merl-uniform-8``, ``merl-uniform-16``: the
  uniform design of the demo campaign (``acquisition/defaults/demo_campaign.toml``) at R = 8
  and R = 16, for each material.

Each folder is processed as ``gonio process DIR --merl`` does it (a fresh products folder
every time: nothing reused), :func:`acquisition.products.process.process_folder` with the MERL shape
``--merl`` without a value gives (MERL's native 90×90×180 for a scattered reconstruction,
R×R×R for a binned one). Then, per product of ``summary["products"]``
(:mod:`processing.product_error`): the stated error (held out), the true one (over the
validation pairs the data judge; over all of them beside it), their ratio, the format floor
(the truth tabulated in the product's format) and true/floor, the product against the
reconstruction (``vs rec``: the format's cost on these data), with the bars of the issue
"products as accurate as the measurement":

- every product's stated error within a factor 1.5 of its true error, both ways
  (:data:`acquisition.cli.demo.HONESTY_FACTOR`; a product whose error the data cannot tell
  fails it), in every case;
- ``demo-adaptive`` only: the export ``brdf.bsdf`` true ≤ 1.5 %, ``brdf.binary`` true ≤ 1.2 ×
  its floor, ``textures.exr`` true ≤ 2 %.

When ``mitsuba`` is importable, the export is also read by Mitsuba 3 itself (a ``measured``
BSDF in ``scalar_spectral``; its eval divided by cos θo) at the same 20,000 validation pairs
and its true error (cos²θi-weighted, over all pairs) printed beside our own
:class:`processing.rgl_bsdf.RGLBSDF`'s. The processing time of each case is printed for
orientation only: the time bar (10,000 samples within 60 s) is ``bench_process.py``'s.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import math
import shutil
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from bench_process import CACHE, CAMPAIGN, DEMO_RIG

ROOT = Path(__file__).resolve().parents[1]
DEMO_CAMPAIGN = ROOT / "acquisition" / "defaults" / "demo_campaign.toml"
MATERIALS = Path(__file__).resolve().parent / "materials.py"

#: The issue's bars on the demo's adaptive 0.25 h campaign.
BAR_EXPORT, BAR_TEXTURES, BAR_MERL_OVER_FLOOR = 0.015, 0.02, 1.2


@dataclass(frozen=True)
class Case:
    material: str  # "demo" (the rig's Cook–Torrance) or "merl" (materials.TwoLobesAndRetro as a MERL file)
    design: str  # "adaptive" or "uniform"
    budget_h: float | None = None  # adaptive
    resolution: int | None = None  # uniform

    def label(self) -> str:
        what = "the demo's Cook–Torrance" if self.material == "demo" else "a MERL file: two lobes + retro-reflection"
        how = f"adaptive {self.budget_h:g} h" if self.design == "adaptive" else f"uniform R = {self.resolution}"
        return f"{what}, {how}"


CASES = {
    "demo-adaptive": Case("demo", "adaptive", budget_h=0.25),
    "merl-adaptive": Case("merl", "adaptive", budget_h=1.0),
    "demo-uniform-8": Case("demo", "uniform", resolution=8),
    "demo-uniform-16": Case("demo", "uniform", resolution=16),
    "merl-uniform-8": Case("merl", "uniform", resolution=8),
    "merl-uniform-16": Case("merl", "uniform", resolution=16),
}


def campaign_text(case: Case) -> str:
    if case.design == "adaptive":
        return CAMPAIGN.format(budget_h=case.budget_h)
    text = DEMO_CAMPAIGN.read_text()
    assert "resolution = 8\n" in text, "the demo campaign's [grid] resolution line moved"
    return text.replace("resolution = 8\n", f"resolution = {case.resolution}\n")


def rig_text(case: Case) -> str:
    """The demo rig's TOML, with the MERL material's ``[sample]`` for ``merl``."""
    if case.material == "demo":
        return DEMO_RIG.read_text()
    from materials import merl_sample

    from drivers.rig import dump_rig, load_rig

    # the material's file, kept beside the folders, named by the source that made it
    where = CACHE / f"material-{hashlib.sha256(MATERIALS.read_bytes()).hexdigest()[:12]}"
    where.mkdir(parents=True, exist_ok=True)
    return dump_rig(replace(load_rig(DEMO_RIG), sample=merl_sample(where)))


def case_folder(name: str, case: Case) -> Path:
    """The cached simulated campaign folder of ``case`` (built with ``gonio run --simulate``'s runner)."""
    from acquisition.campaign import parse_campaign
    from acquisition.run.staged import run_campaign
    from drivers.rig import load_rig

    text, rig = campaign_text(case), rig_text(case)
    key = hashlib.sha256((text + rig).encode()).hexdigest()[:12]
    folder = CACHE / f"products-{name}-{key}"
    if (folder / "done").exists():
        return folder
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    rig_path = folder.with_name(folder.name + ".rig.toml")
    rig_path.write_text(rig)
    print(f"building {folder} (once) ...", flush=True)
    t0 = time.perf_counter()
    result = run_campaign(parse_campaign(tomllib.loads(text), f"{name}.toml", text), load_rig(rig_path), folder,
                          simulate=True)
    (folder / "done").write_text(f"{result.samples_done}\n")
    print(f"  {result.samples_done} samples, {result.hardware_s / 3600:.2f} h simulated, built in "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    return folder


# -- the table ---------------------------------------------------------------------------------------
def _pct(x, width: int = 9) -> str:
    return f"{100 * x:{width}.2f}" if x is not None and math.isfinite(x) else f"{'—':>{width}}"


def _cover(c) -> str:
    """The coverage to 0.001 %: a few uncovered pairs can hold most of ``true all``."""
    return f"{100 * c:7.3f}%" if c is not None and math.isfinite(c) else f"{'—':>8}"


def _ratio(a, b, width: int = 11) -> str:
    return f"{a / b:{width}.2f}" if a is not None and b else f"{'—':>{width}}"


def honest(e: dict) -> bool:
    """The stated error within HONESTY_FACTOR of the true one, both ways."""
    from acquisition.cli.demo import HONESTY_FACTOR

    held, true = e.get("held_out"), e.get("truth")
    return held is not None and true is not None and true / HONESTY_FACTOR <= held <= true * HONESTY_FACTOR


def issue_bars(products: dict) -> dict[str, tuple[str, bool | None]]:
    """The demo adaptive case's bars: product -> (the bar, met; None: the product is missing)."""
    def get(name, key):
        return (products.get(name) or {}).get(key)

    exp, tex, merl, floor = get("brdf.bsdf", "truth"), get("textures.exr", "truth"), get("brdf.binary", "truth"), \
        get("brdf.binary", "floor")
    return {
        "brdf.bsdf": (f"true <= {BAR_EXPORT:.1%}", None if exp is None else exp <= BAR_EXPORT),
        "brdf.binary": (f"true <= {BAR_MERL_OVER_FLOOR:g} x floor",
                        None if merl is None or floor is None else merl <= BAR_MERL_OVER_FLOOR * floor),
        "textures.exr": (f"true <= {BAR_TEXTURES:.0%}", None if tex is None else tex <= BAR_TEXTURES),
    }


def _verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("PASS" if ok else "FAIL")


def print_table(products: dict, bars: dict | None) -> list[str]:
    """The case's table; returns the failed bars, one phrase each."""
    from acquisition.cli.demo import HONESTY_FACTOR

    failed = []
    print(f"  {'product':<28} {'stated [%]':>10} {'true [%]':>9} {'stated/true':>11} {'floor [%]':>9} "
          f"{'true/floor':>10} {'vs rec [%]':>10} {'coverage':>8} {'true all [%]':>12} "
          f"{f'{HONESTY_FACTOR:g}x':>5}  issue bar")
    for name, e in products.items():
        ok = honest(e)
        bar = (bars or {}).get(name)
        tail = f"{bar[0]}: {_verdict(bar[1])}" if bar else ""
        note = f"   ({e['note']})" if e.get("held_out") is None and e.get("note") else ""
        print(f"  {name:<28} {_pct(e.get('held_out'), 10)} {_pct(e.get('truth'))} "
              f"{_ratio(e.get('held_out'), e.get('truth'))} {_pct(e.get('floor'))} "
              f"{_ratio(e.get('truth'), e.get('floor'), 10)} {_pct(e.get('against_reconstruction'), 10)} "
              f"{_cover(e.get('coverage'))} "
              f"{_pct(e.get('truth_all'), 12)} {'PASS' if ok else 'FAIL':>5}  {tail}{note}")
        if not ok:
            held, true = e.get("held_out"), e.get("truth")
            failed.append(f"{name}: stated/true {held / true:.2f}" if held is not None and true else
                          f"{name}: no stated error ({e.get('note') or 'no truth'})")
        if bar and bar[1] is False:
            failed.append(f"{name}: {bar[0]} (true {100 * e['truth']:.2f} %"
                          + (f", floor {100 * e['floor']:.2f} %" if name == "brdf.binary" else "") + ")")
    for name, (what, ok) in (bars or {}).items():
        if ok is None and name not in products:
            failed.append(f"{name}: missing ({what})")
    return failed


# -- the export as Mitsuba 3 reads it ----------------------------------------------------------------
def mitsuba_check(folder: Path, products: Path, max_zenith_deg: float) -> str:
    """One line: the export's true error as Mitsuba reads it, beside RGLBSDF's (module notes)."""
    try:
        import mitsuba as mi
    except ImportError:
        return "mitsuba is not importable: the export as Mitsuba reads it is not checked"
    sys.path.insert(0, str(ROOT))  # the tests' own reader of a Mitsuba eval, not a copy of it
    from acquisition.products.judgement import simulated_truth
    from acquisition.run.journal import Journal
    from processing.product_error import validation_pairs, weighted_relative_error
    from processing.rgl_bsdf import RGLBSDF
    from tests.processing.test_rgl_bsdf import mitsuba_eval

    mi.set_variant("scalar_spectral")
    with Journal.open(folder, read_only=True) as j:
        truth = simulated_truth(j.meta())
    wi, wo = validation_pairs(max_zenith_deg)
    w = wi[:, 2] ** 2
    mean = lambda f: f.mean(axis=-1) if f.ndim == 2 else f  # noqa: E731  (the judge's channel mean)
    true = mean(np.asarray(truth.eval(wi, wo), dtype=np.float64))
    path = products / "brdf.bsdf"
    t0 = time.perf_counter()
    theirs = mitsuba_eval(mi, path, wi, wo) / wo[:, 2]
    seconds = time.perf_counter() - t0
    ours = mean(np.asarray(RGLBSDF.from_file(path).eval(wi, wo), dtype=np.float64))
    e_mi, e_ours = weighted_relative_error(theirs, true, w)[0], weighted_relative_error(ours, true, w)[0]
    scale = float(np.max(np.abs(ours)))
    diff = float(np.max(np.abs(theirs - ours)) / scale) if scale > 0 else math.nan
    return (f"brdf.bsdf as Mitsuba {mi.__version__} reads it ('measured', scalar_spectral, eval / cos θo) at the "
            f"{wi.shape[0]:,} validation pairs: true {100 * e_mi:.3f} % (all pairs); our RGLBSDF {100 * e_ours:.3f} %; "
            f"largest difference {diff:.1e} of the peak ({seconds:.1f} s)")


def run_case(name: str, case: Case, work: Path) -> list[str]:
    from acquisition.cli.process import merl_shape  # what `gonio process DIR --merl` (no value) takes
    from acquisition.products.process import ProcessSettings, process_folder

    folder = case_folder(name, case)
    shape = merl_shape("auto", folder, None)
    products = work / name
    t0 = time.perf_counter()
    summary = process_folder(folder, ProcessSettings(merl_shape=shape), products=products)
    wall = time.perf_counter() - t0
    fac, tex = summary["factorization"], summary.get("textures", {})
    print(f"\n== {name}: {case.label()}; {summary['samples']:,} samples; gonio process --merl "
          f"({'x'.join(map(str, shape))}): {wall:.1f} s", flush=True)
    print(f"   textures {fac['parametrization']} {fac['domain']} R = {tex.get('resolution')}, J = {fac['terms']}"
          + (f", target {100 * tex['target']:.2f} % {'reached' if tex.get('reached') else 'MISSED'}"
             if tex.get("target") is not None else "")
          + f"; export {summary['export'].get('theta_i')} θi slices, warp {summary['export'].get('warp')}")
    failed = print_table(summary["products"], issue_bars(summary["products"]) if name == "demo-adaptive" else None)
    grid = tomllib.loads(campaign_text(case)).get("grid", {})
    print("  " + mitsuba_check(folder, products, float(grid.get("max_zenith_deg", 90.0))), flush=True)
    print(f"  {name}: " + ("all bars met" if not failed else "FAILED: " + "; ".join(failed)), flush=True)
    return [f"{name}: {f}" for f in failed]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default="all", help=f"all, or a comma-separated list of: {', '.join(CASES)}")
    ap.add_argument("--budget-h", type=float, default=None, metavar="H",
                    help="the adaptive cases' budget in planned hours (default: 0.25 demo, 1 MERL, the issue's)")
    ap.add_argument("-v", "--verbose", action="store_true", help="show the library's progress lines (log.info)")
    args = ap.parse_args()
    names = list(CASES) if args.cases.strip() == "all" else [c.strip() for c in args.cases.split(",") if c.strip()]
    unknown = [n for n in names if n not in CASES]
    if unknown or not names:
        ap.error(f"--cases {args.cases!r}: expected all or some of {', '.join(CASES)}")
    if args.budget_h is not None and not args.budget_h > 0:
        ap.error(f"--budget-h {args.budget_h}: expected a positive number of hours")
    if args.verbose:
        logging.basicConfig(level=logging.INFO, format="    %(name)s: %(message)s")
    work = Path(tempfile.mkdtemp(prefix="bench-products-"))
    failed = []
    try:
        for name in names:
            case = CASES[name]
            if case.design == "adaptive" and args.budget_h is not None:
                case = replace(case, budget_h=args.budget_h)
            failed += run_case(name, case, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print("\n" + ("every bar met" if not failed else f"{len(failed)} bar(s) failed:\n  " + "\n  ".join(failed)))


if __name__ == "__main__":
    main()
