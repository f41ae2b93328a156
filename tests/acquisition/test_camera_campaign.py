"""A simulated camera campaign: an HDR bracket per configuration, raw files journalled."""

import tomllib

import pytest

from acquisition.campaign import parse_campaign
from acquisition.run.journal import Journal
from acquisition.run.staged import run_campaign
from drivers.rig import parse_rig

from .test_manual import SIM_RIG


def camera_rig_text() -> str:
    """The simulated rig with a small simulated camera for its detector."""
    return SIM_RIG.read_text().replace('[detector]\ndriver = "simulated"',
                                       '[detector]\ndriver = "simulated-camera"\nwidth = 64\nheight = 48')

CAMPAIGN = """
[campaign]
name = "camera"
[grid]
theta_i_deg = [30.0]
phi_i_deg = [0.0]
theta_o_deg = [20.0, 40.0]
phi_o_deg = [180.0]
[capture]
exposures_s = [0.002, 0.02]
[reference]
white_every_s = 1000
"""


def test_camera_campaign_writes_one_raw_per_exposure_and_they_decode(tmp_path):
    rawpy = pytest.importorskip("rawpy")
    rig = parse_rig(tomllib.loads(camera_rig_text()), "rig.toml")
    campaign = parse_campaign(tomllib.loads(CAMPAIGN), "c.toml", CAMPAIGN)
    result = run_campaign(campaign, rig, tmp_path / "f", simulate=True)
    assert result.samples_done == 2
    with Journal.open(tmp_path / "f") as j:
        rows = list(j.rows())
    samples = [r for r in rows if r.kind == "sample"]
    whites = [r for r in rows if r.kind == "white"]
    assert len(whites) == 2 and all(len(r.files) == 2 for r in rows)
    means = []
    for r in samples + whites:
        for name in r.files:
            path = tmp_path / "f" / name
            assert path.suffix == ".dng" and path.exists()
            with rawpy.imread(str(path)) as raw:
                means.append(float(raw.raw_image_visible.mean()) - raw.black_level_per_channel[0])
    # ten times the exposure, about ten times the signal (below saturation)
    assert means[1] > 5 * means[0]
    # the white reference (a Spectralon) is brighter than the grey sample here
    assert means[-1] > means[1]
    assert not list((tmp_path / "f" / "captures").glob(".*part"))  # no half-written file left


def _lambert_camera_run(tmp_path, campaign_text=CAMPAIGN):
    text = camera_rig_text()
    rig = parse_rig(tomllib.loads(text + '\n[sample]\nmodel = "Lambert"\nalbedo = 0.4\nseed = 3\n'), "rig.toml")
    campaign = parse_campaign(tomllib.loads(campaign_text), "c.toml", campaign_text)
    run_campaign(campaign, rig, tmp_path / "f", simulate=True)
    return tmp_path / "f"


def test_camera_captures_reduce_to_the_true_brdf(tmp_path):
    import numpy as np

    from acquisition.reduction.reduce import load_samples

    folder = _lambert_camera_run(tmp_path)
    s = load_samples(folder)
    assert np.all(s.brdf.valid)
    assert np.allclose(s.brdf.f_r, 0.4 / np.pi, rtol=0.02)


def test_a_corrupt_capture_is_reported_and_left_out(tmp_path, caplog):
    import numpy as np

    from acquisition.reduction.reduce import load_samples

    folder = _lambert_camera_run(tmp_path)
    with Journal.open(folder) as j:
        victim = next(j.rows("sample")).files[0]
    path = folder / victim
    path.write_bytes(path.read_bytes()[:300])  # cut into the image data
    s = load_samples(folder)
    assert np.isnan(s.brdf.f_r[0]) and not s.brdf.valid[0]
    assert np.isfinite(s.brdf.f_r[1])
    assert any(victim.split("/")[-1] in rec.getMessage() for rec in caplog.records)


def test_captures_on_a_local_dask_cluster(tmp_path):
    import numpy as np

    distributed = pytest.importorskip("dask.distributed")
    from acquisition.reduction.reduce import load_samples

    folder = _lambert_camera_run(tmp_path)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        s = load_samples(folder, scheduler=client)
    local = load_samples(folder)
    assert np.array_equal(s.brdf.f_r, local.brdf.f_r)


