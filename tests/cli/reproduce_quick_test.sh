#!/usr/bin/env bash
# `sieve reproduce --quick` end to end (a few minutes): every step of the --full pipeline at
# toy size exits 0 and leaves its marker; the report holds the papers' comparison tables and
# the validation gate's choice names a checkpoint that exists; a second run resumes by
# skipping every step; every step that deals work to ranks, run under `mpirun -np 2`
# (--launch), gives the same tables. Usage: reproduce_quick_test.sh PATH_TO_SIEVE
set -u
sieve="$1"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails+1)); }

r="$tmp/r"
if ! "$sieve" reproduce --quick --out "$r" >"$tmp/first.log" 2>&1; then
  tail -30 "$tmp/first.log"
  for f in "$r"/steps/*.log; do echo "== $f"; tail -5 "$f"; done
  echo "FAIL: reproduce --quick exited non-zero"; exit 1
fi
ran=$(grep -c '^\[done\]' "$tmp/first.log")
markers=$(ls "$r"/steps/*.done | wc -l)
[ "$ran" -ge 40 ] || fail "only $ran steps ran"
[ "$ran" -eq "$markers" ] || fail "$ran steps ran but $markers markers were written"
grep -q '^wrote .*/report.md' "$tmp/first.log" || fail "no report written: $(tail -3 "$tmp/first.log")"

for heading in "Stage I, step by step" "PARL-VLA Table 1" "PARL-VLA Table 3" "PARL-VLA Fig. 3" "MO-VLA Table 1" \
               "shipped (the stage-II gate's choice), per word" "setting A: stage II from it" \
               "setting B: stage II's start (the validation gate's choice), per word" \
               "Step times"; do
  grep -qF "$heading" "$r/report.md" || fail "report.md lacks '$heading'"
done
# the comparisons come before the evaluations one by one
cmp_line=$(grep -n "The papers' comparisons" "$r/report.md" | cut -d: -f1)
first_eval=$(grep -n '^## bc_fixed_0.3$' "$r/report.md" | cut -d: -f1)
[ -n "$cmp_line" ] && [ -n "$first_eval" ] && [ "$cmp_line" -lt "$first_eval" ] || fail "comparisons not first"

# the gate's choice names one of the two candidates, and it exists
choice=$(grep -o '`[^`]*\.ckpt`' "$r/tables/shipped_choice.md" | tr -d '`')
case "$choice" in
  "$r/runs/grpo_replay/final.ckpt"|"$r/runs/bc_polish/final.ckpt") [ -s "$choice" ] || fail "$choice missing" ;;
  *) fail "shipped_choice.md names '$choice'" ;;
esac
grep -q "(1 episodes per task" "$r/tables/shipped_choice.md" || fail "choice text: $(cat "$r/tables/shipped_choice.md")"
# the second gate ships stage II or its start, whichever it names exists
choice2=$(grep -o '`[^`]*\.ckpt`' "$r/tables/stage2_choice.md" | tr -d '`')
case "$choice2" in
  "$r/runs/morl_b/final.ckpt"|"$choice") [ -s "$choice2" ] || fail "$choice2 missing" ;;
  *) fail "stage2_choice.md names '$choice2'" ;;
esac
grep -q "mean EU" "$r/tables/stage2_choice.md" || fail "stage II choice text: $(cat "$r/tables/stage2_choice.md")"

# every evaluation report is JSON with cells or fronts; every plot is a PNG
python3 - "$r/tables" <<'PY' || fails=$((fails+1))
import json, pathlib, sys
bad = []
for p in sorted(pathlib.Path(sys.argv[1]).glob("*.json")):
    j = json.loads(p.read_text())
    if not (j.get("cells") or j.get("fronts")): bad.append(p.name)
if bad: sys.exit("FAIL: reports without cells or fronts: %s" % bad)
PY
for p in grpo_kl grpo_success morl_success mo_vla_returns; do
  [ "$(head -c 8 "$r/plots/$p.png" | od -An -tx1 | tr -d ' \n')" = "89504e470d0a1a0a" ] || fail "plots/$p.png is not a PNG"
done

# resumed: every step is skipped, nothing runs again
if "$sieve" reproduce --quick --out "$r" >"$tmp/second.log" 2>&1; then
  grep -q '^\[run \]' "$tmp/second.log" && fail "the rerun ran: $(grep '^\[run \]' "$tmp/second.log" | head -3)"
  skipped=$(grep -c '^\[skip\]' "$tmp/second.log")
  [ "$skipped" -eq "$markers" ] || fail "the rerun skipped $skipped of $markers steps"
