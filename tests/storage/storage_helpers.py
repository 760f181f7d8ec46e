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


def race_pixel_ticks(i: int) -> np.ndarray:
    """Pixel ``i``'s ticks as the racing scan writer writes them: ``(7 i) mod 23`` photons
    (some pixels empty), sorted, below a 250 000-tick dwell, each value naming the pixel."""
    n = (7 * i) % 23
    return np.arange(n, dtype=np.int64) * 1000 + i % 1000


def race_pixel_markers(i: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel ``i``'s marker records: ``i mod 3`` of them, codes 1."""
    n = i % 3
    return np.arange(n, dtype=np.int64) * 10 + 5, np.ones(n, np.uint8)
