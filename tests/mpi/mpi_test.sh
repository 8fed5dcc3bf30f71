#!/usr/bin/env bash
# Sieve under OpenMPI's mpirun. `sieve eval` on 2 ranks (each with 1 and with 2 worker
# processes of its own) and on 3 writes the same JSON and Markdown bytes as one process; GRPO
# (data-parallel update: on 2, 3 and 4 ranks) and stage II on 2 ranks end with the same
# final.ckpt bytes as one process, and a GRPO run
# stopped on 2 ranks resumes on 1 to the same bytes; ranks that run other arguments
# stop at start with a message; a command that does not deal work to ranks refuses to run
# under mpirun; demonstrations on 2 ranks are the same files, and BC on 2 ranks (and on 4
# with 4 batch parts, and stopped on 2 then resumed on 1) the same final.ckpt, as one
# process; a rank killed mid-run ends the run (non-zero, the rank named), not a hang.
# Usage: mpi_eval_test.sh PATH_TO_SIEVE
set -u
sieve="$1"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
# this machine's slots may be fewer than the ranks; workers are processes of their own
mpi=(mpirun --oversubscribe --bind-to none)
shipped="${SIEVE_HOME:-.}/models/default.ckpt"
fails=0
pass=0
ok() { pass=$((pass+1)); }
bad() { echo "FAIL: $*"; fails=$((fails+1)); }
# four_parts KIND CONFIG: `train KIND` with 4 batch parts on 4 ranks ends with the bytes of one
# single-threaded process
four_parts() {
  local k=$1 cfg=$2
  OMP_NUM_THREADS=1 "$sieve" train "$k" --config "$cfg" --out "$tmp/${k}4a" --quiet >"$tmp/${k}4a.log" 2>&1 ||
    bad "$k, 4 parts, one thread: $(tail -3 "$tmp/${k}4a.log")"
  timeout 300 "${mpi[@]}" -np 4 "$sieve" train "$k" --config "$cfg" --out "$tmp/${k}4b" --quiet >"$tmp/${k}4b.log" 2>&1 ||
    bad "$k, 4 ranks: $(tail -5 "$tmp/${k}4b.log")"
  if [ -s "$tmp/${k}4a/final.ckpt" ] && cmp -s "$tmp/${k}4a/final.ckpt" "$tmp/${k}4b/final.ckpt"; then ok
  else bad "train $k with 4 parts: 4 ranks and one single-threaded process ended with other weights"; fi
}
# stop_resume KIND CONFIG STEP ONE: stopped at STEP on 2 ranks, resumed on 1: the bytes of ONE
stop_resume() {
  local k=$1 cfg=$2 step=$3 one=$4
  timeout 300 "${mpi[@]}" -np 2 "$sieve" train "$k" --config "$cfg" --out "$tmp/${k}_r" --quiet --stop-at "$step" \
    >"$tmp/${k}_r.log" 2>&1
  "$sieve" train "$k" --config "$cfg" --out "$tmp/${k}_r" --quiet >>"$tmp/${k}_r.log" 2>&1 ||
    bad "$k resumed on one process: $(tail -3 "$tmp/${k}_r.log")"
  if [ -s "$tmp/${k}_r/final.ckpt" ] && cmp -s "$one" "$tmp/${k}_r/final.ckpt"; then ok
  else bad "$k stopped on 2 ranks and resumed on 1 ended with other weights"; fi
}

grid=(eval --model "$shipped" --suite drawer-close,hammer,goal-press-red --perturb "none;light:3" --episodes 3
      --seed 1000000 --keep 0.5)
"$sieve" "${grid[@]}" --workers 1 --json "$tmp/one.json" >"$tmp/one.log" 2>&1 || bad "one process: $(tail -3 "$tmp/one.log")"
for w in 1 2; do
  timeout 300 "${mpi[@]}" -np 2 "$sieve" "${grid[@]}" --workers $w --json "$tmp/mpi$w.json" >"$tmp/mpi$w.log" 2>&1 ||
    bad "mpirun -np 2, --workers $w: $(tail -5 "$tmp/mpi$w.log")"
  if [ -s "$tmp/one.json" ] && cmp -s "$tmp/one.json" "$tmp/mpi$w.json" && cmp -s "$tmp/one.md" "$tmp/mpi$w.md"; then ok
  else bad "2 ranks with --workers $w wrote other bytes than one process"; fi
