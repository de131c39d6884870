#!/usr/bin/env python3
"""No import circle between the files of src/, and the layers of docs/architecture.md kept.

    python3 tests/scripts/import_cycles.py [--graph]

Builds the file-level import graph of the crate: an edge from file A to file B for every path
in A that names an item of B, from `use crate::…`, `use super::…`, `use self::…` (nested groups
expanded) and `crate::…`, `super::…`, `self::…` paths in code, each resolved to the deepest file
that exists (`src/a/b.rs` or `src/a/b/mod.rs`; an inline `mod tests { … }` is part of its file,
so its `super::` is the file's own module). Declaring a child (`mod x;`) is no edge, and neither
is a module's root re-exporting items of its own children (`pub use x::Item;` in `a.rs` or
`a/mod.rs`). Comments and string literals are skipped.

Prints every cycle (a strongly connected component of more than one file) with the references
that close it, then every import against the layer rule of docs/architecture.md ("a module only
imports the ones below it"), and exits 1 if there is either. `--graph` prints every edge too.
"""

import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
SRC = ROOT / "src"

# The layers of docs/architecture.md, each module with the modules directly below it that it may
# import; a module may import whatever those may, transitively. The top row (processes,
# commands, benchmarks, the robot client) imports every row below and one another; nothing below
# imports them.
BELOW = {
    "domain": [],
    "device": ["domain"],
    "scene": ["domain", "device"],
    "env": ["scene"],
    "nets": ["env"],
    "planner": ["env"],
    "train": ["nets", "planner"],
    "store": ["domain", "scene"],
    "scene_cache": ["env", "store"],
    "jobs": ["train", "store", "scene_cache"],
    "infer": ["jobs"],
    "api": ["infer"],
}
TOP = ["server", "cli", "bench", "robot"]

# Imports against the layers that docs/architecture.md means to allow: (from, to) → why.
ALLOWED = {}


def allowed_below():
    """Every module → the set of modules it may import."""
    closure = {}

    def below(module):
        if module not in closure:
            found = set()
            for lower in BELOW[module]:
                found |= {lower} | below(lower)
            closure[module] = found
        return closure[module]

    for module in BELOW:
        below(module)
    everything = set(BELOW) | set(TOP)
    for module in TOP:
        closure[module] = everything - {module}
    return closure


def blank(text):
    """The text with comments, string and character literals replaced by spaces (newlines
    kept, so offsets and line numbers stay those of the file)."""
    out = list(text)
    i, n = 0, len(text)

    def wipe(start, end):
        for k in range(start, end):
            if out[k] != "\n":
                out[k] = " "

    while i < n:
        c = text[i]
        if text.startswith("//", i):
            end = text.find("\n", i)
            end = n if end < 0 else end
            wipe(i, end)
            i = end
        elif text.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if text.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif text.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            wipe(i, j)
            i = j
        elif (m := re.compile(r'b?r(#*)"').match(text, i)) and (
            i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")
        ):
            close = '"' + m.group(1)
            end = text.find(close, m.end())
            end = n if end < 0 else end + len(close)
            wipe(i, end)
            i = end
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            wipe(i, j + 1)
            i = j + 1
        elif c == "'" and (m := re.compile(r"'(\\(u\{[0-9a-fA-F]+\}|x..|.)|[^'\\\n])'").match(text, i)):
            wipe(i, m.end())
            i = m.end()
        else:
            i += 1
    return "".join(out)


def module_of(path):
    """`src/a/b.rs` and `src/a/b/mod.rs` → ("a", "b"); `src/lib.rs` → ()."""
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "mod" or parts == ["lib"]:
        parts = parts[:-1]
    return tuple(parts)


def inline_modules(clean):
    """(start, end, name) of every inline `mod name { … }` of a file."""
    spans = []
    for m in re.finditer(r"\bmod\s+(\w+)\s*\{", clean):
        depth, j = 0, m.end() - 1
        while j < len(clean):
            if clean[j] == "{":
                depth += 1
            elif clean[j] == "}":
                depth -= 1
                if depth == 0:
                    break
            j += 1
        spans.append((m.end(), j, m.group(1)))
    return spans


def expand_use(tree):
    """A use tree (`a::{b, c::{d as e, self}, f::*}`) → its paths, each (segments, the name it
    brings in: the last segment or its rename; None for a glob)."""
    tree = re.sub(r"\s+as\s+", "@", tree.strip())
    tree = re.sub(r"\s+", "", tree)
    if tree.startswith("::"):
        tree = tree[2:]
    m = re.match(r"^((?:[\w]+::)*)\{(.*)\}$", tree)
    if not m:
        path, _, rename = tree.partition("@")
        segments = [s for s in path.split("::") if s]
        if segments[-1:] == ["*"]:
            return [(segments[:-1], None)]
        name = rename or segments[-1]
        # `a::b::{self}` names `a::b`.
        if segments[-1:] == ["self"]:
            segments = segments[:-1]
            name = rename or (segments[-1] if segments else None)
        return [(segments, name)]
    prefix = [s for s in m.group(1).split("::") if s]
    items, depth, start, body = [], 0, 0, m.group(2)
    for k, ch in enumerate(body + ","):
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
        elif ch == "," and depth == 0:
            if body[start:k]:
                items.append(body[start:k])
            start = k + 1
    paths = []
    for item in items:
        for segments, name in expand_use(item):
            if not segments and item == "self":  # `a::{self}` brings in `a`
                name = prefix[-1] if prefix else None
            paths.append((prefix + segments, name))
    return paths


