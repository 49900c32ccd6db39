#!/usr/bin/env python3
"""Refuse an import cycle between files of one folder (run by scripts/check_layers.sh).

    import_cycles.py [--crate-root DIR]...      (default: src sim/src)

Each `.rs` file below a crate root is a module (`src/app/config.rs` is `crate::app::config`;
`mod.rs`, `lib.rs` and `main.rs` are their folder's module). A file *uses* a sibling (another
file of its folder, not the folder's own `mod.rs` / `lib.rs` / `main.rs`) when a non-comment line
names it by path: `crate::app::config::…`, `super::config::…` (from `src/app/mission.rs`), or
inside a `use …::{…}` group. The check fails on any cycle among siblings (a → b → a, or
longer): one of them should own what both need. Prints each cycle and exits 1; else prints
"import cycles: none" and exits 0.
"""
import argparse
import os
import re
import sys

PARENTS = {"mod.rs", "lib.rs", "main.rs"}


def module_path(root, path):
    """Module path (list of names, without `crate`) of the file `path` under crate root `root`."""
    rel = os.path.relpath(path, root)
    parts = rel[:-3].split(os.sep)
    if parts[-1] in ("mod", "lib", "main"):
        parts = parts[:-1]
    return parts


def strip_comments(text):
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return "\n".join(line.split("//", 1)[0] for line in text.splitlines())


def expand_use(tree):
    """`a::{b::C, d}` → ["a::b::C", "a::d"] (nested groups, `self`, globs and renames kept)."""
    tree = re.sub(r"\s+", "", tree)
    out = []

    def go(prefix, s):
        i = s.find("{")
        if i < 0:
            for item in split_top(s):
                item = item.split("as", 1)[0] if re.search(r"\bas\b", item) else item
                out.append(prefix + item)
            return
        head, body = s[:i], s[i + 1:matching(s, i)]
        for item in split_top(body):
            if item == "self":
                out.append((prefix + head).rstrip(":"))
            else:
                go(prefix + head, item)

    go("", tree)
    return out


def matching(s, i):
    depth = 0
    for j in range(i, len(s)):
        depth += {"{": 1, "}": -1}.get(s[j], 0)
        if depth == 0:
            return j
    return len(s)


def split_top(s):
    items, depth, cur = [], 0, ""
    for ch in s:
        if ch == "," and depth == 0:
            items.append(cur)
            cur = ""
            continue
        depth += {"{": 1, "}": -1}.get(ch, 0)
        cur += ch
    if cur:
        items.append(cur)
    return [i for i in items if i]


def paths_named(text):
    """Every `crate::…` / `super::…` / `self::…` path a file's code names."""
    text = strip_comments(text)
    found = []
    for m in re.finditer(r"\buse\s+([^;]+);", text):
        found += expand_use(m.group(1))
    found += re.findall(r"\b((?:crate|super|self)(?:::\w+)+)", text)
    return found


def resolve(path, here):
    """The absolute module path (list) `path` names from module `here` (list), or None."""
    parts = path.split("::")
    if parts[0] == "crate":
        return parts[1:]
    base = list(here)
    while parts and parts[0] in ("super", "self"):
        if parts[0] == "super":
            if not base:
                return None
            base = base[:-1]
        parts = parts[1:]
    return base + parts


def edges(root):
    """{file: {sibling files it uses}} for every folder below `root`."""
    files = {}
    for d, _, names in os.walk(root):
        for n in names:
            if n.endswith(".rs"):
                p = os.path.join(d, n)
                files[p] = module_path(root, p)
    by_module = {tuple(m): p for p, m in files.items()}
    graph = {}
    for p, mod in files.items():
        if os.path.basename(p) in PARENTS:
            continue
        # A file's own module is `here`; `super` from it is its folder's module.
        here = mod
        text = open(p, encoding="utf-8").read()
        uses = set()
        for named in paths_named(text):
            target = resolve(named, here)
            if not target:
                continue
            # The longest prefix that is a module file.
            for k in range(len(target), 0, -1):
                q = by_module.get(tuple(target[:k]))
                if q:
                    break
            else:
                continue
            same_folder = os.path.dirname(q) == os.path.dirname(p)
            if q != p and same_folder and os.path.basename(q) not in PARENTS:
                uses.add(q)
        graph[p] = uses
    return graph


def cycles(graph):
    """Elementary cycles found by DFS (each reported once, from its smallest file)."""
    found, seen = [], set()
    for start in sorted(graph):
        stack = [(start, [start])]
        while stack:
            node, path = stack.pop()
            for nxt in sorted(graph.get(node, ())):
                if nxt == start:
                    key = frozenset(path)
                    if key not in seen and min(path) == start:
                        seen.add(key)
                        found.append(path + [start])
                elif nxt not in path and nxt > start:
                    stack.append((nxt, path + [nxt]))
    return found


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--crate-root", action="append", dest="roots")
    a = ap.parse_args()
    roots = a.roots or ["src", "sim/src"]
    bad = []
    for r in roots:
        bad += cycles(edges(r))
    for c in bad:
        print("import cycle: " + " → ".join(c))
    if bad:
        print(f"import cycles: {len(bad)} (one file of each should own what both need)")
        return 1
    print("import cycles: none")
    return 0


if __name__ == "__main__":
    sys.exit(main())
