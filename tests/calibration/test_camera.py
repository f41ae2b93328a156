"""Camera calibration against the simulator's ground truth, and every way it must refuse."""

import numpy as np
import pytest

from calibration.board import BoardSpec, detect, exposure_problem, load_image
from calibration.camera import CameraCalibration, calibrate, calibrate_images, load_camera, save_camera
from calibration.files import CalibrationError
from simulator.charuco import render_charuco
from simulator.render import look_at

from .scenes import BOARD, SPEC, TRUE_K

cv2 = pytest.importorskip("cv2")


@pytest.fixture(scope="module")
def detections(views):
    return [detect(v.image, BOARD, f"view {i}") for i, v in enumerate(views)]


@pytest.fixture(scope="module")
def calibration(detections):
    return calibrate(detections, board=BOARD)


def test_twelve_views_recover_the_intrinsics(calibration):
    cal = calibration
    # the simulator's lens is k1, k2 only: the default model frees exactly those
    assert cal.model == "radial2" and cal.dist[2:].tolist() == [0.0, 0.0, 0.0]
    assert abs(cal.fx / TRUE_K.fx - 1) < 0.005 and abs(cal.fy / TRUE_K.fy - 1) < 0.005
    assert abs(cal.cx - TRUE_K.cx) < 2.0 and abs(cal.cy - TRUE_K.cy) < 2.0
    assert cal.rms_px < 0.5
    assert cal.dist[0] == pytest.approx(TRUE_K.k1, abs=0.01)
    assert len(cal.views) == 12 and not cal.rejected
    assert all(0 < v.error_px < 0.5 and 12 <= v.corners <= BOARD.n_corners for v in cal.views)
    assert cal.normal_spread_deg > 30
    # OpenCV's one-sigma uncertainties are consistent with the actual errors
    assert abs(cal.fx - TRUE_K.fx) < 4 * cal.std["fx"] and abs(cal.cx - TRUE_K.cx) < 4 * cal.std["cx"]


def test_a_torn_view_is_rejected_and_named(views, detections):
    # a frame torn by a rolling shutter (the board moved during readout): its lower half 3 px over
    img = views[3].image.copy()
    img[240:] = np.roll(img[240:], 3, axis=1)
    torn = detect(img, BOARD, "torn.png")
    cal = calibrate(detections[:8] + [torn], board=BOARD)
    assert [n for n, _ in cal.rejected] == ["torn.png"]
    assert "x the median" in cal.rejected[0][1]
    assert len(cal.views) == 8 and cal.rms_px < 0.5
    assert abs(cal.fx / TRUE_K.fx - 1) < 0.005


def test_too_few_views_is_an_error_listing_what_was_rejected(views):
    blank = np.full((480, 640), 37, np.uint8)
    with pytest.raises(CalibrationError, match=r"2 usable view\(s\), expected >= 4 \(rejected: blank\.png: blank"):
        calibrate_images([("a.png", views[0].image), ("b.png", views[1].image), ("blank.png", blank)], BOARD)


def test_square_on_views_are_refused_not_solved(texture):
    # camera straight above, moved and rolled: OpenCV alone returns fx ≈ 4200 px at 0.1 px rms
    poses = [look_at([x, y, 0.4], [x, y, 0.0], up=(np.sin(r), np.cos(r), 0.0))
             for x, y, r in [(0, 0, 0), (0.02, 0, 0.3), (-0.02, 0.01, -0.5), (0, -0.02, 1.0), (0.01, 0.02, 2.0)]]
    dets = [detect(render_charuco(SPEC, TRUE_K, p, texture=texture, supersample=1, key=f"fp{i}").image, BOARD, f"fp{i}")
            for i, p in enumerate(poses)]
    with pytest.raises(CalibrationError, match=r"all 5 views show the board square-on .*tilt the board"):
        calibrate(dets)


