"""ChArUco boards in calibration images (calibration.board): reading image files, the board's
table, finding the corners against the simulator's ground truth, and every image it must refuse
with its reason."""

import numpy as np
import pytest

from calibration.board import BoardSpec, board_from_table, detect, exposure_problem, load_image, to_gray8
from calibration.files import CalibrationError
from drivers.config import ConfigError, Table
from simulator.charuco import render_charuco
from simulator.render import look_at

from .scenes import BOARD, SPEC, TRUE_K

cv2 = pytest.importorskip("cv2")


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


def test_the_corners_found_are_the_simulated_ones_on_the_board_grid(views):
    d = detect(views[0].image, BOARD, "view 0")
    assert d.image_size == (640, 480) and d.markers > 0
    assert len(set(d.ids.tolist())) == len(d.ids) >= 12
    assert np.abs(d.corners_px - views[0].corners_px()[d.ids]).max() < 0.5
    # board frame: z = 0, x and y whole squares from the outer corner, inner corners only
    assert np.all(d.object_m[:, 2] == 0)
    squares = d.object_m[:, :2] / BOARD.square_m
    np.testing.assert_allclose(squares, np.rint(squares), atol=1e-6)
    assert squares.min() >= 1 - 1e-6 and squares[:, 0].max() <= BOARD.squares_x - 1 + 1e-6


def test_too_few_corners_are_named(views):
    n = len(detect(views[0].image, BOARD).ids)
    with pytest.raises(CalibrationError, match=rf"v0\.png: only {n} ChArUco corners found \(expected >= {n + 1}\)"):
        detect(views[0].image, BOARD, "v0.png", min_corners=n + 1)


def test_the_board_table_round_trips_and_a_bad_one_is_named():
    assert board_from_table(Table(BOARD.to_body(), "cam.toml", "board")) == BOARD
    bad = {**BOARD.to_body(), "marker_m": 0.04}
    # (the message today reads "board: board: marker_m ...": BoardSpec's own prefix after the table's)
    with pytest.raises(ConfigError, match=r"^cam\.toml: board: (board: )?marker_m 0.04 m must be smaller than square_m 0.03 m"):
        board_from_table(Table(bad, "cam.toml", "board"))
    with pytest.raises(ConfigError, match=r"^cam\.toml: board\.colour"):
        board_from_table(Table({**BOARD.to_body(), "colour": "white"}, "cam.toml", "board"))
    missing = {k: v for k, v in BOARD.to_body().items() if k != "square_m"}
    # (today prefixed twice, "cam.toml: board: cam.toml: board.square_m: ...": the table's own
    # ConfigError is a ValueError, caught and wrapped again by board_from_table)
    with pytest.raises(ConfigError, match=r"cam\.toml: board\.square_m: is required"):
        board_from_table(Table(missing, "cam.toml", "board"))


def test_to_gray8_scales_deep_images_to_their_top_and_keeps_8_bit_ones():
    rng = np.random.default_rng(0)
    u8 = rng.integers(0, 256, (20, 30), dtype=np.uint8)
    np.testing.assert_array_equal(to_gray8(u8), u8)
    twelve = (u8.astype(np.uint16) * 16)  # 12 bits in 16: would read nearly black as is
    g = to_gray8(twelve)
    top = np.percentile(twelve.astype(float), 99.9)
    np.testing.assert_array_equal(g, np.clip(np.rint(twelve * (255.0 / top)), 0, 255).astype(np.uint8))
    rgb = np.stack([u8, u8, u8], axis=-1)
    np.testing.assert_array_equal(to_gray8(rgb.astype(np.float64)), to_gray8(u8.astype(np.float64)))  # grey: the mean


def test_files_that_are_not_images_are_named(tmp_path):
    (tmp_path / "junk.npy").write_bytes(b"not numpy")
    with pytest.raises(CalibrationError, match=r"junk\.npy: not a numpy array file"):
        load_image(tmp_path / "junk.npy")
    np.save(tmp_path / "tiny.npy", np.zeros((4, 4)))
    with pytest.raises(CalibrationError, match=r"tiny\.npy: expected an image \(H, W\) or \(H, W, 1\|3\|4\), got .* shape \(4, 4\)"):
        load_image(tmp_path / "tiny.npy")
    np.save(tmp_path / "five.npy", np.zeros((16, 16, 5)))
    with pytest.raises(CalibrationError, match=r"shape \(16, 16, 5\)"):
        load_image(tmp_path / "five.npy")
