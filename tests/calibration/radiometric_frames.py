"""The radiometric calibration tests' frames: DNG files of the simulator's sensor model with a
known dark current, read noise and gain, and hot pixels where wanted; a simulated vignetted
camera looking at a uniform target (the flats)."""

import numpy as np

from calibration.radiometric import read_plane, stack_frames
from simulator.camera import SimulatedCamera
from simulator.clock import VirtualClock
from simulator.dng import write_dng
from simulator.render import Intrinsics, PointLight, Vignetting, look_at
from simulator.sensor import Sensor, digitize, noise_rng

H, W = 120, 160
#: The truth: 60 e-/s dark current, 3 e- read noise, 1.5 e-/DN (the simulator's defaults but for the dark current).
SENSOR = Sensor(dark_current_e_per_s=60.0, read_noise_e=3.0, e_per_dn=1.5)
DARK_EXPOSURES = (0.01, 0.5, 1.0, 2.0)


def write_frames(folder, sensor, mean_e_of_t, exposures, frames, tag, seed=1):
    """DNG files of the sensor model: mean electrons per pixel mean_e_of_t(t) (H, W)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for t in exposures:
        for k in range(frames):
            raw = digitize(mean_e_of_t(t), sensor, 1.0, noise_rng(seed, f"{tag} {t!r} {k}"))
            path = folder / f"{tag}_{t:.5f}_{k}.dng"
            write_dng(path, raw, cfa_pattern=sensor.cfa_pattern, black_level_dn=sensor.black_levels(),
                      white_level_dn=sensor.white_level_dn, exposure_s=float(t), iso=100)
            paths.append(path)
    return paths


def hot_map(n=20, seed=5):
    """n hot pixels with 100-3000 e-/s of extra dark current, at random places."""
    rng = np.random.default_rng(seed)
    extra = np.zeros((H, W))
    idx = rng.choice(H * W, n, replace=False)
    extra.flat[idx] = rng.uniform(100.0, 3000.0, n)
    return extra


def dark_files(folder, sensor=SENSOR, hot=None, frames=4):
    hot = np.zeros((H, W)) if hot is None else hot
    return write_frames(folder, sensor, lambda t: (sensor.dark_current_e_per_s + hot) * t, DARK_EXPOSURES, frames, "dark")


def load(paths):
    return stack_frames(read_plane(p) for p in paths)


INTR = Intrinsics.centred(W, H, 200.0)
VIGNETTING = Vignetting(cos4=True, poly=(-0.15,))  # 43 % darker in the corners


def uniform_target_camera(folder, irradiance_w_m2=12.0, vignetting=VIGNETTING, seed=3):
    """A simulated vignetted camera 0.3 m above a 20 m Lambertian sheet lit from 1 km: uniform radiance."""
    from processing.models import Lambert

    light = None if irradiance_w_m2 == 0 else PointLight.from_irradiance((0.0, 0.0, 1000.0), irradiance_w_m2)
    pose = look_at((0.0, 0.0, 0.3))
    return SimulatedCamera(Lambert(1.0), lambda: (pose, light), VirtualClock(), intrinsics=INTR, folder=folder,
                           vignetting=vignetting, sample_size_m=20.0, seed=seed)
