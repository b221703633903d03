"""The house: which of the project's packages import which, drawn and checked.

    python tools/import_graph.py            # the Mermaid drawing (docs/architecture.md)
    python tools/import_graph.py --check    # exit FAILED if any import runs up or sideways

Every `import` and `from ... import` is read from the source with `ast`, wherever it is (at
module level or inside a function), relative imports resolved against the importing module.
The floors, lowest first: the model, the wire, the two processes, the tools. A package may
import only packages on lower floors (and itself); the two processes never import each other.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mavlink_bridge.exit_codes import ExitCode

ROOT = Path(__file__).resolve().parents[1]
FLOORS: dict[str, int] = {
    "slung_load_model": 0,
    "mavlink_bridge": 1,
    "offboard": 2,
    "plant_sim": 2,
    "tools": 3,
}
FLOOR_NAMES = ("model", "wire", "processes", "tools")
# Third-party packages only one floor may import: the wire owns MAVLink.
OWNED_IMPORTS = {"pymavlink": "mavlink_bridge"}
# Within the bridge, one module selects MAVLink 2 and imports pymavlink for everyone.
PYMAVLINK_GATE = "mavlink_bridge/dialect.py"


@dataclass(frozen=True)
class Import:
    path: str  # the importing file, relative to the repository
    line: int
    module: str  # the absolute module name imported

    @property
    def top(self) -> str:
        return self.module.split(".")[0]


def module_name(path: Path, root: Path = ROOT) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(source: str, path: str, module: str, is_package: bool) -> Iterator[Import]:
    """Every import in `source` (a file of `module`), relative ones made absolute."""
    tree = ast.parse(source, path)
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield Import(path, node.lineno, alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                assert node.module is not None
                yield Import(path, node.lineno, node.module)
                continue
            base = package.split(".") if package else []
            if node.level > 1:
                base = base[: len(base) - (node.level - 1)]
            target = ".".join([*base, node.module] if node.module else base)
            if node.module is None:  # `from . import a, b`: each name may be a module
                for alias in node.names:
                    yield Import(path, node.lineno, f"{target}.{alias.name}")
            else:
                yield Import(path, node.lineno, target)


def project_imports(root: Path = ROOT) -> Iterator[Import]:
    for package in FLOORS:
        for path in sorted((root / package).rglob("*.py")):
            rel = str(path.relative_to(root))
            yield from imports_of(
                path.read_text(), rel, module_name(path, root), path.name == "__init__.py"
            )


def violations(found: Iterator[Import]) -> list[str]:
    """What breaks the house's rules, one line each (empty: the house is sound)."""
    bad = []
    for imp in found:
        here = imp.path.split("/")[0]
        there = imp.top
        if there in FLOORS and there != here and FLOORS[there] >= FLOORS[here]:
            way = "beside it" if FLOORS[there] == FLOORS[here] else "above it"
            bad.append(f"{imp.path}:{imp.line} imports {imp.module} ({there} is {way})")
        owner = OWNED_IMPORTS.get(there)
        if owner is not None and here not in (owner, "tools"):
            bad.append(f"{imp.path}:{imp.line} imports {there}: only {owner} may")
        if there == "pymavlink" and here == "mavlink_bridge" and imp.path != PYMAVLINK_GATE:
            bad.append(f"{imp.path}:{imp.line} imports pymavlink: use {PYMAVLINK_GATE}")
    return bad


def package_edges(found: Iterator[Import]) -> set[tuple[str, str]]:
    return {
        (imp.path.split("/")[0], imp.top)
        for imp in found
        if imp.top in FLOORS and imp.top != imp.path.split("/")[0]
    }


def mermaid(edges: set[tuple[str, str]]) -> str:
    """The drawing: one subgraph per floor, top floor first; arrows point down."""
    lines = ["flowchart TB"]
    for floor in sorted(set(FLOORS.values()), reverse=True):
        lines.append(f"  subgraph floor{floor}[{FLOOR_NAMES[floor]}]")
        lines.extend(f"    {p}" for p, f in FLOORS.items() if f == floor)
        lines.append("  end")
    lines.extend(f"  {a} --> {b}" for a, b in sorted(edges))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="import_graph.py",
        description="Draw the project's package imports as Mermaid, or --check the floors.",
    )
    p.add_argument("--check", action="store_true", help="exit 1 on any upward/sideways import")
    args = p.parse_args(argv)
    if args.check:
        bad = violations(project_imports())
        for line in bad:
            print(line)
        print(f"{len(bad)} violation(s)" if bad else "the house is sound: every import runs down")
        return ExitCode.FAILED if bad else ExitCode.OK
    print(mermaid(package_edges(project_imports())))
    return ExitCode.OK


if __name__ == "__main__":
    sys.exit(main())
