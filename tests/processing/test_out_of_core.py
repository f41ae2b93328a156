import numpy as np
import pytest

pytest.importorskip("dask.array")

from processing.factorize import factorize
from processing.matrix import brdf_matrix
from processing.models import CookTorrance
from processing.out_of_core import factorize_out_of_core, model_matrix

MODEL = CookTorrance(0.2, 0.5, 0.3, 1.5)


def test_lazy_model_matrix_equals_the_in_memory_one():
    lazy = model_matrix(MODEL, 12, max_zenith_deg=80.0, block_rows=50)
    assert lazy.shape == (144, 144) and len(lazy.chunks[0]) == 3
    assert np.allclose(lazy.compute(), brdf_matrix(MODEL, 12, max_zenith_deg=80.0), rtol=1e-12)


@pytest.mark.parametrize("J", [1, 4, 8])
def test_out_of_core_error_is_within_1_percent_of_optimal(J):
    m = brdf_matrix(MODEL, 16, max_zenith_deg=80.0)
    optimal = factorize(m, J).relative_error
    got = factorize_out_of_core(model_matrix(MODEL, 16, max_zenith_deg=80.0, block_rows=64), J)
    # a bar, not a stopping tolerance: the randomized range finder runs a fixed number of power
    # iterations; measured at the optimum to 1e-14 for J = 1, 4, 8 on every CPU configuration
    # (issue 20), far inside the 1 %
    assert got.relative_error <= optimal * 1.01 + 1e-12
    # the blockwise error formula agrees with the dense one
    dense = np.linalg.norm(m - got.g @ got.h.T) / np.linalg.norm(m)
    assert got.relative_error == pytest.approx(dense, rel=1e-6, abs=1e-12)


def test_bad_input():
    with pytest.raises(ValueError, match="terms"):
        factorize_out_of_core(np.eye(4), 0)
    with pytest.raises(ValueError, match="matrix"):
        factorize_out_of_core(np.zeros((2, 2, 2)), 1)
    z = factorize_out_of_core(np.zeros((6, 6)), 2)
    assert z.relative_error == 0.0 and np.all(np.isfinite(z.g))
