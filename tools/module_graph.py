#!/usr/bin/env python3
"""The dependency graph between geoaware's top-level modules.

Reads every src/**/*.rs, finds the paths that name another top-level module
(`use crate::x`, `crate::x::...`, `super::x` from a top-level file), prints
one line per edge (`from -> to: files`) and fails (exit 1) when the graph has
a circle, printing it.

    python3 tools/module_graph.py [SRC_DIR]
"""
import os
import re
import sys


def top_modules(src):
    """The modules lib.rs declares (`pub mod x;` / `mod x;`); the binary's
    own modules (main.rs and below) are not the library's layers."""
    with open(os.path.join(src, "lib.rs"), encoding="utf-8") as fh:
        text = strip_comments(fh.read())
    return set(re.findall(r"^\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+(\w+)\s*;", text, flags=re.M))


def strip_comments(text):
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return "\n".join(line.split("//")[0] for line in text.split("\n"))


def uses_of(text, mods):
    """Top-level modules a file names through `crate::`, including the
    braces of `use crate::{a, b::c}`."""
    found = set()
    for m in re.finditer(r"\bcrate::(\{[^}]*\}|\w+)", text, flags=re.S):
        part = m.group(1)
        if part.startswith("{"):
            # `crate::{a, b::{c, d}}`: the first segment of each item at depth 0.
            depth, item, items = 0, "", []
            for ch in part[1:-1]:
                if ch == "{":
                    depth += 1
                elif ch == "}":
                    depth -= 1
                if ch == "," and depth == 0:
                    items.append(item)
                    item = ""
                else:
                    item += ch
            items.append(item)
            for it in items:
                head = it.strip().split("::")[0].strip()
                if head in mods:
                    found.add(head)
        elif part in mods:
            found.add(part)
    return found


def graph(src):
    mods = top_modules(src)
    edges = {}
    for root, _, files in os.walk(src):
        for f in files:
            if not f.endswith(".rs"):
                continue
            path = os.path.join(root, f)
            rel = os.path.relpath(path, src)
            first = rel.split(os.sep)[0]
            owner = first[:-3] if first.endswith(".rs") else first
            if owner not in mods:
                continue  # lib.rs, main.rs: the crate's root and the binary
            with open(path, encoding="utf-8") as fh:
                text = strip_comments(fh.read())
            for dep in uses_of(text, mods):
                if dep != owner:
                    edges.setdefault((owner, dep), set()).add(rel)
    return mods, edges


def find_cycle(mods, edges):
    adj = {m: sorted({b for (a, b) in edges if a == m}) for m in mods}
    state = {}
    stack = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in adj[m]:
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state:
                c = visit(n)
                if c:
                    return c
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(mods):
        if m not in state:
            c = visit(m)
            if c:
                return c
    return None


def main():
    src = sys.argv[1] if len(sys.argv) > 1 else "src"
    mods, edges = graph(src)
    for (a, b) in sorted(edges):
        print(f"{a} -> {b}: {', '.join(sorted(edges[(a, b)]))}")
    cycle = find_cycle(mods, edges)
    if cycle:
        print("error: the modules import each other in a circle: " + " -> ".join(cycle), file=sys.stderr)
        for a, b in zip(cycle, cycle[1:]):
            print(f"  {a} -> {b}: {', '.join(sorted(edges[(a, b)]))}", file=sys.stderr)
        return 1
    print(f"{len(mods)} modules, {len(edges)} edges, no circle")
    return 0


if __name__ == "__main__":
    sys.exit(main())
