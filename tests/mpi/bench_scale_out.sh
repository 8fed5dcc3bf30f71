#!/usr/bin/env bash
# The scale-out cost model's inputs, measured on this machine in one run (a benchmark: it
# prints figures and writes JSON; nothing here passes or fails on speed). Each pair runs side by
# side, alternating, ROUNDS times; medians are reported.
#   1. `sieve eval` of the 14-task grid: one process with 1 worker, `mpirun -np 2` with 1 worker
#      per rank, one process with 2 workers (same JSON checked)
#   2. BC steps: one process on 1 and on 2 threads, and 2 ranks of 1 thread (per-step time, the
#      gradients' all-gather per step and its bytes; the same final.ckpt checked)
#   3. GRPO iterations of configs/grpo_default.json from the shipped policy: one process with 2
#      workers and 2 ranks of 1 worker (rollout, update and the ranks' sharing of rollouts)
# Usage: tests/mpi/bench_scale_out.sh BUILD_DIR [OUT.json]   (ROUNDS=3, EPISODES=10 per task)
set -euo pipefail
B=$(readlink -f "${1:-build}")
OUT=${2:-/tmp/sieve_scale_out.json}
S=$B/sieve
ROUNDS=${ROUNDS:-3}
EPISODES=${EPISODES:-10}
export SIEVE_HOME=${SIEVE_HOME:-$(pwd)} OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
MPI=(mpirun --bind-to none -np 2)
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
shipped=$SIEVE_HOME/models/default.ckpt
now() { date +%s.%N; }
timed() {  # timed NAME CMD...: wall seconds appended to $TMP/NAME.t
  local n=$1; shift
  local t0; t0=$(now)
  "$@" > "$TMP/$n.log" 2>&1 || { echo "$n failed: $(tail -5 "$TMP/$n.log")" >&2; exit 1; }
  awk -v a="$(now)" -v b="$t0" "BEGIN {print a - b}" >> "$TMP/$n.t"
}
median() { sort -g "$TMP/$1.t" | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2] + a[NR/2+1]) / 2}'; }

echo "1. sieve eval, 14 tasks x $EPISODES episodes, $ROUNDS rounds"
grid=(eval --model "$shipped" --suite all --episodes "$EPISODES" --keep 0.5)
for r in $(seq 1 "$ROUNDS"); do
  timed eval_w1 "$S" "${grid[@]}" --workers 1 --json "$TMP/w1.json"
  timed eval_np2 "${MPI[@]}" "$S" "${grid[@]}" --workers 1 --json "$TMP/np2.json"
  timed eval_w2 "$S" "${grid[@]}" --workers 2 --json "$TMP/w2.json"
done
cmp -s "$TMP/w1.json" "$TMP/np2.json" && cmp -s "$TMP/w1.json" "$TMP/w2.json" && same_eval=true || same_eval=false

echo "2. BC steps"
"$S" demos --suite drawer-close,hammer --episodes 4 --workers 2 --out "$TMP/d" > /dev/null 2>&1
BC_STEPS=${BC_STEPS:-600}
# the recipe's BC (configs/bc_default.json: its model and batch) on a small demonstration set
python3 - "$SIEVE_HOME/configs/bc_default.json" "$TMP/d" "$BC_STEPS" > "$TMP/bc.json" <<'PY'
import json, sys
c = json.load(open(sys.argv[1]))
c.update(demos=sys.argv[2], steps=int(sys.argv[3]), warmup=20, ckpt_every=100000, log_every=50, eval_episodes=0, workers=1)
print(json.dumps(c))
PY
for r in $(seq 1 "$ROUNDS"); do
  rm -rf "$TMP"/bc_*
  timed bc_t1 env OMP_NUM_THREADS=1 "$S" train bc --config "$TMP/bc.json" --out "$TMP/bc_t1" --quiet
  timed bc_t2 env OMP_NUM_THREADS=2 "$S" train bc --config "$TMP/bc.json" --out "$TMP/bc_t2" --quiet
  timed bc_np2 "${MPI[@]}" "$S" train bc --config "$TMP/bc.json" --out "$TMP/bc_np2" --quiet
  # the gather's time per step on rank 0, past the first logged rows
  python3 -c "
import json,sys
rows=[json.loads(l) for l in open('$TMP/bc_np2/metrics.jsonl')]; rows=rows[2:] or rows
print(sum(r['gather_ms_per_step'] for r in rows)/len(rows))" >> "$TMP/bc_gather_ms.t"
done
cmp -s "$TMP/bc_t1/final.ckpt" "$TMP/bc_np2/final.ckpt" && cmp -s "$TMP/bc_t1/final.ckpt" "$TMP/bc_t2/final.ckpt" &&
  same_bc=true || same_bc=false
params=$("$S" weights "$TMP/bc_t1/final.ckpt" "$TMP/bc_t1/final.ckpt" | cut -d' ' -f1)

