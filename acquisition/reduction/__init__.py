"""Reduction: a campaign's journal to BRDF samples (``reduce``), camera captures to pixel
values (``reduce_pixels``), radiometric calibrations applied (``radiometric``)."""
