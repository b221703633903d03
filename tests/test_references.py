"""The repository carries its own knowledge: every reference in it points at a file in it.

Markdown links in the README and docs, repository paths quoted anywhere in docs, code and
tests (`docs/model.md`, `offboard/loop.py`, ...), and no reference to notes that live
outside the repository.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOP = ("slung_load_model", "mavlink_bridge", "offboard", "plant_sim", "tools", "tests", "docs")
PATH = re.compile(
    r"(?<![\w/.-])((?:" + "|".join(TOP) + r")/[\w./-]*[\w-]\.(?:py|md|toml|png|json))(?![\w/])"
)
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
OUTSIDE = re.compile(r"\.\./shared|NOTES\.md|NOTES §")
CHECKERS = ("test_architecture.py", "test_references.py")  # their examples name made-up files


def _texts() -> list[Path]:
    files = [*ROOT.glob("*.md"), *ROOT.glob("*.cff"), *(ROOT / "docs").glob("*.md")]
    for top in TOP:
        if top != "docs":
            files += (ROOT / top).rglob("*.py")
            files += (ROOT / top).rglob("*.toml")
    return sorted(files)


def test_markdown_links_resolve() -> None:
    bad = []
    for path in [*ROOT.glob("*.md"), *(ROOT / "docs").glob("*.md")]:
        for m in LINK.finditer(path.read_text()):
            target = m.group(1)
            external = target.startswith(("http://", "https://", "mailto:"))
            if not external and not (path.parent / target).exists():
                bad.append(f"{path.relative_to(ROOT)}: link to {target}")
    assert not bad, "\n".join(bad)


def test_repository_paths_exist() -> None:
    bad = []
    for path in _texts():
        if path.name in CHECKERS:
            continue
        for m in PATH.finditer(path.read_text()):
            if not (ROOT / m.group(1)).exists():
                bad.append(f"{path.relative_to(ROOT)}: {m.group(1)}")
    assert not bad, "\n".join(bad)


def test_nothing_points_outside_the_repository() -> None:
    bad = [
        f"{p.relative_to(ROOT)}: {m.group(0)}"
        for p in _texts()
        if p.name not in CHECKERS
        for m in OUTSIDE.finditer(p.read_text())
    ]
    assert not bad, "\n".join(bad)


def test_the_checker_sees_a_missing_path() -> None:
    assert [m.group(1) for m in PATH.finditer("see `offboard/no_such.py` and docs/x.md.")] == [
        "offboard/no_such.py",
        "docs/x.md",
    ]
