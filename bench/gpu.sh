#!/usr/bin/env bash
# On a CUDA machine: the learner's figures in one file.
#   1. bench/update.py on the GPU: fp32, bf16 convs, bf16 all_but_outputs, each also under torch.compile;
#      per-phase GFLOP/s against the GPU's own matmul peak;
#   2. a 10-minute slice of configs/paper_lift.yaml (the paper's warm-up of 8,000 steps, then 600 s with
#      learning on) with the learner on CUDA and paper_lift's own schedule, and its projected wall time.
# It needs a CUDA build of torch in the venv (requirements.txt pins the version; on a GPU machine install
# the CUDA wheel of that version first) and exits with a message where no CUDA device is visible.
#   bash bench/gpu.sh [OUT_FILE]        (default: runs/gpu_bench.txt)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
out=${1:-runs/gpu_bench.txt}
"$PY" -c "import sys, torch; sys.exit(0 if torch.cuda.is_available() else \
'bench/gpu.sh: no CUDA device visible to torch ' + torch.__version__ + ' (torch.cuda.is_available() is False)')"
mkdir -p "$(dirname "$out")"
{
  echo "# bench/gpu.sh, $(date -u +%Y-%m-%dT%H:%M:%SZ), commit $(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>/dev/null || true
  "$PY" -c "import torch; print('torch', torch.__version__, 'CUDA', torch.version.cuda, torch.cuda.get_device_name())"
  echo; echo "## bench/update.py --device cuda --compile"
  "$PY" bench/update.py --device cuda --compile --updates 30
  echo; echo "## configs/paper_lift.yaml slice: 8,000 warm-up steps, then 600 s with learning on (CUDA learner)"
  "$PY" bench/train.py --device cuda --modes shipped --precisions "bf16 all_but_outputs" --learning-starts 8000 --seconds 600
} 2>&1 | tee "$out"
echo "figures written to $out"
