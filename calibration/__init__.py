"""Calibration: camera intrinsics, sample pose, arm zero offsets, and the radiometric ones —
dark signal, linearity, flat field, the white standard (its reflectance and its measured
level), lamp drift.

Every calibration is a TOML file with an id (:mod:`calibration.files`), kept in a
``calibrations/`` folder beside the campaigns, so the journal can record which were in force.
OpenCV is imported only by the functions that need it.
"""

from processing.lazy import export_lazily

# Loaded on first use (processing.lazy): reading a calibration file needs no OpenCV or SciPy.
export_lazily(__name__, {
    ".board": "BoardSpec Detection detect exposure_problem load_image",
    ".camera": "CameraCalibration ViewResult calibrate calibrate_images load_camera save_camera",
    ".files": "CalibrationError CalibrationFile calibrations_folder read_calibration write_calibration",
    ".peaks": "Peak PeakError fit_peak",
    ".pose": "PixelGeometry SamplePose board_to_sample estimate_pose load_pose pixel_geometry pose_from_image "
             "save_pose",
    ".zero": "FIXED_BY_CONVENTION FITTED_JOINTS PeakMeasurement Station ZeroFit ZeroSettings corrected_rig "
             "fit_offsets plan_stations predict_peaks_deg",
    ".zero_scan": "ZeroCalibration calibrate_zero measure_peaks save_zero",
})
