import os
import warnings

import pytest

# One xdist worker per core: each worker's native libraries (finufft's OpenMP, OpenBLAS) get
# the cores divided among the workers, set before any of them loads.  With a thread per
# core in each of two workers on two cores, OpenMP's spin-waiting doubled the CPU time of
# finufft-heavy tests (test_adaptive_false_alarms[noise]: 24 s of CPU against 12 s).
if os.environ.get("PYTEST_XDIST_WORKER"):
    _share = max(1, (os.cpu_count() or 1) // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, str(_share))

# finufft warns when a tolerance cannot be met exactly; the accuracy is tested instead.
warnings.filterwarnings("ignore", message=".*FINUFFT eps tolerance.*")

# pytest-xdist (pyproject addopts: -n auto --dist loadgroup): each file runs on one worker,
# so a module's daemon, browser or data set is built once; tests/packaging is one group
# (its wheel, a session fixture, is built once). The longest groups are handed out first
# so that the workers finish together (pytest --durations; docs/getting-started.md).
LONG_FIRST = (
    "tests/server/test_console.py",
    "tests/server/test_remote_cluster.py",
    "tests/packaging",
)


def _group(item: pytest.Item) -> str:
    path = item.nodeid.split("::")[0]
    return "tests/packaging" if path.startswith("tests/packaging/") else path


def pytest_collection_modifyitems(config, items):
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_group(item)))

    def rank(item):
        g = _group(item)
        return LONG_FIRST.index(g) if g in LONG_FIRST else len(LONG_FIRST)

    items.sort(key=rank)  # stable: the order within a group and among the rest is kept


@pytest.fixture
def rng():
    import numpy as np

    return np.random.default_rng(12345)


def pytest_configure(config):
    os.environ.setdefault("MPLBACKEND", "Agg")
