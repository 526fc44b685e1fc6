#!/usr/bin/env python3
"""The shape of odah's library, for issue #27's before/after figures.

    python3 tools/module_graph.py [--functions N]

Prints, for src/ (the library; main.rs is the CLI):
- each top-level module and the top-level modules it imports (any
  `crate::x`, `use crate::{x, ...}` or `super::x` that reaches another one);
- import circles between top-level modules (none is the goal);
- library modules that import a CLI layer (`commands`; none is the goal);
- the lines of src/main.rs and src/cli/, and the functions longer than N
  lines (default 100), longest first.

A reading of the source text, not of rustc's resolution: good enough to
count edges and long functions, not a compiler."""

import argparse
import re
import sys
from collections import defaultdict
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src"


def module_of(path: Path) -> list[str]:
    """The module path of a source file: src/fit/gpu.rs -> ['fit', 'gpu']."""
    rel = path.relative_to(SRC).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] in ("mod", "lib", "main"):
        parts = parts[:-1]
    return parts


# The binary's own modules (src/main.rs and src/cli/): the CLI layer.
CLI = {"cli"}


def top_levels() -> set[str]:
    names = set()
    for p in SRC.iterdir():
        if p.name in CLI:
            continue
        if p.is_dir():
            names.add(p.name)
        elif p.suffix == ".rs" and p.stem not in ("lib", "main"):
            names.add(p.stem)
    return names


def strip_comments(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return "\n".join(line.split("//")[0] for line in text.splitlines())


def imports(path: Path, tops: set[str]) -> set[str]:
    """Top-level modules a file refers to."""
    text = strip_comments(path.read_text())
    found = set()
    for m in re.finditer(r"crate::(\{[^}]*\}|\w+)", text):
        grp = m.group(1)
        names = re.findall(r"(?:^|[{,\s])(\w+)", grp.strip("{}")) if grp.startswith("{") else [grp]
        found.update(n for n in names if n in tops)
    mod = module_of(path)
    # `super::x` reaches the crate root only from a top-level module itself
    # (src/x.rs or src/x/mod.rs); from anything below one it stays inside it.
    if len(mod) == 1:
        for m in re.finditer(r"super::(\w+)", text):
            if m.group(1) in tops:
                found.add(m.group(1))
    return found


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, on, stack, out = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def functions(path: Path) -> list[tuple[int, str, int]]:
    """(lines, name, first line) of every fn with a body, by brace matching."""
    lines = path.read_text().splitlines()
    out = []
    fn = re.compile(r"^\s*(pub(\([\w:]+\))?\s+)?(const\s+)?(unsafe\s+)?fn\s+(\w+)")
    for i, line in enumerate(lines):
        m = fn.match(line)
        if not m:
            continue
        depth, started = 0, False
        for j in range(i, len(lines)):
            code = lines[j].split("//")[0]
            code = re.sub(r'"(\\.|[^"\\])*"', '""', code)
            code = re.sub(r"'(\\.|[^'\\])'", "''", code)
            for ch in code:
                if ch == "{":
                    depth += 1
                    started = True
                elif ch == "}":
                    depth -= 1
            if started and depth == 0:
                out.append((j - i + 1, m.group(5), i + 1))
                break
            if not started and code.rstrip().endswith(";"):
                break
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--functions", type=int, default=100, help="list functions longer than this")
    args = ap.parse_args()
    tops = top_levels()
    graph = defaultdict(set)
    files = sorted(p for p in SRC.rglob("*.rs"))
    for p in files:
        mod = module_of(p)
        if not mod or mod[0] in CLI:  # lib.rs / main.rs / the CLI layer
            continue
        graph[mod[0]].update(imports(p, tops) - {mod[0]})
    print("## Imports between top-level modules (library)\n")
    for m in sorted(tops):
        print(f"- {m} → {', '.join(sorted(graph.get(m, ()))) or '(none)'}")
    circ = cycles(graph)
    print("\n## Import circles\n")
    print("\n".join(f"- {' ⇄ '.join(c)}" for c in circ) or "none")
    # The old CLI layer inside the library was `commands`; the binary's is
    # src/cli/, which the library cannot import at all.
    layer = sorted(m for m, deps in graph.items() if "commands" in deps)
    print("\n## Library modules importing a CLI layer\n")
    print(", ".join(layer) if layer else "none")
    main_rs = SRC / "main.rs"
    cli_lines = sum(len(p.read_text().splitlines()) for p in (SRC / "cli").glob("*.rs")) if (SRC / "cli").is_dir() else 0
    print(f"\n## src/main.rs: {len(main_rs.read_text().splitlines())} lines (src/cli/: {cli_lines})\n")
    long = []
    for p in files:
        for n, name, line in functions(p):
            if n > args.functions:
                long.append((n, f"{p.relative_to(SRC.parent)}:{line} {name}"))
    long.sort(reverse=True)
    over200 = sum(1 for n, _ in long if n > 200)
    print(f"## Functions over {args.functions} lines: {len(long)} ({over200} over 200)\n")
    for n, where in long:
        print(f"- {n:4d}  {where}")


if __name__ == "__main__":
    main()