def test_parallel_board_planes_are_refused(texture):
    # one tilted orientation, the board only slid around in its plane: Zhang's degenerate case
    base = look_at([0.0, -0.25, 0.3], [0.0, 0.0, 0.0])
    poses = [type(base)(base.rotation, base.position_m + np.array([dx, dy, 0.0]))
             for dx, dy in [(0, 0), (0.03, 0.0), (-0.03, 0.02), (0.0, -0.03), (0.02, 0.03)]]
    dets = [detect(render_charuco(SPEC, TRUE_K, p, texture=texture, supersample=1, key=f"par{i}").image, BOARD, f"par{i}")
            for i, p in enumerate(poses)]
    with pytest.raises(CalibrationError, match=r"board planes of all 5 views are parallel within [0-9.]+°"):
        calibrate(dets)


def test_blank_saturated_and_boardless_images_give_their_reason(views, texture):
    assert "blank" in exposure_problem(np.zeros((480, 640), np.uint8))
    assert "saturated: 100% of the pixels at full scale 255" in exposure_problem(np.full((480, 640), 255, np.uint8))
    assert "saturated" in exposure_problem(np.full((480, 640), 65535, np.uint16))
    twelve_bit = np.full((480, 640), 4095, np.uint16)
    twelve_bit[:100] = 300
    assert "saturated: 79% of the pixels at full scale 4095" in exposure_problem(twelve_bit)  # 12 bits in 16
    assert "NaN" in exposure_problem(np.full((480, 640), np.nan))
    assert exposure_problem(views[0].image) is None
    chess = (np.kron((np.indices((12, 16)).sum(axis=0) % 2), np.ones((40, 40))) * 200 + 20).astype(np.uint8)
    with pytest.raises(CalibrationError, match=r"chess\.png: board not found: no DICT_5X5_100 markers"):
        detect(chess, BOARD, "chess.png")  # a plain chessboard: well exposed, no markers
    away = render_charuco(SPEC, TRUE_K, look_at([0.0, 0.0, 0.4], target=[0.3, 0.0, 0.6]), texture=texture, supersample=1)
    with pytest.raises(CalibrationError, match=r"away\.png: blank: pixel values span only"):
        detect(away.image, BOARD, "away.png")  # the camera looks past the sample
    wrong_dict = BoardSpec(7, 5, 0.03, 0.022, "DICT_6X6_100")
    with pytest.raises(CalibrationError, match="no DICT_6X6_100 markers"):
        detect(views[0].image, wrong_dict, "v0.png")


def test_a_legacy_board_read_as_a_new_one_says_to_check_the_legacy_flag():
    # boards with an even number of rows differ between OpenCV < 4.6 and later: the markers
    # are found, the corners silently not (docs/hardware.md)
    from simulator.charuco import CharucoSpec

    old = CharucoSpec(squares_x=6, squares_y=4, square_m=0.04, marker_m=0.03, legacy=True)
    image = render_charuco(old, TRUE_K, look_at([0.05, -0.15, 0.35], up=(0, 1, 0)), supersample=1).image
    with pytest.raises(CalibrationError, match=r"markers found but no ChArUco corners of a 6x4 DICT_5X5_100 board: "
                                               r"check the board size and the legacy flag .*--legacy"):
        detect(image, BoardSpec(6, 4, 0.04, 0.03), "old.png")
    assert len(detect(image, BoardSpec(6, 4, 0.04, 0.03, legacy=True), "old.png").ids) == 15


def test_views_of_two_sizes_are_refused(detections):
    import dataclasses

    small = dataclasses.replace(detections[0], name="small.png", image_size=(320, 240))
    with pytest.raises(CalibrationError, match=r"small\.png: image size 320x240 differs from view 1's 640x480"):
        calibrate(detections[1:5] + [small])


def test_saved_and_loaded_unchanged(calibration, tmp_path):
    f = save_camera(calibration, tmp_path)
    back = load_camera(f.path)
    assert back.id == f.id and f.id.startswith("camera-")
    np.testing.assert_array_equal(back.matrix, calibration.matrix)
    np.testing.assert_array_equal(back.dist, calibration.dist)
    assert back.views == calibration.views and back.rejected == calibration.rejected and back.board == BOARD
    assert back.rms_px == calibration.rms_px and back.std == calibration.std


def test_a_malformed_camera_file_names_the_key(calibration, tmp_path):
    from calibration.files import write_calibration

    body = calibration.to_body()
    body["distortion"] = [0.1, 0.2]
    path = write_calibration("camera", body, tmp_path / "bad.toml").path
    with pytest.raises(ValueError, match=r"bad\.toml: camera\.distortion: expected 5 finite numbers"):
        load_camera(path)


