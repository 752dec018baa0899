#!/usr/bin/env bash
# One array task of scripts/slurm/submit-render: renders its share of the passes as a partial.
#SBATCH --cpus-per-task=2
set -euo pipefail
k=${SLURM_ARRAY_TASK_ID:?not an array task}
n=$DERMA_PARTS p=$DERMA_PASSES
a=$(( k * p / n + 1 )); b=$(( (k + 1) * p / n ))
part=$DERMA_OUT/part-$k.exr ckpt=$DERMA_OUT/part-$k.ckpt
resume=()
[[ -f $ckpt ]] && resume=(--resume "$ckpt")
exec "$DERMA_BIN" render "$DERMA_SCENE" --set 'ppm.radius_schedule="pass"' --passes "$a..$b" \
  --partial "$part" --checkpoint "$ckpt" --checkpoint-every 4 "${resume[@]}"
