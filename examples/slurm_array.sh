#!/usr/bin/env bash
# corplex on a Slurm array: each array task profiles one shard of a corpus,
# then one dependent job merges the shard profiles into the metrics of the
# whole corpus (identical to one `corplex analyze` over it).
#
#   N=64
#   jid=$(sbatch --parsable --array=0-$((N - 1)) examples/slurm_array.sh SPEC OUT [ANALYZE_FLAGS...])
#   sbatch --dependency=afterok:$jid examples/slurm_array.sh --merge OUT [MERGE_FLAGS...]
#
# Task I of N (N = SLURM_ARRAY_TASK_COUNT, I = SLURM_ARRAY_TASK_ID minus
# SLURM_ARRAY_TASK_MIN, so the array may start at 1) runs
#   corplex analyze SPEC --shard I/N --profile-out OUT/shards/I.json --threads $SLURM_CPUS_PER_TASK
# The merge step runs
#   corplex merge OUT/shards/*.json --out OUT --profile-out OUT/profile.json
# and writes OUT/metrics.{csv,json,md}; it fails (exit 2) while a shard is
# missing. The script is plain bash: without sbatch, set the SLURM_ARRAY_*
# variables by hand and run it once per task, then with --merge.
# CORPLEX names the binary (default: corplex on PATH).
#
#SBATCH --job-name=corplex-shard
#SBATCH --array=0-63
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
#SBATCH --time=01:00:00
#SBATCH --output=corplex-shard-%A_%a.log

set -euo pipefail

corplex=${CORPLEX:-corplex}
usage="usage: $0 SPEC OUT [ANALYZE_FLAGS...] (as array task) | $0 --merge OUT [MERGE_FLAGS...]"

if [[ ${1:-} == --merge ]]; then
    [[ $# -ge 2 ]] || { echo "$usage" >&2; exit 2; }
    out=$2
    shift 2
    shopt -s nullglob
    profiles=("$out"/shards/*.json)
    if [[ ${#profiles[@]} -eq 0 ]]; then
        echo "$0: no shard profiles in $out/shards" >&2
        exit 2
    fi
    exec "$corplex" merge -q "${profiles[@]}" --out "$out" --profile-out "$out/profile.json" "$@"
fi

[[ $# -ge 2 ]] || { echo "$usage" >&2; exit 2; }
spec=$1
out=$2
shift 2
: "${SLURM_ARRAY_TASK_ID:?not an array task (set SLURM_ARRAY_TASK_ID, or submit with sbatch --array)}"
: "${SLURM_ARRAY_TASK_COUNT:?SLURM_ARRAY_TASK_COUNT is not set}"
min=${SLURM_ARRAY_TASK_MIN:-0}
max=${SLURM_ARRAY_TASK_MAX:-$((min + SLURM_ARRAY_TASK_COUNT - 1))}
count=$SLURM_ARRAY_TASK_COUNT
if [[ $((max - min + 1)) -ne $count ]]; then
    echo "$0: the array must be one range (--array=A-B), not $count tasks over $min-$max" >&2
    exit 2
fi
index=$((SLURM_ARRAY_TASK_ID - min))
mkdir -p "$out/shards"
threads=()
if [[ -n ${SLURM_CPUS_PER_TASK:-} ]]; then
    threads=(--threads "$SLURM_CPUS_PER_TASK")
fi
exec "$corplex" analyze -q "$spec" --shard "$index/$count" \
    --profile-out "$out/shards/$index.json" "${threads[@]}" "$@"
