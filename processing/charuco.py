"""ChArUco boards: the specification of a printed board, its ``cv2.aruco.CharucoBoard``, and
where the board lies on the sample — the one copy that the calibration (which finds the
board in images) and the simulator (which renders it as the sample) share.

Board frame (OpenCV's): origin at the board's top-left outer corner, x along the columns of
squares, y along the rows (downwards in ``generateImage``), z into the board.

Sample frame (docs/conventions.md; the BRDF's local frame): origin at the board's centre,
normal +z out of the board, x along the board's x, y = z × x (along the board's −y, towards
its top edge as printed). So board z is sample −z, and X_s = R_sb X_b + t_sb with
R_sb = diag(1, −1, −1), t_sb = (−W/2, H/2, 0), W × H the board's squares area
(:func:`board_to_sample`).

Camera poses (OpenCV's): the camera's pose in the sample frame is x_c = R (X_s − C); the
board's pose in the camera frame (what ``cv2.solvePnP`` finds) x_c = R_cb X_b + t_cb.
:func:`board_in_camera` and :func:`camera_in_sample` turn one into the other.

The board is built with OpenCV's 4.7+/5 API (``cv2.aruco.CharucoBoard(size, square, marker,
dictionary)``, ``setLegacyPattern`` for boards printed by OpenCV < 4.6). OpenCV is imported
when a board is made, not with this module.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import numpy.typing as npt

_R_SB = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board as printed.

    Parameters
    ----------
    squares_x, squares_y : int
        Chessboard squares along x (columns) and y (rows), >= 2.
    square_m, marker_m : float
        Side of a square and of a marker, m (0 < marker_m < square_m).
    dictionary : str
        A ``cv2.aruco`` predefined dictionary name, e.g. ``"DICT_5X5_100"``.
    legacy : bool
        Boards printed by OpenCV < 4.6 (or calib.io) need ``setLegacyPattern(True)``.
    """

    squares_x: int
    squares_y: int
    square_m: float
    marker_m: float
    dictionary: str = "DICT_5X5_100"
    legacy: bool = False

    def __post_init__(self) -> None:
        for key in ("squares_x", "squares_y"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 2:
                raise ValueError(f"board: {key} must be an integer >= 2 squares (at least 2×2), got {v!r}")
        for key in ("square_m", "marker_m"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise ValueError(f"board: {key} must be a length > 0 m, got {v!r}")
        if not self.marker_m < self.square_m:
            raise ValueError(f"board: marker_m {self.marker_m!r} m must be smaller than square_m {self.square_m!r} m")
        if not re.fullmatch(r"DICT_[A-Z0-9_]+", str(self.dictionary)):
            raise ValueError(f"board: dictionary {self.dictionary!r} is not a cv2.aruco dictionary name "
                             "(e.g. DICT_5X5_100)")

    @classmethod
    def parse(cls, size: str, square_m: float, marker_m: float, dictionary: str = "DICT_5X5_100",
              legacy: bool = False) -> "BoardSpec":
        """From the command line's ``SQUARES_XxSQUARES_Y`` (e.g. ``"7x5"``)."""
        m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", size)
        if m is None:
            raise ValueError(f"--board {size!r}: expected SQUARES_XxSQUARES_Y, e.g. 7x5")
        return cls(int(m[1]), int(m[2]), float(square_m), float(marker_m), dictionary, legacy)

    @property
    def width_m(self) -> float:
        return self.squares_x * self.square_m

    @property
    def height_m(self) -> float:
        return self.squares_y * self.square_m

    @property
    def n_corners(self) -> int:
        """Inner chessboard corners, the most a view can give."""
        return (self.squares_x - 1) * (self.squares_y - 1)

    def board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard`` (cached): :func:`charuco_board`."""
        return charuco_board(self)

    def board_to_sample(self) -> tuple[np.ndarray, np.ndarray]:
        """:func:`board_to_sample` of this board."""
        return board_to_sample(self)

    def to_body(self) -> dict[str, Any]:
        """The fields as a calibration file's ``[board]`` table."""
        return {"squares_x": int(self.squares_x), "squares_y": int(self.squares_y), "square_m": float(self.square_m),
                "marker_m": float(self.marker_m), "dictionary": self.dictionary, "legacy": bool(self.legacy)}


@lru_cache(maxsize=8)
def charuco_board(spec: BoardSpec) -> Any:
    """The ``cv2.aruco.CharucoBoard`` of a board (cached per spec).

    Raises
    ------
    ValueError
        ``cv2.aruco`` has no such dictionary, or the dictionary has fewer markers than the
        board needs.
    """
    import cv2

    if not hasattr(cv2.aruco, spec.dictionary):
        raise ValueError(f"board: cv2.aruco has no dictionary {spec.dictionary!r} (e.g. DICT_5X5_100, DICT_6X6_250)")
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    n_markers = (spec.squares_x * spec.squares_y) // 2
    if n_markers > dictionary.bytesList.shape[0]:
        raise ValueError(f"board: {spec.squares_x}x{spec.squares_y} squares need {n_markers} markers; "
                         f"{spec.dictionary} has only {dictionary.bytesList.shape[0]}")
    board = cv2.aruco.CharucoBoard((spec.squares_x, spec.squares_y), spec.square_m, spec.marker_m, dictionary)
    if spec.legacy:
        board.setLegacyPattern(True)
    return board


def board_to_sample(board: BoardSpec) -> tuple[np.ndarray, np.ndarray]:
    """(R_sb (3, 3), t_sb (3,) m): X_sample = R_sb X_board + t_sb, the board centred on the
    sample (see the module notes). R_sb is diagonal, so X_board = R_sb (X_sample − t_sb)."""
    return _R_SB.copy(), np.array([-board.width_m / 2, board.height_m / 2, 0.0])


def board_in_camera(board: BoardSpec, rotation: npt.ArrayLike,
                    position_m: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(R_cb (3, 3), t_cb (3,) m), the board's pose in the camera frame (x_c = R_cb X_b + t_cb),
    of a camera at C with rotation R in the sample frame (x_c = R (X_s − C)):
    R_cb = R R_sb, t_cb = R t_sb − R C."""
    r = np.asarray(rotation, dtype=float)
    r_sb, t_sb = board_to_sample(board)
    return r @ r_sb, r @ t_sb - r @ np.asarray(position_m, dtype=float)


def camera_in_sample(board: BoardSpec, r_cb: npt.ArrayLike, t_cb: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), C (3,) m), the camera's pose in the sample frame (x_c = R (X_s − C)), of the
    board's pose (R_cb, t_cb) in the camera frame: the inverse of :func:`board_in_camera`.

    x_c = R_cb X_b + t_cb and X_b = R_sbᵀ (X_s − t_sb) give x_c = R X_s + t with
    R = R_cb R_sbᵀ, t = t_cb − R t_sb, and C = −Rᵀ t.
    """
    r_sb, t_sb = board_to_sample(board)
    rotation = np.asarray(r_cb, dtype=float) @ r_sb.T
    t = np.asarray(t_cb, dtype=float) - rotation @ t_sb
    return rotation, -rotation.T @ t
