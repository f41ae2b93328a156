"""Shared fixtures: simulated calibration views with known intrinsics (rendered once per
session) and ``gonio`` with the calibrate subcommands."""

import pytest

cv2 = pytest.importorskip("cv2")

from simulator.charuco import BoardTexture, render_charuco  # noqa: E402

from .scenes import SPEC, SUPERSAMPLE, TRUE_K, calibration_poses  # noqa: E402


@pytest.fixture(scope="session")
def texture():
    return BoardTexture(SPEC)


@pytest.fixture(scope="session")
def views(texture):
    """Twelve simulated calibration views (1 DN noise) of the true camera."""
    return [render_charuco(SPEC, TRUE_K, pose, texture=texture, supersample=SUPERSAMPLE, noise_dn=1.0, seed=0, key=f"view {i}")
            for i, pose in enumerate(calibration_poses(12))]


@pytest.fixture(scope="session")
def view_files(views, tmp_path_factory):
    """The views as PNG files (what a camera writes)."""
    folder = tmp_path_factory.mktemp("views")
    paths = []
    for i, v in enumerate(views):
        path = folder / f"view{i:02d}.png"
        assert cv2.imwrite(str(path), v.image)
        paths.append(path)
    return paths


@pytest.fixture
def gonio():
    """``gonio`` as the console script runs it (acquisition.cli.main), returning the exit code."""
    from acquisition import cli

    return cli.main
