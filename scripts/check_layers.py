#!/usr/bin/env python3
"""The structure checks of the workspace (issue 26), run by scripts/test.sh:

* no import circle between the files of any Rust crate or of the Python
  packages (``training/unrealnet_train``, ``clients/python``): the crates'
  edges are kept by Cargo, the files' edges inside a crate only by this;
* no Rust or Python source file over ``MAX_FILE_LINES`` lines;
* the top crate's ``src/`` (the command line) under ``MAX_TOP_LINES`` lines.

A Rust file's edges are the modules its code names (``crate::a::b``,
``super::x``, ``self::x``, a child or sibling module in a ``use``), comments
and strings left out, resolved through the re-exports of ``lib.rs`` /
``mod.rs`` (``pub use a::X`` makes ``crate::X`` an edge to ``a``); ``mod``
declarations and re-exports themselves are not edges. Exit status 1 and one
line per problem when anything fails.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MAX_FILE_LINES = 1000
MAX_TOP_LINES = 6000
RUST_CRATES = ["src", *sorted(str(p.parent.relative_to(ROOT)) + "/src" for p in ROOT.glob("crates/*/Cargo.toml")), "clients/rust/src"]
PY_PACKAGES = ["training/unrealnet_train", "clients/python/unrealnet_client"]


def strip_rust(text: str) -> str:
    """Code without comments, string and char literals (roughly: enough for paths)."""
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    text = re.sub(r'r#*"(?:.|\n)*?"#*', '""', text)
    text = re.sub(r'"(?:\\.|[^"\\])*"', '""', text)
    return "\n".join(line.split("//", 1)[0] for line in text.split("\n"))


def rust_modules(src: Path) -> dict[tuple[str, ...], Path]:
    mods = {}
    for p in src.rglob("*.rs"):
        rel = p.relative_to(src).with_suffix("").parts
        if rel[0] == "bin":
            continue
        if rel[-1] in ("mod", "lib", "main"):
            rel = rel[:-1]
        mods[rel] = p
    return mods


def is_root_file(p: Path) -> bool:
    return p.name in ("mod.rs", "lib.rs", "main.rs")


def reexports(code: str) -> dict[str, list[str]]:
    """`pub use a::b::{X, Y as Z};` -> {X: [a, b, X], Z: [a, b, Y]}."""
    out: dict[str, list[str]] = {}
    for m in re.finditer(r"pub(?:\([^)]*\))?\s+use\s+([^;]+);", code):
        body = " ".join(m.group(1).split())
        if "{" in body:
            prefix, names = body.split("{", 1)
            names = names.rsplit("}", 1)[0].split(",")
        elif "::" in body:
            prefix, last = body.rsplit("::", 1)
            names = [last]
        else:
            prefix, names = "", [body]
        segs = [s for s in prefix.strip().strip(":").split("::") if s]
        for n in names:
            n = n.strip()
            if not n or "::" in n:
                continue
            src, _, alias = n.partition(" as ")
            out[(alias or src).strip()] = segs + [src.strip()]
    return out


def check_rust(src: Path, problems: list[str]) -> None:
    mods = rust_modules(src)
    codes = {k: strip_rust(p.read_text()) for k, p in mods.items()}
    exports = {k: reexports(codes[k]) for k, p in mods.items() if is_root_file(p)}

    def resolve(base: tuple[str, ...], segs: list[str], depth: int = 0) -> tuple[str, ...] | None:
        node = base
        for s in segs:
            if node + (s,) in mods:
                node = node + (s,)
                continue
            ex = exports.get(node, {}).get(s)
            if ex is not None and depth < 8:
                target = ex[:-1]
                if target and target[0] in ("crate", "self", "super"):
                    t = resolve_rel(node, target, depth + 1)
                    return t if t is not None else node
                if target and node + (target[0],) in mods:
                    return resolve(node, target, depth + 1) or node
                return None  # an external crate's item
            return node
        return node

    def resolve_rel(here: tuple[str, ...], segs: list[str], depth: int = 0):
        base = here
        i = 0
        while i < len(segs) and segs[i] in ("crate", "self", "super"):
            if segs[i] == "crate":
                base = ()
            elif segs[i] == "super":
                base = base[:-1]
            i += 1
        return resolve(base, segs[i:], depth)

    edges: dict[tuple[str, ...], set[tuple[str, ...]]] = {k: set() for k in mods}
    for k, p in mods.items():
        code = codes[k]
        # unit tests (`#[cfg(test)] mod tests { use super::*; .. }`, at the
        # end of a file) are not the module's edges
        cut = re.search(r"#\[cfg\(test\)\]\s*(?:pub\s+)?mod\s+\w+\s*\{", code)
        if cut:
            code = code[: cut.start()]
        if is_root_file(p):
            # declarations and re-exports are not edges
            code = re.sub(r"(?m)^\s*(?:#\[[^\]]*\]\s*)*pub(?:\([^)]*\))?\s+(?:mod|use)\s+[^;]+;", "", code)
            code = re.sub(r"(?m)^\s*(?:#\[[^\]]*\]\s*)*mod\s+\w+\s*;", "", code)
        found = set()
        for m in re.finditer(r"\b((?:crate|super|self)(?:::\w+)+)", code):
            t = resolve_rel(k, m.group(1).split("::"))
            if t is not None:
                found.add(t)
        # `use child::...` (2018 paths are relative to the module)
        for m in re.finditer(r"\buse\s+(\w+)::", code):
            if k + (m.group(1),) in mods:
                found.add(k + (m.group(1),))
        for t in found:
            if t != k:
                edges[k].add(t)
    for cycle in cycles(edges):
        names = [str(mods[n].relative_to(ROOT)) for n in cycle]
        problems.append(f"import circle in {src.relative_to(ROOT)}: " + " -> ".join(names + names[:1]))


def check_python(pkg: Path, problems: list[str]) -> None:
    if not pkg.is_dir():
        return
    mods = {p.stem: p for p in pkg.glob("*.py") if p.stem != "__init__"}
    edges = {m: set() for m in mods}
    for m, p in mods.items():
        text = p.read_text()
        for mm in re.finditer(r"(?m)^\s*from\s+\.(\w*)\s+import\s+([^\n(]+|\([^)]*\))", text):
            target, names = mm.group(1), mm.group(2)
            if target:
                edges[m].add(target)
            else:
                for n in re.split(r"[,\s()]+", names):
                    if n in mods:
                        edges[m].add(n)
        for mm in re.finditer(r"(?m)^\s*(?:from|import)\s+" + re.escape(pkg.name) + r"\.(\w+)", text):
            edges[m].add(mm.group(1))
        edges[m].discard(m)
        edges[m] &= set(mods)
    for cycle in cycles(edges):
        names = [str(mods[n].relative_to(ROOT)) for n in cycle]
        problems.append("import circle: " + " -> ".join(names + names[:1]))


def cycles(edges: dict) -> list[list]:
    """The strongly connected components of more than one node (Tarjan)."""
    index, low, on, stack, out = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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
    for v in list(edges):
        if v not in index:
            visit(v)
    return out


def main() -> int:
    problems: list[str] = []
    for src in RUST_CRATES:
        if (ROOT / src).is_dir():
            check_rust(ROOT / src, problems)
    for pkg in PY_PACKAGES:
        check_python(ROOT / pkg, problems)
    files = [p for d in ("src", "crates", "clients", "training", "benches", "tests", "scripts", "fuzz", "deploy")
             for p in (ROOT / d).rglob("*") if p.suffix in (".rs", ".py") and "target" not in p.parts
             and ".venv" not in p.parts and "egg-info" not in str(p)]
    for p in sorted(files):
        n = len(p.read_text(errors="replace").splitlines())
        if n > MAX_FILE_LINES:
            problems.append(f"{p.relative_to(ROOT)}: {n} lines, over {MAX_FILE_LINES}")
    top = sum(len(p.read_text().splitlines()) for p in (ROOT / "src").rglob("*.rs"))
    if top > MAX_TOP_LINES:
        problems.append(f"src/ (the top crate): {top} lines, over {MAX_TOP_LINES}")
    for line in problems:
        print(line)
    print(f"structure: {len(problems)} problem(s); top crate src/ {top} lines")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
