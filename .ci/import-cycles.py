#!/usr/bin/env python3
"""Fails if the files of any crate import each other in a cycle.

Every path a file names through `crate::`, `super::` or `self::` (in `use`
items and inline) is resolved to the file that defines the item, following
`pub use` re-exports (so `crate::Breakdown`, re-exported by lib.rs, counts
as a use of error.rs). A strongly connected component of more than one file
is a cycle. So is one among sibling modules (test modules aside), a folder module standing for
all its files: `solver/arrowhead/structure.rs` using `solver/system.rs`
while `system.rs` uses `arrowhead/mod.rs` is a cycle of `arrowhead` and
`system`. Usage: .ci/import-cycles.py [--known SRC:MOD,MOD,...] SRC...

`--known` names one module-level cycle that is reported but tolerated,
exactly as it stands (one that grows or changes fails): a debt with its
issue, not an exemption.
"""

import re
import sys
from pathlib import Path

PATH_RE = re.compile(r"\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)+)")
USE_RE = re.compile(r"\buse\s+([^;]+);", re.S)
MOD_RE = re.compile(r"^\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+([a-z_][a-z0-9_]*)\s*;", re.M)


def strip_comments(text):
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def split_inline_modules(text):
    """The text without its inline `mod name { … }` blocks, and the blocks."""
    inner, out, pos = [], [], 0
    for mt in re.finditer(r"\bmod\s+([a-z_][a-z0-9_]*)\s*\{", text):
        if mt.start() < pos:
            continue
        depth, k = 0, mt.end() - 1
        while k < len(text):
            depth += text[k] == "{"
            depth -= text[k] == "}"
            if depth == 0:
                break
            k += 1
        out.append(text[pos : mt.start()])
        inner.append((mt.group(1), text[mt.end() : k]))
        pos = k + 1
    out.append(text[pos:])
    return "".join(out), inner


def expand_use(tree):
    """`a::{b, c::{d, e}}` -> ['a::b', 'a::c::d', 'a::c::e']."""
    tree = re.sub(r"\s+", "", tree)
    out = []

    def rec(prefix, t):
        if "{" not in t:
            t = re.sub(r"\bas\b.*", "", t)
            out.append(prefix + t)
            return
        head, rest = t.split("{", 1)
        body = rest[: rest.rfind("}")]
        depth, part, parts = 0, "", []
        for ch in body:
            if ch == "," and depth == 0:
                parts.append(part)
                part = ""
                continue
            depth += ch == "{"
            depth -= ch == "}"
            part += ch
        parts.append(part)
        for p in parts:
            if p:
                rec(prefix + head, p)

    rec("", tree)
    return [re.sub(r"as[A-Za-z_0-9]+$", "", p) for p in out]


