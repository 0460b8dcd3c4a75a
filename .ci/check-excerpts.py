#!/usr/bin/env python3
"""Checks that every excerpt block quoted in a document is the study's.

    check-excerpts.py DOC GENERATED [--write]

A block is the text between `<!-- excerpt NAME -->` and `<!-- /excerpt -->`.
Every block in DOC must be present in GENERATED (the study's excerpts.md)
with the same text; `--write` copies the study's blocks into DOC instead.
"""
import re
import sys

BLOCK = re.compile(r"<!-- excerpt (\S+) -->\n(.*?)<!-- /excerpt -->", re.S)


def main(argv):
    if len(argv) not in (3, 4) or (len(argv) == 4 and argv[3] != "--write"):
        sys.exit(__doc__)
    doc_path, gen_path = argv[1], argv[2]
    doc = open(doc_path, encoding="utf-8").read()
    generated = dict(BLOCK.findall(open(gen_path, encoding="utf-8").read()))
    quoted = BLOCK.findall(doc)
    if not quoted:
        sys.exit(f"{doc_path}: no excerpt blocks")
    stale = []
    for name, text in quoted:
        if name not in generated:
            sys.exit(f"{doc_path}: excerpt {name!r} is not in {gen_path}")
        if text != generated[name]:
            stale.append(name)
    if len(argv) == 4:
        doc = BLOCK.sub(
            lambda m: f"<!-- excerpt {m[1]} -->\n{generated[m[1]]}<!-- /excerpt -->", doc
        )
        open(doc_path, "w", encoding="utf-8").write(doc)
        print(f"{doc_path}: rewrote {len(stale)} of {len(quoted)} excerpts")
    elif stale:
        sys.exit(
            f"{doc_path}: excerpts {', '.join(stale)} differ from {gen_path} "
            f"(run .ci/check-excerpts.py {doc_path} {gen_path} --write)"
        )


if __name__ == "__main__":
    main(sys.argv)
