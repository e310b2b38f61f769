#!/usr/bin/env python3
"""The workspace's crate graph, from `cargo metadata`, as a Mermaid diagram.

    scripts/crate-graph.py            print the diagram
    scripts/crate-graph.py --write    put it into docs/ARCHITECTURE.md between its markers
    scripts/crate-graph.py --check    fail when docs/ARCHITECTURE.md holds another one

Nodes are the workspace's packages; an arrow A --> B says A's code uses B (a normal
dependency: what A's library or binary is built from; test-only dependencies are left out).
"""
import json
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "ARCHITECTURE.md"
BEGIN = "<!-- crate-graph:begin (scripts/crate-graph.py --write) -->"
END = "<!-- crate-graph:end -->"


def metadata():
    out = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--no-deps", "--offline"],
        cwd=ROOT, check=True, capture_output=True, text=True,
    ).stdout
    return json.loads(out)


RUNTIME = {"stack", "v2v"}
TOOLS = {"actor-reasoner", "bench", "evaluation", "launcher", "monitor", "recorder", "sim",
         "stack-tests", "system-tests"}


def group(package):
    """Where a package sits: a process on the vehicle, what the processes share, a library,
    or a research tool."""
    name = package["name"]
    if name.startswith("ar-"):
        return "processes"
    if name in RUNTIME:
        return "runtime"
    if name in TOOLS:
        return "tools"
    return "libraries"


def diagram():
    packages = sorted(metadata()["packages"], key=lambda p: p["name"])
    names = {p["name"] for p in packages}
    ident = {n: n.replace("-", "_") for n in names}
    lines = ["```mermaid", "flowchart LR"]
    titles = {
        "processes": "processes on the vehicle",
        "runtime": "what the processes share",
        "libraries": "libraries",
        "tools": "research tools, CLI and tests",
    }
    for g in ["processes", "runtime", "libraries", "tools"]:
        members = [p["name"] for p in packages if group(p) == g]
        if not members:
            continue
        lines.append(f'  subgraph {g}["{titles[g]}"]')
        lines += [f"    {ident[m]}[{m}]" for m in members]
        lines.append("  end")
    for p in packages:
        deps = sorted({
            d["name"] for d in p["dependencies"]
            if d["name"] in names and d.get("kind") is None
        })
        lines += [f"  {ident[p['name']]} --> {ident[d]}" for d in deps]
    lines.append("```")
    return "\n".join(lines) + "\n"


def current(text):
    start, end = text.index(BEGIN) + len(BEGIN), text.index(END)
    return text[start:end].strip("\n") + "\n"


def main():
    graph = diagram()
    mode = sys.argv[1] if len(sys.argv) > 1 else ""
    if mode == "--write":
        text = DOC.read_text()
        start, end = text.index(BEGIN) + len(BEGIN), text.index(END)
        DOC.write_text(text[:start] + "\n" + graph + text[end:])
    elif mode == "--check":
        if current(DOC.read_text()) != graph:
            sys.exit(f"{DOC} holds a stale crate graph: run scripts/crate-graph.py --write")
    else:
        sys.stdout.write(graph)


if __name__ == "__main__":
    main()
