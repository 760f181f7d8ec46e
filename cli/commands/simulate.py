"""``fluxprobe simulate SCENE.json --output STREAM.npy``: the simulated lab, offline.

``fluxprobe simulate-array [SCENE] --nx 8 --ny 6 --exposure 0.02 --dead-time 50e-9 -o
ARRAY.zarr``: a simulated SPAD array (seed E.5) written as an array store.
"""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "simulate",
        help="generate a photon timestamp stream from a scene file",
        description="Simulate a scene (JSON/YAML, see scenes/ and docs/scenes.md) and write "
        "its int64 ticks to a .npy file, with a .json sidecar holding resolution_s, "
        "exposure_s and the scene.",
    )
    p.add_argument("scene", help="scene file (.json or .yaml)")
    p.add_argument("--output", "-o", required=True, help="output .npy file")
    p.add_argument("--seed", type=int, default=None, help="override the scene's seed")
    p.set_defaults(func=run)

    a = sub.add_parser(
        "simulate-array",
        help="simulate a SPAD array viewing a lab scene, write an array store",
        description="Simulate an nx×ny SPAD array (seed E.5): every pixel on one clock from "
        "t = 0, a non-paralyzable dead time per pixel; writes an array store (a scan store "
        "marked array.clock = common) for `fluxprobe image --dead-time`.",
    )
    a.add_argument(
        "scene", nargs="?", default="fan-passive",
        help="fan-passive (default: the fan in bright ambient light), or a lab scene "
        "(fan, bottle, a scene file)",
    )  # fmt: skip
    a.add_argument("--output", "-o", required=True, help="output store directory")
    a.add_argument("--nx", type=int, default=8, help="pixels per row (default 8)")
    a.add_argument("--ny", type=int, default=6, help="rows (default 6)")
    a.add_argument("--exposure", type=float, default=0.02, help="exposure in s (default 0.02)")
    a.add_argument(
        "--dead-time", type=float, default=50e-9, help="dead time per pixel in s (default 50e-9)"
    )
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--overwrite", action="store_true", help="replace an existing store")
    a.set_defaults(func=run_array)


def run_array(args: argparse.Namespace) -> int:
    from fluxprobe.errors import InputError
    from fluxprobe.probing.simulate.lab import lab_scene
    from fluxprobe.storage.array import simulate_array

    if args.nx < 1 or args.ny < 1:
        raise InputError(f"--nx and --ny must be positive, got {args.nx} x {args.ny}")
    lab = lab_scene(args.scene, seed=args.seed)
    path = simulate_array(
        args.output, nx=args.nx, ny=args.ny, exposure_s=args.exposure,
        dead_time_s=args.dead_time, lab=lab, seed=args.seed, overwrite=args.overwrite,
    )  # fmt: skip
    print(
        f"{args.nx}x{args.ny} SPAD array, {args.exposure:g} s, dead time {args.dead_time:g} s "
        f"-> {path}"
    )
    return 0


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    import numpy as np

    from fluxprobe.errors import InputError
    from fluxprobe.probing.simulate import load_scene, simulate

    out = Path(args.output)
    if out.suffix.lower() != ".npy":
        raise InputError(f"--output must end in .npy, got {args.output!r}")
    scene = load_scene(args.scene)
    stream = simulate(scene, seed=args.seed)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.save(out, stream.ticks)
    meta = {
        "resolution_s": stream.resolution_s,
        "exposure_s": stream.exposure_s,
        "n_timestamps": stream.n,
        "seed": scene.seed if args.seed is None else args.seed,
        "scene": scene.model_dump(mode="json"),
    }
    out.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n")
    print(
        f"{stream.n} timestamps over {stream.exposure_s:g} s at {stream.resolution_s:g} s "
        f"ticks -> {out}"
    )
    return 0
