#!/bin/bash
# A Slurm job array over one dataset: each task infers its shard of the pair list, then evaluates its shard
# of KITTI 2015; one job afterwards pools the shards' metrics. Submit with step 1 (--array=0-7, not 0-14:2):
# --shard auto takes index = SLURM_ARRAY_TASK_ID - SLURM_ARRAY_TASK_MIN and count = SLURM_ARRAY_TASK_COUNT.
#
#   sbatch docs/slurm-array.sh
#   sbatch --dependency=afterany:<jobid> --wrap \
#     'psmnet-cl eval-merge eval/shard-*.json --json eval/kitti2015.json'
#
#SBATCH --job-name=psmnet
#SBATCH --array=0-7
#SBATCH --cpus-per-task=8
#SBATCH --output=logs/psmnet-%A_%a.out
set -euo pipefail
mkdir -p disp eval

# --skip-existing: a resubmitted task leaves the disparities an earlier attempt wrote (they are written
# atomically; an empty or unreadable file is inferred again; it is not checked which weights or max
# disparity made it). eval-merge refuses to merge until every task's JSON is there (or --allow-partial).
psmnet-cl infer --weights pretrained_model_KITTI2015.tar --align-corners \
  --list pairs.txt --out-dir disp --format png --shard auto --skip-existing

psmnet-cl eval --dataset kitti2015 --root data_scene_flow --weights pretrained_model_KITTI2015.tar --align-corners \
  --shard auto --json "eval/shard-${SLURM_ARRAY_TASK_ID}.json"
