"""Simulated camera frames per second, against the bare model on as many direction pairs.

    .venv/bin/python benchmarks/bench_camera_render.py [--width 1024] [--height 768] [--repeats 5]

For each model, in the same run and interleaved: the bare ``model.eval`` on W·H random
direction pairs (the baseline), :func:`simulator.render.render_sample` (geometry + model),
render + sensor (mosaic, Poisson and read noise, digitization to a raw frame), and a whole
``SimulatedCamera.capture`` in "frame16" mode (adds OpenCV demosaicing) with the pose
moving between frames so that nothing is cached. The sample fills about half the frame, so
the model is evaluated on about half the pixels: ratios below 2 mean the camera costs less
than one model evaluation per pixel would. Each figure is the best of K repeats; machines
here are shared and noisy, the ratios are the result.
"""

from __future__ import annotations

import argparse

import numpy as np
from timing import best_of

from processing.models import CookTorrance, Lambert, ModifiedPhong
from simulator.camera import Sensor, SimulatedCamera, digitize, electron_rate, noise_rng
from simulator.clock import VirtualClock
from simulator.render import Intrinsics, PointLight, look_at, render_sample

MODELS = {
    "Lambert": Lambert(0.5),
    "ModifiedPhong RGB": ModifiedPhong([0.1, 0.2, 0.3], [0.5, 0.4, 0.3], 50.0),
    "CookTorrance RGB": CookTorrance([0.1, 0.2, 0.3], 0.5, 0.2, 1.5),
}


def hemisphere(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def best(fn, repeats):
    return best_of(fn, repeats)[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--height", type=int, default=768)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    k = Intrinsics.centred(args.width, args.height, 1.2 * args.width)
    n = args.width * args.height
    rng = np.random.default_rng(0)
    wi, wo = hemisphere(rng, n), hemisphere(rng, n)
    light = PointLight([0.1, 0.05, 0.4], 2.0)
    # sample side chosen so that it covers about half the image at 0.3 m
    size_m = 0.3 * np.sqrt(0.5 * n) / k.fx
    sensor = Sensor()
    print(f"{args.width}x{args.height} px ({n:,} pixels), best of {args.repeats}")
    print(f"{'model':<20}{'model.eval/s':>14}{'render fps':>12}{'+sensor fps':>13}{'capture fps':>13}"
          f"{'render/model':>14}{'+sensor/model':>15}{'capture/model':>15}")
    for name, model in MODELS.items():
        step = iter(range(10**9))

        def source():
            i = next(step)  # a new pose every frame: no render cache hits
            return look_at([0.02 * np.cos(i), -0.1 + 0.001 * i, 0.28]), light

        cam = SimulatedCamera(model, source, VirtualClock(), intrinsics=k, output="frame16",
                              sample_size_m=size_m, sensor=sensor)
        pose = look_at([0.02, -0.1, 0.28])

        def raw_frame():
            res = render_sample(model, k, pose, light, size_m)
            digitize(electron_rate(res.radiance_w_m2_sr, sensor) * 0.01, sensor, 1.0, noise_rng(0, "bench"))

        t_model = best(lambda: model.eval(wi, wo), args.repeats)
        t_render = best(lambda: render_sample(model, k, pose, light, size_m), args.repeats)
        t_raw = best(raw_frame, args.repeats)
        t_cap = best(lambda: cam.capture(0.01, 10.0), args.repeats)
        print(f"{name:<20}{n / t_model:>14,.0f}{1 / t_render:>12.2f}{1 / t_raw:>13.2f}{1 / t_cap:>13.2f}"
              f"{t_render / t_model:>14.2f}{t_raw / t_model:>15.2f}{t_cap / t_model:>15.2f}")
    print("(sample covers "
          f"{render_sample(Lambert(0.5), k, look_at([0.02, -0.1, 0.28]), light, size_m).mask.mean():.0%} "
          "of the frame)")


if __name__ == "__main__":
    main()
