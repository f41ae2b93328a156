"""Factorization of an N = 4096 (R = 64) Cook–Torrance BRDF matrix: speed, optimality, memory.

    .venv/bin/python benchmarks/bench_factorize.py [--resolution 64] [--terms 8] [--no-memory] [--raw-only]

Reports, all measured in the same run:

- raw captures reduced per second (``capture_rate`` of one file: decode, super-pixels, ROI
  rate) against the bare rawpy decode of the same DNG files (``rawpy.imread`` + LibRaw's
  unpack, which the first ``raw_image_visible`` access triggers; no copy, no arithmetic:
  the floor any reader pays), as the rate ratio ROI / bare (higher is better, 1 = the
  reduction costs nothing beyond the decode; target >= 0.7);
- seconds of numpy's full SVD (the baseline) and of every ``factorize`` method, their ratio
  to the baseline, and each method's relative error over the optimal (Eckart–Young) error
  √(Σ_{i>J} σ_i²)/‖M‖ from the baseline's singular values;
- a sweep of the randomized method's power iterations q and oversampling p, and whether
  the defaults meet the target: >= 30× faster than the full SVD at <= 1 % above optimal;
- peak memory (RSS high-water mark, /proc/self/status VmHWM reset via clear_refs) of
  building the matrix and of each factorization at a few R, each in a fresh process, fitted
  to peak = a + c·8N² bytes, and the largest R that fits a 24 GB machine under that model
  (the full SVD's time grows as N³ on top: R = 138 would take ~(138/64)⁶ ≈ 100× the R = 64
  time).

Machines here are shared and noisy: absolute seconds move from run to run; the ratios are
the result. The matrix: CookTorrance(kd=0.2, ks=0.5, m=0.3, n=1.5) up to θ = 80° (a gonio's
usual reach; at 90° the 1/(cos θi cos θo) of the grazing cells flattens the spectrum until
every rank-8 approximation is equally bad, which would make "within 1 % of optimal" empty).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np
from timing import best_of

from processing.factorize import factorize
from processing.matrix import brdf_matrix
from processing.models import CookTorrance

MODEL_ARGS = (0.2, 0.5, 0.3, 1.5)
MAX_ZENITH_DEG = 80.0
SPEEDUP_TARGET = 30.0
ERROR_TARGET = 0.01
BUDGET_BYTES = 24e9  # "a 24 GB machine", all of it for this process (no swap, nothing else running)

# Run in a fresh interpreter per R: peak RSS of each step above the RSS just before it.
_MEMORY_PROBE = r"""
import json, sys, time
import numpy as np
from processing.factorize import factorize
from processing.matrix import brdf_matrix
from processing.models import CookTorrance

def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) * 1024
def reset():
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")

R, J, args, zmax, steps = (int(sys.argv[1]), int(sys.argv[2]), json.loads(sys.argv[3]), float(sys.argv[4]),
                           sys.argv[5].split(","))
runs = {"randomized": lambda m: factorize(m, J, method="randomized"),
        "lanczos": lambda m: factorize(m, J, method="lanczos"),
        "numpy full SVD": lambda m: np.linalg.svd(m, full_matrices=False)}
out = {"R": R, "N": R * R}
reset(); base = status("VmRSS")
m = brdf_matrix(CookTorrance(*args), R, max_zenith_deg=zmax)
out["matrix"] = status("VmHWM") - base
for name in steps:
    reset(); before = status("VmRSS")
    result = runs[name](m)
    out[name] = status("VmHWM") - before
    del result
