#!/usr/bin/env bash
# A SLURM job array for the experiments of mfp: one array task per shard of the trials, then
# one merge job that waits for every task and combines the parts into the whole run.
#
# Two ways to use it, from the repository root after `cargo build --release -p mfp`:
#
#   scripts/slurm_array.sh            submits the array (--array=0-(N-1)) and the merge job
#                                     (--dependency=afterok on the array) and prints both ids;
#   sbatch scripts/slurm_array.sh     submits the array alone, with N = 8 from the #SBATCH line
#                                     below; merge afterwards with `scripts/slurm_array.sh merge`
#                                     (or the `mfp merge` line this script prints).
#
# Array task I runs `$MFP_BIN $MFP_COMMAND --shard I/N --out $MFP_PARTS/I --resume`: slice I of
# the trials of every experiment, stored as each trial finishes. `--resume` makes a requeued or
# preempted task keep the trials it had finished. The merge job runs
# `$MFP_BIN merge --out $MFP_OUT $MFP_PARTS/0 ... $MFP_PARTS/(N-1)`. Every trial is seeded by
# the run's seed and its own index alone, so the merged metrics.json and figures are
# byte-identical to those of the same command run unsharded on one machine.
#
# Settings (environment variables; the defaults in brackets):
#   MFP_SHARDS   N, the number of shards [8]
#   MFP_BIN      the release binary [target/release/mfp]
#   MFP_COMMAND  the run, without --shard/--out, split at spaces [reproduce --full]; e.g.
#                "cartpole --full", "gridworld --full", "gridworld --irl --full",
#                "grasp --seeds 10", and any of them with "--config my.toml"
#   MFP_PARTS    the folder of the parts [parts]
#   MFP_OUT      the folder of the merged run [results/full]
#   MFP_DRY_RUN  1: print the commands instead of running or submitting them [0]
#
# The #SBATCH lines set the array and the resources of one task; edit them for your cluster
# (a task of `reproduce --full` at N = 8 runs about an eighth of the full run's trials).
# Options given to sbatch on its command line override them.
#
#SBATCH --job-name=mfp-shard
#SBATCH --array=0-7
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
#SBATCH --time=04:00:00
#SBATCH --output=mfp-shard-%A_%a.log

set -euo pipefail

MFP_SHARDS="${MFP_SHARDS:-8}"
MFP_BIN="${MFP_BIN:-target/release/mfp}"
MFP_COMMAND="${MFP_COMMAND:-reproduce --full}"
MFP_PARTS="${MFP_PARTS:-parts}"
MFP_OUT="${MFP_OUT:-results/full}"
MFP_DRY_RUN="${MFP_DRY_RUN:-0}"

die() {
    echo "slurm_array.sh: $*" >&2
    exit 1
}

# Runs "$@", or prints it (one shell-quoted line) under MFP_DRY_RUN=1.
run() {
    if [[ "$MFP_DRY_RUN" == 1 ]]; then
        local line
        line="$(printf '%q ' "$@")"
        echo "${line% }"
    else
        "$@"
    fi
}

[[ "$MFP_SHARDS" =~ ^[1-9][0-9]*$ ]] || die "MFP_SHARDS must be a whole number ≥ 1, not '$MFP_SHARDS'"
read -r -a command <<<"$MFP_COMMAND"
[[ ${#command[@]} -gt 0 ]] || die "MFP_COMMAND is empty"

# The part folders of N shards, in shard order, into the array `parts`.
part_list() {
    parts=()
    local i
    for ((i = 0; i < $1; i++)); do
        parts+=("$MFP_PARTS/$i")
    done
}
part_list "$MFP_SHARDS"

# One array task: shard SLURM_ARRAY_TASK_ID of N.
shard_task() {
    local i="$1" n="$2"
    [[ "$i" =~ ^[0-9]+$ && "$i" -lt "$n" ]] || die "task $i is not a shard of 0..$((n - 1))"
    [[ -x "$MFP_BIN" || "$MFP_DRY_RUN" == 1 ]] || die "no binary at $MFP_BIN (cargo build --release -p mfp)"
    run "$MFP_BIN" "${command[@]}" --shard "$i/$n" --out "$MFP_PARTS/$i" --resume
}

merge() {
    [[ -x "$MFP_BIN" || "$MFP_DRY_RUN" == 1 ]] || die "no binary at $MFP_BIN (cargo build --release -p mfp)"
    run "$MFP_BIN" merge --out "$MFP_OUT" "${parts[@]}"
}

if [[ -n "${SLURM_ARRAY_TASK_ID:-}" ]]; then
    # Inside an array task. The array must be 0-(N-1): with `sbatch` alone N is the array's
    # size, so the #SBATCH --array line and MFP_SHARDS cannot disagree unnoticed.
    cd "${SLURM_SUBMIT_DIR:-.}"
    n="${SLURM_ARRAY_TASK_COUNT:-$MFP_SHARDS}"
    if [[ -n "${SLURM_ARRAY_TASK_MIN:-}" && "${SLURM_ARRAY_TASK_MIN}" != 0 ]] ||
        [[ -n "${SLURM_ARRAY_TASK_MAX:-}" && "${SLURM_ARRAY_TASK_MAX}" != $((n - 1)) ]]; then
        die "the array must be 0-$((n - 1)), one task per shard (it is ${SLURM_ARRAY_TASK_MIN}-${SLURM_ARRAY_TASK_MAX})"
    fi
    part_list "$n"
    shard_task "$SLURM_ARRAY_TASK_ID" "$n"
    if [[ "$SLURM_ARRAY_TASK_ID" == 0 ]]; then
        echo "when every task has finished: $MFP_BIN merge --out $MFP_OUT ${parts[*]}" >&2
    fi
    exit 0
fi

case "${1:-submit}" in
    merge)
        # The merge job (or a merge by hand once the array has finished).
        cd "${SLURM_SUBMIT_DIR:-.}"
        merge
        ;;
    submit)
        # Submit the array, then the merge job that runs when every task has succeeded.
        script="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)/$(basename "${BASH_SOURCE[0]}")"
        exports="ALL,MFP_SHARDS=$MFP_SHARDS,MFP_BIN=$MFP_BIN,MFP_PARTS=$MFP_PARTS,MFP_OUT=$MFP_OUT"
        if [[ "$MFP_DRY_RUN" == 1 ]]; then
            array_id="ARRAY_JOB_ID"
            run sbatch --parsable --array="0-$((MFP_SHARDS - 1))" --export="$exports" "$script"
        else
            command -v sbatch >/dev/null || die "sbatch not found: run this on a SLURM login node"
            # MFP_COMMAND travels in the environment (--export=ALL): it holds spaces.
            array_id="$(MFP_COMMAND="$MFP_COMMAND" sbatch --parsable \
                --array="0-$((MFP_SHARDS - 1))" --export="$exports" "$script")"
            array_id="${array_id%%;*}"
        fi
        run sbatch --parsable --job-name=mfp-merge --dependency="afterok:$array_id" \
            --export="$exports" --output=mfp-merge-%j.log \
            --wrap="cd $(printf '%q' "$PWD") && $(printf '%q' "$script") merge"
        echo "submitted: array $array_id ($MFP_SHARDS shards of '$MFP_COMMAND' into $MFP_PARTS/), then a merge into $MFP_OUT" >&2
        ;;
    *)
        die "usage: scripts/slurm_array.sh [submit | merge]  (or: sbatch scripts/slurm_array.sh)"
        ;;
esac
