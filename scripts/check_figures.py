#!/usr/bin/env python3
"""Check that every figure an older README.md and docs/learning.md held is still in the docs.

    python3 scripts/check_figures.py --old-rev ef16670

reads README.md and docs/learning.md as they were at --old-rev (`git show REV:PATH`), takes every
numeric token out of them and looks for each in the working tree's README.md, docs/**/*.md and
configs/**/README.md. It prints the tokens found nowhere and exits 1 if there are any, 0 if none.

What counts as a token:
- a number with its sign where the sign is one (+90.7, −3.12, -4.76; a dash between two numbers,
  as in 90.1–94.0, is a range, not a sign), decimals (92.3), thousands with commas (1,940), and
  fractions (650/700) as one token;
- run names (A23, B3007), since the docs cite results by them, and wall times (21:25) as one token.

What is skipped, because it says nothing on its own or is not a figure:
- bare integers 0–20 (list items, counts of words, steps, "seed 7"), which occur everywhere;
- years and dates (2026, 2026-12-24) are not figures of a run;
- digits that are part of a word or an identifier (mw8, x86-64-v3, d8344ce, res1, A_stage1_50.json),
  and tokens inside links' targets and anchors.

A token is found when the new text holds it with no digit (or decimal point before a digit) on
either side, so 92.9 does not match 92.95 and 3.12 does not match 13.12. Signs must match: −3.12
is not found by 3.12. The minus sign (U+2212) and the hyphen-minus are treated as the same sign.
"""
import argparse
import glob
import os
import re
import subprocess
import sys

NUM = re.compile(
    r"(?<![\w.])"                       # not inside a word or after a decimal point
    r"(?P<sign>(?<![\d)])[+−-])?"        # a sign only where no number or ')' precedes it
    r"(?P<num>\d{1,3}(?:,\d{3})+(?:\.\d+)?|\d+(?:\.\d+)?)"
    r"(?P<frac>/\d+(?:\.\d+)?)?"
    r"(?![\w]|\.\d)"                     # not followed by a letter, digit or more decimals
)
RUN = re.compile(r"(?<![\w/.-])([AB]\d{1,4})(?![\w])")
DATE = re.compile(r"\b\d{4}-\d{2}-\d{2}\b")
TIME = re.compile(r"(?<![\w:.])\d{1,2}:\d{2}(?::\d{2})?(?![\w:])")
LINK_TARGET = re.compile(r"\]\([^)]*\)")


def strip(text):
    text = LINK_TARGET.sub("]()", text)
    return DATE.sub(" ", text)


def tokens(text):
    out = set()
    text = strip(text)
    for m in TIME.finditer(text):
        out.add(m.group(0))          # wall times: 21:25, 47:05
    text = TIME.sub(" ", text)
    for m in NUM.finditer(text):
        sign = (m.group("sign") or "").replace("-", "−")
        num, frac = m.group("num"), m.group("frac") or ""
        if not sign and not frac and "." not in num and "," not in num:
            v = int(num)
            if v <= 20 or 1990 <= v <= 2030:
                continue
        out.add(sign + num + frac)
    for m in RUN.finditer(text):
        out.add(m.group(1))
    return out


def present(token, text):
    if token[0] in "+−":
        sign, body = token[0], token[1:]
        signs = "[−-]" if sign == "−" else re.escape(sign)
        pat = r"(?<![\w.])" + signs + re.escape(body) + r"(?!\d|\.\d)"
    else:
        pat = r"(?<![\d.])" + re.escape(token) + r"(?!\d|\.\d)"
    return re.search(pat, text) is not None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--old-rev", required=True, help="git revision whose README.md and docs/learning.md are the old docs")
    ap.add_argument("--repo", default=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    args = ap.parse_args()

    old = {}
    for path in ("README.md", "docs/learning.md"):
        old[path] = subprocess.run(["git", "-C", args.repo, "show", f"{args.old_rev}:{path}"],
                                   check=True, capture_output=True, text=True).stdout

    files = [os.path.join(args.repo, "README.md")]
    files += sorted(glob.glob(os.path.join(args.repo, "docs", "**", "*.md"), recursive=True))
    files += sorted(glob.glob(os.path.join(args.repo, "configs", "**", "README.md"), recursive=True))
    new = "\n".join(strip(open(f, encoding="utf-8").read()) for f in files)

    missing = 0
    total = 0
    for path, text in old.items():
        toks = sorted(tokens(text))
        total += len(toks)
        lost = [t for t in toks if not present(t, new)]
        missing += len(lost)
        print(f"{args.old_rev}:{path}: {len(toks)} figures, {len(lost)} missing")
        for t in lost:
            print(f"  missing: {t}")
    print(f"searched {len(files)} files; {total} figures, {missing} missing")
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