echo "3. GRPO iterations"
ITERS=${GRPO_ITERS:-3}
python3 - "$SIEVE_HOME/configs/grpo_default.json" "$shipped" "$ITERS" > "$TMP/grpo.json" <<'PY'
import json, sys
c = json.load(open(sys.argv[1])); c["init"] = sys.argv[2]; c["iterations"] = int(sys.argv[3])
print(json.dumps(c))
PY
for r in $(seq 1 "$ROUNDS"); do
  rm -rf "$TMP"/g1 "$TMP"/g2
  timed grpo_w2 "$S" train grpo --config "$TMP/grpo.json" --out "$TMP/g1" --quiet
  sed 's/"workers": *[0-9]*/"workers": 1/' "$TMP/grpo.json" > "$TMP/grpo1.json"
  timed grpo_np2 "${MPI[@]}" "$S" train grpo --config "$TMP/grpo1.json" --out "$TMP/g2" --quiet
  for g in g1 g2; do
    python3 -c "
import json
rows=[json.loads(l) for l in open('$TMP/$g/metrics.jsonl')]
n=len(rows)
print(sum(r['rollout_seconds'] for r in rows)/n, sum(r['update_seconds'] for r in rows)/n, sum(r.get('share_seconds',0) for r in rows)/n,
      sum(r.get('share_bytes_received',0) for r in rows)/n)" >> "$TMP/$g.split"
  done
done
# (the manifests differ: each names its own workers; the weights must not)
"$S" weights "$TMP/g1/final.ckpt" "$TMP/g2/final.ckpt" | grep -q " 0 differ" && same_grpo=true || same_grpo=false
split() { sort -g "$TMP/$1.split" | awk -v c="$2" '{a[NR]=$c} END {print a[int((NR+1)/2)]}'; }

ew1=$(median eval_w1) enp2=$(median eval_np2) ew2=$(median eval_w2)
t1=$(median bc_t1) t2=$(median bc_t2) np2=$(median bc_np2) gms=$(median bc_gather_ms)
gw2=$(median grpo_w2) gnp2=$(median grpo_np2)
eps=$((14 * EPISODES))
python3 - "$OUT" <<PY
import json, sys
eps, steps, iters = $eps, $BC_STEPS, $ITERS
r = {
  "rounds": $ROUNDS,
  "eval": {"episodes": eps, "one_worker_s": $ew1, "mpirun_np2_s": $enp2, "two_workers_s": $ew2,
           "speedup_np2": $ew1 / $enp2, "speedup_two_workers": $ew1 / $ew2,
           "seconds_per_episode_per_core": $ew1 / eps, "same_json": "$same_eval" == "true"},
  "bc": {"steps": steps, "batch": 32, "batch_parts": 2, "params": int("$params"),
         "one_thread_ms_per_step": 1000 * $t1 / steps, "two_threads_ms_per_step": 1000 * $t2 / steps,
         "np2_ms_per_step": 1000 * $np2 / steps, "np2_gather_ms_per_step": $gms,
         "gather_bytes_per_rank_per_step": 2 * int("$params") * 4, "same_final_ckpt": "$same_bc" == "true",
         "note": "wall times include start-up and loading; per-step figures are whole-run wall time / steps"},
  "grpo": {"iterations": iters, "one_process_two_workers_s": $gw2, "np2_one_worker_s": $gnp2,
           "w2_rollout_s": $(split g1 1), "w2_update_s": $(split g1 2),
           "np2_rollout_s": $(split g2 1), "np2_update_s": $(split g2 2), "np2_share_s": $(split g2 3), "np2_share_bytes_received": $(split g2 4),
           "same_weights": "$same_grpo" == "true"},
}
json.dump(r, open(sys.argv[1], "w"), indent=1)
e, b, g = r["eval"], r["bc"], r["grpo"]
print(f"eval {eps} episodes: 1 worker {e['one_worker_s']:.1f} s, mpirun -np 2 {e['mpirun_np2_s']:.1f} s "
      f"({e['speedup_np2']:.2f}x), 2 workers {e['two_workers_s']:.1f} s ({e['speedup_two_workers']:.2f}x); "
      f"{e['seconds_per_episode_per_core']:.3f} s per episode per core; same JSON: {e['same_json']}")
print(f"bc {steps} steps: 1 thread {b['one_thread_ms_per_step']:.1f} ms/step, 2 threads {b['two_threads_ms_per_step']:.1f}, "
      f"2 ranks {b['np2_ms_per_step']:.1f} (gather {b['np2_gather_ms_per_step']:.2f} ms/step, "
      f"{b['gather_bytes_per_rank_per_step']/1e6:.2f} MB); same final.ckpt: {b['same_final_ckpt']}")
print(f"grpo {iters} iterations: 1 process 2 workers {g['one_process_two_workers_s']:.1f} s "
      f"(rollout {g['w2_rollout_s']:.2f} s, update {g['w2_update_s']:.2f} s per iteration), 2 ranks "
      f"{g['np2_one_worker_s']:.1f} s (rollout {g['np2_rollout_s']:.2f}, update {g['np2_update_s']:.2f}, "
      f"sharing {g['np2_share_s']:.3f} s, {g['np2_share_bytes_received']/1e6:.1f} MB received); same weights: {g['same_weights']}")
print("wrote", sys.argv[1])
PY
