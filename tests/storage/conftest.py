"""Fixtures of the storage tests."""

from __future__ import annotations

from pathlib import Path

import pytest
from storage_helpers import real_data_dir


@pytest.fixture
def real_dir() -> Path:
    """The folder of real PicoQuant files (the test is skipped without it)."""
    return real_data_dir()
