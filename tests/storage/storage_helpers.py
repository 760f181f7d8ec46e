"""Helpers of the storage tests: the real-data folder, the child writer, expected data."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
WRITER_SCRIPT = Path(__file__).resolve().parent / "writer_proc.py"


def real_data_dir() -> Path:
    """``../shared/data/real`` beside the repository checkout (skips the test if absent)."""
    d = REPO.parent / "shared" / "data" / "real"
    if not d.is_dir():
        pytest.skip(f"real data folder {d} not present")
    return d


def expected_ticks(start: int, stop: int) -> np.ndarray:
    """The deterministic tick sequence the child writer produces (strictly increasing)."""
    i = np.arange(start, stop, dtype=np.int64)
    return 5 * i + (i % 3)


def expected_channels(start: int, stop: int) -> np.ndarray:
    return (np.arange(start, stop) % 2).astype(np.uint8)


def start_writer(*args: str) -> subprocess.Popen:
    """Run ``writer_proc.py`` in a child Python process; stdout is line-buffered text."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen(
        [sys.executable, str(WRITER_SCRIPT), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        bufsize=1,
        env=env,
        cwd=REPO,
    )
