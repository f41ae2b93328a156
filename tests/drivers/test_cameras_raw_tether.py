"""drivers/cameras/raw_tether.py, the compatibility module: its names are the raw cameras' own, not copies."""

from __future__ import annotations

import drivers.cameras.gphoto2 as gphoto2
import drivers.cameras.raw_files as raw_files
import drivers.cameras.raw_folder as raw_folder
import drivers.cameras.raw_tether as raw_tether


def test_every_name_it_exports_is_the_object_of_the_module_that_now_holds_it() -> None:
    homes = (gphoto2, raw_files, raw_folder)
    for name in raw_tether.__all__:
        home = [m for m in homes if name in vars(m)]
        assert home, f"{name} is in raw_tether.__all__ but defined in none of the raw camera modules"
        assert getattr(raw_tether, name) is getattr(home[0], name), name


def test_it_exports_both_cameras_and_what_they_share() -> None:
    assert {"GPhoto2Camera", "RawFolderCamera", "transfer_atomically", "is_raw_file", "RAW_EXTENSIONS",
            "parse_get_config", "parse_shutter_speed", "ConfigEntry"} == set(raw_tether.__all__)
