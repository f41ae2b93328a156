"""Suite-wide settings: derandomized Hypothesis by default, a fixed seed per test, opt-in
hardware tests."""

import os
import random
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

# "ci" (the default, used by `make test` and CI) is derandomized: the same examples every run.
# HYPOTHESIS_PROFILE=dev explores new random examples. Neither times anything: no per-example
# deadline and no too-slow health check, both of which fail on a slow or busy machine.
# A @settings(...) in a test module inherits these (the profile is loaded before tests import).
_UNTIMED = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("ci", derandomize=True, max_examples=60, **_UNTIMED)
settings.register_profile("dev", max_examples=300, **_UNTIMED)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(autouse=True)
def _seed_per_test(request):
    """The global RNGs seeded from the test's own id, so that no result depends on which
    tests ran before it in the same process (``make test`` splits the suite over xdist
    workers, and the split is not fixed). The project's code draws from its own seeded
    generators; this guards a stray ``random.random()``. crc32, not ``hash()``: stable
    across processes."""
    seed = zlib.crc32(request.node.nodeid.encode())
    random.seed(seed)
    np.random.seed(seed)


def pytest_addoption(parser):
    parser.addoption("--hardware", metavar="RIG.toml", default=None,
                     help="run the hardware tests against the real bench described by RIG.toml")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--hardware"):
        return
    skip = pytest.mark.skip(reason="needs a real bench: pass --hardware RIG.toml")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def hardware_rig(request):
    path = request.config.getoption("--hardware")
    if not path:
        pytest.skip("needs a real bench: pass --hardware RIG.toml")
    return path
