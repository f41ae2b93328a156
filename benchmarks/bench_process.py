"""``gonio process`` on a simulated adaptive campaign: each stage's time against a plain SVD.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_process.py [--samples 10000] [--resolution 32]

The folder: the demo rig (``acquisition/defaults/demo_rig.toml``) measuring an adaptive
campaign (``[design] kind = "adaptive"``, isotropic and reciprocal, θ up to 80°) whose
``budget_h`` buys about ``--samples`` samples, run with ``gonio run --simulate``'s own
:func:`acquisition.run.staged.run_campaign`. It is built once and kept in
``benchmarks/.cache/`` (ignored by git; delete it to rebuild), keyed by the campaign's text.

Then, on fresh products folders, the stages of :func:`acquisition.products.process.process_folder`,
each called as it calls it and in its order:

- ``load_samples`` (:mod:`acquisition.reduction.reduce`, with the calibrations in force at run time);
- ``reconstruction``: ``_scattered`` — the adaptive design's own reconstruction
  (:func:`acquisition.designs.adaptive_stages.assess`: the fit, the choice of k by leave-one-out, the LOO
  residuals of every sample);
- ``to_matrix <p>``: the reconstruction at the R⁴ cell-pair centres, per parametrization;
- ``choose_representation``: every parametrization × domain × fit at J = 4 (``_factorize``);
- ``write_textures`` (OpenEXR);
- ``MERL 90x90x180``: ``to_isotropic_table`` at MERL's bin centres and ``write_merl``;
- ``fits``: modified Phong and Cook–Torrance;
- ``report``: :func:`acquisition.products.report.folder_report`, and inside it (timed apart, not
  added) the method sweep of each matrix × domain and the homomorphic runs;
- ``process_folder`` as a whole, with ``--merl 90,90,180`` (so that it runs every stage above),
  at R and J = 4 as given, and with the defaults (R and J chosen for the target, up to R = 64;
  the export and the previews too): what ``gonio process DIR --merl`` runs.

Every time is printed absolute (for orientation) and as a ratio to the baseline measured in
the same run: a plain :func:`processing.factorize.factorize` of the same standard matrix
(J = 4, ``svd``, missing cells as zeros), best of three, taken after the matrix is made and
again at the end, the shorter kept. Machines here are shared: the
ratios are the result. Run with one BLAS thread (``OPENBLAS_NUM_THREADS=1``), as the target
(10,000 samples, R = 32, the whole ``process_folder`` within 60 s on 2 cores) is stated for.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import os
import shutil
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np
from timing import best_of

ROOT = Path(__file__).resolve().parents[1]
CACHE = Path(__file__).resolve().parent / ".cache"
DEMO_RIG = ROOT / "acquisition" / "defaults" / "demo_rig.toml"
MERL_SHAPE = (90, 90, 180)
TERMS = 4

CAMPAIGN = """
[campaign]
name = "bench-process-adaptive"
seed = 3

[design]
kind = "adaptive"
budget_h = {budget_h:.4f}
pilot_steps = 8

[grid]
max_zenith_deg = 80.0

[symmetry]
isotropic = true
reciprocal = true

[capture]
exposures_s = [0.02]
repeats = 2

[reference]
dark_every = 40
white_every_s = 120
white_reflectance = 0.99
white_config_deg = [0.0, 10.0, 180.0, 30.0]
"""

#: Valid samples per planned hour of this campaign on the demo rig (measured: 8,931 at 1.65 h,
#: 24,190 at 4 h); the budget is sized by it, so the count is near, not exactly, --samples.
SAMPLES_PER_HOUR = 5400.0


def adaptive_folder(samples: int) -> Path:
    """The cached simulated adaptive campaign folder of about ``samples`` samples."""
    from acquisition.campaign import parse_campaign
    from acquisition.run.staged import run_campaign
    from drivers.rig import load_rig

    text = CAMPAIGN.format(budget_h=max(0.05, samples / SAMPLES_PER_HOUR))
    key = hashlib.sha256((text + DEMO_RIG.read_text()).encode()).hexdigest()[:12]
    folder = CACHE / f"adaptive-{samples}-{key}"
    if (folder / "done").exists():
        return folder
    shutil.rmtree(folder, ignore_errors=True)
    folder.parent.mkdir(parents=True, exist_ok=True)
    print(f"building the adaptive folder {folder} (once) ...", flush=True)
    t0 = time.perf_counter()
    result = run_campaign(parse_campaign(tomllib.loads(text), "bench_process.toml", text), load_rig(DEMO_RIG), folder,
                          simulate=True)
    (folder / "done").write_text(f"{result.samples_done}\n")
    print(f"  {result.samples_done} samples, {result.hardware_s / 3600:.2f} h simulated, built in "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    return folder


class Stages:
    """Wall times of named stages, printed as they finish, and the baseline's."""

    def __init__(self):
        self.times: dict[str, float] = {}
        self.base = float("inf")

    def baseline(self, m) -> None:
        """The plain factorize of the standard matrix ``m``, best of 3; taken twice in a run
        (after the matrix is made, and at the end), the shorter kept: load drifts."""
        from processing.factorize import factorize

        mz = np.where(m.mask, m.values, 0.0)
        self.base = min(self.base, best_of(lambda: factorize(mz, TERMS, method="svd"), 3)[0])

    def run(self, name: str, fn):
        t0 = time.perf_counter()
        out = fn()
        self.times[name] = time.perf_counter() - t0
        print(f"  {name:<34} {self.times[name]:9.2f} s", flush=True)
        return out


