#!/usr/bin/env bash
# One odah dataset over a Slurm job array: each array task runs one shard on
# one GPU into its own folder; a dependent job merges them.
#   sbatch --array=1-8 docs/deploy/slurm-array.sh study.toml /scratch/$USER/dataset
#   sbatch --dependency=afterok:<array job id> --wrap \
#       "odah merge /scratch/$USER/dataset.shard*of8 --out /scratch/$USER/dataset"
#SBATCH --job-name=odah
#SBATCH --gres=gpu:1
#SBATCH --cpus-per-task=4
#SBATCH --time=12:00:00
set -euo pipefail
config=$1
out=$2
n=${SLURM_ARRAY_TASK_COUNT:?run as a job array (sbatch --array=1-N)}
i=${SLURM_ARRAY_TASK_ID:?}
# Rerunning a task (requeue, preemption) resumes its shard where it stopped.
odah pipeline "$config" --out "$out.shard${i}of${n}" --shard "$i/$n"
