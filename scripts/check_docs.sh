#!/usr/bin/env bash
# The docs still point at what exists and their cheap commands still run (run by scripts/check.sh).
#
#   scripts/check_docs.sh            (from anywhere inside the repository; ≈ 5 s)
#
# 1. Links: every relative link and image path in README.md, docs/*.md, sim/README.md,
#    CONTRIBUTING.md, CHANGELOG.md and ARCHITECTURE.md names an existing file, and a `#anchor`
#    an existing heading of that file (GitHub's anchors: lower case, punctuation dropped, spaces
#    to hyphens). Links inside code (fenced blocks, `inline`) are not links and are skipped.
# 2. Commands: a fenced block right after a `<!-- doc-check -->` line is run, line by line, with
#    bash from the repository's root, `adp-bridge` and `adp-sim` being the debug binaries that
#    `cargo test` built (target/debug; BIN_DIR overrides). Every line must exit 0 within 60 s.
#    A fenced block right after `<!-- doc-check: output -->` is output the doc quotes: each of
#    its non-empty lines must appear, whitespace-trimmed, in what the commands of the block
#    before it printed (stdout and stderr). Only cheap commands get the marker (help, a
#    --no-figures reproduction, a report on a stored log): no flights.
set -euo pipefail
cd "$(dirname "$0")/.."

BIN_DIR=${BIN_DIR:-$PWD/target/debug}
for b in adp-bridge adp-sim; do
    if [[ ! -x "$BIN_DIR/$b" ]]; then
        echo "check_docs: $BIN_DIR/$b missing (build it: cargo build --workspace, or run cargo test first)" >&2
        exit 1
    fi
done

mkdir -p target/doc-check   # where the doc-check commands write (--json needs its directory)
BIN_DIR="$BIN_DIR" python3 - README.md docs/*.md sim/README.md CONTRIBUTING.md CHANGELOG.md ARCHITECTURE.md <<'EOF'
import os, re, subprocess, sys, tempfile, unicodedata

files = sys.argv[1:]
errors = []
FENCE = re.compile(r"^\s*(```|~~~)")
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")


def slug(text):
    """GitHub's heading anchor: markup stripped, lower case, only letters, digits, '-', '_'
    and spaces kept, spaces to hyphens."""
    text = re.sub(r"`([^`]*)`", r"\1", text)
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", text)
    text = re.sub(r"<[^>]+>", "", text).strip().lower()
    out = []
    for ch in text:
        cat = unicodedata.category(ch)
        if ch in "-_" or cat[0] in "LN" or cat == "Mn":
            out.append(ch)
        elif ch == " ":
            out.append("-")
    return "".join(out)


def scan(path):
    """(anchors, links with line numbers, doc-check blocks) of one markdown file."""
    anchors, seen, links, blocks = set(), {}, [], []
    marker, in_fence, fence, block_start = None, False, None, 0
    lines = open(path, encoding="utf-8").read().split("\n")
    for n, line in enumerate(lines, 1):
        m = FENCE.match(line)
        if in_fence:
            if m and m.group(1) == fence:
                in_fence = False
                if marker:
                    blocks.append((marker, block_start, lines[block_start:n - 1]))
                    marker = None
            continue
        if m:
            in_fence, fence, block_start = True, m.group(1), n
            continue
        s = line.strip()
        if s == "<!-- doc-check -->":
            marker = "run"
            continue
        if s == "<!-- doc-check: output -->":
            marker = "output"
            continue
        if s:
            marker = None if not s.startswith("<!--") else marker
        h = HEADING.match(line)
        if h:
            a = slug(h.group(2))
            k = seen.get(a, 0)
            seen[a] = k + 1
            anchors.add(a if k == 0 else f"{a}-{k}")
        for a in re.findall(r'<a\s+(?:name|id)="([^"]+)"', line):
            anchors.add(a)
        code_free = re.sub(r"`[^`]*`", "", line)
        for target in LINK.findall(code_free):
            links.append((n, target))
    return anchors, links, blocks


cache = {}
def info(path):
    if path not in cache:
        cache[path] = scan(path)
    return cache[path]


n_links = 0
for path in files:
    if not os.path.exists(path):
        errors.append(f"{path}: missing (scripts/check_docs.sh checks it)")
        continue
    _, links, _ = info(path)
    for n, target in links:
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        n_links += 1
        file_part, _, anchor = target.partition("#")
        dest = os.path.normpath(os.path.join(os.path.dirname(path), file_part)) if file_part else path
        if not os.path.exists(dest):
            errors.append(f"{path}:{n}: link to {target}: {dest} does not exist")
            continue
        if anchor:
            if not dest.endswith(".md") or os.path.isdir(dest):
                continue
            if anchor not in info(dest)[0]:
                errors.append(f"{path}:{n}: link to {target}: no heading #{anchor} in {dest}")

bin_dir = os.environ["BIN_DIR"]
env = dict(os.environ, PATH=bin_dir + os.pathsep + os.environ["PATH"], NO_COLOR="1")
n_cmds = n_out = 0
for path in files:
    if not os.path.exists(path):
        continue
    printed = None
    for kind, start, body in info(path)[2]:
        if kind == "run":
            printed = ""
            for line in body:
                cmd = line.strip()
                if not cmd or cmd.startswith("#"):
                    continue
                n_cmds += 1
                try:
                    r = subprocess.run(["bash", "-c", cmd], env=env, capture_output=True,
                                       text=True, timeout=60)
                except subprocess.TimeoutExpired:
                    errors.append(f"{path}:{start}: `{cmd}` took over 60 s")
                    continue
                printed += r.stdout + r.stderr
                if r.returncode != 0:
                    tail = (r.stdout + r.stderr).strip().splitlines()[-3:]
                    errors.append(f"{path}:{start}: `{cmd}` exited {r.returncode}: " + " | ".join(tail))
                else:
                    print(f"check_docs: ran {path}:{start}: {cmd}")
        else:
            if printed is None:
                errors.append(f"{path}:{start}: a doc-check output block with no doc-check command block before it")
                continue
            have = {l.strip() for l in printed.splitlines()}
            for line in body:
                if line.strip():
                    n_out += 1
                    if line.strip() not in have:
                        errors.append(f"{path}:{start}: quoted output no longer printed: {line.strip()}")

for e in errors:
    print("check_docs: " + e, file=sys.stderr)
print(f"check_docs: {len(files)} files, {n_links} relative links, {n_cmds} commands, "
      f"{n_out} quoted output lines: {'FAILED, ' + str(len(errors)) + ' problem(s)' if errors else 'ok'}")
sys.exit(1 if errors else 0)
EOF