def absolute(segments, here):
    """A path's segments from module `here` made absolute (from the crate root); None for paths
    outside the crate."""
    head = segments[0]
    if head == "crate":
        start, rest = [], segments[1:]
    elif head in ("self", "super"):
        start, rest = list(here), segments
        while rest and rest[0] in ("self", "super"):
            if rest[0] == "super":
                if not start:
                    return None
                start.pop()
            rest = rest[1:]
    else:
        return None
    return start + rest


def resolve(segments, here, modules, reexports):
    """A path's segments from module `here` → the module (a key of `modules`) holding what it
    names: the deepest existing prefix, and through a root's re-export of a child's item (the
    path `crate::a::Item`, where `a` re-exports `Item` of `a::b`, names `a::b`'s). None for
    paths outside the crate."""
    full = absolute(segments, here) if segments else None
    for _ in range(16):  # re-exports of re-exports, no deeper
        if full is None:
            return None
        k = next(k for k in range(len(full), -1, -1) if tuple(full[:k]) in modules)
        module = tuple(full[:k])
        through = reexports.get(module, {}).get(full[k]) if k < len(full) else None
        if through is None:
            return module
        full = through + full[k + 1 :]
    return module


USE = re.compile(r"(?P<vis>\bpub(?:\s*\([^)]*\))?\s+)?\buse\s+(?P<tree>[^;]+);")
PATH = re.compile(r"(?<![\w$:])((?:crate|self|super)(?:\s*::\s*(?:\w+))+)")


class File:
    """A source file: its module, its text without comments and literals, its inline modules."""

    def __init__(self, path):
        self.path = path
        self.module = module_of(path)
        self.clean = blank(path.read_text(errors="replace"))
        self.spans = inline_modules(self.clean)

    def module_at(self, offset):
        """The module at an offset: the file's, or an inline one within it."""
        module = list(self.module)
        for start, end, name in self.spans:
            if start <= offset <= end:
                module.append(name)
        return tuple(module)

    def line_of(self, offset):
        return self.clean.count("\n", 0, offset) + 1

    def uses(self):
        """(match, module there, segments, name) of every `use` of the file."""
        for m in USE.finditer(self.clean):
            here = self.module_at(m.start())
            for segments, name in expand_use(m.group("tree")):
                yield m, here, segments, name

    def reexports(self, modules):
        """Name → absolute segments of what the file's module re-exports (`pub use`, its paths
        from `crate`, `self`, `super` or a child module)."""
        found = {}
        for m, here, segments, name in self.uses():
            if m.group("vis") and here == self.module and name is not None:
                if segments and here + (segments[0],) in modules:
                    segments = ["self"] + segments
                target = absolute(segments, here)
                if target:
                    found[name] = target
        return found


def references(file, modules, reexports):
    """(line, target module, path text) of every reference of a file to a module."""
    found = []
    masked = list(file.clean)
    for m, here, segments, _ in file.uses():
        masked[m.start() : m.end()] = re.sub(r"[^\n]", " ", m.group(0))
        target = resolve(segments, here, modules, reexports)
        if target is None:
            continue
        # A module's root re-exporting its own children's items is not an import of them.
        own = target[: len(file.module)] == file.module
        if m.group("vis") and own and here == file.module:
            continue
        found.append((file.line_of(m.start()), target, "::".join(segments)))
    masked = "".join(masked)
    for m in PATH.finditer(masked):
        segments = re.sub(r"\s+", "", m.group(1)).split("::")
        target = resolve(segments, file.module_at(m.start()), modules, reexports)
        if target is not None:
            found.append((file.line_of(m.start()), target, "::".join(segments)))
    return found


def strongly_connected(graph):
    """Tarjan's components of `graph` (node → set of nodes)."""
    index, low, stack, on_stack, components = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            components.append(sorted(component))

    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return components


def main():
    files = {}
    for path in sorted(SRC.rglob("*.rs")):
        if path == SRC / "main.rs":
            continue  # the binary: a crate of its own, over `hausr::`
        file = File(path)
        files[file.module] = file
    reexports = {module: file.reexports(files) for module, file in files.items()}
    name = lambda module: str(files[module].path.relative_to(ROOT))
    graph, why = {}, {}
    for module, file in files.items():
        graph.setdefault(module, set())
        for line, target, text in references(file, files, reexports):
            if target == module:
                continue
            graph[module].add(target)
            why.setdefault((module, target), (line, text))
    if "--graph" in sys.argv[1:]:
        for module in sorted(graph):
            for target in sorted(graph[module]):
                print(f"{name(module)} -> {name(target)}")

    failed = False
    cycles = [c for c in strongly_connected(graph) if len(c) > 1]
    for component in cycles:
        failed = True
        print(f"import cycle between {len(component)} files:")
        members = set(component)
        for module in component:
            for target in sorted(graph[module] & members):
                line, text = why[(module, target)]
                print(f"  {name(module)}:{line} -> {name(target)}  ({text})")
    if not cycles:
        print(f"import cycles: none among {len(files)} files")

    may = allowed_below()
    violations = []
    for module in sorted(graph):
        for target in sorted(graph[module]):
            if not module or not target or module[0] == target[0]:
                continue
            if module[0] not in may or target[0] not in may:
                violations.append((module, target, "a module the layer rule does not list"))
            elif target[0] not in may[module[0]] and (module[0], target[0]) not in ALLOWED:
                violations.append((module, target, f"{module[0]} does not sit above {target[0]}"))
    for module, target, reason in violations:
        failed = True
        line, text = why[(module, target)]
        print(f"layer rule: {name(module)}:{line} imports {name(target)} ({text}): {reason}")
    if not violations:
        print("layer rule (docs/architecture.md): kept")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
