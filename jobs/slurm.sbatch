#!/bin/bash
# Slurm job: one rank per socket, threads fill it. Edit the resources and the dataset.
#SBATCH --job-name=brickcast
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=2
#SBATCH --cpus-per-task=16
#SBATCH --time=00:30:00
set -euo pipefail
echo "brickcast $(git -C "$SLURM_SUBMIT_DIR" rev-parse --short HEAD 2>/dev/null) on $SLURM_JOB_NUM_NODES nodes, $SLURM_NTASKS ranks x $SLURM_CPUS_PER_TASK threads"
srun "$SLURM_SUBMIT_DIR/target/release/brickcast" render "${DATASET:-demo}" --resolution "${RES:-2048}" -o "${OUT:-render.png}"
