#!/usr/bin/env python3
"""The module import graph of src/, and its cycles.

Reads every `use crate::…`, `crate::x::…`, `super::…` and `self::…` path (and
`use child::…` of a module's own children) in src/**/*.rs, with comments,
strings and `#[cfg(test)]` modules left out, and builds two graphs:

  - the top-level modules of the library (`cli`, `config`, `data`, `models`,
    …): an edge A -> B when a file under A names something of B;
  - within models/, one node per folder or file (`models`, `models/simd`,
    `models/gcn_gru`, `models/gcn_gru/fused`, …): an edge when a file names
    something that lives in another. A folder's mod.rs and its own files
    are separate nodes, so `mod.rs` re-exporting a file that uses it back is
    a cycle too.

Prints each graph's cycles: every group of modules that reach one another
(a strongly connected component), the cycles of up to --longest modules in
it, and the references that make their edges; exits 1 if there is any.

  python3 scripts/import-graph.py            # the cycles, exit 1 if any
  python3 scripts/import-graph.py --edges    # every edge too
  python3 scripts/import-graph.py --tests    # with #[cfg(test)] modules
"""

import argparse
import re
import signal
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / "src"


def strip(text):
    """`text` with comments, string and char literals blanked (newlines
    kept, so line numbers hold)."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            i = j
        elif text.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if text.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif text.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif re.match(r'b?r#*"', text[i:i + 12]) and not (i and (text[i - 1].isalnum() or text[i - 1] == "_")):
            m = re.match(r'b?r(#*)"', text[i:])
            end = '"' + m.group(1)
            j = text.find(end, i + m.end())
            j = n if j < 0 else j + len(end)
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append(re.sub(r"[^\n]", " ", text[i:j + 1]))
            i = j + 1
        elif c == "'":
            # A char literal ('a', '\n', '\u{1F600}'), not a lifetime ('a).
            m = re.match(r"'(\\u\{[0-9a-fA-F]+\}|\\.|[^\\'])'", text[i:])
            if m:
                out.append(" " * m.end())
                i += m.end()
            else:
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def drop_test_modules(code):
    """`code` without `#[cfg(test)] mod name { … }` blocks."""
    while True:
        m = re.search(r"#\[cfg\(test\)\]\s*(pub(\([^)]*\))?\s+)?mod\s+\w+\s*\{", code)
        if not m:
            return code
        depth, j = 1, m.end()
        while j < len(code) and depth:
            depth += {"{": 1, "}": -1}.get(code[j], 0)
            j += 1
        code = code[: m.start()] + re.sub(r"[^\n]", " ", code[m.start():j]) + code[j:]


def module_of(path):
    """src/a/b.rs and src/a/b/mod.rs -> ["a", "b"]; src/lib.rs -> []."""
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] in ("mod", "lib"):
        parts = parts[:-1]
    return parts


def expand_use(tree):
    """`a::{b, c::{d, e}}` -> ["a::b", "a::c::d", "a::c::e"]."""
    tree = re.sub(r"\s+", "", tree)
    m = re.search(r"\{", tree)
    if not m:
        return [re.sub(r"\bas\w+$", "", tree)] if tree else []
    prefix = tree[: m.start()]
    depth, parts, cur = 0, [], ""
    for ch in tree[m.end():]:
        if ch == "{":
            depth += 1
        elif ch == "}":
            if depth == 0:
                break
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    parts.append(cur)
    out = []
    for p in parts:
        for q in expand_use(p):
            out.append(prefix + q if q != "self" else prefix.rstrip(":"))
    return out


def children_of(code):
    return set(re.findall(r"^\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+(\w+)\s*;", code, re.M))


def references(path, code):
    """(absolute path segments, line) of each path `code` names in the crate."""
    here = module_of(path)
    kids = children_of(code)
    refs = []

    def resolve(segs):
        if segs[0] == "crate":
            return segs[1:]
        if segs[0] in ("super", "self"):
            base = list(here)
            while segs and segs[0] in ("super", "self"):
                if segs[0] == "super":
                    base = base[:-1]
                segs = segs[1:]
            return base + segs
        if segs[0] in kids:
            return here + segs
        return None

    def line_of(pos):
        return code.count("\n", 0, pos) + 1

    spans = []
    for m in re.finditer(r"\buse\s+([^;]*);", code):
        spans.append((m.start(), m.end()))
        for p in expand_use(m.group(1)):
            segs = [s for s in p.split("::") if s]
            if segs and (target := resolve(segs)) is not None:
                refs.append((target, line_of(m.start())))
    in_use = lambda pos: any(a <= pos < b for a, b in spans)
    names = "crate|super|self" + "".join("|" + re.escape(k) for k in kids)
    for m in re.finditer(r"(?<![\w:$])((?:%s)(?:::\w+)+)" % names, code):
        if in_use(m.start()):
            continue
        segs = m.group(1).split("::")
        if (target := resolve(segs)) is not None:
            refs.append((target, line_of(m.start())))
    return refs


def sccs(nodes, edges):
    """Tarjan's strongly connected components."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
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
            out.append(sorted(comp))

    sys.setrecursionlimit(10_000)
    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return out


