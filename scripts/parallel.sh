#!/usr/bin/env bash
# The shards of an mfp run on one machine, several at a time, then the merge: the single-host
# counterpart of scripts/slurm_array.sh.
#
# Usage, from the repository root after `cargo build --release -p mfp`:
#
#   scripts/parallel.sh [N [JOBS]]
#
# runs `$MFP_BIN $MFP_COMMAND --shard I/N --out $MFP_PARTS/I --resume` for I = 0 .. N-1, JOBS of
# them at a time (xargs -P), and then `$MFP_BIN merge --out $MFP_OUT $MFP_PARTS/0 ...`. The
# merged metrics.json and figures are byte-identical to those of the same command run
# unsharded: every trial is seeded by the run's seed and its own index alone, never by its
# shard or thread. Stopped half way, the same call again resumes every shard (`--resume` keeps
# the trials each part had finished) and merges.
#
# Each shard runs its trials on RAYON_NUM_THREADS threads, by default the machine's cores
# divided by JOBS (at least 1), so JOBS shards together use every core once.
#
# Settings (arguments, then environment variables; the defaults in brackets):
#   N            the number of shards [MFP_SHARDS, or 4]
#   JOBS         shards run at once [MFP_JOBS, or N]
#   MFP_BIN      the release binary [target/release/mfp]
#   MFP_COMMAND  the run, without --shard/--out, split at spaces [reproduce --full]; e.g.
#                "cartpole --full", "gridworld --irl --full", "grasp --seeds 10", and any of
#                them with "--config my.toml"
#   MFP_PARTS    the folder of the parts [parts]
#   MFP_OUT      the folder of the merged run [results/full]
#   MFP_DRY_RUN  1: print the commands instead of running them [0]

set -euo pipefail

N="${1:-${MFP_SHARDS:-4}}"
JOBS="${2:-${MFP_JOBS:-$N}}"
MFP_BIN="${MFP_BIN:-target/release/mfp}"
MFP_COMMAND="${MFP_COMMAND:-reproduce --full}"
MFP_PARTS="${MFP_PARTS:-parts}"
MFP_OUT="${MFP_OUT:-results/full}"
MFP_DRY_RUN="${MFP_DRY_RUN:-0}"

die() {
    echo "parallel.sh: $*" >&2
    exit 1
}

[[ "$N" =~ ^[1-9][0-9]*$ ]] || die "N must be a whole number ≥ 1, not '$N'"
[[ "$JOBS" =~ ^[1-9][0-9]*$ ]] || die "JOBS must be a whole number ≥ 1, not '$JOBS'"
read -r -a command <<<"$MFP_COMMAND"
[[ ${#command[@]} -gt 0 ]] || die "MFP_COMMAND is empty"
[[ -x "$MFP_BIN" || "$MFP_DRY_RUN" == 1 ]] || die "no binary at $MFP_BIN (cargo build --release -p mfp)"

cores="$(nproc 2>/dev/null || echo 1)"
threads=$((cores / JOBS))
export RAYON_NUM_THREADS="${RAYON_NUM_THREADS:-$((threads > 0 ? threads : 1))}"

parts=()
for ((i = 0; i < N; i++)); do
    parts+=("$MFP_PARTS/$i")
done

# The shards: xargs hands each index to one `bash -c`, which runs (or prints) that shard's
# command; a failed shard makes xargs exit non-zero, and `set -e` stops before the merge.
shard='i="$1"; shift; cmd=("$@" --shard "$i/'"$N"'" --out "'"$MFP_PARTS"'/$i" --resume)
if [[ "'"$MFP_DRY_RUN"'" == 1 ]]; then line="$(printf "%q " "${cmd[@]}")"; echo "${line% }";
else "${cmd[@]}"; fi'
seq 0 $((N - 1)) | xargs -P "$JOBS" -I{} bash -c "$shard" shard {} "$MFP_BIN" "${command[@]}"

# The same with GNU parallel (which also keeps a log and can resume a list of jobs):
#   parallel -j "$JOBS" --halt now,fail=1 "$MFP_BIN" "${command[@]}" \
#       --shard {}/"$N" --out "$MFP_PARTS"/{} --resume ::: $(seq 0 $((N - 1)))

if [[ "$MFP_DRY_RUN" == 1 ]]; then
    line="$(printf '%q ' "$MFP_BIN" merge --out "$MFP_OUT" "${parts[@]}")"
    echo "${line% }"
else
    "$MFP_BIN" merge --out "$MFP_OUT" "${parts[@]}"
fi
