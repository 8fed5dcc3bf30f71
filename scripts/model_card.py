#!/usr/bin/env python3
"""Writes a shipped policy's manifest (models/NAME.json) from its run folder and an
evaluation, and prints the results table for it (docs/results.md).

  python3 scripts/model_card.py --run runs/bc --eval runs/bc/eval50.json \
      --made-by "sieve demos ..." --made-by "sieve train bc ..." --out models/default.json

The evaluation is the JSON `sieve eval --json` writes (one preference, one keep ratio, no
perturbation). Nothing here is measured: every figure comes from those two files.
"""
import argparse
import json
import os
import sys
import tempfile

def write_atomic(path, text):
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-")
    with os.fdopen(fd, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", required=True, help="the run folder (config.json)")
    ap.add_argument("--eval", required=True, help="sieve eval --json output")
    ap.add_argument("--made-by", action="append", default=[], help="one recipe command (repeat)")
    ap.add_argument("--demonstrations", default="", help="episodes,steps the run trained on")
    ap.add_argument("--protocol", default="", help="how the evaluation was run, in words")
    ap.add_argument("--out", required=True, help="manifest to write, e.g. models/default.json")
    a = ap.parse_args()

    cfg = json.load(open(os.path.join(a.run, "config.json")))
    ev = json.load(open(a.eval))
    cells = ev.get("cells", [])
    if not cells:
        sys.exit(f"{a.eval}: no cells")
    if len({(c["keep_ratio"], json.dumps(c.get("preference")), c.get("perturbation")) for c in cells}) != 1:
        sys.exit(f"{a.eval}: expected one keep ratio, preference and perturbation")
    out_cells = [{k: c[k] for k in ("task", "keep_ratio", "episodes", "successes", "success_rate", "ci95")}
                 for c in cells]
    if any("suite" not in c for c in cells):
        sys.exit(f"{a.eval}: cells without a 'suite' field; re-run sieve eval with this build")
    suites = {}
    for s in dict.fromkeys(c["suite"] for c in cells):  # in the order the evaluation lists them
        have = [c for c in cells if c["suite"] == s]
        if have:
            n = sum(c["episodes"] for c in have)
            k = sum(c["successes"] for c in have)
            suites[s] = {"episodes": n, "successes": k, "success_rate": k / n}
    n = sum(c["episodes"] for c in cells)
    k = sum(c["successes"] for c in cells)
    manifest = {
        "file": os.path.splitext(os.path.basename(a.out))[0] + ".ckpt",
        "stage": cfg.get("stage", "bc"),
        "made_by": a.made_by,
        "run_dir": os.path.normpath(a.run),
    }
    if a.demonstrations:
        e, s = a.demonstrations.split(",")
        manifest["demonstrations"] = {"episodes": int(e), "steps": int(s)}
    manifest["config"] = cfg
    manifest["evaluation"] = {"protocol": a.protocol, "episodes": n, "successes": k, "success_rate": k / n,
                              "suites": suites, "cells": out_cells}
    write_atomic(a.out, json.dumps(manifest, indent=2) + "\n")

    print("| task | successes | success, 95% Wilson interval |")
    print("|---|---|---|")
    for c in out_cells:
        lo, hi = c["ci95"]
        print(f"| {c['task']} | {c['successes']}/{c['episodes']} | {100 * c['success_rate']:.0f}% "
              f"[{100 * lo:.0f}, {100 * hi:.0f}] |")
    for s, v in suites.items():
        print(f"| **{s}** | {v['successes']}/{v['episodes']} | **{100 * v['success_rate']:.1f}%** |")
    print(f"| **all** | {k}/{n} | **{100 * k / n:.1f}%** |")
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
