"""Compiled shared libraries kept by the digest of everything that makes them, for builds that repeat the same
compile many times in one sitting (the test suite and CI build the same six FMUs for five platforms again and
again).

Off unless $RDOB_COMPILE_CACHE names a folder. A binary is served from there only when all of its key is equal:
the whole compile command (compiler, target, flags, sources, output name), every C source and header in the
build folder and its subfolders (path and bytes), and the compiler's identity: the resolved path, size and
modification time of its executable and what ``--version`` prints (for zig's C compiler: the ziglang package's
version and its zig executable). zig brings its own C libraries, so those are inside the key; a system
compiler's headers and libraries (mingw-w64's, the machine's cc) are not, which is why the cache is for one
sitting in which nothing is installed, and is off by default: a user's ``rdob build`` always compiles.
"""
from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import importlib.util
import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Callable

from .files import write_atomically

ENV = "RDOB_COMPILE_CACHE"
SOURCES = (".c", ".h")
"""The files of a build folder, and of its subfolders, that a compile reads (its sources and headers)."""


def cached_compile(command: list[str], folder: str | os.PathLike[str], target: str,
                   run: Callable[[list[str], str | os.PathLike[str]], None]) -> bytes:
    """The bytes of ``target``, which ``run(command, folder)`` writes in ``folder``: from the cache folder
    ($RDOB_COMPILE_CACHE) when an equal compile was kept there, else compiled (and kept). Either way ``target``
    is in ``folder`` afterwards, as a compile leaves it."""
    cache = os.environ.get(ENV)
    output = Path(folder) / target
    if not cache:
        run(command, folder)
        return output.read_bytes()
    kept = Path(cache) / f"{compile_key(command, folder)}{output.suffix}"
    if kept.is_file():
        data = kept.read_bytes()
        output.write_bytes(data)
        return data
    run(command, folder)
    data = output.read_bytes()
    try:
        write_atomically(kept, data)
    except OSError:                  # a cache that cannot be written: compiled each time
        pass
    return data


def compile_key(command: list[str], folder: str | os.PathLike[str]) -> str:
    """sha256 of the compile: its command, the compiler's identity and the sources in ``folder``."""
    h = hashlib.sha256(json.dumps([command, compiler_identity(tuple(command[:3]))]).encode())
    root = Path(folder)
    for path in sorted(root.rglob("*")):                 # the loop FMUs' parts keep theirs in subfolders
        if path.suffix in SOURCES and path.is_file():
            h.update(f"\0{path.relative_to(root).as_posix()}\0{path.stat().st_size}\0".encode())
            h.update(path.read_bytes())
    return h.hexdigest()


@functools.cache
def compiler_identity(head: tuple[str, ...]) -> list[str]:
    """What tells one installed compiler from another: for zig's (``python -m ziglang cc``) the ziglang
    version and its zig executable, else the compiler executable (command's first word) and its --version."""
    if head[1:3] == ("-m", "ziglang"):
        spec = importlib.util.find_spec("ziglang")
        folder = Path(spec.origin).parent if spec and spec.origin else None
        executable = next((p for p in (folder / "zig", folder / "zig.exe") if p.is_file()), None) if folder else None
        return ["ziglang", importlib.metadata.version("ziglang"), *_file_identity(executable)]
    program = shutil.which(head[0])
    version = subprocess.run([program or head[0], "--version"], capture_output=True, text=True).stdout
    return [*_file_identity(program), version]


def _file_identity(path: str | os.PathLike[str] | None) -> list[str]:
    if path is None:
        return ["?"]
    real = os.path.realpath(path)
    stat = os.stat(real)
    return [real, str(stat.st_size), str(stat.st_mtime_ns)]
