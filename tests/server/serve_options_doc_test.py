#!/usr/bin/env python3
"""server/README.md's option table against `sieve serve --help`: the same options, each with
the default the binary prints (`--opt TYPE=DEFAULT`; none or off where it prints none).

  python3 tests/server/serve_options_doc_test.py build/sieve server/README.md
"""
import re
import subprocess
import sys


def help_options(sieve):
    out = subprocess.run([sieve, "serve", "--help"], capture_output=True, text=True, check=True).stdout
    opts = {}
    for line in out.splitlines():
        # "  --queue UINT:integer >= 0=256   pending ...": name, type[:validator][=default]
        m = re.match(r"\s+(--[a-z0-9-]+)(?: (\S.*?))?(?:\s{2,}|$)", line)
        if not m or m.group(1) == "--help":
            continue
        spec = m.group(2) or ""
        kind = re.split(r"[:= ]", spec)[0] or None
        default = re.search(r"(?<![<>!])=(\S+)$", spec)
        opts[m.group(1)] = (kind, default.group(1) if default else None)
    return opts


def table_options(readme):
    text = open(readme, encoding="utf-8").read()
    start = text.index("| option | default | meaning |")
    rows = {}
    for line in text[start:].splitlines()[2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        name = cells[0].strip("`").split()[0]
        if name in rows:
            raise SystemExit(f"{readme}: {name} is listed twice")
        rows[name] = cells[1]
    return rows


def main():
    sieve, readme = sys.argv[1], sys.argv[2]
    binary, doc = help_options(sieve), table_options(readme)
    problems = []
    for name in sorted(set(binary) - set(doc)):
        problems.append(f"{name} is an option of `sieve serve` but not in {readme}")
    for name in sorted(set(doc) - set(binary)):
        problems.append(f"{name} is in {readme} but `sieve serve --help` has no such option")
    for name in sorted(set(binary) & set(doc)):
        kind, default = binary[name]
        want = default if default is not None else ("off" if kind is None else "none")
        if doc[name] != want:
            problems.append(f"{name}: {readme} says default '{doc[name]}', --help says '{want}'")
    if len(binary) < 20:
        problems.append(f"only {len(binary)} options parsed from --help: the parser is out of date")
    for p in problems:
        print("FAIL:", p)
    print(f"{len(binary)} options checked, {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
