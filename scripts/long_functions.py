#!/usr/bin/env python3
"""List the functions longer than a limit in src/ and sim/src/, tests left out (issue 20):

    long_functions.py [--max N] [--allow FILE] [DIR...]     (default: 100 lines; src sim/src)

A function's length is counted from its `fn` line to its closing brace. Code inside a
`#[cfg(test)]` module is left out, and so is everything in a `tests` folder. Functions named in
the allow file (`path::fn_name  # why`, one per line) are reported as kept, with the reason.
Exit 1 when a function over the limit is not allowed.
"""
import argparse
import os
import re
import sys

FN = re.compile(r"^\s*(?:pub(?:\([^)]*\))?\s+)?(?:const\s+)?(?:async\s+)?(?:unsafe\s+)?fn\s+(\w+)")


def code_only(line):
    """The line without its `//` comment and string contents (braces in strings don't count)."""
    line = re.sub(r'"(?:\\.|[^"\\])*"', '""', line)
    line = re.sub(r"'(?:\\.|[^'\\])'", "''", line)
    return line.split("//", 1)[0]


def functions(path):
    """(name, first line, length) of every function outside `#[cfg(test)]` modules."""
    lines = open(path, encoding="utf-8").read().splitlines()
    out = []
    i, n = 0, len(lines)
    skip_depth = None  # brace depth at which a #[cfg(test)] module ends
    depth = 0
    pending_test = False
    while i < n:
        line = code_only(lines[i])
        if skip_depth is None:
            if re.match(r"^\s*#\[cfg\(test\)\]", lines[i]):
                pending_test = True
            elif pending_test and re.match(r"^\s*(pub\s+)?mod\s+\w+\s*\{", line):
                skip_depth = depth
                pending_test = False
            elif pending_test and line.strip() and not line.strip().startswith("#"):
                pending_test = False
            m = FN.match(line)
            if m and skip_depth is None and "{" in "".join(code_only(x) for x in lines[i:i + 30]):
                # Find the body's end by brace matching from the first `{` after the signature.
                d, started, j = 0, False, i
                while j < n:
                    for ch in code_only(lines[j]):
                        if ch == "{":
                            d += 1
                            started = True
                        elif ch == "}":
                            d -= 1
                    if started and d == 0:
                        break
                    if not started and code_only(lines[j]).rstrip().endswith(";"):
                        break  # a declaration without a body (trait method)
                    j += 1
                if started:
                    out.append((m.group(1), i + 1, j - i + 1))
        depth += line.count("{") - line.count("}")
        if skip_depth is not None and depth <= skip_depth:
            skip_depth = None
        i += 1
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--max", type=int, default=100)
    ap.add_argument("--allow")
    ap.add_argument("dirs", nargs="*", default=["src", "sim/src"])
    a = ap.parse_args()
    allowed = {}
    if a.allow:
        for raw in open(a.allow, encoding="utf-8"):
            entry, _, why = raw.partition("#")
            if entry.strip():
                allowed[entry.strip()] = why.strip()
    bad = 0
    for d in a.dirs:
        for root, dirs, names in os.walk(d):
            dirs[:] = [x for x in dirs if x != "tests"]
            for name in sorted(names):
                if not name.endswith(".rs"):
                    continue
                p = os.path.join(root, name)
                for fn, line, length in functions(p):
                    if length <= a.max:
                        continue
                    key = f"{p}::{fn}"
                    if key in allowed:
                        print(f"kept  {length:4d} lines  {p}:{line} {fn}  ({allowed[key]})")
                    else:
                        print(f"LONG  {length:4d} lines  {p}:{line} {fn}")
                        bad += 1
    print(f"functions over {a.max} lines not allowed: {bad}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