def test_every_pixel_is_a_sample_with_its_own_directions(tmp_path):
    import numpy as np

    from acquisition.reduction.reduce_pixels import load_pixel_samples
    from drivers.kinematics import directions
    from processing.models import CookTorrance

    text = camera_rig_text()
    sample = 'model = "CookTorrance"\nkd = 0.3\nks = 0.4\nroughness = 0.3\nior = 1.5\nseed = 5\n'
    rig = parse_rig(tomllib.loads(text + "\n[sample]\n" + sample), "rig.toml")
    campaign = parse_campaign(tomllib.loads(CAMPAIGN), "c.toml", CAMPAIGN)
    run_campaign(campaign, rig, tmp_path / "f", simulate=True)
    s = load_pixel_samples(tmp_path / "f", stride=2)
    assert len(s.f_r) == 2 * (32 // 2) * (24 // 2)  # two captures, every other super-pixel of 32x24
    # the pixels of one image see a spread of directions, not one
    assert np.ptp(s.theta_o) > 1.0 and np.ptp(s.phi_i) > 0.5
    truth = CookTorrance(0.3, 0.4, 0.3, 1.5).eval(directions(s.phi_i, s.theta_i), directions(s.phi_o, s.theta_o))
    ratio = s.f_r / truth
    assert np.median(np.abs(ratio - 1)) < 0.01 and np.all(np.abs(ratio - 1) < 0.1)


def test_gonio_process_on_a_camera_campaign_roi_and_pixels(tmp_path, capsys):
    from acquisition.cli import main

    grid = CAMPAIGN.replace("theta_i_deg = [30.0]\nphi_i_deg = [0.0]\ntheta_o_deg = [20.0, 40.0]\nphi_o_deg = [180.0]",
                            "resolution = 2\nmax_zenith_deg = 60.0\n[symmetry]\nisotropic = true\nreciprocal = true")
    folder = _lambert_camera_run(tmp_path, grid)
    assert main(["process", str(folder), "--terms", "1"]) == 0
    roi = capsys.readouterr().out
    assert main(["process", str(folder), "--terms", "1", "--pixels", "--stride", "2"]) == 0
    pixels = capsys.readouterr().out
    n_roi, n_pix = (int(text.split(" samples")[0]) for text in (roi, pixels))
    assert n_pix > 20 * n_roi  # one image, many samples
    assert (folder / "products" / "report.md").exists()


def test_a_resumed_camera_campaign_writes_the_same_images(tmp_path):
    import hashlib

    import numpy as np

    from acquisition.planner import make_plan
    from acquisition.run.bench import open_bench
    from acquisition.run.folder import open_folder
    from acquisition.run.runner import RunInterrupted, Runner

    text = camera_rig_text()
    rig = parse_rig(tomllib.loads(text), "rig.toml")
    c = CAMPAIGN.replace("white_every_s = 1000", "white_every_s = 1000\ndark_every = 1")
    campaign = parse_campaign(tomllib.loads(c), "c.toml", c)

    def images(folder):
        with Journal.open(folder) as j:
            return [hashlib.sha256(np.asarray(__import__("rawpy").imread(str(folder / f)).raw_image_visible).tobytes()).hexdigest()
                    for r in j.rows() for f in r.files]

    run_campaign(campaign, rig, tmp_path / "ref", simulate=True)
    plan = make_plan(campaign, rig)
    journal, plan = open_folder(tmp_path / "cut", campaign, rig, plan, simulate=True)
    import signal

    def stop_after_first(done, total, eta):
        if done == 1:
            signal.raise_signal(signal.SIGINT)

    with journal, open_bench(rig, simulate=True) as bench:
        with pytest.raises(RunInterrupted):
            Runner(plan, bench, journal, progress=stop_after_first).run()
    run_campaign(campaign, rig, tmp_path / "cut", simulate=True)
    assert images(tmp_path / "cut") == images(tmp_path / "ref")


# -- a sample that is not where the rig's geometry puts it: the pose calibration ---------------
TILT_DEG = 5.0


def _rotation_y(deg):
    import numpy as np

    a = np.radians(deg)
    return np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])


