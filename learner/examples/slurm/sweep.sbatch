#!/usr/bin/env bash
# Runs the thesis's parameter sweep on a Slurm cluster as a job array: task I of N runs shard
# I/N of the grid into its own folder, and a last job merges the shards and writes the report.
#
#   sbatch --array=1-20 learner/examples/slurm/sweep.sbatch /data/corpus_two /scratch/sweep
#   # when every task has finished (or chain it with --dependency=afterok:JOBID):
#   tiltscan-learn sweep merge --out /scratch/sweep/merged /scratch/sweep/shard-*
#
# The shards are deterministic (feature setting i goes to shard i mod N + 1), so a failed or
# pre-empted task is simply run again with the same index: it resumes from its
# results.jsonl. Every shard prepares the corpus itself (a minute or less) and computes only
# its own feature settings. Change --array and nothing else to use more or fewer nodes; keep N
# the same for all tasks of one sweep (a folder refuses a sweep with another shard). A task
# requeued while its old run still writes the folder (on another node, sharing the file
# system) is refused with that run's pid instead of appending beside it: run it again once
# the old one has ended. This needs file locks (flock) on the shared file system.
#
#SBATCH --job-name=tiltscan-sweep
#SBATCH --cpus-per-task=8
#SBATCH --mem=4G
#SBATCH --time=08:00:00
#SBATCH --output=tiltscan-sweep-%A_%a.log
#SBATCH --requeue
set -euo pipefail

corpus=${1:?usage: sbatch --array=1-N sweep.sbatch CORPUS OUT [GRID]}
out=${2:?usage: sbatch --array=1-N sweep.sbatch CORPUS OUT [GRID]}
grid=${3:-}
learn=${TILTSCAN_LEARN:-tiltscan-learn}

index=${SLURM_ARRAY_TASK_ID:?run this with sbatch --array=1-N}
count=${SLURM_ARRAY_TASK_COUNT:?run this with sbatch --array=1-N}
threads=${SLURM_CPUS_PER_TASK:-1}

args=(sweep "$corpus" --out "$out/shard-$index" --shard "$index/$count" --threads "$threads")
if [ -n "$grid" ]; then
    args+=(--grid "$grid")
fi
echo "shard $index/$count on $(hostname), $threads threads: $learn ${args[*]}"
exec "$learn" "${args[@]}"
