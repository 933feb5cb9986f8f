#!/usr/bin/env bash
# The GPU measurements of docs/gpu.md in one command: the cuda-marked tests, then
# `sphstereo bench` at 640 and 1600 ERP (raft_large, random weights: speed and
# memory; raft_small with the shared pretrained weights: accuracy against the
# fp32 20-iteration recipe). Sized for about 8 minutes (15 at most: each step
# has a time limit) on one data-centre GPU with 16 cores and no internet.
#
# Usage: scripts/gpu_bench.sh [OUT_DIR]        (default: out/gpu; OUT_DIR is created)
# Environment:
#   SPHSTEREO_PYTHON   a Python that already has requirements.txt installed: used
#                      as is (no set-up); otherwise scripts/bootstrap.sh makes .venv
#                      (that needs the package registries or a local wheel folder
#                      through PIP_FIND_LINKS).
#   RAFT_SMALL_WEIGHTS the pretrained raft_small file (default: ../shared/models/
#                      raft-small.pth beside the checkout, else shared/models/ inside it).
# Writes into OUT_DIR: cuda_tests.txt, bench_speed.{txt,json}, bench_compile.{txt,json},
# bench_accuracy.{txt,json}. Exit status: 0 if every step passed, 1 otherwise, 3
# without a CUDA device.
set -uo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${1:-$root/out/gpu}"
mkdir -p "$out"
cd "$root"

if [ -n "${SPHSTEREO_PYTHON:-}" ]; then
  py="$SPHSTEREO_PYTHON"
else
  bash "$root/scripts/bootstrap.sh" || { echo "[gpu_bench] set-up failed" >&2; exit 1; }
  py="$root/.venv/bin/python"
fi
export PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}"
export TORCHINDUCTOR_CACHE_DIR="${TORCHINDUCTOR_CACHE_DIR:-/tmp/sphstereo_inductor}"

weights="${RAFT_SMALL_WEIGHTS:-}"
for candidate in "$root/../shared/models/raft-small.pth" "$root/shared/models/raft-small.pth"; do
  if [ -z "$weights" ] && [ -f "$candidate" ]; then weights="$candidate"; fi
done

if ! "$py" -c 'import sys, torch; sys.exit(0 if torch.cuda.is_available() else 1)'; then
  echo "[gpu_bench] no CUDA device (torch.cuda.is_available() is False): nothing to measure" >&2
  exit 3
fi

failed=0
step() {  # step NAME TIMEOUT_S LOG COMMAND...
  local name="$1" limit="$2" log="$3"; shift 3
  echo "[gpu_bench] $name (at most ${limit} s) -> $log"
  local start=$SECONDS
  timeout "$limit" "$@" >>"$log" 2>&1
  local rc=$?
  echo "[gpu_bench] $name: exit $rc after $((SECONDS - start)) s" | tee -a "$log"
  [ "$rc" -eq 0 ] || failed=1
}

{
  date --iso-8601=seconds
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv 2>&1 || true
  "$py" -c 'import torch; print("torch", torch.__version__, "CUDA", torch.version.cuda,
                                 torch.cuda.get_device_name(0))'
  echo "raft_small weights: ${weights:-not found}"
} >"$out/cuda_tests.txt" 2>&1

# 1. GPU against CPU, per precision; options; CUDA graphs; 1600 x 1600 memory.
step 'cuda tests' 200 "$out/cuda_tests.txt" \
  "$py" -m pytest -m cuda -q -rs test/device/test_device_pipeline_cuda.py

bench=("$py" -m sphstereo_ros.cli bench --device cuda --fisheye 1280)
# 2. Speed and memory: the published recipe beside the device path and one option
#    changed at a time; raft_large with random weights (timing only).
step 'bench speed' 300 "$out/bench_speed.txt" \
  "${bench[@]}" --erp 640 1600 --backend raft_large --baseline --no-accuracy \
  --warmup 3 --runs 10 --json "$out/bench_speed.json" \
  --variant fp32:precision=fp32 --variant fp16:precision=fp16 --variant bf16:precision=bf16 \
  --variant fp16-channels-last:precision=fp16,channels_last=on \
  --variant fp16-graphs:precision=fp16,cuda_graphs=on \
  --variant fp16-lowmem:precision=fp16,corr=lowmem \
  --variant fp16-8-iterations:precision=fp16,iterations=8 \
  --variant fp16-no-cudnn-benchmark:precision=fp16,cudnn_benchmark=off
# 3. torch.compile (its compilation time is not part of the timed runs).
step 'bench compile' 240 "$out/bench_compile.txt" \
  "${bench[@]}" --erp 1600 --backend raft_large --no-accuracy --warmup 3 --runs 10 \
  --json "$out/bench_compile.json" \
  --variant fp16:precision=fp16 \
  --variant fp16-compile:precision=fp16,compile=on \
  --variant fp16-compile-graphs:precision=fp16,compile=on,cuda_graphs=on
# 4. Accuracy on rendered scenes with ground truth: the same pretrained weights in
#    the recipe (fp32, 20 iterations) and in each mode; 'MAE to baseline' and the
#    MAE against ground truth are the figures of the 0.05 px criterion.
if [ -n "$weights" ]; then
  step 'bench accuracy' 180 "$out/bench_accuracy.txt" \
    "${bench[@]}" --erp 1600 --backend raft_small --weights "$weights" --baseline \
    --frames 3 --warmup 1 --runs 3 --json "$out/bench_accuracy.json" \
    --variant fp32:precision=fp32 --variant fp16:precision=fp16 --variant bf16:precision=bf16 \
    --variant fp16-8-iterations:precision=fp16,iterations=8
else
  echo "[gpu_bench] accuracy skipped: no raft_small weights (set RAFT_SMALL_WEIGHTS)" \
    | tee "$out/bench_accuracy.txt"
  failed=1
fi
echo "[gpu_bench] done: results in $out"
exit "$failed"