def test_image_files_png_and_npy(views, tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), views[0].image)
    np.save(tmp_path / "b.npy", views[1].image.astype(np.float64) / 255.0)  # a float frame in [0, 1]
    (tmp_path / "c.png").write_bytes(b"not a png")
    np.testing.assert_array_equal(load_image(tmp_path / "a.png"), views[0].image)
    assert load_image(tmp_path / "b.npy").dtype == np.float64
    assert len(detect(load_image(tmp_path / "b.npy"), BOARD, "b.npy").ids) == BOARD.n_corners
    with pytest.raises(CalibrationError, match=r"c\.png: cv2\.imread cannot read it"):
        load_image(tmp_path / "c.png")
    with pytest.raises(CalibrationError, match=r"nope\.png: no such image file"):
        load_image(tmp_path / "nope.png")


def test_board_spec_validation():
    assert BoardSpec.parse("7x5", 0.03, 0.022) == BOARD
    with pytest.raises(ValueError, match="expected SQUARES_XxSQUARES_Y"):
        BoardSpec.parse("7by5", 0.03, 0.022)
    with pytest.raises(ValueError, match="marker_m 0.04 m must be smaller than square_m 0.03 m"):
        BoardSpec(7, 5, 0.03, 0.04)
    with pytest.raises(ValueError, match="has only 50"):
        BoardSpec(12, 10, 0.01, 0.007, "DICT_4X4_50").board()
    with pytest.raises(ValueError, match="no dictionary 'DICT_9X9_1'"):
        BoardSpec(7, 5, 0.03, 0.022, "DICT_9X9_1").board()


def test_cli_camera_writes_the_calibration(gonio, view_files, tmp_path, capsys):
    out = tmp_path / "CAM.toml"
    args = ["calibrate", "camera", *map(str, view_files[:8]), "--board", "7x5", "--square-m", "0.03",
            "--marker-m", "0.022", "--dict", "DICT_5X5_100", "--out", str(out)]
    assert gonio(args) == 0
    text = capsys.readouterr().out
    cal = load_camera(out)
    assert f"camera calibration {cal.id}: wrote {out}" in text and "rms" in text
    assert isinstance(cal, CameraCalibration) and abs(cal.fx / TRUE_K.fx - 1) < 0.005
    assert [v.name for v in cal.views] == [str(p) for p in view_files[:8]]


def test_cli_camera_errors_are_one_line_exit_2(gonio, view_files, tmp_path, capsys):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.zeros((480, 640), np.uint8))
    base = ["--board", "7x5", "--square-m", "0.03", "--marker-m", "0.022", "--out", str(tmp_path)]
    for images, expected in [([view_files[0], blank], "1 usable view(s), expected >= 4"),
                             ([tmp_path / "missing.png"] * 4, "no such image file")]:
        assert gonio(["calibrate", "camera", *map(str, images), *base]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and expected in err and "Traceback" not in err
    assert gonio(["calibrate", "camera", str(view_files[0]), "--board", "7", "--square-m", "0.03", "--marker-m", "0.02"]) == 2
    assert "expected SQUARES_XxSQUARES_Y" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.toml"))


def test_a_dng_is_read_linear_through_rawpy(views, tmp_path):
    pytest.importorskip("rawpy")
    from simulator.dng import write_dng

    # the view as a 14-bit Bayer raw (grey scene: every channel alike)
    raw = (512 + views[0].image.astype(np.float64) / 255 * 12000).astype(np.uint16)
    path = write_dng(tmp_path / "v.dng", raw, cfa_pattern="RGGB", black_level_dn=512, white_level_dn=16383)
    image = load_image(path)
    assert image.dtype == np.uint16 and image.ndim == 3
    d = detect(image, BOARD, "v.dng")
    assert d.ids.tolist() == detect(views[0].image, BOARD).ids.tolist()  # the corners the 8-bit view shows
    assert np.abs(d.corners_px - views[0].corners_px()[d.ids]).max() < 1.0  # demosaicking costs a little