def short_cycles(comp, edges, longest):
    """Every simple cycle of at most `longest` modules within `comp`, each
    once (starting at its smallest module), shortest first."""
    members, found = set(comp), []

    def walk(path):
        v = path[-1]
        for w in sorted(edges[v]):
            if w == path[0]:
                found.append(list(path))
            elif w in members and w > path[0] and w not in path and len(path) < longest:
                walk(path + [w])

    for start in sorted(comp):
        walk([start])
    return sorted(found, key=lambda c: (len(c), c))


def report(title, nodes, edges, why, show_edges, longest):
    print(f"== {title}: {len(nodes)} modules, {sum(len(v) for v in edges.values())} edges")
    if show_edges:
        for a in sorted(edges):
            for b in sorted(edges[a]):
                print(f"  {a} -> {b}: {', '.join(sorted(why[(a, b)]))}")
    found = 0
    for comp in sccs(nodes, edges):
        if len(comp) < 2:
            continue
        found += 1
        print(f"cycle among {len(comp)} modules: {', '.join(comp)}")
        cycles = short_cycles(comp, edges, longest)
        for c in cycles:
            print(f"  {' -> '.join(c + [c[0]])}")
        if not cycles:
            print(f"  (no cycle of {longest} modules or fewer: --longest N)")
        for a, b in sorted({(c[i], c[(i + 1) % len(c)]) for c in cycles for i in range(len(c))}):
            sites = sorted(why[(a, b)])
            more = f" (+{len(sites) - 3} more)" if len(sites) > 3 else ""
            print(f"    {a} -> {b}: {', '.join(sites[:3])}{more}")
    if not found:
        print("no cycles")
    return found


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--edges", action="store_true", help="print every edge")
    ap.add_argument("--tests", action="store_true", help="count #[cfg(test)] modules too")
    ap.add_argument("--longest", type=int, default=3, metavar="N",
                    help="list the cycles of up to N modules (default 3)")
    args = ap.parse_args()

    files = sorted(p for p in SRC.rglob("*.rs") if p.name != "main.rs")
    model_nodes = {"/".join(module_of(p)) for p in files if module_of(p)[:1] == ["models"]}
    top_nodes = {module_of(p)[0] for p in files if module_of(p)}
    top, inner = defaultdict(set), defaultdict(set)
    top_why, inner_why = defaultdict(set), defaultdict(set)

    def model_node(segs):
        """The deepest models/ node a path is inside."""
        for k in range(len(segs), 0, -1):
            if "/".join(segs[:k]) in model_nodes:
                return "/".join(segs[:k])
        return None

    for p in files:
        here = module_of(p)
        if not here:
            continue  # lib.rs: the module list
        code = strip(p.read_text())
        if not args.tests:
            code = drop_test_modules(code)
        for target, line in references(p, code):
            if not target:
                continue
            site = f"{p.relative_to(ROOT)}:{line}"
            a, b = here[0], target[0]
            if b in top_nodes and a != b:
                top[a].add(b)
                top_why[(a, b)].add(site)
            if a == "models" and b == "models":
                na, nb = model_node(here), model_node(target)
                if nb and na != nb:
                    inner[na].add(nb)
                    inner_why[(na, nb)].add(site)
    for n in top_nodes:
        top.setdefault(n, set())
    for n in model_nodes:
        inner.setdefault(n, set())
    found = report("top-level modules", top_nodes, top, top_why, args.edges, args.longest)
    found += report("within models/", model_nodes, inner, inner_why, args.edges, args.longest)
    return 1 if found else 0


if __name__ == "__main__":
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `| head` is not an error
    sys.exit(main())