def staged(folder: Path, R: int, products: Path, stages: Stages, summary: dict) -> None:
    """The stages of process_folder, called as it calls them (module notes)."""
    from acquisition.products import process, report
    from acquisition.reduction.reduce import load_samples
    from acquisition.run.journal import Journal
    from drivers.kinematics import directions
    from processing.representation import DOMAINS
    from processing.textures import write_textures

    settings = process.ProcessSettings(terms=TERMS, resolution=R, merl_shape=MERL_SHAPE)
    s = stages.run("load_samples", lambda: load_samples(folder, **process.run_time_calibrations(folder)))
    with Journal.open(folder, read_only=True) as j:
        meta = j.meta()
    cfg = tomllib.loads(meta["campaign_text"])
    zmax = float(cfg.get("grid", {}).get("max_zenith_deg", 90.0))
    ok = s.brdf.valid
    rec = stages.run("reconstruction (_scattered)", lambda: process._scattered(s, ok, zmax, cfg, meta))
    matrices = {}
    for name in process._parametrizations(settings):
        matrices[name] = stages.run(f"to_matrix {name}", lambda: rec.to_matrix(R, parametrization=name,
                                                                               max_zenith_deg=zmax))
    stages.baseline(matrices["standard"])
    products.mkdir(parents=True, exist_ok=True)
    for name, m in matrices.items():
        process.write_matrix(products / process.matrix_file(name), m)
    samples = (directions(s.phi_i[ok], s.theta_i[ok]), directions(s.phi_o[ok], s.theta_o[ok]), s.brdf.f_r[ok])
    choice = stages.run("choose_representation", lambda: process._factorize(matrices, settings, samples))
    stages.run("write_textures", lambda: write_textures(products / "textures.exr", choice.factorization,
                                                        max_zenith_deg=zmax,
                                                        parametrization=choice.chosen.parametrization))
    stages.run("MERL 90x90x180", lambda: process._write_merl(products / "brdf.binary", s, ok, MERL_SHAPE, zmax, folder,
                                                            rec))
    stages.run("fits", lambda: process._fits(s))
    stages.run("report (folder_report)", lambda: report.folder_report(folder, summary, products=products))
    print("  inside the report (timed apart):", flush=True)
    for name, m in matrices.items():
        for d in DOMAINS:
            stages.run(f"  method sweep {name} {d}", lambda: report.method_sweep(
                m.values, m.mask, empty=m.empty if m.empty.any() else None, log_domain=d == "log", group=name))
    stages.run("  homomorphic runs", lambda: report._homomorphic_runs(matrices["standard"]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=10_000, help="about this many samples (default %(default)d)")
    ap.add_argument("--resolution", type=int, default=32, help="the matrix grid R (default %(default)d)")
    ap.add_argument("-v", "--verbose", action="store_true", help="show the library's progress lines (log.info)")
    args = ap.parse_args()
    if args.verbose:
        logging.basicConfig(level=logging.INFO, format="    %(name)s: %(message)s")
    if os.environ.get("OPENBLAS_NUM_THREADS") != "1":
        print("note: OPENBLAS_NUM_THREADS is not 1; the target is stated for one BLAS thread", file=sys.stderr)
    from acquisition.products.process import ProcessSettings, process_folder

    folder = adaptive_folder(args.samples)
    work = Path(tempfile.mkdtemp(prefix="bench-process-"))
    try:
        print(f"process_folder of {folder.name} at R = {args.resolution}, J = {TERMS}, --merl "
              f"{','.join(map(str, MERL_SHAPE))}:", flush=True)
        stages = Stages()
        settings = ProcessSettings(terms=TERMS, resolution=args.resolution, merl_shape=MERL_SHAPE)
        summary = stages.run("process_folder (whole)",
                             lambda: process_folder(folder, settings, products=work / "whole"))
        print(f"  ({summary['samples']} samples; chosen {summary['factorization']['parametrization']}, "
              f"{summary['factorization']['domain']}, {summary['factorization']['method']})")
        # what a user runs: R and J chosen for the target (up to R = 64), MERL, the export, the previews
        auto = stages.run("process_folder (defaults)", lambda: process_folder(
            folder, ProcessSettings(merl_shape=MERL_SHAPE), products=work / "defaults"))
        t = auto["textures"]
        print(f"  (defaults: R = {t['resolution']}, J = {auto['factorization']['terms']}; "
              + "; ".join(f"{k} {v['held_out']:.2%} held out" for k, v in auto["products"].items()
                          if v.get("held_out") is not None) + ")")
        print("stage by stage:", flush=True)
        staged(folder, args.resolution, work / "staged", stages, summary)
        from acquisition.products.report import load_matrix

        m = load_matrix(work / "staged")
        stages.baseline(m)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    n, base = m.values.shape[0], stages.base
    print(f"\nbaseline: plain factorize of the standard {n}x{n} matrix (J = {TERMS}, svd; best of 3, twice): "
          f"{base:.3f} s")
    print(f"  {'stage':<34} {'seconds':>9} {'/ baseline':>11}")
    for name, t in stages.times.items():
        print(f"  {name:<34} {t:9.2f} {t / base:11.1f}")


if __name__ == "__main__":
    main()