done
# 3 ranks over 18 episodes: shares of 6 each, the same report again
timeout 300 "${mpi[@]}" -np 3 "$sieve" "${grid[@]}" --workers 1 --json "$tmp/mpi3r.json" >"$tmp/mpi3r.log" 2>&1 ||
  bad "mpirun -np 3: $(tail -5 "$tmp/mpi3r.log")"
if cmp -s "$tmp/one.json" "$tmp/mpi3r.json"; then ok; else bad "3 ranks wrote other bytes than one process"; fi

# ranks with other arguments (MPMD: rank 1 evaluates another seed) stop at start
out="$(timeout 120 "${mpi[@]}" -np 1 "$sieve" "${grid[@]}" --workers 1 : -np 1 "$sieve" "${grid[@]}" --workers 1 --json "$tmp/x.json" 2>&1)"
rc=$?
if [ $rc -ne 0 ] && grep -q "rank 1 runs another binary or other arguments" <<<"$out"; then ok
else bad "mismatched ranks: rc $rc: $out"; fi
# a command that does not deal its work to ranks refuses
out="$(timeout 120 "${mpi[@]}" -np 2 "$sieve" render --task drawer-close --out "$tmp/r.png" 2>&1)"
rc=$?
if [ $rc -ne 0 ] && grep -q "deal their work to ranks" <<<"$out"; then ok
else bad "render under mpirun: rc $rc: $out"; fi

# demonstrations: episodes dealt to 2 ranks, rank 0 writes the same files as one process
demos=(demos --suite drawer-close,button-press --episodes 3 --workers 1)
"$sieve" "${demos[@]}" --out "$tmp/d1" >"$tmp/d1.log" 2>&1 || bad "demos, one process: $(tail -3 "$tmp/d1.log")"
timeout 300 "${mpi[@]}" -np 2 "$sieve" "${demos[@]}" --out "$tmp/d2" >"$tmp/d2.log" 2>&1 ||
  bad "demos, 2 ranks: $(tail -5 "$tmp/d2.log")"
same=1
for f in drawer-close.demo button-press.demo summary.json; do
  [ -s "$tmp/d1/$f" ] && cmp -s "$tmp/d1/$f" "$tmp/d2/$f" || same=0
done
if [ $same -eq 1 ]; then ok; else bad "demos on 2 ranks wrote other files than one process"; fi

# BC: each batch's parts dealt to ranks, the gradients summed in part order: the same
# final.ckpt (with its closing evaluation) on 1 process, on 2 ranks, on 4 ranks with 4 parts,
# on 3 ranks with 2 parts (the third waits, with a warning), and after a run stopped on 2
# ranks resumes on 1
bc_json() {
  cat <<JSON
{"stage": "bc", "demos": "$tmp/d1", "steps": 120, "batch": 16, "lr": 0.001, "warmup": 10, "ckpt_every": 50,
 "eval_episodes": 1, "workers": 1, "seed": 3 $1}
JSON
}
bc_json "" >"$tmp/bc.json"
bc_json ', "batch_parts": 4' >"$tmp/bc4.json"
"$sieve" train bc --config "$tmp/bc.json" --out "$tmp/bc1" --quiet >"$tmp/bc1.log" 2>&1 || bad "bc, one process: $(tail -3 "$tmp/bc1.log")"
timeout 300 "${mpi[@]}" -np 2 "$sieve" train bc --config "$tmp/bc.json" --out "$tmp/bc2" --quiet >"$tmp/bc2.log" 2>&1 ||
  bad "bc, 2 ranks: $(tail -5 "$tmp/bc2.log")"
if [ -s "$tmp/bc1/final.ckpt" ] && cmp -s "$tmp/bc1/final.ckpt" "$tmp/bc2/final.ckpt"; then ok
else bad "train bc on 2 ranks ended with other weights than on one process"; fi
four_parts bc "$tmp/bc4.json"
stop_resume bc "$tmp/bc.json" 50 "$tmp/bc1/final.ckpt"
out="$(timeout 300 "${mpi[@]}" -np 3 "$sieve" train bc --config "$tmp/bc.json" --out "$tmp/bc3" --quiet 2>&1)"
rc=$?
if [ $rc -eq 0 ] && grep -q "ranks 2.. wait during BC" <<<"$out" && cmp -s "$tmp/bc1/final.ckpt" "$tmp/bc3/final.ckpt"; then ok
else bad "bc on more ranks than parts: rc $rc: $out"; fi
# a rank killed mid-run: mpirun ends the run and names it
( timeout 300 "${mpi[@]}" -np 2 "$sieve" eval --model "$shipped" --suite all --episodes 20 --workers 1 --json "$tmp/k.json" \
    >"$tmp/k.log" 2>&1; echo $? >"$tmp/k.rc" ) &
