import pytest

from tests.packaging import wheel_smoke as ws


@pytest.fixture(scope="session")
def dists(tmp_path_factory):
    """The sdist and the wheel (built from the sdist) of a clean copy of the checkout."""
    tmp = tmp_path_factory.mktemp("dists")
    src = ws.copy_files(ws.ROOT, ws.clone_files(), tmp / "src")
    return ws.build(src, tmp / "dist")
