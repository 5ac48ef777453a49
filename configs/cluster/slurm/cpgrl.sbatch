#!/bin/bash
# cpgrl on Slurm: router + learner on the first node, actors on the others.
# sbatch --nodes=3 configs/cluster/slurm/cpgrl.sbatch
# Checkpoints go to $RUN_DIR; on the time limit / preemption (USR1, 120 s before) the learner
# gets SIGINT, writes its checkpoint and the job requeues with --resume.
#SBATCH --job-name=cpgrl
#SBATCH --nodes=3
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=2
#SBATCH --time=04:00:00
#SBATCH --signal=B:USR1@120
#SBATCH --requeue
#SBATCH --output=cpgrl-%j.log
set -euo pipefail

# Knobs (environment): BIN, RUN_ID, RUN_DIR, ACTORS_PER_NODE, PORT, and LEARNER_ARGS for
# extra learner flags (e.g. LEARNER_ARGS="--iterations 500").
BIN=${BIN:-$PWD/target/release}
RUN_ID=${RUN_ID:-forward-cluster}
RUN_DIR=${RUN_DIR:-$PWD/runs/$RUN_ID}
ACTORS_PER_NODE=${ACTORS_PER_NODE:-2}
PORT=${PORT:-7447}
mapfile -t NODES < <(scontrol show hostnames "$SLURM_JOB_NODELIST")
HEAD=${NODES[0]}
ENDPOINT="tcp/${HEAD}:${PORT}"

# The router keeps the run's final policy in $RUN_DIR/store for robots started later.
srun --nodes=1 --ntasks=1 -w "$HEAD" --overlap \
  "$BIN/broker" --listen "tcp/0.0.0.0:${PORT}" --lease-ms 3000 --store "$RUN_DIR/store" &
ROUTER=$!

# shellcheck disable=SC2086 # LEARNER_ARGS is a list of flags
"$BIN/learner" serve --config configs/train/forward_cpu.toml --connect "$ENDPOINT" \
  --run "$RUN_ID" --out "$RUN_DIR" --resume --quiet ${LEARNER_ARGS:-} &
LEARNER=$!
trap 'kill -INT $LEARNER; wait $LEARNER; scontrol requeue $SLURM_JOB_ID' USR1

id=0
for node in "${NODES[@]:1}"; do
  for k in $(seq 1 "$ACTORS_PER_NODE"); do
    srun --nodes=1 --ntasks=1 -w "$node" --overlap \
      "$BIN/actor" --connect "$ENDPOINT" --run "$RUN_ID" --id "$id" --threads 1 --lease-ms 3000 &
    id=$((id + 1))
  done
done

wait $LEARNER
kill $ROUTER 2>/dev/null || true