# rank 1: the process whose environment says so and whose command line is this eval (no pgrep:
# /proc is read directly, so the test needs nothing beyond bash and coreutils)
rank1() {
  local d
  for d in /proc/[0-9]*; do
    tr '\0' ' ' 2>/dev/null <"$d/cmdline" | grep -q -- "eval --model $shipped --suite all --episodes 20" || continue
    tr '\0' '\n' 2>/dev/null <"$d/environ" | grep -qx 'OMPI_COMM_WORLD_RANK=1' || continue
    echo "${d#/proc/}"
    return
  done
}
pid=
for i in $(seq 1 100); do
  pid=$(rank1)
  [ -n "$pid" ] && break
  sleep 0.1
done
sleep 1
[ -n "$pid" ] && kill -9 "$pid"
for i in $(seq 1 300); do [ -s "$tmp/k.rc" ] && break; sleep 0.1; done
if [ -n "$pid" ] && [ -s "$tmp/k.rc" ] && [ "$(cat "$tmp/k.rc")" != 0 ] && grep -qi "rank 1" "$tmp/k.log" && [ ! -e "$tmp/k.json" ]; then ok
else bad "killed rank: pid '${pid:-}', rc '$(cat "$tmp/k.rc" 2>/dev/null)', $(tail -5 "$tmp/k.log")"; fi
wait

# training: rollouts and collection dealt to ranks, the update the same on every rank
cat >"$tmp/grpo.json" <<JSON
{"init": "$shipped", "tasks": ["drawer-close", "hammer"], "iterations": 2, "groups_per_iter": 2, "group_size": 2,
 "minibatch": 16, "dynamic_filter": false, "workers": 1}
JSON
cat >"$tmp/morl.json" <<JSON
{"init": "$shipped", "tasks": ["drawer-close", "button-press"], "iterations": 2, "episodes_per_iter": 4,
 "updates_per_iter": 20, "batch": 32, "warmup_updates": 10, "warmup_actor_every": 5, "eval_episodes": 0, "workers": 1}
JSON
for t in grpo morl; do
  "$sieve" train $t --config "$tmp/$t.json" --out "$tmp/${t}1" --quiet >"$tmp/${t}1.log" 2>&1 || bad "$t, one process: $(tail -3 "$tmp/${t}1.log")"
  timeout 300 "${mpi[@]}" -np 2 "$sieve" train $t --config "$tmp/$t.json" --out "$tmp/${t}2" --quiet >"$tmp/${t}2.log" 2>&1 ||
    bad "$t, 2 ranks: $(tail -5 "$tmp/${t}2.log")"
  if [ -s "$tmp/${t}1/final.ckpt" ] && cmp -s "$tmp/${t}1/final.ckpt" "$tmp/${t}2/final.ckpt"; then ok
  else bad "train $t on 2 ranks ended with other weights than on one process"; fi
done
# GRPO's update is data-parallel like BC's: 3 ranks over its 2 parts (the third waits), and
# 4 parts on 4 ranks against one single-threaded process, end with the same bytes
timeout 300 "${mpi[@]}" -np 3 "$sieve" train grpo --config "$tmp/grpo.json" --out "$tmp/grpo3" --quiet >"$tmp/grpo3.log" 2>&1 ||
  bad "grpo, 3 ranks: $(tail -5 "$tmp/grpo3.log")"
if [ -s "$tmp/grpo1/final.ckpt" ] && cmp -s "$tmp/grpo1/final.ckpt" "$tmp/grpo3/final.ckpt"; then ok
else bad "train grpo on 3 ranks ended with other weights than on one process"; fi
sed 's/"minibatch": 16,/"minibatch": 16, "batch_parts": 4,/' "$tmp/grpo.json" >"$tmp/grpo4.json"
four_parts grpo "$tmp/grpo4.json"
stop_resume grpo "$tmp/grpo.json" 1 "$tmp/grpo1/final.ckpt"

echo "mpi: $pass passed, $fails failed"
[ $fails -eq 0 ]