else
  fail "the rerun exited non-zero: $(tail -3 "$tmp/second.log")"
fi

# --report rewrites report.md from the finished steps, running nothing
tables=$(grep -c '^## ' "$r/report.md")
if "$sieve" reproduce --report --out "$r" >"$tmp/report.log" 2>&1; then
  grep -q '^\[run \]' "$tmp/report.log" && fail "--report ran a step"
  grep -qF -- "--report: the steps finished so far" "$r/report.md" || fail "--report: $(head -1 "$r/report.md")"
  [ "$(grep -c '^## ' "$r/report.md")" -eq "$tables" ] || fail "--report wrote other sections than --quick"
  [ "$(grep -c '| earlier run' "$r/report.md")" -eq "$markers" ] || fail "--report lists other steps than the markers"
  grep -q '| not run yet' "$r/report.md" && fail "--report: a finished folder has steps not run yet"
  # the step table follows the pipeline's order (the recipe first), whatever the markers' times
  touch -d '2001-01-01' "$r/steps/plot_morl.done"
  "$sieve" reproduce --report --out "$r" >/dev/null 2>&1
  [ "$(grep -A2 '^| step | minutes' "$r/report.md" | tail -1 | cut -d' ' -f2)" = "demos" ] || fail "--report: first step not demos"
  [ "$(grep '| earlier run' "$r/report.md" | tail -1 | cut -d' ' -f2)" = "plot_morl" ] || fail "--report: last step not plot_morl"
else
  fail "--report exited non-zero: $(cat "$tmp/report.log")"
fi
# a folder part way through: the steps still to run are listed, and markers of steps this
# pipeline no longer has are named
rm "$r/steps/plot_morl.done" "$r/steps/eval_single_safety.done"
echo '{}' > "$r/steps/old_step.done"
if "$sieve" reproduce --report --out "$r" >"$tmp/report2.log" 2>&1; then
  [ "$(grep -c '| not run yet |' "$r/report.md")" -eq 2 ] || fail "--report: $(grep -c '| not run yet |' "$r/report.md") steps not run yet, not 2"
  grep -q '^| plot_morl | – | not run yet |' "$r/report.md" || fail "--report: plot_morl not listed as not run yet"
  grep -qF "$((markers - 2)) of $markers steps of \`--full\` have finished" "$r/report.md" || fail "--report: no count of finished steps"
  grep -q "no longer has.*old_step" "$r/report.md" || fail "--report: the foreign marker is not named"
else
  fail "--report on a partial folder exited non-zero: $(cat "$tmp/report2.log")"
fi
"$sieve" reproduce --report --out "$tmp/none" >/dev/null 2>&1 && fail "--report on a missing folder exited 0"

# every step that deals work to ranks under `mpirun -np 2` (--launch): the same tables as one
# process (paths aside: each run names its own folder)
m="$tmp/m"
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
if "$sieve" reproduce --quick --out "$m" --launch "mpirun --oversubscribe --bind-to none -np 2" >"$tmp/mpi.log" 2>&1; then
  grep -q "mpirun" "$m/steps/bc.log" 2>/dev/null && fail "the step log holds mpirun's own complaints: $(tail -3 "$m/steps/bc.log")"
  python3 - "$r" "$m" <<'PY' || fails=$((fails+1))
import pathlib, sys
r, m = sys.argv[1], sys.argv[2]
names = sorted(p.name for p in pathlib.Path(r, "tables").glob("*.json"))
differ = [n for n in names if pathlib.Path(m, "tables", n).read_text().replace(m, r) != pathlib.Path(r, "tables", n).read_text()]
if not names or differ: sys.exit("FAIL: under --launch mpirun -np 2 these tables differ: %s" % (differ or "none written"))
PY
else
  tail -5 "$tmp/mpi.log"
  for f in "$m"/steps/*.log; do echo "== $f"; tail -3 "$f"; done | tail -20
  fail "reproduce --quick --launch 'mpirun -np 2' exited non-zero"
fi

if [ $fails -ne 0 ]; then echo "$fails failure(s)"; exit 1; fi
echo "reproduce --quick: $ran steps, report and resume OK"
