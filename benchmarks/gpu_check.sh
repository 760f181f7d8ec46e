#!/usr/bin/env bash
# The GPU check (issue 23, item 5): run it on a machine with a GPU, in a checkout with the
# project installed (.venv, or PYTHON=...), in ≤ 5 minutes.  It writes its figures to $OUT
# (default gpu-check-out/) and prints a markdown summary:
#   1. which OpenCL devices there are, and which one the engine takes (FLUXPROBE_OPENCL_DEVICE
#      defaults to "gpu" here);
#   2. the engine-equality tests on that device (OpenCL against the exact numpy reference,
#      and a daemon job with engine=opencl against the NUFFT engine);
#   3. E.2.1's high band (the first 1/10: 3 MHz–1 GHz at 0.1 s, 1.67·10⁸ frequencies ×
#      7.7k photons) on the GPU's direct sums against the CPU's NUFFT engine, in the same
#      run: seconds, and whether they find the same lines;
#   4. the fan image (24 × 15 pixels, 50 ms dwells) with --engine opencl against lattice.
# Nothing here is needed by CI; without a GPU step 1 says so and the rest runs on the CPU.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
FP=("$PY" -m fluxprobe.cli.main)
OUT=${OUT:-gpu-check-out}
mkdir -p "$OUT"
E21_FMAX=${E21_FMAX:-1e9}  # a dry run on a CPU: E21_FMAX=2e7
if [ -z "${FLUXPROBE_OPENCL_DEVICE+x}" ]; then  # the GPU if there is one, else the default
    FLUXPROBE_OPENCL_DEVICE=$("$PY" -c "import fluxprobe.probing.opencl as o
print('gpu' if any(d.kind == 'GPU' for d in o.list_devices()) else '')")
    export FLUXPROBE_OPENCL_DEVICE
fi
secs() {
    local t0=$EPOCHREALTIME
    "$@" >/dev/null
    "$PY" -c "print(f'{$EPOCHREALTIME - $t0:.2f}')"
}

echo "## GPU check — $(date -u +%FT%TZ), commit $(git rev-parse --short HEAD 2>/dev/null || echo ?)"
(nvidia-smi -L 2>/dev/null || echo "nvidia-smi: not found") | sed 's/^/    /'
"$PY" - <<'PY'
import fluxprobe.probing.opencl as o
for d in o.list_devices():
    print(f"    {d.label}: {d.kind}, {d.runtime}, fp64={d.fp64}")
ok = o.available()
print(f"engine device: {ok.device if ok else 'none: ' + ok.reason}")
PY

echo "### 1. engine equality on the device"
"$PY" -m pytest -q -p no:cacheprovider tests/probing/test_opencl.py tests/probing/test_engines.py \
    tests/server/test_opencl_job.py 2>&1 | tail -n 3 | sed 's/^/    /'

echo "### 2. E.2.1 high band to ${E21_FMAX} Hz: device direct sums against the CPU NUFFT engine"
"${FP[@]}" simulate probing/scenes/figure1.json --output "$OUT/figure1.npy" >/dev/null
band=(--band "3e6:${E21_FMAX}@0.1")
t_cpu=$(secs "${FP[@]}" probe "$OUT/figure1.npy" "${band[@]}" --engine nufft -q -o "$OUT/e21-nufft.json")
t_gpu=$(secs "${FP[@]}" probe "$OUT/figure1.npy" "${band[@]}" --engine opencl -q -o "$OUT/e21-opencl.json")
"$PY" - "$OUT" "$t_cpu" "$t_gpu" <<'PY'
import json, sys
out, t_cpu, t_gpu = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
a = json.load(open(f"{out}/e21-nufft.json"))
b = json.load(open(f"{out}/e21-opencl.json"))
fa = sorted(round(c["frequency"], 3) for c in a["components"])
fb = sorted(round(c["frequency"], 3) for c in b["components"])
print(f"| engine | seconds | components |\n|---|---|---|")
print(f"| nufft (CPU) | {t_cpu:.1f} | {len(fa)} |\n| opencl (device) | {t_gpu:.1f} | {len(fb)} |")
print(f"same lines: {fa == fb}; device/CPU time: {t_gpu / t_cpu:.2f}")
PY

echo "### 3. fan image, 24 x 15 at 50 ms: --engine opencl against lattice"
rm -rf "$OUT/fan-lattice.zarr" "$OUT/fan-opencl.zarr"
"${FP[@]}" scan --nx 24 --ny 15 --dwell 0.05 --fast --overwrite -o "$OUT/fan.zarr" -q >/dev/null
t_lat=$(secs "${FP[@]}" image "$OUT/fan.zarr" -o "$OUT/fan-lattice.zarr" --fundamentals 20e6,108 --engine lattice)
t_ocl=$(secs "${FP[@]}" image "$OUT/fan.zarr" -o "$OUT/fan-opencl.zarr" --fundamentals 20e6,108 --engine opencl)
echo "lattice (CPU) ${t_lat} s, opencl ${t_ocl} s"
"${FP[@]}" render "$OUT/fan-opencl.zarr" --fps 1e3 --frames 4 --scale 8 -o "$OUT/fan-opencl.png" >/dev/null
echo "frames: $OUT/fan-opencl.png"
