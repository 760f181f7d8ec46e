"""``fluxprobe bench --target all``: every performance target in one table.

Each target runs in its own process (``fluxprobe bench --target e21`` / ``e22``), so that
its peak RSS is its own; each process times the plain banded finufft scan
(:func:`probing.bench.plain_scan`: double precision, finufft's defaults, exact weights every
sub-band) beside the default path and the float64 option in the same run, interleaved, and
reports medians.  The table gives, per target: the default path's time, the plain peer's
time of the same run, their ratio (wall and CPU time), the goal and whether it is met, and
the process's peak RSS; above it the machine (CPU model, cores, load average at start and
end, finufft version, commit).  Written to ``targets.md`` and ``targets.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from fluxprobe.errors import FluxprobeError

#: E.2.1 (1.67·10⁹ frequencies): the band's first 2 % by default (3.3·10⁷, ~0.3 s a scan)
E21_FRACTION = 0.02
GOALS = {"e21": 0.3, "e22": 0.25, "adaptive": 0.02}


def _child(argv: list[str], out: Path) -> dict:
    cmd = [sys.executable, "-m", "fluxprobe.cli", "bench", *argv, "-o", str(out)]
    print("$ fluxprobe bench " + " ".join(argv), flush=True)
    done = subprocess.run(cmd, text=True, capture_output=True)
    if done.stdout:
        print(done.stdout.rstrip(), flush=True)
    if done.returncode != 0:
        tail = (done.stderr or "").strip().splitlines()[-1:] or ["no output"]
        raise FluxprobeError(f"bench {' '.join(argv)} failed: {tail[0]}")
    return json.loads((out / "bench.json").read_text())


def _pick(
    rows: list[dict], engine: str, precision: str | None = None, fitting: bool = False
) -> dict | None:
    """The first row of this engine (and precision): a scan's, or the fitting stage's."""
    for r in rows:
        if r.get("engine") != engine:
            continue
        if precision is not None and r.get("precision") != precision:
            continue
        if ("fitting" in r.get("case", "")) != fitting:
            continue
        return r
    return None


def _median(xs: list[float]) -> float | None:
    xs = sorted(xs)
    n = len(xs)
    return None if n == 0 else (xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2]))


def _tier_rows(rep: dict, label: str, goal: float, key: str) -> list[dict]:
    rows = rep["rows"]
    plain = _pick(rows, "nufft-plain")
    out = []
    kinds = (("float32", "default (float32 detection)"), ("float64", "--precision float64"))
    for prec, what in kinds:
        r = _pick(rows, "nufft", prec)
        if r is None or plain is None:
            continue
        out.append(
            {
                "target": f"{label}, {what}",
                "key": key if prec == "float32" else f"{key}-float64",
                "seconds": r["seconds"],
                "peer": "plain banded finufft scan, same run",
                "peer_seconds": plain["seconds"],
                "ratio": r["vs_plain"],
                "cpu_ratio": r.get("cpu_vs_plain"),
                "ratios_all": [a / b for a, b in zip(r["seconds_all"], plain["seconds_all"])],
                "goal": goal if prec == "float32" else None,
                "met": (r["vs_plain"] <= goal) if prec == "float32" else None,
                "same_detections": r.get("same_detections_as_plain"),
                "repeats": r.get("repeats"),
                "extrapolated_from": r.get("slice_frequencies"),
                "frequencies": r["N"],
                "peak_rss_mb": rep.get("peak_rss_mb"),
                "tier": r.get("tier"),
            }
        )
    return out


def _adaptive_row(rep: dict) -> dict | None:
    rows = rep["rows"]
    ad = [r for r in rows if r.get("engine") == "adaptive"]
    ex = _pick(rows, "nufft", "float32", fitting=True)
    if not ad or ex is None:
        return None
    secs = _median([r["seconds"] for r in ad])
    row = {
        "target": "E.2.2 adaptive (fluxprobe probe --fmax 17e9)",
        "key": "e22-adaptive",
        "seconds": secs,
        "peer": "its exhaustive plan (default path, scan + fitting), same run",
        "peer_seconds": ex["seconds"],
        "ratio": secs / ex["seconds"],
        "cpu_ratio": None,
        "ratios_all": [r["seconds"] / ex["seconds"] for r in ad],
        "goal": GOALS["adaptive"],
        "met": secs / ex["seconds"] <= GOALS["adaptive"],
        "repeats": len(ad),
        "frequencies": ad[0]["N"],
        "peak_rss_mb": rep.get("peak_rss_mb"),
    }
    if "recall" in ad[0]:
        row["strong_lines"] = f"{ad[0]['found']}/{ad[0]['strong_reference']}"
        row["met"] = row["met"] and ad[0]["found"] == ad[0]["strong_reference"]
    else:
        row["strong_lines"] = "not measured (needs --exhaustive-result RESULT.json)"
    return row


def _fmt(x: float | None, spec: str = ".3g") -> str:
    return "—" if x is None else format(x, spec)


def table(rows: list[dict], machine: dict) -> str:
    """The targets as a markdown table, the machine above it."""
    m = machine
    load = m.get("load_average")
    end = m.get("load_average_end")
    lines = [
        f"Machine: {m.get('cpu', '?')}, {m.get('cores')} cores, load average "
        f"{'/'.join(str(x) for x in load or [])} at the start, "
        f"{'/'.join(str(x) for x in end or [])} at the end (1/5/15 min); finufft "
        f"{m.get('finufft')}, Python {m.get('python')}, commit {m.get('commit')}.  Times are "
        "medians, extrapolated linearly from the slice named; ratios are medians of the "
        "same-run ratios' numerator and denominator (wall time; CPU time of the process in "
        "brackets).",
        "",
        "| target | time (s) | peer, same run | peer (s) | ratio (CPU) | goal | met | peak RSS "
        "| notes |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        goal = "—" if r.get("goal") is None else f"≤ {r['goal']}×"
        met = "—" if r.get("met") is None else ("**yes**" if r["met"] else "**no**")
        notes = []
        if r.get("extrapolated_from"):
            notes.append(f"slice of {r['extrapolated_from']:.3g} of {r['frequencies']:.3g} freqs")
        if r.get("same_detections") is not None:
            notes.append(f"same detections as plain: {r['same_detections']}")
        if r.get("strong_lines"):
            notes.append(f"lines ≥ 1.5× threshold found: {r['strong_lines']}")
        tier = r.get("tier") or {}
        if tier.get("tier_skipped"):
            notes.append("tier skipped (margin too wide to pay): double path")
        elif tier.get("layout"):
            notes.append(
                f"tier {'×'.join(map(str, tier['layout']))}, δ {tier['delta_noise']:.2f} noise"
            )
        if r.get("repeats"):
            each = ", ".join(f"{x:.2f}" for x in r["ratios_all"])
            notes.append(f"{r['repeats']} rounds: {each}")
        cpu = f" ({r['cpu_ratio']:.2f})" if r.get("cpu_ratio") is not None else ""
        lines.append(
            f"| {r['target']} | {_fmt(r['seconds'])} | {r['peer']} | {_fmt(r['peer_seconds'])} "
            f"| {r['ratio']:.3f}×{cpu} | {goal} | {met} | "
            f"{_fmt(r.get('peak_rss_mb'), '.0f')} MB | {'; '.join(notes)} |"
        )
    return "\n".join(lines) + "\n"


def run_all(args: argparse.Namespace, out: Path, info: dict) -> int:
    t0 = time.perf_counter()
    repeats = str(args.repeats or 3)
    f21 = args.fraction if args.fraction < 1 else E21_FRACTION
    e21 = _child(["--target", "e21", "--fraction", repr(f21), "--repeats", repeats], out / "e21")
    e22_argv = ["--target", "e22", "--fraction", repr(args.e22_fraction), "--repeats", repeats]
    if args.exhaustive_result:
        e22_argv += ["--exhaustive-result", str(args.exhaustive_result)]
    e22 = _child(e22_argv, out / "e22")
    rows = _tier_rows(e21, "E.2.1 high band (1.67e9 freqs x 7.7k ts)", GOALS["e21"], "e21")
    rows += _tier_rows(e22, "E.2.2 exhaustive scan (5.67e10 freqs x 940k ts)", GOALS["e22"], "e22")
    ad = _adaptive_row(e22)
    if ad is not None:
        rows.append(ad)
    machine = {**info, "load_average_end": [round(x, 2) for x in os.getloadavg()]}
    report = {"machine": machine, "rows": rows, "total_seconds": time.perf_counter() - t0}
    (out / "targets.json").write_text(json.dumps(report, indent=1, default=str) + "\n")
    text = table(rows, machine)
    (out / "targets.md").write_text(text)
    print()
    print(text, end="")
    print(f"-> {out}/targets.md, {out}/targets.json ({report['total_seconds']:.0f} s)")
    return 0
