import os
import warnings

import pytest

# finufft warns when a tolerance cannot be met exactly; the accuracy is tested instead.
warnings.filterwarnings("ignore", message=".*FINUFFT eps tolerance.*")


@pytest.fixture
def rng():
    import numpy as np

    return np.random.default_rng(12345)


def pytest_configure(config):
    os.environ.setdefault("MPLBACKEND", "Agg")