def _tilted_sample(monkeypatch, q):
    """The simulated bench renders the sample tilted by ``q`` (sample frame -> nominal frame):
    every capture's camera and light, nominal as the arms put them, move into the sample's frame."""
    import simulator.bench as bench
    from simulator.render import CameraPose, PointLight

    nominal = bench.simulated_camera

    def simulated_camera(world, rig, folder):
        camera = nominal(world, rig, folder)
        source = camera.pose_source

        def pose_source():
            pose, light = source()
            pose = CameraPose(pose.rotation @ q, q.T @ pose.position_m)
            return pose, None if light is None else PointLight(q.T @ light.position_m, light.intensity_w_sr)

        camera.pose_source = pose_source
        return camera

    monkeypatch.setattr(bench, "simulated_camera", simulated_camera)


def _true_pose(rig, q, width=64, height=48):
    """The pose calibration of the tilted sample, as ``gonio calibrate pose`` would find it with
    the camera on the normal (the detector arm at θo = 0, its azimuth at 0: the pose's default
    ``detector_deg``; on the normal the arm's azimuth sets the camera's roll)."""
    import numpy as np

    from calibration.board import BoardSpec
    from calibration.pose import SamplePose
    from drivers.kinematics import detector_camera

    r_n, c_n = detector_camera(0.0, 0.0, rig.geometry.detector_distance_m)
    return SamplePose(r_n @ q, q.T @ c_n, np.zeros(3), np.zeros(3), 0.1, 24, (width, height), None,
                      BoardSpec(7, 5, 0.03, 0.022))


GRID_CAMPAIGN = CAMPAIGN.replace("theta_i_deg = [30.0]\nphi_i_deg = [0.0]\ntheta_o_deg = [20.0, 40.0]\nphi_o_deg = [180.0]",
                                 "resolution = 2\nmax_zenith_deg = 60.0\n[symmetry]\nisotropic = true\nreciprocal = true")


def _tilted_run(tmp_path, monkeypatch, q, campaign_text=CAMPAIGN):
    text = camera_rig_text()
    sample = 'model = "CookTorrance"\nkd = 0.3\nks = 0.4\nroughness = 0.3\nior = 1.5\nseed = 5\n'
    rig = parse_rig(tomllib.loads(text + "\n[sample]\n" + sample), "rig.toml")
    campaign = parse_campaign(tomllib.loads(campaign_text), "c.toml", campaign_text)
    with monkeypatch.context() as m:
        _tilted_sample(m, q)
        run_campaign(campaign, rig, tmp_path / "f", simulate=True)
    return rig, tmp_path / "f"


def test_the_pose_calibration_gives_the_tilted_samples_own_directions(tmp_path, monkeypatch):
    import numpy as np

    from acquisition.reduction.reduce_pixels import load_pixel_samples
    from drivers.kinematics import directions
    from processing.models import CookTorrance

    q = _rotation_y(TILT_DEG)  # tilted in the plane of incidence (φi = 0, φo = 180)
    rig, folder = _tilted_run(tmp_path, monkeypatch, q)
    nominal = load_pixel_samples(folder, stride=2)
    posed = load_pixel_samples(folder, stride=2, pose=_true_pose(rig, q))
    assert len(posed.f_r) == len(nominal.f_r) > 0

    # the directions: the same camera ray, seen in the sample's frame, is ωo rotated by Qᵀ;
    # a rotation by δ about y turns a vector by δ sin(angle to y), so by at most δ and by
    # nearly δ for rays near the plane of incidence
    wo_n, wo_p = directions(nominal.phi_o, nominal.theta_o), directions(posed.phi_o, posed.theta_o)
    turned = np.degrees(np.arccos(np.clip(np.sum(wo_n * wo_p, axis=-1), -1, 1)))
    sin_to_y = np.hypot(wo_n[:, 0], wo_n[:, 2])
    np.testing.assert_allclose(turned, TILT_DEG * sin_to_y, atol=1e-6)
    assert np.allclose((wo_n @ q)[:, 2], wo_p[:, 2], atol=1e-9)  # ωo_sample = Qᵀ ωo_nominal

    # the BRDF against the truth at the directions each reduction reports
    model = CookTorrance(0.3, 0.4, 0.3, 1.5)

    def error(s):
        truth = model.eval(directions(s.phi_i, s.theta_i), directions(s.phi_o, s.theta_o))
        return np.abs(s.f_r / truth - 1)

    # how much the truth itself changes between the nominal and the true directions: the
    # error a reduction that ignores the tilt must show (the measured f_r is the true one)
    changes = np.abs(model.eval(directions(nominal.phi_i, nominal.theta_i), wo_n)
                     / model.eval(directions(posed.phi_i, posed.theta_i), wo_p) - 1)
    e_nominal, e_posed, change = np.median(error(nominal)), np.median(error(posed)), np.median(changes)
    assert e_nominal > 0.5 * change
    # with the pose: as close as an untilted sample (the per-pixel test's 1 %), an improvement
    # of at least half of what the directions alone account for (the irradiance cos θi(p)/d²
    # of the tilted plane adds to the nominal reduction's error)
    assert e_posed < 0.01
    assert e_nominal - e_posed > 0.5 * change


