#!/usr/bin/env bash
# Drives the built `sieve` binary: bad arguments give a clear message and a non-zero exit;
# demos and render write what they promise. Usage: cli_test.sh PATH_TO_SIEVE
set -u
sieve="$1"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
fails=0
pass=0

expect_fail() {  # expect_fail "pattern" args...
  local pattern="$1"; shift
  local out rc
  out="$("$sieve" "$@" 2>&1)"; rc=$?
  if [ $rc -eq 0 ]; then echo "FAIL: '$*' exited 0"; fails=$((fails+1)); return; fi
  if ! grep -q -- "$pattern" <<<"$out"; then
    echo "FAIL: '$*' output lacks '$pattern': $out"; fails=$((fails+1)); return
  fi
  pass=$((pass+1))
}

expect_fail "drawer-open" render --task drawer-opn --out "$tmp/x.png"
expect_fail "valid suites" demos --suite mw9 --episodes 1 --out "$tmp/d"
expect_fail "background" render --task hammer --perturb fog:2 --out "$tmp/x.png"
expect_fail "severity must be" render --task hammer --perturb light:9 --out "$tmp/x.png"
expect_fail "episodes" demos --suite goal --episodes 0 --out "$tmp/d"
expect_fail "speed" demos --suite goal --episodes 1 --speed 2 --out "$tmp/d"
expect_fail "bad --speed 'nan'" demos --suite goal --episodes 1 --speed nan --out "$tmp/d"
expect_fail "bad --smoothness" demos --suite goal --episodes 1 --smoothness 0.1:0.2:0.3 --out "$tmp/d"
expect_fail "--workers must be" demos --suite goal --episodes 1 --workers 0 --out "$tmp/d"
# serve refuses out-of-range options before it binds
expect_fail "--worker-nice must be in 0..19" serve --init-random --port 0 --worker-nice 40
expect_fail "--max-body-mb must be in" serve --init-random --port 0 --max-body-mb 1e30
expect_fail "must be >= 1" bench sim --episodes 0
expect_fail "--speed must lie" bench sim --speed nan
expect_fail "size" render --task hammer --size 4000 --out "$tmp/x.png"
expect_fail "out" render --task hammer
expect_fail "subcommand" frobnicate
expect_fail "choose one of --quick" reproduce --out "$tmp/r"
expect_fail "choose one of --quick" reproduce --quick --recipe --out "$tmp/r"
expect_fail "not a reproduce folder" reproduce --report --out "$tmp/none"
# A report folder whose first step finished with other arguments is refused, not reused.
mkdir -p "$tmp/r/steps"
echo '{"args": " '"'"'demos'"'"' '"'"'--episodes'"'"' '"'"'999'"'"'", "seconds": 1}' > "$tmp/r/steps/demos.done"
expect_fail "finished earlier with other arguments" reproduce --recipe --out "$tmp/r"
# ... and so is one whose step read a config with other contents under the same name.
mkdir -p "$tmp/c/steps"
q() { local out=""; for a in "$@"; do out+=" '$a'"; done; printf '%s' "$out"; }
printf '{"args": "%s", "seconds": 1}\n' "$(q demos --suite all --episodes 40 --seed 100000 --styles --randomize --workers 2 --out "$tmp/c/data/demos")" >"$tmp/c/steps/demos.done"
printf '{"args": "%s", "seconds": 1}\n' "$(q demos --suite all --episodes 60 --seed 200000 --styles --randomize --workers 2 --out "$tmp/c/data/demos2")" >"$tmp/c/steps/demos2.done"
printf '{"args": "%s", "configs": {"%s": "0000000000000000"}, "seconds": 1}\n' \
  "$(q train bc --config "$tmp/c/configs/bc.json" --out "$tmp/c/runs/bc" --quiet)" "$tmp/c/configs/bc.json" >"$tmp/c/steps/bc.done"
expect_fail "finished earlier with another config" reproduce --recipe --out "$tmp/c"
expect_fail "stage-I checkpoint" train morl --out "$tmp/m"
expect_fail "variant" train morl --init x.ckpt --variant sac --out "$tmp/m"
expect_fail "not an evaluation report" front <(echo '{"stage": "bc"}')
expect_fail "bad evaluation cell" front <(echo '{"cells": [{"task": "hammer"}]}')
expect_fail "cannot open" front "$tmp/none.json"
expect_fail "weights" train morl --init x.ckpt --weights cone --out "$tmp/m"
expect_fail "keep ratio in (0, 1\]" train bc --demos "$tmp" --fixed-keep 0 --out "$tmp/b"
expect_fail "keep ratio in (0, 1\]" train grpo --init x.ckpt --fixed-keep 0 --out "$tmp/g"
expect_fail "keep ratio in (0, 1\]" train grpo --init x.ckpt --fixed-keep 1.5 --out "$tmp/g"
expect_fail "dagger beta" train bc --demos "$tmp" --config <(echo '{"dagger": {"rounds": 1, "beta": 3}}') --out "$tmp/b"

