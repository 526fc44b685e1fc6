#!/usr/bin/env python3
"""Mutation testing of odah's GLSL passes (issue #32), outside CI.

cargo-mutants mutates Rust only; this does for a shader what it does for a
function: one small change at a time (an operator, a comparison, a swizzle, a
literal), then the tests that cover the pass. A mutant the build rejects
(glslang or naga) is unviable; one the tests pass is missed.

    tools/shader_mutants.py glsl/lbs_skin.comp --test body_lbs [--filter gpu_] [--max 40] [--seed 1]
    tools/shader_mutants.py glsl/lbs_skin.comp --test body_lbs --only mutants.out/shaders/lbs_skin.comp.txt

The shader is restored after every mutant, also on Ctrl-C. Results go to
mutants.out/shaders/<file>.txt (one line per mutant) and a summary to stdout;
`--only` retries the mutants an earlier results file lists as missed (after
new tests) and writes <file>.only.txt beside it.
Run scripts/mutants' environment first (source scripts/lavapipe-env).
"""
import argparse
import pathlib
import random
import re
import signal
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent

# (name, pattern, replacement): each match is one mutant.
RULES = [
    ("+ -> -", r"(?<=[\w\)\]]) \+ (?=[\w\(])", " - "),
    ("- -> +", r"(?<=[\w\)\]]) - (?=[\w\(])", " + "),
    ("* -> /", r"(?<=[\w\)\]]) \* (?=[\w\(])", " / "),
    ("< -> <=", r"(?<=\w) < (?=[\w\(])", " <= "),
    ("<= -> <", r" <= ", " < "),
    ("> -> >=", r"(?<=\w) > (?=[\w\(])", " >= "),
    (">= -> >", r" >= ", " > "),
    ("== -> !=", r" == ", " != "),
    ("!= -> ==", r" != ", " == "),
    ("&& -> ||", r" && ", " || "),
    ("+= -> -=", r" \+= ", " -= "),
    (".x -> .y", r"\.x\b", ".y"),
    (".y -> .z", r"\.y\b", ".z"),
    (".z -> .x", r"\.z\b", ".x"),
    ("1.0 -> 0.0", r"\b1\.0\b", "0.0"),
    ("0.5 -> 1.0", r"\b0\.5\b", "1.0"),
    ("2.0 -> 1.0", r"\b2\.0\b", "1.0"),
    ("n -> n+1", r"(?<![\w.])([1-9])u?(?![\w.])", None),
    ("negate", r"= -(?=\w)", "= "),
]


def code_spans(text):
    """Lines that are code: not comments, preprocessor, or declarations of
    bindings (mutating those only breaks the build)."""
    for i, line in enumerate(text.split("\n")):
        s = line.strip()
        if not s or s.startswith(("//", "#", "layout", "*", "/*")):
            continue
        code = line.split("//", 1)[0]
        yield i, code


def mutants(text):
    lines = text.split("\n")
    out = []
    for i, code in code_spans(text):
        for name, pat, rep in RULES:
            for m in re.finditer(pat, code):
                if rep is None:
                    new = str(int(m.group(1)) + 1) + m.group(0)[len(m.group(1)):]
                else:
                    new = rep
                mutated = code[: m.start()] + new + code[m.end():]
                rest = lines[i][len(code):]
                out.append((i + 1, name, code.strip(), mutated.strip(), mutated + rest))
    return out


def run(cmd, timeout):
    try:
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
        return p.returncode, p.stdout + p.stderr
    except subprocess.TimeoutExpired:
        return None, ""


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("shader")
    ap.add_argument("--test", action="append", required=True, help="cargo test target (repeatable)")
    ap.add_argument("--max", type=int, default=0, help="at most this many mutants, drawn by --seed (0: all)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--profile", default="mutants")
    ap.add_argument("--timeout", type=float, default=300)
    ap.add_argument("--filter", action="append", default=[],
                    help="only the tests whose names contain this (repeatable), as scripts/mutants")
    ap.add_argument("--only", help="an earlier results file: retry just the mutants it lists as MISSED")
    a = ap.parse_args()
    path = (ROOT / a.shader).resolve()
    original = path.read_text()
    ms = mutants(original)
    total = len(ms)
    if a.only:
        missed = set()
        for row in pathlib.Path(a.only).read_text().splitlines():
            status, where, name, _, _, after = row.split("\t")
            if status == "MISSED":
                missed.add((int(where.rsplit(":", 1)[1]), name, after))
        ms = [m for m in ms if (m[0], m[1], m[3]) in missed]
        found = {(m[0], m[1], m[3]) for m in ms}
        if found != missed:
            sys.exit(f"shader_mutants: {len(missed - found)} of {a.only}'s missed mutants are not in {a.shader} any more")
    elif a.max and len(ms) > a.max:
        ms = sorted(random.Random(a.seed).sample(ms, a.max))
    base = ["cargo", "test", "--profile", a.profile, "--quiet"]
    for t in a.test:
        base += ["--test", t]

    def restore(*_):
        path.write_text(original)
        sys.exit(130)

    signal.signal(signal.SIGINT, restore)
    signal.signal(signal.SIGTERM, restore)
    filters = ["--", *a.filter] if a.filter else []
    rc, log = run(base + filters, a.timeout * 3)
    if rc != 0:
        sys.exit(f"shader_mutants: the tests fail on the unmutated tree:\n{log[-3000:]}")
    results = []
    lines = original.split("\n")
    try:
        for n, (line, name, before, after, new_line) in enumerate(ms, 1):
            mutated = lines.copy()
            mutated[line - 1] = new_line
            path.write_text("\n".join(mutated))
            t0 = time.time()
            rc, log = run(base + ["--no-run"], a.timeout)
            if rc != 0:
                status = "unviable"
            else:
                rc, log = run(base + filters, a.timeout)
                status = "timeout" if rc is None else ("caught" if rc != 0 else "MISSED")
            results.append((status, line, name, before, after))
            print(f"[{n}/{len(ms)}] {status:8} {a.shader}:{line} {name}: {after}  ({time.time() - t0:.0f} s)", flush=True)
    finally:
        path.write_text(original)
    outdir = ROOT / "mutants.out" / "shaders"
    outdir.mkdir(parents=True, exist_ok=True)
    (outdir / (path.name + (".only.txt" if a.only else ".txt"))).write_text(
        "".join(f"{s}\t{a.shader}:{l}\t{nm}\t{b}\t=>\t{af}\n" for s, l, nm, b, af in results)
    )
    count = {s: sum(1 for r in results if r[0] == s) for s in ("caught", "MISSED", "timeout", "unviable")}
    viable = count["caught"] + count["MISSED"] + count["timeout"]
    score = 100.0 * (count["caught"] + count["timeout"]) / viable if viable else float("nan")
    print(f"{a.shader}: {total} mutants, {len(ms)} tried: {count['caught']} caught, {count['MISSED']} missed, "
          f"{count['timeout']} timeout, {count['unviable']} unviable; score {score:.1f} % of viable")
    for s, l, nm, b, af in results:
        if s == "MISSED":
            print(f"  missed {a.shader}:{l} {nm}: {b}  =>  {af}")


if __name__ == "__main__":
    main()
