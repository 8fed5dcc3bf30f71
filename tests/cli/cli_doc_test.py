#!/usr/bin/env python3
"""docs/cli.md against every subcommand's `--help`.

    python3 tests/cli/cli_doc_test.py build/sieve docs/cli.md

The subcommands are read from `sieve --help` and, for a group (`bench`, `train`), from the
group's `--help`. docs/cli.md has one section per subcommand, headed by the command in
backticks (`## \\`sieve eval\\``, `### \\`sieve bench sim\\``) and running to the next heading.
For every subcommand:
- it has a section;
- every long flag its `--help` prints (but --help) appears in its section;
- every long flag its section attributes to it exists in its `--help`.

A flag in prose or in a code span belongs to the section's subcommand. In a code span or a
code-block line that starts with a command, the flags belong to that command: to a subcommand
after `sieve SUB` (or `build/sieve SUB`), to nothing after another program (`mpirun`, `curl`, …)
or an unknown subcommand. Quoted strings inside code (`--launch 'mpirun …'`) are values, not flags.
Flags outside every subcommand's section are not checked.
"""
import re
import subprocess
import sys

FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
HEADING = re.compile(r"^(#+)\s+(.*)$")


def run_help(sieve, path):
    out = subprocess.run([sieve, *path, "--help"], capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"`sieve {' '.join(path)} --help` exited {out.returncode}: {out.stderr}")
    return out.stdout


def parse_help(text):
    """(long flags, subcommand names) of one --help text."""
    flags, subs = set(), []
    section = None
    for line in text.splitlines():
        if re.match(r"^\S.*:$", line):
            section = line[:-1]
            continue
        if section == "Options":
            m = re.match(r"\s+(?:-\w,)?(--[a-z0-9-]+)", line)
            if m and m.group(1) != "--help":
                flags.add(m.group(1))
        elif section == "Subcommands":
            m = re.match(r"\s{2}([a-z][a-z0-9-]*)\s", line)
            if m:
                subs.append(m.group(1))
    return flags, subs


def commands(sieve):
    """{('eval',): flags, ('bench', 'sim'): flags, ...} for every leaf subcommand."""
    _, top = parse_help(run_help(sieve, []))
    out = {}
    for name in top:
        flags, subs = parse_help(run_help(sieve, [name]))
        if subs:
            for sub in subs:
                out[(name, sub)] = parse_help(run_help(sieve, [name, sub]))[0]
        else:
            out[(name,)] = flags
    return out


def match_command(words, cmds):
    """The longest known subcommand path at the start of words, or None."""
    for n in (2, 1):
        if tuple(words[:n]) in cmds:
            return tuple(words[:n])
    return None


def code_flags(code, default, cmds):
    """[(command or None, flag)] of one code span or one (joined) code-block line."""
    code = re.sub(r"'[^']*'|\"[^\"]*\"", " ", code)
    out = []
    current = default
    words = code.split()
    if words and not words[0].startswith("-") and words[0] not in ("sieve", "build/sieve"):
        current = None          # another program's line: its flags are not ours
    i = 0
    while i < len(words):
        w = words[i]
        if w in ("sieve", "build/sieve"):
            current = match_command(words[i + 1:], cmds)
            i += 1 + (len(current) if current else 0)
            continue
        for f in FLAG.findall(w):
            out.append((current, f))
        i += 1
    return out


def section_flags(lines, cmd, cmds):
    """[(command or None, flag)] of one section's lines."""
    out = []
    in_block = False
    block_line = ""
    for line in lines:
        if line.startswith("```"):
            in_block = not in_block
            continue
        if in_block:
            block_line += " " + line.rstrip("\\")
            if not line.rstrip().endswith("\\"):
                out += code_flags(block_line, cmd, cmds)
                block_line = ""
            continue
        prose = line
        for m in re.finditer(r"`([^`]*)`", line):
            out += code_flags(m.group(1), cmd, cmds)
        prose = re.sub(r"`[^`]*`", " ", prose)
        prose = re.sub(r"\]\([^)]*\)", "]", prose)
        out += [(cmd, f) for f in FLAG.findall(prose)]
    return out


def main():
    sieve, doc = sys.argv[1], sys.argv[2]
    cmds = commands(sieve)
    text = open(doc, encoding="utf-8").read().splitlines()

    sections = {}
    current, body = None, []
    for line in text + ["# end"]:
        h = HEADING.match(line)
        if h:
            if current is not None:
                sections.setdefault(current, []).extend(body)
            m = re.match(r"`(?:build/)?sieve ([a-z ]+)`$", h.group(2).strip())
            current = match_command(m.group(1).split(), cmds) if m else None
            body = []
        else:
            body.append(line)

    problems = []
    seen = {}
    for cmd, lines in sections.items():
        for owner, flag in section_flags(lines, cmd, cmds):
            if owner is None:
                continue
            seen.setdefault(owner, set()).add(flag)
            if flag not in cmds[owner] and flag not in ("--help", "--verbose"):
                problems.append(f"{doc} gives `sieve {' '.join(owner)}` the flag {flag}, which its --help does not have")
    for cmd, flags in sorted(cmds.items()):
        name = "sieve " + " ".join(cmd)
        if cmd not in sections:
            problems.append(f"{doc} has no section for `{name}`")
            continue
        documented = set(FLAG.findall("\n".join(sections[cmd])))
        for flag in sorted(flags - documented):
            problems.append(f"`{name} --help` has {flag}, which its section in {doc} does not mention")
    if len(cmds) < 14:
        problems.append(f"only {len(cmds)} subcommands found in --help: the parser is out of date")
    for p in sorted(set(problems)):
        print("FAIL:", p)
    nflags = sum(len(f) for f in cmds.values())
    print(f"{len(cmds)} subcommands, {nflags} flags checked, {len(set(problems))} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