class Crate:
    def __init__(self, src):
        self.src = Path(src)
        self.files = {}  # module path tuple -> file
        root = self.src / "lib.rs"
        if not root.exists():
            root = self.src / "main.rs"
        self.add((), root)
        self.reexports = {m: self.pub_uses(m) for m in self.files}

    def add(self, module, path):
        self.files[module] = path
        text = strip_comments(path.read_text())
        base = path.parent if path.name in ("lib.rs", "mod.rs", "main.rs") or module == () else path.with_suffix("")
        for name in MOD_RE.findall(text):
            for cand in (base / f"{name}.rs", base / name / "mod.rs"):
                if cand.exists():
                    self.add(module + (name,), cand)
                    break

    def pub_uses(self, module):
        text = strip_comments(self.files[module].read_text())
        names = {}
        for m in re.finditer(r"\bpub(?:\([^)]*\))?\s+use\s+([^;]+);", text):
            for p in expand_use(m.group(1)):
                segs = p.split("::")
                names[segs[-1]] = segs
        return names

    def absolute(self, module, segs):
        if segs[0] == "crate":
            return list(segs[1:])
        base = list(module)
        i = 0
        while i < len(segs) and segs[i] in ("super", "self"):
            if segs[i] == "super":
                base = base[:-1]
            i += 1
        return base + list(segs[i:])

    def resolve(self, module, segs, depth=0):
        """The module whose file defines what `segs` (from `module`) names."""
        path = self.absolute(module, segs)
        cur = ()
        for i, s in enumerate(path):
            if cur + (s,) in self.files:
                cur = cur + (s,)
                continue
            re_ = self.reexports.get(cur, {}).get(s)
            if re_ and re_[0] not in ("crate", "super", "self") and cur + (re_[0],) in self.files:
                re_ = ["self"] + re_
            if re_ and depth < 20 and re_[0] in ("crate", "super", "self"):
                return self.resolve(cur, re_, depth + 1)
            return cur
        return cur

    def graph(self, tests=True):
        """File edges; without `tests`, those of test modules (a `tests`
        file or inline `mod tests`) left out: a test may use any layer."""
        edges = {m: set() for m in self.files}
        for m, f in self.files.items():
            if not tests and m and m[-1] == "tests":
                continue
            # An inline module (`mod tests { … }`) is scanned as a child of
            # the file's module: its `super` is the file.
            outer, inner = split_inline_modules(strip_comments(f.read_text()))
            inner = [(n, t) for n, t in inner if tests or n != "tests"]
            for text, module in [(outer, m)] + [(t, m + ("<inline>",)) for _, t in inner]:
                self.scan(m, module, text, edges)
        return edges

    def scan(self, m, module, text, edges):
        if True:
            for u in USE_RE.findall(text):
                for p in expand_use(u):
                    segs = [s for s in p.split("::") if s != "*"]
                    if not segs:
                        continue
                    # A path from a child module (`use child::Item`) is
                    # relative to this one.
                    if segs[0] not in ("crate", "super", "self") and module + (segs[0],) in self.files:
                        segs = ["self"] + segs
                    if segs[0] in ("crate", "super", "self"):
                        t = self.resolve(module, segs)
                        if t != m:
                            edges[m].add(t)
            for head, tail in PATH_RE.findall(USE_RE.sub("", text)):
                segs = [head] + tail.strip(":").split("::")
                t = self.resolve(module, segs)
                if t != m:
                    edges[m].add(t)


def sccs(edges):
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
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
            out.append(comp)

    sys.setrecursionlimit(10000)
    for v in edges:
        if v not in index:
            visit(v)
    return out


def sibling_edges(edges):
    """File edges lifted to the level where the two files' modules part:
    `a::x::y -> a::z` becomes `a::x -> a::z`. A module using its own
    ancestor or descendant is inside one folder and lifts to nothing."""
    out = {}
    for a, targets in edges.items():
        for b in targets:
            k = 0
            while k < min(len(a), len(b)) and a[k] == b[k]:
                k += 1
            if k == len(a) or k == len(b):
                continue
            out.setdefault(a[: k + 1], set()).add(b[: k + 1])
            out.setdefault(b[: k + 1], set())
    return out


def main():
    bad = False
    args, known = sys.argv[1:], set()
    while args and args[0] == "--known":
        src, mods = args[1].split(":", 1)
        known.add((src.rstrip("/"), tuple(sorted(mods.split(",")))))
        args = args[2:]
    for src in args:
        crate = Crate(src)
        edges = crate.graph(tests=False)
        # The crate root declares every module and re-exports their items:
        # it is the crate's table of contents, not a layer of it.
        for m in edges:
            edges[m].discard(())
        edges[()] = set()
        cycles = [c for c in sccs(edges) if len(c) > 1]
        for c in cycles:
            bad = True
            names = sorted(str(crate.files[m].relative_to(crate.src)) for m in c)
            print(f"{src}: import cycle among {', '.join(names)}")
        lifted = sibling_edges(edges)
        folder_cycles = [c for c in sccs(lifted) if len(c) > 1 and any(len(m) > 0 for m in c)]
        for c in folder_cycles:
            names = sorted("::".join(m) for m in c)
            if (src.rstrip("/"), tuple(names)) in known:
                print(f"{src}: known import cycle among the modules {', '.join(names)} (tolerated)")
                continue
            bad = True
            print(f"{src}: import cycle among the modules {', '.join(names)}")
        cycles += [c for c in folder_cycles if (src.rstrip("/"), tuple(sorted("::".join(m) for m in c))) not in known]
        if not cycles:
            print(f"{src}: {len(crate.files)} files, no import cycle")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
