"""SimulatedCamera as a Camera role device: outputs, limits, clock, seeding, extremes."""

import numpy as np
import pytest
from scipy.ndimage import binary_dilation, binary_erosion

from drivers.errors import DeviceError, DeviceTimeoutError, LimitError
from drivers.roles import Camera, Frame, RawCapture
from processing.models import CookTorrance, Lambert
from simulator.camera import SimulatedCamera
from simulator.clock import VirtualClock
from simulator.render import Intrinsics, PointLight, look_at
from simulator.sensor import DEFAULT_SENSITIVITY, Sensor

K = Intrinsics(300.0, 300.0, 80.0, 60.0, 160, 120)
LIGHT = np.array([0.1, 0.05, 0.3])


class Scene:
    """A pose source the test can move."""

    def __init__(self, camera=(0.05, -0.1, 0.25), light=LIGHT):
        self.camera, self.light = np.asarray(camera, float), light

    def __call__(self):
        return look_at(self.camera), self.light


def make(output="frame16", model=None, scene=None, tmp_path=None, **kw):
    kw.setdefault("intrinsics", K)
    kw.setdefault("light_intensity_w_sr", 2.0)
    return SimulatedCamera(model or Lambert(0.37), scene or Scene(), VirtualClock(), output=output,
                           folder=tmp_path, **kw)


def test_satisfies_the_camera_role_and_is_a_context_manager(tmp_path):
    with make("dng", tmp_path=tmp_path) as cam:
        assert isinstance(cam, Camera)
        cap = cam.capture(0.01, timeout_s=1.0)
    assert isinstance(cap, RawCapture) and cap.path.exists() and cap.path.suffix == ".dng"
    with pytest.raises(DeviceError, match="camera sim: is closed"):
        cam.capture(0.01, timeout_s=1.0)


def test_set_exposure_limits_name_camera_value_and_range():
    cam = make(exposure_limits_s=(1e-4, 2.0), gain_limits=(1.0, 8.0), name="left")
    assert cam.set_exposure(0.5, 2.0, timeout_s=1.0) == (0.5, 2.0)
    with pytest.raises(LimitError, match=r"camera left: exposure 5 s is outside the limits \[0.0001, 2\] s"):
        cam.set_exposure(5.0, 1.0, timeout_s=1.0)
    with pytest.raises(LimitError, match=r"camera left: gain 9 is outside the limits \[1, 8\]"):
        cam.set_exposure(0.1, 9.0, timeout_s=1.0)
    with pytest.raises(LimitError, match="exposure nan"):
        cam.set_exposure(float("nan"), 1.0, timeout_s=1.0)
    with pytest.raises(LimitError, match="exposure"):
        cam.capture(3.0, timeout_s=100.0)


def test_capture_advances_the_virtual_clock_by_exposure_and_readout():
    cam = make(readout_s=0.04)
    t0 = cam.clock.now()
    frame = cam.capture(0.01, timeout_s=1.0, frames=3)
    assert cam.clock.now() - t0 == pytest.approx(3 * (0.01 + 0.04))
    assert frame.time_s == pytest.approx(cam.clock.now())
    assert frame.meta["time_start_s"] == pytest.approx(t0)


def test_capture_longer_than_the_timeout_times_out_after_the_timeout():
    cam = make(readout_s=0.05)
    with pytest.raises(DeviceTimeoutError, match="camera sim: .*more than the timeout 0.2 s"):
        cam.capture(0.1, timeout_s=0.2, frames=2)
    assert cam.clock.now() == pytest.approx(0.2)


def test_dng_output_takes_one_frame_only(tmp_path):
    with pytest.raises(ValueError, match="frames must be 1"):
        make("dng", tmp_path=tmp_path).capture(0.01, 1.0, frames=2)


def test_constructor_refuses_impossible_combinations(tmp_path):
    with pytest.raises(ValueError, match="needs a folder"):
        make("dng")
    with pytest.raises(ValueError, match="mono"):
        make("dng", tmp_path=tmp_path, sensor=Sensor(cfa_pattern=None))
    with pytest.raises(ValueError, match="output"):
        make("jpeg")


