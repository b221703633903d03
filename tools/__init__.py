"""The tools a user runs (demo, simulate, paper report, benchmarks), installed as the package
`tools` for the console scripts `slung-demo`, `slung-simulate` and `slung-paper-report`.

Each tool also runs as a script (`python tools/demo.py`), where its directory is on sys.path;
so a tool imports its siblings relatively when it is imported as `tools.<name>` (`__package__`
set) and as top-level modules when run as a script or imported by the tests (pytest's
`pythonpath`). mypy reads the relative branch (`TYPE_CHECKING`). See docs/architecture.md.
"""
