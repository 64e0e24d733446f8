#!/usr/bin/env bash
# Runs the thesis's parameter sweep on a Slurm cluster as a job array: task I runs shard I/N of
# the grid into OUT/shard-I. N is given on the command line, not taken from the array, so that
# one failed task can be run again alone with the same N:
#
#   jobid=$(sbatch --parsable --array=1-20 learner/examples/slurm/sweep.sbatch \
#       /data/corpus_two /scratch/sweep 20)
#   # the merge and report, once every task has ended well:
#   sbatch --dependency=afterok:$jobid --wrap \
#       'tiltscan-learn sweep merge --out /scratch/sweep/merged /scratch/sweep/shard-*'
#   # task 7 failed, was pre-empted or reached its time limit (the SIGTERM lets its runs in
#   # progress finish and be written): run it again alone; it resumes from its results.jsonl
#   sbatch --array=7 learner/examples/slurm/sweep.sbatch /data/corpus_two /scratch/sweep 20
#   # (a failed task leaves the afterok merge pending for good: scancel it and submit the
#   # merge again once the task has ended well)
#
# Array ids are the shard numbers, 1 to N (an id outside them is refused before any work; a
# shard that takes no feature setting, with N above the grid's number of them, ends at once
# without failing, and the merge does not need it). The
# shards are deterministic (feature setting i goes to shard i mod N + 1). Every shard prepares
# the corpus itself (a minute or less) and computes only its own feature settings. Task 1 also
# computes and writes the default run (the thesis's settings, about 100 MB for corpus two)
# beside its results, once for the whole sweep, so it takes one run of the method longer than
# the others; tasks 2..N write none, and the merge copies shard 1's (shard folders of an earlier
# version, with a run in each, merge as before). With shard 1's run.json gone (removed), the
# merge is refused before writing anything: run task 1 again (its runs are done, so it only
# writes the run) and merge again. To use more or fewer nodes, change --array and N together;
# keep N the same for every task of one sweep (a shard folder refuses a sweep with another
# shard). A task requeued while its old run still writes the folder (on another node, sharing
# the file system) is refused with that run's pid instead of appending beside it: run it again
# once the old one has ended. This needs file locks (flock) on the shared file system.
#
#SBATCH --job-name=tiltscan-sweep
#SBATCH --cpus-per-task=8
#SBATCH --mem=4G
#SBATCH --time=08:00:00
#SBATCH --output=tiltscan-sweep-%A_%a.log
#SBATCH --requeue
set -euo pipefail

usage="usage: sbatch --array=1-N sweep.sbatch CORPUS OUT N [GRID]"
corpus=${1:?$usage}
out=${2:?$usage}
count=${3:?$usage}
grid=${4:-}
learn=${TILTSCAN_LEARN:-tiltscan-learn}

index=${SLURM_ARRAY_TASK_ID:?run this with sbatch --array=1-N (SLURM_ARRAY_TASK_ID is not set)}
if ! [[ $count =~ ^[1-9][0-9]*$ ]]; then
    echo "sweep.sbatch: N must be the number of shards, 1 or more, not '$count'; $usage" >&2
    exit 2
fi
if ! [[ $index =~ ^[0-9]+$ ]] || ((index < 1 || index > count)); then
    echo "sweep.sbatch: array task $index is not a shard of 1..$count: use --array with ids 1 to $count" >&2
    exit 2
fi
threads=${SLURM_CPUS_PER_TASK:-1}

args=(sweep "$corpus" --out "$out/shard-$index" --shard "$index/$count" --threads "$threads")
if [ -n "$grid" ]; then
    args+=(--grid "$grid")
fi
echo "shard $index/$count on $(uname -n), $threads threads: $learn ${args[*]}"
exec "$learn" "${args[@]}"
