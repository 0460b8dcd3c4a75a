#!/usr/bin/env python3
"""The cycle check itself, on small constructed crates: it must fail on a
two-file cycle however the files name each other (a `use` of `crate::`,
a `super::` path from a folder module, an inline path, a re-export), and
pass on the same files without the back edge."""

import subprocess
import sys
import tempfile
from pathlib import Path

CHECK = Path(__file__).with_name("import-cycles.py")


def check(files):
    with tempfile.TemporaryDirectory() as d:
        for name, text in files.items():
            p = Path(d) / name
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(text)
        r = subprocess.run([sys.executable, CHECK, d], capture_output=True, text=True)
        return r.returncode, r.stdout


CASES = {
    # name: (files, expect a cycle)
    "use crate:: both ways": (
        {
            "lib.rs": "mod a;\nmod b;\n",
            "a.rs": "use crate::b::B;\npub struct A;\n",
            "b.rs": "use crate::a::A;\npub struct B;\n",
        },
        True,
    ),
    # The shape of solver/arrowhead/mod.rs <-> solver/system.rs.
    "folder module and its sibling, through super::": (
        {
            "lib.rs": "mod solver;\n",
            "solver/mod.rs": "mod arrowhead;\nmod system;\n",
            "solver/arrowhead/mod.rs": "use super::system::System;\npub struct Arrow;\n",
            "solver/system.rs": "use super::arrowhead::Arrow;\npub struct System;\n",
        },
        True,
    ),
    "an inline path, no use item": (
        {
            "lib.rs": "mod a;\nmod b;\n",
            "a.rs": "pub fn f() -> u8 { crate::b::g() }\n",
            "b.rs": "pub fn g() -> u8 { 1 }\npub fn h() -> u8 { crate::a::f() }\n",
        },
        True,
    ),
    "through a re-export of the parent": (
        {
            "lib.rs": "mod m;\n",
            "m/mod.rs": "mod a;\nmod b;\npub use a::A;\n",
            "m/a.rs": "use super::b::B;\npub struct A;\n",
            "m/b.rs": "use super::A;\npub struct B;\n",
        },
        True,
    ),
    # Each file one way, the folders both ways: a.rs -> m/b.rs while
    # m/c.rs -> a.rs is a cycle of the modules `a` and `m`.
    "two folders through different files": (
        {
            "lib.rs": "mod a;\nmod m;\n",
            "a.rs": "use crate::m::b::B;\npub struct A;\n",
            "m/mod.rs": "pub mod b;\npub mod c;\n",
            "m/b.rs": "pub struct B;\n",
            "m/c.rs": "use crate::a::A;\npub struct C;\n",
        },
        True,
    ),
    "a test module may use any layer": (
        {
            "lib.rs": "mod a;\nmod b;\n",
            "a.rs": "use crate::b::B;\npub struct A;\n",
            "b.rs": "pub struct B;\n#[cfg(test)]\nmod tests {\n    use crate::a::A;\n}\n",
        },
        False,
    ),
    "one direction only": (
        {
            "lib.rs": "mod a;\nmod b;\n",
            "a.rs": "use crate::b::B;\npub struct A;\n",
            "b.rs": "pub struct B;\n",
        },
        False,
    ),
    "a comment naming the other file is no import": (
        {
            "lib.rs": "mod a;\nmod b;\n",
            "a.rs": "use crate::b::B;\npub struct A;\n",
            "b.rs": "// unlike crate::a::A\npub struct B;\n",
        },
        False,
    ),
}


def main():
    failed = 0
    for name, (files, cycle) in CASES.items():
        code, out = check(files)
        if (code != 0) != cycle or (cycle and "import cycle" not in out):
            failed += 1
            print(f"FAIL {name}: exit {code}, output {out.strip()!r}")
        else:
            print(f"ok   {name}")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