def test_gonio_process_applies_the_calibrations_in_force_at_run_time(tmp_path, monkeypatch, capsys):
    import shutil

    from acquisition.cli import main
    from calibration.pose import save_pose

    monkeypatch.chdir(tmp_path)  # no calibrations/ in the working directory but the test's
    q = _rotation_y(TILT_DEG)
    text = camera_rig_text()
    rig_text = text + '\n[sample]\nmodel = "CookTorrance"\nkd = 0.3\nks = 0.4\nroughness = 0.3\nior = 1.5\nseed = 5\n'
    (tmp_path / "rig.toml").write_text(rig_text)
    (tmp_path / "c.toml").write_text(GRID_CAMPAIGN)
    rig = parse_rig(tomllib.loads(rig_text), "rig.toml")
    pose = save_pose(_true_pose(rig, q), tmp_path / "lab" / "pose.toml")
    folder = tmp_path / "runs" / "f"
    with monkeypatch.context() as m:
        _tilted_sample(m, q)
        assert main(["run", "c.toml", "--rig", "rig.toml", "--out", str(folder), "--simulate",
                     "--calibration", str(pose.path)]) == 0
    kept = folder / "calibrations" / f"{pose.id}.toml"
    assert kept.read_text() == pose.path.read_text()  # the folder holds what was in force
    shutil.move(pose.path, tmp_path / "elsewhere.toml")  # the original may go anywhere later
    base = ["process", str(folder), "--pixels", "--stride", "2", "--terms", "1"]

    def fits(*extra):
        assert main(base + list(extra)) == 0, capsys.readouterr().err
        capsys.readouterr()
        return (folder / "products" / "fits.json").read_text()

    by_default = fits()
    assert fits("--pose", str(tmp_path / "elsewhere.toml")) == by_default
    assert fits("--no-run-calibrations") != by_default  # the nominal pose: other directions, other fits

    kept.unlink()
    assert main(base) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert pose.id in err and str(folder / "calibrations") in err and "--pose" in err
    assert fits("--pose", str(tmp_path / "elsewhere.toml")) == by_default  # the flag overrides


def test_products_are_reused_by_the_calibrations_contents_not_their_paths(tmp_path, monkeypatch):
    import json
    import shutil

    import numpy as np

    from acquisition.products.process import ProcessSettings, process_folder
    from calibration.pose import save_pose

    q = _rotation_y(TILT_DEG)
    rig, folder = _tilted_run(tmp_path, monkeypatch, q, GRID_CAMPAIGN)
    a = save_pose(_true_pose(rig, q), tmp_path / "a.toml").path
    settings = dict(pixels=True, stride=2, terms=1)

    def process(pose_path):
        process_folder(folder, ProcessSettings(**settings, pose_file=str(pose_path)))
        manifest = json.loads((folder / "products" / "manifest.json").read_text())
        return manifest["key"], (folder / "products" / "matrix.npz").stat().st_mtime_ns, manifest["summary"]["fits"]

    key, stamp, fit = process(a)
    b = tmp_path / "elsewhere" / "b.toml"
    b.parent.mkdir()
    shutil.copyfile(a, b)
    assert process(b)[:2] == (key, stamp)  # same contents at another path: reused
    save_pose(_true_pose(rig, np.eye(3)), b)  # other contents at the same path: recomputed
    key2, _, fit2 = process(b)
    assert key2 != key and fit2 != fit
    assert process(a)[0] == key  # and back