print(json.dumps(out))
"""


def speed(R: int, J: int) -> None:
    t = time.perf_counter()
    m = brdf_matrix(CookTorrance(*MODEL_ARGS), R, max_zenith_deg=MAX_ZENITH_DEG)
    n = R * R
    print(f"matrix: CookTorrance{MODEL_ARGS} at R = {R} (N = {n}), max zenith {MAX_ZENITH_DEG:g} deg, "
          f"built in {time.perf_counter() - t:.1f} s; J = {J}")
    t_np, (u, s, vt) = best_of(lambda: np.linalg.svd(m, full_matrices=False), 1)
    del u, vt
    optimal = np.sqrt(np.sum(s[J:] ** 2)) / np.linalg.norm(m)
    print(f"numpy full SVD (baseline): {t_np:8.3f} s   optimal rank-{J} error (Eckart–Young) {optimal:.6f}")
    print(f"{'method':34s} {'seconds':>9s} {'speed-up':>9s} {'error/optimal - 1':>18s}")
    rows = [("svd", {}), ("randomized", {}), ("lanczos", {}), ("lanczos", dict(lanczos_solver="propack"))]
    for method, kw in rows:
        repeats = 1 if method == "svd" else 3
        sec, f = best_of(lambda: factorize(m, J, method=method, **kw), repeats)
        label = method + (" (propack)" if kw else " (arpack)" if method == "lanczos" else "")
        print(f"{label:34s} {sec:9.3f} {t_np / sec:8.1f}x {f.relative_error / optimal - 1:18.2e}")
    print("randomized sweep (p = oversampling, q = power iterations):")
    verdict = None
    for p in (5, 10):
        for q in (0, 1, 2, 3, 4):
            sec, f = best_of(lambda: factorize(m, J, method="randomized", oversampling=p, power_iterations=q), 2)
            gap = f.relative_error / optimal - 1
            default = (p, q) == (10, 3)
            ok = t_np / sec >= SPEEDUP_TARGET and gap <= ERROR_TARGET
            if default:
                verdict = (ok, t_np / sec, gap)
            print(f"  p={p:2d} q={q}: {sec:7.3f} s {t_np / sec:8.1f}x  error/optimal - 1 = {gap:9.2e}"
                  f"{'  <- default' if default else ''}{'' if ok else '  (misses target)'}")
    ok, ratio, gap = verdict
    print(f"default randomized (p=10, q=3): {ratio:.0f}x faster than the full SVD at {gap:.1e} above optimal -> "
          f"{'MEETS' if ok else 'DOES NOT MEET'} the target (>= {SPEEDUP_TARGET:g}x, <= {ERROR_TARGET:.0%})")


#: (R, steps) of the memory probes. Each method is fitted where its working set has reached
#: its asymptotic form: the full SVD's is all N² (any R), the iterative methods' only above
#: R ≈ 54, where the error's row blocks (2**23 cells) stop growing with N².
PROBES = ((32, ("numpy full SVD",)), (40, ("numpy full SVD",)), (48, ("numpy full SVD",)),
          (64, ("randomized", "lanczos")), (72, ("randomized", "lanczos")))


def memory(J: int) -> None:
    print("\npeak memory above the RSS before each step (fresh process per R; M = bytes of the matrix):")
    # A fixed mmap threshold: glibc's sliding one would keep freed arrays resident and let the
    # next step reuse them unseen by the high-water mark.
    env = dict(__import__("os").environ, MALLOC_MMAP_THRESHOLD_="65536")
    results = []
    for R, steps in PROBES:
        cmd = [sys.executable, "-c", _MEMORY_PROBE, str(R), str(J), json.dumps(MODEL_ARGS), str(MAX_ZENITH_DEG),
               ",".join(steps)]
        out = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True, env=env).stdout)
        results.append(out)
        mbytes = 8 * out["N"] ** 2
        cells = "  ".join(f"{k} {v / 1e6:7.1f} MB ({v / mbytes:4.2f} M)" for k, v in out.items() if k not in ("R", "N"))
        print(f"  R = {R:3d} (M = {mbytes / 1e6:6.1f} MB): {cells}")
    print(f"model: peak(R) = a + c·8N² bytes (N = R²), least squares over the probes; a factorization also needs M "
          f"resident (+1 in c). Budget {BUDGET_BYTES / 1e9:g} GB, all of it for the process.")
    for name in ("matrix", "randomized", "lanczos", "numpy full SVD"):
        x, y = np.array([(8.0 * r["N"] ** 2, r[name]) for r in results if name in r]).T
        c, a = np.polyfit(x, y, 1)
        total = c + (0.0 if name == "matrix" else 1.0)
        r_max = int(((BUDGET_BYTES - max(a, 0.0)) / (8.0 * total)) ** 0.25)
        print(f"  {name:16s} c = {c:5.2f}{'' if name == 'matrix' else ' + 1'}  a = {a / 1e6:7.1f} MB  ->  "
              f"largest R ≈ {r_max} (N = {r_max ** 2}, M = {8 * r_max ** 4 / 1e9:.1f} GB)")


#: ROI reduction rate / bare decode rate the camera pipeline must reach: it keeps up with the
#: camera when the ROI costs little beyond the decode.
RAW_RATE_TARGET = 0.7


def raw_throughput(n_files: int = 24, repeats: int = 7) -> None:
    """Raw captures reduced per second (decode + super-pixels + ROI rate, the first stage of
    ``gonio process`` for cameras) against the bare rawpy decode of the same DNG files.

    Every file is timed on its own, the variants one after the other in an order rotated
    from repeat to repeat, and each file counts with its best of ``repeats``: a burst of load
    on a shared machine would have to hit every repeat of a file to show. The files are in
    the page cache for all variants (written just before, read by every one). Rates are
    given in wall-clock and in process CPU time, which other processes disturb less (LibRaw
    unpacks an uncompressed DNG on one thread, so the two agree on an idle machine); the
    target must hold in both."""
    import tempfile

    import rawpy

    from processing.captures import capture_rate
    from processing.models import Lambert
    from processing.raw import read_raw
    from simulator.camera import SimulatedCamera
    from simulator.clock import VirtualClock
    from simulator.render import Intrinsics, PointLight, look_at

    with tempfile.TemporaryDirectory() as d:
        pose = look_at([0.1, 0.0, 0.3])
        cam = SimulatedCamera(Lambert(0.5), lambda: (pose, PointLight([0.0, 0.1, 0.4], 2.0)), VirtualClock(),
                              intrinsics=Intrinsics.centred(1024, 768, 2400.0), folder=d)
        files = [str(cam.capture(0.01, 10.0).path) for _ in range(n_files)]

        def bare(f):  # open + unpack: the first raw_image_visible access unpacks; a view, not copied
            with rawpy.imread(f) as raw:
                raw.raw_image_visible  # noqa: B018 (the access is the work timed)

        def bare_copy(f):  # what this benchmark called "bare decode" before: + a full-frame uint16 copy
            with rawpy.imread(f) as raw:
                raw.raw_image_visible.copy()

        def roi(f):
            capture_rate([f], [0.01], 1)

        def whole(f):
            read_raw(f)

        runs = {"bare": bare, "bare_copy": bare_copy, "roi": roi, "whole": whole}
        names = list(runs)
        wall = {name: np.full((repeats, n_files), np.inf) for name in names}
        cpu = {name: np.full((repeats, n_files), np.inf) for name in names}
        for k in range(repeats):
            for i, f in enumerate(files):
                for name in names[k % len(names):] + names[:k % len(names)]:  # rotated: no variant always first
                    t, c = time.perf_counter(), time.process_time()
                    runs[name](f)
                    cpu[name][k, i], wall[name][k, i] = time.process_time() - c, time.perf_counter() - t
        # each file's best over the repeats, summed: a burst of load has to hit every repeat of
        # a file to count
        rate = {name: n_files / wall[name].min(axis=0).sum() for name in names}
        rate_cpu = {name: n_files / cpu[name].min(axis=0).sum() for name in names}
        ratio, ratio_cpu = rate["roi"] / rate["bare"], rate_cpu["roi"] / rate_cpu["bare"]
        print(f"\nraw captures (1024x768 DNG, {n_files} files, each the best of {repeats}; wall-clock, CPU time):")
        for name, label in (("bare", "bare decode: rawpy.imread + unpack (no copy)"),
                            ("bare_copy", "bare decode + full-frame uint16 copy (former bare)"),
                            ("roi", "ROI reduction: capture_rate, 1 exposure"),
                            ("whole", "whole-frame read_raw (normalized mosaic, for scale)")):
            print(f"  {label:52s} {rate[name]:8.1f} files/s  {rate_cpu[name]:8.1f} files/s CPU")
        ok = min(ratio, ratio_cpu) >= RAW_RATE_TARGET
        print(f"  ROI reduction rate / bare decode rate = {ratio:.3f} (CPU time {ratio_cpu:.3f}; higher is better, "
              f"1 = no cost beyond the decode) -> {'MEETS' if ok else 'DOES NOT MEET'} "
              f"the target >= {RAW_RATE_TARGET:g}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--terms", type=int, default=8)
    ap.add_argument("--no-memory", action="store_true", help="skip the memory measurements")
    ap.add_argument("--raw-only", action="store_true", help="only the raw-capture throughput")
    a = ap.parse_args()
    t = time.perf_counter()
    raw_throughput()
    if a.raw_only:
        return
    speed(a.resolution, a.terms)
    if not a.no_memory:
        memory(a.terms)
    print(f"\ntotal {time.perf_counter() - t:.0f} s")


if __name__ == "__main__":
    main()
