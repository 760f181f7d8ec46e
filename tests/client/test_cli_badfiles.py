"""Damaged files through the real CLI (issue 14, finding 7): a bounded mutation fuzz.

Mutants (fixed seed) of small real PicoQuant files (the first 1500 records of three real
HydraHarp T3 files and 3000 of the real PicoHarp PT3 file, header made to agree), of a
PicoHarp T2 file written by
``storage.ptu.write_ptu`` and of a ``.npy`` stream: header byte flips, body byte flips,
truncation, appended garbage, tag values and tag types (``.npy``: dtype/shape fields, huge
words).  Each goes through ``fluxprobe probe FILE --frequencies 1e3`` in process with stderr
captured; a few through a real subprocess.  The oracle of damage is independent of our
reader (ptufile, numpy, size and bit arithmetic; see ``badfiles.py``).

Expected: no traceback, and every damaged mutant refused with one line (non-zero exit) or
accepted with a WARNING line on stderr.  A mutant the oracle calls clean may do anything
but crash.  The fuzz takes ~20–40 s on the 2-core VM; a mutant's oracle and verdict are
deterministic (no statistics, no false failures).
"""

from __future__ import annotations

import collections
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import badfiles as bf  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
REAL = REPO.parent / "shared" / "data" / "real"
REAL_T3 = (
    "hydraharp_v10_t3.ptu",
    "hydraharp_v20_t3.ptu",
    "microtime200_hh400_beads_t3_image.ptu",
)
REAL_PT3 = "picoharp300_single_emitter_trace1.pt3"
N_MUTANTS = 240  # 40 of each kind; of every 5: 3 PTU, 1 PT3, 1 .npy
SEED = 20261217


def _bases(tmp_path: Path) -> tuple[dict[str, bytes], np.ndarray, bytes]:
    from fluxprobe.storage.ptu import write_ptu

    if not REAL.is_dir():
        pytest.skip(f"real data folder {REAL} not present")
    rng = np.random.default_rng(SEED)
    bases = {name: bf.small_real_ptu(REAL / name, 1500) for name in REAL_T3}
    bases[REAL_PT3] = bf.small_real_pt3(REAL / REAL_PT3, 3000)
    ticks = np.cumsum(rng.integers(1, 3 * 10**8, 1200)).astype(np.int64)
    write_ptu(tmp_path / "w.ptu", ticks, 4e-12, channels=rng.integers(1, 3, ticks.size))
    bases["written.ptu"] = (tmp_path / "w.ptu").read_bytes()
    np.save(tmp_path / "n.npy", ticks)
    return bases, ticks, (tmp_path / "n.npy").read_bytes()


def run_fuzz(tmp_path: Path, n: int = N_MUTANTS, seed: int = SEED):
    """Every mutant's (family, kind, damage, verdict, last stderr line)."""
    bases, ticks, npy = _bases(tmp_path)
    facts = {}
    for name, raw in bases.items():
        p = tmp_path / f"base_{name}"
        p.write_bytes(raw)
        if name.endswith(".ptu"):
            facts[name] = bf.ptu_facts(p)
        verdict, err = bf.cli_verdict(_argv(p))
        assert verdict == "silent", f"undamaged {name}: {verdict}: {err}"
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        kind = bf.KINDS[i % len(bf.KINDS)]
        if i % 5 == 4:
            p = tmp_path / f"m{i}.npy"
            p.write_bytes(bf.mutate_npy(npy, rng, kind))
            damage = bf.npy_damage(ticks, p)
            fam = "npy"
        elif i % 5 == 3:
            p = tmp_path / f"m{i}.pt3"
            p.write_bytes(bf.mutate_pt3(bases[REAL_PT3], rng, kind))
            damage = bf.pt3_damage(bases[REAL_PT3], p.read_bytes())
            fam = "pt3"
        else:
            name = (*REAL_T3, "written.ptu")[i % 4]
            p = tmp_path / f"m{i}.ptu"
            p.write_bytes(bf.mutate_ptu(bases[name], rng, kind))
            damage = bf.ptu_damage(facts[name], bf.ptu_facts(p))
            fam = "ptu"
        verdict, err = bf.cli_verdict(_argv(p))
        last = err.strip().splitlines()[-1] if err.strip() else ""
        rows.append((fam, kind, damage, verdict, last))
        p.unlink()
    return rows


def _argv(path: Path) -> list[str]:
    out = str(path.with_name("out.json"))
    extra = ["--resolution", "4e-12"] if path.suffix == ".npy" else []
    return ["probe", str(path), *extra, "--frequencies", "1e3", "-q", "-o", out]


def summary(rows) -> dict:
    """Counts by (family, damaged/clean, verdict)."""
    c = collections.Counter((f, "damaged" if d else "clean", v) for f, _, d, v, _ in rows)
    return {" ".join(k): n for k, n in sorted(c.items())}


def test_mutated_files_are_refused_or_warned(tmp_path):
    rows = run_fuzz(tmp_path)
    counts = summary(rows)
    print(counts)
    crashed = [r for r in rows if r[3] in ("traceback", "bad")]
    assert not crashed, f"{len(crashed)} mutants crashed or gave a messy error: {crashed[:3]}"
    silent = [r for r in rows if r[2] and r[3] == "silent"]
    assert not silent, f"{len(silent)} damaged mutants accepted in silence: {silent[:5]}"
    # the fuzz exercised every outcome it should (a fuzz that damages nothing tests nothing)
    damaged = sum(1 for r in rows if r[2])
    assert damaged >= N_MUTANTS // 2, counts
    assert any(r[3] == "warned" for r in rows) and any(r[3] == "refused" for r in rows)


def _cli(*args) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop("FLUXPROBE_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "fluxprobe.cli", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )


def test_damaged_files_in_a_real_process(tmp_path):
    """The same verdicts from a real ``python -m fluxprobe.cli`` process (its own logging
    set-up, real stderr): appended garbage warns, a cut file is one line, a record made
    to go back in time warns, and a .npy with an object dtype is one line."""
    bases, ticks, npy = _bases(tmp_path)
    raw = bases["written.ptu"]
    data = bf.tag_offsets(raw)["_data"][0]
    cases = {
        "garbage.ptu": raw + b"\x01\x02\x03\x04\x05\x06",
        "cut.ptu": raw[: data + 4 * 100 + 2],
        "back.ptu": raw[:-4] + (5).to_bytes(4, "little"),  # last record: channel 0, time 5
        "object.npy": npy.replace(b"<i8", b"|O", 1),
    }
    want = {
        "garbage.ptu": (0, "6 bytes after the"),
        "cut.ptu": (2, "file is truncated"),
        "back.ptu": (0, "go back in time"),
        "object.npy": (2, "cannot read"),
    }
    for name, content in cases.items():
        p = tmp_path / name
        p.write_bytes(content)
        r = _cli(*_argv(p))
        rc, text = want[name]
        lines = [ln for ln in r.stderr.splitlines() if "merging detector" not in ln]
        assert r.returncode == rc and "Traceback" not in r.stderr, (name, r.stderr)
        assert len(lines) == 1 and text in lines[0], (name, r.stderr)
        assert ("WARNING" in lines[0]) == (rc == 0), (name, r.stderr)