# demos: summary.json in the documented shape, one file per task
if "$sieve" demos --suite goal --episodes 2 --seed 5 --size 16 --out "$tmp/demos" >"$tmp/log" 2>&1; then
  python_ok=$(grep -c '"successes"' "$tmp/demos/summary.json")
  if [ "$python_ok" -eq 6 ] && [ -s "$tmp/demos/goal-press-red.demo" ] && grep -q '"episodes": 2' "$tmp/demos/summary.json"; then
    pass=$((pass+1))
  else
    echo "FAIL: demos summary: $(cat "$tmp/demos/summary.json")"; fails=$((fails+1))
  fi
else
  echo "FAIL: demos exited non-zero: $(cat "$tmp/log")"; fails=$((fails+1))
fi

# demos --weak-from: the tasks of an evaluation report below --below, or an empty folder that
# BC reads as no demonstrations
cat >"$tmp/eval.json" <<'JSON'
{"cells": [{"task": "drawer-close", "episodes": 10, "successes": 10},
           {"task": "hammer", "episodes": 10, "successes": 5},
           {"task": "goal-press-red", "episodes": 10, "successes": 8},
           {"task": "goal-press-red", "episodes": 10, "successes": 10}]}
JSON
expect_fail "not an evaluation report" demos --weak-from <(echo '{"cells": [{"task": "hammer"}]}') --out "$tmp/w"
expect_fail "has no cells" demos --weak-from <(echo '{}') --out "$tmp/w"
expect_fail "below must lie" demos --weak-from "$tmp/eval.json" --below 0 --out "$tmp/w"
expect_fail "excludes" demos --weak-from "$tmp/eval.json" --suite all --out "$tmp/w"
if out="$("$sieve" demos --weak-from "$tmp/eval.json" --below 0.95 --episodes 1 --size 16 --out "$tmp/w" 2>&1)" &&
   grep -q "below 95% in .*: hammer,goal-press-red$" <<<"$out" && [ -s "$tmp/w/hammer.demo" ] &&
   [ -s "$tmp/w/goal-press-red.demo" ] && [ ! -e "$tmp/w/drawer-close.demo" ]; then
  pass=$((pass+1))
else
  echo "FAIL: demos --weak-from: $out"; fails=$((fails+1))
fi
if "$sieve" demos --weak-from "$tmp/eval.json" --below 0.4 --out "$tmp/w0" >/dev/null 2>&1 &&
   [ -z "$(ls "$tmp/w0" | grep '\.demo$')" ] &&
   "$sieve" train bc --demos "$tmp/demos,$tmp/w0" --out "$tmp/bw" --quiet --config <(echo '{"steps": 2, "batch": 2,
     "eval_episodes": 0, "model": {"image_size": 16, "patch_size": 8, "d_model": 16, "num_layers": 1}}') >"$tmp/log" 2>&1 &&
   [ -s "$tmp/bw/final.ckpt" ]; then
  pass=$((pass+1))
else
  echo "FAIL: an empty --weak-from folder in training: $(cat "$tmp/log")"; fails=$((fails+1))
fi

