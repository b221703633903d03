"""On-disk cache of compiled solver code, shared by every process of the user.

A library is named by a hash of everything that determines its content (the serialized NLP,
the solver plugin, the CasADi version, the compiler and its flags), so a changed problem never
loads stale code. Building is serialised per key with an advisory file lock, and the finished
library is moved into place with an atomic rename: a reader sees either no file or a whole one,
also when two processes build at once.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import casadi as ca

from ..errors import OffboardError

CACHE_ENV_VAR = "SLUNG_SOLVER_CACHE"
DEFAULT_CACHE_DIR = Path.home() / ".cache" / "slung-load-nmpc" / "solvers"
# -O1: ~6-12 s per problem here; -O2/-O3 took 3-10x longer and ran no faster (docs/model.md §4).
# -march=native gains ~10 % on the Hessian; the cache key names the CPU, so a cache shared
# between machines never hands one a library built for another.
COMPILE_FLAGS = ("-O1", "-march=native", "-fPIC", "-shared")


def _cpu_identity() -> bytes:
    """What -march=native depends on: the architecture and the CPU's feature flags."""
    ident = platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith(("flags", "Features", "model name")):
                    ident += "|" + line.strip()
                    if line.startswith(("flags", "Features")):
                        break
    except OSError:
        ident += "|" + platform.processor()
    return ident.encode()


class CompileError(OffboardError):
    """The C compiler failed on generated code."""


def cache_dir(override: str | Path | None = None) -> Path:
    if override is not None:
        return Path(override).expanduser()
    env = os.environ.get(CACHE_ENV_VAR)
    return Path(env).expanduser() if env else DEFAULT_CACHE_DIR


def find_c_compiler() -> str | None:
    """$CC if set (None when it does not resolve), else cc or gcc on PATH."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    return shutil.which("cc") or shutil.which("gcc")


def cache_key(material: bytes, compiler: str) -> str:
    h = hashlib.sha256()
    for part in (
        material,
        str(ca.CasadiMeta.version()).encode(),
        compiler.encode(),
        " ".join(COMPILE_FLAGS).encode(),
        _cpu_identity(),
    ):
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    return h.hexdigest()[:32]


@contextmanager
def _exclusive(lock_path: Path) -> Iterator[None]:
    with open(lock_path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)  # waits while another process builds the same key
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _compile_objects(compiler: str, sources: list[Path]) -> list[Path]:
    """Compile each source to an object file, all at once: the files are independent, so two
    cores roughly halve the build (the Hessian dominates)."""
    objects = [src.with_suffix(".o") for src in sources]
    cmds = [
        [compiler, *COMPILE_FLAGS, "-c", str(s), "-o", str(o)]
        for s, o in zip(sources, objects, strict=True)
    ]
    procs = [
        subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for c in cmds
    ]
    errors = []
    for cmd, proc in zip(cmds, procs, strict=True):
        _, err = proc.communicate()
        if proc.returncode != 0:
            errors.append(f"{' '.join(cmd)} failed:\n{err[-2000:]}")
    if errors:
        raise CompileError("\n".join(errors))
    return objects


def cached_library(
    material: bytes,
    write_c_sources: Callable[[Path], list[Path]],
    directory: Path,
    compiler: str,
    prefix: str = "nlp",
) -> tuple[Path, bool]:
    """Path of the shared library for `material`, building it if absent.

    `write_c_sources(build_dir)` writes the C files to compile into `build_dir` and returns
    their paths; it is only called on a miss. Returns (library path, whether this call
    compiled it). Raises CompileError.
    """
    library = directory / f"{prefix}_{cache_key(material, compiler)}.so"
    if library.exists():
        return library, False
    directory.mkdir(parents=True, exist_ok=True)
    with _exclusive(library.with_suffix(".lock")):
        if library.exists():  # another process finished it while we waited
            return library, False
        build = Path(tempfile.mkdtemp(prefix=".build-", dir=directory))
        try:
            objects = _compile_objects(compiler, write_c_sources(build))
            partial = build / library.name
            cmd = [compiler, "-shared", *(str(o) for o in objects), "-o", str(partial), "-lm"]
            run = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if run.returncode != 0:
                raise CompileError(f"{' '.join(cmd)} failed:\n{run.stderr[-2000:]}")
            os.replace(partial, library)
        finally:
            shutil.rmtree(build, ignore_errors=True)
    return library, True
