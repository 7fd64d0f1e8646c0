#!/usr/bin/env bash
# One experiment on a Slurm allocation: a worker on every node (one `srun`
# step), the master in the batch script itself, given every node as
# host:port from `scontrol show hostnames`.
#
#   sbatch --nodes=4 deploy/slurm/tolman.sbatch --preset esn-fi-vickrey --runs 11
#
# Every argument goes to `master run` (see `master run --help`). The binaries
# and the token must be on a filesystem all nodes see:
#   TOLMAN_BIN         folder holding `master`, `worker`, `worker-health`
#                      (default: target/release of the submit directory)
#   TOLMAN_TOKEN_FILE  the shared worker token, readable only by you
#                      (default: $HOME/.config/tolman/worker-token)
#   TOLMAN_PORT        the workers' port (default 50051)
#   TOLMAN_OUT         results folder (default: results-$SLURM_JOB_ID)
#   TOLMAN_WAIT        seconds to wait for every worker to serve (default 120)
#
#SBATCH --job-name=tolman
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --exclusive
#SBATCH --time=04:00:00
#SBATCH --output=tolman-%j.out
set -euo pipefail

: "${SLURM_JOB_ID:?run this script with sbatch (or inside salloc)}"
bin=${TOLMAN_BIN:-${SLURM_SUBMIT_DIR:-$PWD}/target/release}
token=${TOLMAN_TOKEN_FILE:-$HOME/.config/tolman/worker-token}
port=${TOLMAN_PORT:-50051}
out=${TOLMAN_OUT:-results-$SLURM_JOB_ID}
wait_secs=${TOLMAN_WAIT:-120}

for b in master worker worker-health; do
  [ -x "$bin/$b" ] || { echo "tolman.sbatch: $bin/$b is missing (set TOLMAN_BIN)" >&2; exit 2; }
done
[ -r "$token" ] || { echo "tolman.sbatch: cannot read the token $token (set TOLMAN_TOKEN_FILE)" >&2; exit 2; }

mapfile -t hosts < <(scontrol show hostnames "$SLURM_JOB_NODELIST")
workers=$(printf "%s:$port," "${hosts[@]}")
workers=${workers%,}
echo "tolman.sbatch: job $SLURM_JOB_ID, workers $workers"

# One worker per node, each on all of that node's CPUs. They bind every
# interface, which the worker allows only because the token is given.
srun --nodes="${#hosts[@]}" --ntasks-per-node=1 --kill-on-bad-exit=0 \
  "$bin/worker" --listen "0.0.0.0:$port" --token-file "$token" &
workers_step=$!
trap 'kill "$workers_step" 2>/dev/null || true; wait "$workers_step" 2>/dev/null || true' EXIT

# Wait until every worker answers its health check (SERVING).
deadline=$((SECONDS + wait_secs))
for h in "${hosts[@]}"; do
  until "$bin/worker-health" --addr "$h:$port" --token-file "$token" >/dev/null 2>&1; do
    if ! kill -0 "$workers_step" 2>/dev/null; then
      echo "tolman.sbatch: the worker step ended before $h:$port served" >&2
      exit 1
    fi
    if [ "$SECONDS" -ge "$deadline" ]; then
      echo "tolman.sbatch: $h:$port did not serve within ${wait_secs}s" >&2
      exit 1
    fi
    sleep 1
  done
done

"$bin/master" run --workers "$workers" --token-file "$token" --out "$out" "$@"
