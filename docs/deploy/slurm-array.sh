#!/usr/bin/env bash
# One odah dataset over a Slurm job array: each array task runs one shard on
# one GPU into its own folder; a dependent job merges them.
#   sbatch --array=1-8 docs/deploy/slurm-array.sh study.toml /scratch/$USER/dataset
#   sbatch --dependency=afterok:<array job id> --wrap \
#       "odah merge /scratch/$USER/dataset.shard*of8 --out /scratch/$USER/dataset"
# odah runs on the node as installed, or from this repository's image
# (docs/deploy/README.md):
#   ODAH_SIF=/path/odah.sif           Apptainer/Singularity, with --nv
#   ODAH_PYXIS_IMAGE=registry#odah    Pyxis/enroot (srun --container-image)
#SBATCH --job-name=odah
#SBATCH --gres=gpu:1
#SBATCH --cpus-per-task=4
#SBATCH --time=12:00:00
set -euo pipefail
config=$1
out=$2
n=${SLURM_ARRAY_TASK_COUNT:?run as a job array (sbatch --array=1-N)}
i=${SLURM_ARRAY_TASK_ID:?}
# A node whose GPU driver odah cannot see fails here, at once, instead of
# rendering some 100x slower on lavapipe.
export ODAH_REQUIRE_GPU=true
export NVIDIA_DRIVER_CAPABILITIES=compute,graphics,utility
data=$(dirname "$(realpath -m "$out")")
conf=$(dirname "$(realpath "$config")")
if [ -n "${ODAH_SIF:-}" ]; then
    # --nv binds the driver's libraries; the Vulkan ICD file is not among
    # them on every Apptainer version, so it is bound where the host has it.
    binds=("$data" "$conf")
    for icd in /usr/share/vulkan/icd.d/nvidia_icd.json /etc/vulkan/icd.d/nvidia_icd.json; do
        [ -f "$icd" ] && binds+=("$icd")
    done
    odah() { apptainer exec --nv --bind "$(IFS=,; echo "${binds[*]}")" "$ODAH_SIF" odah "$@"; }
elif [ -n "${ODAH_PYXIS_IMAGE:-}" ]; then
    # enroot's NVIDIA hook reads NVIDIA_DRIVER_CAPABILITIES from the image
    # (the Dockerfile sets graphics) and from --container-env.
    odah() {
        srun --ntasks=1 --container-image="$ODAH_PYXIS_IMAGE" \
            --container-mounts="$data:$data,$conf:$conf" \
            --container-env=NVIDIA_DRIVER_CAPABILITIES,ODAH_REQUIRE_GPU odah "$@"
    }
fi
odah devices
# Rerunning a task (requeue, preemption) resumes its shard where it stopped.
odah pipeline "$config" --out "$out.shard${i}of${n}" --shard "$i/$n"