# trace --model: the policy's episode, row by row with the expert's phase and action, ending
# as `sieve eval` scores the same seed (same success, same length; the shipped policy
# closes this drawer in 47 steps)
expect_fail "--keep must lie" trace --task drawer-close --model "$tmp/bw/final.ckpt" --keep 0
expect_fail "--exec must be" trace --task drawer-close --model "$tmp/bw/final.ckpt" --exec 99
# eval: --exec past the chunk or below 1 (it used to read past the chunk or crash)
expect_fail "--exec must be 1..4" eval --model "$tmp/bw/final.ckpt" --suite drawer-close --episodes 1 --exec 9
expect_fail "exec) must be >= 1" eval --model "$tmp/bw/final.ckpt" --suite drawer-close --episodes 1 --exec 0
expect_fail "workers must be >= 1" eval --model "$tmp/bw/final.ckpt" --suite drawer-close --episodes 1 --workers 0
expect_fail "'0.5abc' is not a number" eval --model "$tmp/bw/final.ckpt" --suite drawer-close --keep 0.5abc
expect_fail "is a folder, not a file" eval --model "$tmp" --suite drawer-close --episodes 1
expect_fail "non-negative integer" eval --model "$tmp/bw/final.ckpt" --suite drawer-close --seed -1
expect_fail "bad preference weights" eval --model "$tmp/bw/final.ckpt" --suite drawer-close --preference 0.5x,0.5
expect_fail "preference" trace --task drawer-close --model "$tmp/bw/final.ckpt" --preference sideways
shipped="$SIEVE_HOME/models/default.ckpt"
"$sieve" trace --task drawer-close --seed 1000003 --model "$shipped" >"$tmp/trace.csv" 2>"$tmp/log"
"$sieve" eval --model "$shipped" --suite drawer-close --episodes 1 --seed 1000003 --workers 1 \
  --json "$tmp/tr_eval.json" >/dev/null 2>&1