def test_lambert_centre_pixel_recovers_rho_over_pi_e_within_noise():
    # Grey model on an RGGB sensor; the centre pixel (row 60, col 80) is an R site and sees
    # the sample centre. Sixteen frames are averaged.
    sensor = Sensor(black_level_dn=512, e_per_dn=1.5, read_noise_e=3.0)
    cam = make("frame16", sensor=sensor)
    e = 2.0 * LIGHT[2] / np.linalg.norm(LIGHT) ** 3
    radiance = 0.37 / np.pi * e
    exposure_s = 0.02
    frame = cam.capture(exposure_s, 5.0, frames=16)
    # frame16 is black-subtracted and scaled so that the white level is 1
    electrons = DEFAULT_SENSITIVITY * radiance * exposure_s
    expect = electrons / 1.5 / (sensor.white_level_dn - 512)
    measured = frame.data[60, 80, 2]  # BGR: red is channel 2
    sigma = np.sqrt(electrons + 9.0) / 1.5 / (sensor.white_level_dn - 512) / 4  # 16 frames
    assert abs(measured - expect) < 4 * sigma + 1 / 65535
    assert electrons > 1000  # the test exposes well above the noise floor


def test_same_seed_gives_the_same_images_in_any_order():
    poses = [(0.05, -0.1, 0.25), (-0.08, 0.02, 0.3)]

    def run(order):
        scene = Scene()
        cam = make("frame16", model=CookTorrance([0.2, 0.3, 0.4], 0.5, 0.2, 1.5), scene=scene, seed=11)
        out = {}
        for i in order:
            scene.camera = np.asarray(poses[i])
            out[i] = cam.capture(0.02, 1.0).data
        return out

    a, b = run([0, 1]), run([1, 0])
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_repeats_and_other_seeds_give_fresh_noise():
    cam = make("frame16", seed=3)
    first, second = cam.capture(0.02, 1.0), cam.capture(0.02, 1.0)
    assert first.meta["noise_key"] == second.meta["noise_key"]
    assert (first.meta["repeat"], second.meta["repeat"]) == (0, 1)
    m = cam.last_render.mask
    assert np.mean(first.data[m] != second.data[m]) > 0.5
    other = make("frame16", seed=4).capture(0.02, 1.0)
    assert np.mean(first.data[m] != other.data[m]) > 0.5
    # and the scene itself is identical: the means agree within noise
    assert np.mean(first.data[m]) == pytest.approx(np.mean(other.data[m]), rel=0.02)


def test_averaging_frames_reduces_the_noise_by_sqrt_n():
    cam = make("frame16", model=Lambert(0.9))
    assert cam.last_render is None  # nothing rendered yet
    one = cam.capture(0.005, 1.0).data[..., 1]
    mask = cam.last_render.mask
    many = cam.capture(0.005, 5.0, frames=16).data[..., 1]
    ref = make("frame16", model=Lambert(0.9), seed=99).capture(0.005, 5.0, frames=16).data[..., 1]
    # differences of two independent images cancel the (smoothly varying) signal
    ratio = np.std((many - ref)[mask]) / np.std((one - ref)[mask])
    assert ratio == pytest.approx(np.sqrt(2 / 17), rel=0.15)


def test_frame16_is_linear_in_exposure():
    cam = make("frame16", sensor=Sensor(read_noise_e=0.0))
    a = cam.capture(0.01, 1.0, frames=8).data
    b = cam.capture(0.02, 1.0, frames=8).data
    m = cam.last_render.mask & (b[..., 1] < 0.9)
    assert np.median(b[..., 1][m] / a[..., 1][m]) == pytest.approx(2.0, rel=0.01)


def test_frame8_uses_the_documented_gamma():
    cam8 = make("frame8", sensor=Sensor(read_noise_e=0.0), seed=5)
    cam16 = make("frame16", sensor=Sensor(read_noise_e=0.0), seed=5)
    f8, f16 = cam8.capture(0.02, 1.0), cam16.capture(0.02, 1.0)
    assert f8.meta["linear"] is False and "1/2.2" in f8.meta["response"]
    assert f16.meta["linear"] is True and f16.meta["channel_order"] == "BGR"
    # same seed and configuration, so the same raw frame: the 8-bit one is the 16-bit one
    # through the curve
    assert f16.meta["noise_key"] == f8.meta["noise_key"]
    np.testing.assert_array_equal(f8.data, np.rint(255 * f16.data ** (1 / 2.2)) / 255)
    assert f8.data.shape == f16.data.shape == (K.height, K.width, 3)


