"""``fluxprobe simulate SCENE.json --output STREAM.npy``: the simulated lab, offline."""

from __future__ import annotations


def register(sub) -> None:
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


def run(args) -> int:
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