want=$(python3 -c "import json; c = json.load(open('$tmp/tr_eval.json'))['cells'][0]
print(('success' if c['successes'] else 'failure') + ' after %d steps' % round(c['mean_length']))" 2>&1)
if sed -n 2p "$tmp/trace.csv" | grep -q "^step,x,y,z,grip,ax,ay,az,ag,phase,ex,ey,ez,eg,progress" &&
   [ "$(tail -n 1 "$tmp/trace.csv")" = "# $want" ] && [ "$want" != "failure after 200 steps" ] &&
   [ "$(grep -vc '^#\|^step' "$tmp/trace.csv")" = "$(grep -o '[0-9]* steps' <<<"$want" | cut -d' ' -f1)" ]; then
  pass=$((pass+1))
else
  echo "FAIL: trace --model against eval ($want): $(tail -n 2 "$tmp/trace.csv") $(cat "$tmp/log")"; fails=$((fails+1))
fi
# The worker count never changes a result: the shipped policy over two tasks and two
# perturbations gives the same JSON from 1 thread, 2 and 3 episode worker processes, and from
# 2 threads (SIEVE_EPISODE_PROCESSES=0)
for w in 1 2 3; do
  "$sieve" eval --model "$shipped" --suite drawer-close,button-press --perturb "none;light:3" --episodes 2 \
    --seed 1000000 --workers $w --json "$tmp/w$w.json" >/dev/null 2>&1
done
SIEVE_EPISODE_PROCESSES=0 "$sieve" eval --model "$shipped" --suite drawer-close,button-press --perturb "none;light:3" \
  --episodes 2 --seed 1000000 --workers 2 --json "$tmp/w2t.json" >/dev/null 2>&1
if [ -s "$tmp/w1.json" ] && cmp -s "$tmp/w1.json" "$tmp/w2.json" && cmp -s "$tmp/w1.json" "$tmp/w3.json" &&
   cmp -s "$tmp/w1.json" "$tmp/w2t.json"; then pass=$((pass+1))
else echo "FAIL: eval JSON differs between 1, 2, 3 worker processes and 2 threads"; fails=$((fails+1)); fi
# front --returns-png: each report's mean returns per preference, as a PNG beside the joined front
if "$sieve" front "$tmp/w1.json" "$tmp/w2.json" --returns-png "$tmp/returns.png" >"$tmp/log" 2>&1 &&
   [ "$(head -c 8 "$tmp/returns.png" | od -An -tx1 | tr -d ' \n')" = "89504e470d0a1a0a" ] && grep -q "mean" "$tmp/log"; then
  pass=$((pass+1))
else echo "FAIL: front --returns-png: $(cat "$tmp/log")"; fails=$((fails+1)); fi
# trace --frames: what the policy saw every N steps (both views at 64 px, enlarged 4x, 4 px
# apart); writing them leaves the episode exactly as it was
expect_fail "--frames needs --model" trace --task drawer-close --frames "$tmp/fr"
expect_fail "--speed must lie" trace --task drawer-close --speed 2
expect_fail "--frame-every must be" trace --task drawer-close --model "$shipped" --frames "$tmp/fr" --frame-every 0
"$sieve" trace --task drawer-close --seed 1000003 --model "$shipped" --frames "$tmp/fr" --frame-every 10 \
  >"$tmp/trace_fr.csv" 2>"$tmp/log"
sizes=$(python3 -c "import struct, glob
for f in sorted(glob.glob('$tmp/fr/step_*.png')):
    b = open(f, 'rb').read(24); assert b[:8] == b'\x89PNG\r\n\x1a\n', f
    print(f.rsplit('/', 1)[1], *struct.unpack('>II', b[16:24]))" 2>&1)
want_sizes=$(for s in 0001 0011 0021 0031 0041; do echo "step_$s.png 516 256"; done)
if [ "$sizes" = "$want_sizes" ] && diff <(grep -v '^# wrote' "$tmp/trace_fr.csv") "$tmp/trace.csv" >/dev/null &&
   grep -q "^# wrote 5 frames to $tmp/fr" "$tmp/trace_fr.csv"; then
  pass=$((pass+1))
else
  echo "FAIL: trace --frames: $sizes / $(tail -n 2 "$tmp/trace_fr.csv") $(cat "$tmp/log")"; fails=$((fails+1))
fi
mkdir -p "$tmp/empty"
expect_fail "no .demo files in '$tmp/empty'" train bc --demos "$tmp/demos,$tmp/empty" --steps 2 --out "$tmp/be"

# render: a PNG of the two views side by side (2*size x size)
if "$sieve" render --task door-open --seed 2 --perturb light:3 --size 32 --out "$tmp/v.png" >/dev/null 2>&1 &&
   [ "$(head -c 8 "$tmp/v.png" | od -An -tx1 | tr -d ' ')" = "89504e470d0a1a0a" ]; then
  w=$(od -An -tu1 -j16 -N4 "$tmp/v.png" | awk '{print $1*16777216+$2*65536+$3*256+$4}')
  h=$(od -An -tu1 -j20 -N4 "$tmp/v.png" | awk '{print $1*16777216+$2*65536+$3*256+$4}')
  if [ "$w" = 64 ] && [ "$h" = 32 ]; then pass=$((pass+1)); else echo "FAIL: render size ${w}x${h}"; fails=$((fails+1)); fi
else
  echo "FAIL: render"; fails=$((fails+1))
fi

# plot: --smooth N prints (and draws) the trailing mean of the last N values
mkdir -p "$tmp/run"
printf '%s\n' '{"step":1,"rollout_success":0.0}' '{"step":2,"rollout_success":1.0}' '{"step":3,"rollout_success":0.5}' >"$tmp/run/metrics.jsonl"
expect_fail "smooth must be" plot --metric rollout_success --smooth 0 --out "$tmp/p.png" "$tmp/run"
expect_fail "no 'loss' values" plot --metric loss --out "$tmp/p.png" "$tmp/run"
if out="$("$sieve" plot --metric rollout_success --smooth 2 --out "$tmp/p.png" "$tmp/run" 2>&1)" &&
   grep -q "run step 1 rollout_success 0$" <<<"$out" && grep -q "run step 2 rollout_success 0.5$" <<<"$out" &&
   grep -q "run step 3 rollout_success 0.75$" <<<"$out" &&
   [ "$(head -c 8 "$tmp/p.png" | od -An -tx1 | tr -d ' ')" = "89504e470d0a1a0a" ]; then
  pass=$((pass+1))
else
  echo "FAIL: plot --smooth 2: $out"; fails=$((fails+1))
fi
# serve with a checkpoint that cannot load exits 1 at once (it used to keep listening, ignoring SIGTERM)
for i in 1 2 3; do
  timeout 30 "$sieve" serve --model "$tmp/missing.ckpt" --port 0 >"$tmp/serve.log" 2>&1; rc=$?
  if [ $rc -eq 1 ] && grep -q "cannot load the model" "$tmp/serve.log"; then pass=$((pass+1))
  else echo "FAIL: serve with a missing model: rc $rc: $(tail -2 "$tmp/serve.log")"; fails=$((fails+1)); fi
done

# a diverged run (losses at the float limit) still plots; it used to die of a floating-point exception
mkdir -p "$tmp/diverged"
printf '%s\n' '{"step":1,"loss":1e308}' '{"step":2,"loss":-1e308}' '{"step":3,"loss":0.5}' >"$tmp/diverged/metrics.jsonl"
if "$sieve" plot --metric loss --out "$tmp/d.png" "$tmp/diverged" >/dev/null 2>&1 &&
   [ "$(head -c 8 "$tmp/d.png" | od -An -tx1 | tr -d ' ')" = "89504e470d0a1a0a" ]; then
  pass=$((pass+1))
else
  echo "FAIL: plot of a diverged run"; fails=$((fails+1))
fi

echo "cli: $pass passed, $fails failed"
[ $fails -eq 0 ]