def test_mono_sensor_gives_grey_frames():
    frame = make("frame16", sensor=Sensor(cfa_pattern=None)).capture(0.02, 1.0)
    assert frame.data.shape == (K.height, K.width) and frame.meta["channel_order"] == "gray"


def test_exposure_so_long_everything_on_the_sample_saturates():
    cam = make("frame16")
    frame = cam.capture(30.0, timeout_s=60.0)
    mask = cam.last_render.mask
    np.testing.assert_array_equal(frame.meta["saturated_mask"], mask)  # raw pixels at the white level
    assert frame.meta["saturated_pixels"] == mask.sum()
    # demosaicing mixes the sample's edge with the background: look 2 px inside and outside
    assert np.all(frame.data[binary_erosion(mask, iterations=2)] == 1.0)
    assert np.all(frame.data[~binary_dilation(mask, iterations=2)] < 0.01)


def test_light_off_gives_black_level_and_read_noise_only(tmp_path):
    import rawpy

    cam = make("dng", scene=Scene(light=None), tmp_path=tmp_path, sensor=Sensor(black_level_dn=64, read_noise_e=6.0, e_per_dn=1.5))
    cap = cam.capture(1.0, 5.0)
    with rawpy.imread(str(cap.path)) as raw:
        data = raw.raw_image.astype(float)
    assert cap.meta["light_position_m"] is None
    assert data.min() >= 0 and data.max() < 64 + 10 * 4
    assert data.mean() == pytest.approx(64, abs=0.1)
    assert data.std() == pytest.approx(4.0, rel=0.05)  # 6 e⁻ / 1.5 e⁻/DN


def test_grazing_view_is_finite():
    g = np.radians(0.5)
    cam = make("frame16", model=CookTorrance(0.2, 0.8, 0.1, 1.5), scene=Scene(camera=0.4 * np.array([np.cos(g), 0, np.sin(g)])),
               intrinsics=Intrinsics.centred(160, 120, 2000.0))
    frame = cam.capture(0.05, 1.0)
    assert np.all(np.isfinite(frame.data)) and cam.last_render.mask.any()


def test_camera_looking_away_sees_black():
    cam = SimulatedCamera(Lambert(0.5), lambda: (look_at([0, 0, 0.3], target=[0, 0, 1]), LIGHT), VirtualClock(),
                          output="frame16", intrinsics=K)
    frame = cam.capture(1.0, 5.0)
    assert not cam.last_render.mask.any() and frame.data.max() < 0.01


def test_pose_source_may_give_a_point_light_with_its_own_intensity():
    cam = SimulatedCamera(Lambert(0.5), lambda: (look_at([0, 0, 0.3]), PointLight(LIGHT, 4.0)), VirtualClock(),
                          output="frame16", intrinsics=K, light_intensity_w_sr=1.0)
    frame = cam.capture(0.01, 1.0)
    assert frame.meta["light_intensity_w_sr"] == 4.0
    with pytest.raises(TypeError, match="CameraPose"):
        SimulatedCamera(Lambert(0.5), lambda: ("pose", None), VirtualClock(), output="frame16").capture(0.01, 1.0)


def test_meta_records_the_sensor_configuration(tmp_path):
    cam = make("dng", tmp_path=tmp_path, seed=9, sensor=Sensor(cfa_pattern="GBRG", black_level_dn=(10, 11, 12, 13)))
    cam.set_exposure(0.01, 2.0, 1.0)
    meta = cam.capture(0.01, 1.0).meta
    assert meta["gain"] == 2.0 and meta["e_per_dn"] == 0.75 and meta["iso"] == 200.0
    assert meta["black_level_dn"] == [10, 11, 12, 13] and meta["white_level_dn"] == 16383
    assert meta["cfa_pattern"] == "GBRG" and meta["seed"] == 9 and len(meta["noise_key"]) == 64
    second = cam.capture(0.01, 1.0)
    assert second.path != cam.folder / "sim_000000.dng" and second.path.name == "sim_000001.dng"
    assert isinstance(make().capture(0.01, 1.0), Frame)
