"""The import rules of docs/architecture.md, checked on the source tree.

- four floors (model, wire, processes, tools): a package imports only packages below it, also
  inside functions and through relative imports (`tools/import_graph.py` reads them);
- offboard and plant_sim never import each other;
- only mavlink_bridge imports pymavlink (through `mavlink_bridge/dialect.py`) or names MAVLink
  messages and wire fields;
- the drawing in docs/architecture.md is the one the imports make.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator
from pathlib import Path

import import_graph
import pytest

from mavlink_bridge.dialect import mavlink

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("slung_load_model", "offboard", "plant_sim", "mavlink_bridge")
# Wire-level names that only the bridge may spell (message names, encoder methods, fields that
# exist only on the wire).
MESSAGE_NAMES = {m.msgname for m in mavlink.mavlink_map.values()}
WIRE_FIELDS = {
    "time_boot_ms",
    "time_usec",
    "type_mask",
    "custom_mode",
    "base_mode",
    "system_status",
    "target_system",
    "target_component",
    "param_id",
    "param_value",
    "mavpackettype",
    "get_srcSystem",
    "get_srcComponent",
    "get_type",
}


def sources(package: str) -> Iterator[Path]:
    yield from sorted((ROOT / package).rglob("*.py"))


def docstring_nodes(tree: ast.AST) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list):
            for stmt in body:
                if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
                    ids.add(id(stmt.value))
    return ids


def wire_names(tree: ast.AST) -> Iterator[tuple[int, str]]:
    skip = docstring_nodes(tree)
    for node in ast.walk(tree):
        words: list[str] = []
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip:
            words = [node.value]
        elif isinstance(node, ast.Attribute):
            words = [node.attr]
        elif isinstance(node, ast.Name):
            words = [node.id]
        elif isinstance(node, ast.keyword) and node.arg:
            words = [node.arg]
        for w in words:
            low = w.lower()
            if (
                w in MESSAGE_NAMES
                or w in WIRE_FIELDS
                or any(low in (f"{m.lower()}_encode", f"{m.lower()}_send") for m in MESSAGE_NAMES)
            ):
                yield getattr(node, "lineno", 0), w


def test_every_import_runs_down_a_floor() -> None:
    bad = import_graph.violations(import_graph.project_imports(ROOT))
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize(
    ("path", "source", "expected"),
    [
        ("slung_load_model/x.py", "import mavlink_bridge.link\n", "is above it"),
        ("mavlink_bridge/x.py", "def f():\n    from offboard import app\n", "is above it"),
        ("mavlink_bridge/sub/x.py", "from ...plant_sim import physics\n", "is above it"),
        ("offboard/x.py", "from plant_sim.physics import Truth\n", "is beside it"),
        ("plant_sim/x.py", "import offboard.loop\n", "is beside it"),
        ("offboard/x.py", "import pymavlink\n", "only mavlink_bridge may"),
        ("mavlink_bridge/x.py", "from pymavlink import mavutil\n", "use mavlink_bridge/dialect"),
        ("slung_load_model/x.py", "from tools import demo\n", "is above it"),
    ],
)
def test_the_floor_checker_catches_each_kind_of_violation(
    path: str, source: str, expected: str
) -> None:
    module = import_graph.module_name(ROOT / path, ROOT)
    found = import_graph.imports_of(source, path, module, is_package=False)
    bad = import_graph.violations(found)
    assert len(bad) == 1 and expected in bad[0], bad


def test_relative_imports_resolve_against_their_module() -> None:
    found = list(
        import_graph.imports_of(
            "from ..codec import x\nfrom . import encode\n",
            "mavlink_bridge/autopilot_side/decode.py",
            "mavlink_bridge.autopilot_side.decode",
            is_package=False,
        )
    )
    assert [i.module for i in found] == [
        "mavlink_bridge.codec",
        "mavlink_bridge.autopilot_side.encode",
    ]
    assert import_graph.violations(iter(found)) == []


def test_the_drawing_in_the_docs_is_the_house_the_imports_make() -> None:
    doc = (ROOT / "docs" / "architecture.md").read_text()
    block = re.search(r"```mermaid\n(.*?)\n```", doc, re.S)
    assert block is not None, "docs/architecture.md has no mermaid drawing"
    drawn = block.group(1).strip()
    actual = import_graph.mermaid(import_graph.package_edges(import_graph.project_imports(ROOT)))
    assert drawn == actual, "regenerate it: python tools/import_graph.py"
    for line in drawn.splitlines():  # no arrow runs back up
        if "-->" in line:
            a, b = (w.strip() for w in line.split("-->"))
            assert import_graph.FLOORS[a] > import_graph.FLOORS[b], line


@pytest.mark.parametrize("package", ["slung_load_model", "offboard", "plant_sim"])
def test_only_the_bridge_knows_mavlink_names(package: str) -> None:
    bad = []
    for path in sources(package):
        for line, name in wire_names(ast.parse(path.read_text(), str(path))):
            bad.append(f"{path.relative_to(ROOT)}:{line} uses MAVLink name {name!r}")
    assert not bad, "\n".join(bad)


def test_the_name_checker_catches_a_violation() -> None:
    tree = ast.parse("x = 'SET_ATTITUDE_TARGET'\nm.heartbeat_send(1)\n")
    assert {n for _, n in wire_names(tree)} == {"SET_ATTITUDE_TARGET", "heartbeat_send"}


def test_every_package_exists_with_its_type_marker() -> None:
    for package in PACKAGES:
        assert (ROOT / package / "__init__.py").exists(), package
        assert (ROOT / package / "py.typed").exists(), package
