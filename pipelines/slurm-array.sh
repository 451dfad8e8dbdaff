#!/bin/bash
# Reduce one archive across a Slurm job array, then merge the shards.
#
#   sbatch --array=1-8 pipelines/slurm-array.sh pipelines/broadband-seeing.toml /data/night1 /scratch/night1 [REDUCE OPTIONS]
#   sbatch --dependency=afterok:<array job id> --wrap \
#       "cmws merge /scratch/night1/shard-*-of-8 --out /scratch/night1/reduced"
#
# Each task reduces the stacks of its part of the archive (cut between stacks) with the whole
# archive's geometry and calibration, so the merged tables equal a single run's. A task whose
# products are complete is skipped on resubmission; a task killed mid-way leaves nothing behind.
#SBATCH --job-name=cmws-reduce
#SBATCH --cpus-per-task=2
#SBATCH --mem=2G
#SBATCH --time=01:00:00
set -euo pipefail
pipeline=$1
archive=$2
out=$3
shift 3
n=${SLURM_ARRAY_TASK_COUNT:?run as a job array}
i=${SLURM_ARRAY_TASK_ID:?run as a job array}
cmws --no-progress --threads "${SLURM_CPUS_PER_TASK:-2}" reduce "$pipeline" \
    --input "$archive" --shard "$i/$n" --out "$out/shard-$i-of-$n" "$@"
