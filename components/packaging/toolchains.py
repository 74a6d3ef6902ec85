"""The platforms the native FMUs carry binaries for, and the C toolchains that build them from this one machine.

One cross toolchain from PyPI builds them all: zig's C compiler (the ``ziglang`` package, clang with the C
libraries of every target), which links the Linux binaries against glibc 2.17's symbol versions, so that they
load on any Linux from 2012 on. mingw-w64's gcc (Debian: gcc-mingw-w64-x86-64), when on PATH, builds the
Windows DLLs instead: it links msvcrt.dll, which every Windows has (zig's links the Universal C Runtime), and
optimises across files (-flto), which zig's Windows linker does not. FMI 2.0 names only linux64, win64 and
darwin64 among these; its darwin64 binary is one universal Mach-O of both macOS slices (``universal_macho``).

``standard_header``: the FMI headers as the standard publishes them (fmpy's fmi2Functions.h is changed to ignore
FMI2_FUNCTION_PREFIX). ``external_symbols``: the names of external linkage that a set of C files defines, from
which native_build.py writes each FMU's symbols.h.
"""
from __future__ import annotations

import importlib.util
import os
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path
from platform import machine
from collections.abc import Iterable, Sequence
from typing import NamedTuple

from .compile_cache import cached_compile

# -ffp-contract=off: no fused multiply-add, so every operation rounds as Python's does (the sources pin it too,
# portable.h, for an importer's own flags). -O3 reorders no floating-point operation without -ffast-math.
# -flto: the glue and the model are optimised as one, so vars() and state_of() inline and the rollback copy
# of fmi2DoStep has a constant size (the loop ran ~1.25x faster with it)
CFLAGS = ("-std=c99", "-O3", "-ffp-contract=off", "-Wall", "-Wextra")
LINUX_FLAGS = ("-fPIC", "-shared", "-fvisibility=hidden", "-s", "-lm")
WINDOWS_FLAGS = ("-shared", "-s")
MINGW_FLAGS = ("-shared", "-static-libgcc", "-s", "-Wl,--no-insert-timestamp")
DARWIN_FLAGS = ("-shared", "-fvisibility=hidden", "-s")   # -s: no debug map naming the build folder
MINGW = "x86_64-w64-mingw32-gcc"
OLDEST_GLIBC = "2.17"


class Platform(NamedTuple):
    """One binary of a native FMU."""
    name: str            # FMI 3.0's binaries/<arch>-<sys> folder
    fmi2: str | None     # FMI 2.0's binaries/ folder, None where FMI 2.0 names none
    target: str          # zig cc -target
    suffix: str
    flags: tuple[str, ...]
    lto: bool            # zig's linker for the target optimises across files (LLD: ELF; not Mach-O, not PE)


PLATFORMS = (
    Platform("x86_64-linux", "linux64", f"x86_64-linux-gnu.{OLDEST_GLIBC}", ".so", LINUX_FLAGS, True),
    Platform("aarch64-linux", None, f"aarch64-linux-gnu.{OLDEST_GLIBC}", ".so", LINUX_FLAGS, True),
    Platform("x86_64-windows", "win64", "x86_64-windows-gnu", ".dll", WINDOWS_FLAGS, False),
    Platform("x86_64-darwin", "darwin64", "x86_64-macos", ".dylib", DARWIN_FLAGS, False),
    Platform("aarch64-darwin", "darwin64", "aarch64-macos", ".dylib", DARWIN_FLAGS, False),
)
PLATFORM = {p.name: p for p in PLATFORMS}


class ToolchainError(RuntimeError):
    """A C compile failed, or no compiler builds a platform; the message says which and why."""


def zig() -> list[str] | None:
    """The command of zig's C compiler (the ziglang package of this Python), None when it is not installed."""
    return [sys.executable, "-m", "ziglang", "cc"] if importlib.util.find_spec("ziglang") else None


def compiler(platform: Platform) -> list[str] | None:
    """The compiler command and flags that build ``platform`` here, None when none is installed: mingw-w64 for
    Windows, else zig; without zig, the machine's own C compiler ($CC, default cc) for its own platform (its
    glibc then is the oldest the binary loads with)."""
    if platform.fmi2 == "win64" and shutil.which(MINGW):
        return [MINGW, *CFLAGS, "-flto", *MINGW_FLAGS]
    command = zig()
    if command is not None:
        return [*command, "-target", platform.target, *CFLAGS, *(("-flto",) if platform.lto else ()),
                *platform.flags]
    cc = shutil.which(os.environ.get("CC", "cc"))       # without zig: this machine's own, for its own platform
    if cc and platform.name == f"{machine()}-{sys.platform}":
        return [cc, *CFLAGS, "-flto", *platform.flags]
    return None


def missing_platforms() -> list[str]:
    """The platforms no installed compiler builds, each with what would build it."""
    return [p.name for p in PLATFORMS if compiler(p) is None]


def install_hint() -> str:
    return "pip install ziglang (the project's dependency), or reinstall with pip install -e ."


def run_compiler(command: list[str], folder: str | os.PathLike) -> None:
    """Run one compile in ``folder``; ToolchainError with its output when it fails or warns (the sources are
    kept free of warnings)."""
    try:
        result = subprocess.run(command, cwd=folder, capture_output=True, text=True)
    except OSError as exc:
        raise ToolchainError(f"cannot run the C compiler {command[0]!r}: {exc}") from None
    output = (result.stdout + result.stderr).strip()
    if result.returncode != 0 or output:
        raise ToolchainError(f"{' '.join(command)} (in {folder}) "
                             f"{'failed' if result.returncode else 'warned'}:\n{output}")


def build(platform: Platform, folder: str | os.PathLike, sources: Sequence[str], target: str,
          includes: Iterable[str | os.PathLike] = ()) -> bytes:
    """Compile ``sources`` (in ``folder``) into the shared library ``target`` for ``platform``; its bytes."""
    command = compiler(platform)
    if command is None:
        raise ToolchainError(f"no C compiler for {platform.name}: {install_hint()}")
    flags = [f for f in command if f == "-lm"]        # libraries after the sources
    command = [f for f in command if f != "-lm"]
    command = [*command, "-I", ".", *(a for i in includes for a in ("-I", str(i))), *sources, "-o", target, *flags]
    if includes:                  # headers outside the folder: not in a compile cache's key
        run_compiler(command, folder)
        return (Path(folder) / target).read_bytes()
    return cached_compile(command, folder, target, run_compiler)


# --- macOS: one universal binary of both slices (FMI 2.0's darwin64) -------------------------------------------

FAT_MAGIC = 0xCAFEBABE
SLICE_ALIGN = 14                  # 2^14: the 16 KiB pages of Apple silicon


def universal_macho(slices: list[bytes]) -> bytes:
    """One universal ("fat") Mach-O file of the thin ``slices``: the header lipo writes (big-endian magic,
    each slice's CPU type and subtype, offset, size and alignment), each slice on a 16 KiB boundary."""
    header = struct.pack(">II", FAT_MAGIC, len(slices))
    offset = -(-(8 + 20 * len(slices)) // (1 << SLICE_ALIGN)) << SLICE_ALIGN
    body = b""
    for data in slices:
        cputype, subtype = struct.unpack_from("<ii", data, 4)        # a thin 64-bit Mach-O: little-endian
        header += struct.pack(">iiIII", cputype, subtype, offset + len(body), len(data), SLICE_ALIGN)
        body += data + b"\0" * (-len(data) % (1 << SLICE_ALIGN))
    return header + b"\0" * (offset - len(header)) + body


# --- the standard's headers --------------------------------------------------------------------------------------

# fmpy's fmi2Functions.h always exports and never prefixes; the standard's (FMI 2.0.4 headers/fmi2Functions.h)
# exports without FMI2_FUNCTION_PREFIX and prepends it when defined
_FMPY_FMI2 = re.compile(r"/\*\s*Export FMI2 API functions on Windows and under GCC\..*?#define fmi2FullName\(name\) "
                        r"name\n", re.S)
_STANDARD_FMI2 = """/*
  Export FMI2 API functions on Windows and under GCC.
  If custom linking is desired then the FMI2_Export must be
  defined before including this file. For instance,
  it may be set to __declspec(dllimport).
*/
#if !defined(FMI2_Export)
  #if !defined(FMI2_FUNCTION_PREFIX)
    #if defined _WIN32 || defined __CYGWIN__
     /* Note: both gcc & MSVC on Windows support this syntax. */
        #define FMI2_Export __declspec(dllexport)
    #else
      #if __GNUC__ >= 4
        #define FMI2_Export __attribute__ ((visibility ("default")))
      #else
        #define FMI2_Export
      #endif
    #endif
  #else
    #define FMI2_Export
  #endif
#endif

/* Macros to construct the real function name
   (prepend function name by FMI2_FUNCTION_PREFIX) */
#if defined(FMI2_FUNCTION_PREFIX)
  #define fmi2Paste(a,b)     a ## b
  #define fmi2PasteB(a,b)    fmi2Paste(a,b)
  #define fmi2FullName(name) fmi2PasteB(FMI2_FUNCTION_PREFIX, name)
#else
  #define fmi2FullName(name) name
#endif
"""


def standard_header(path: Path) -> bytes:
    """The FMI header ``path`` (one of fmpy's c-code/) as the standard publishes it."""
    text = path.read_bytes()
    if path.name == "fmi2Functions.h":
        text = _FMPY_FMI2.sub(lambda _: _STANDARD_FMI2, text.decode()).encode()
    return text


# --- the FMUs' internal symbols ---------------------------------------------------------------------------------

API = re.compile(r"^fmi[23][A-Z]")          # the FMI functions, prefixed by FMI2/FMI3_FUNCTION_PREFIX


def external_symbols(folder: str | os.PathLike, sources: Sequence[str]) -> list[str]:
    """The names that ``sources`` (in ``folder``) define with external linkage, FMI functions excluded: compiled
    to objects for this machine (by cc in one call, else by zig's, which compiles one file a call) and read by
    nm (binutils)."""
    nm = shutil.which("nm")
    if nm is None:
        raise ToolchainError("no nm on PATH (binutils): the FMUs' symbols.h is derived from their object files")
    flags = ["-std=c99", "-O0", "-c", "-I", "."]
    cc = shutil.which("cc")
    calls = [[cc, *flags, *sources]] if cc else [[*(zig() or ["cc"]), *flags, source] for source in sources]
    for call in calls:                      # one object per source, beside it
        run_compiler(call, folder)
    objects = [f"{Path(source).stem}.o" for source in sources]
    listing = subprocess.run([nm, "-g", "--defined-only", *objects], cwd=folder, capture_output=True, text=True)
    for obj in objects:
        (Path(folder) / obj).unlink()
    names = {line.split()[-1] for line in listing.stdout.splitlines() if len(line.split()) == 3}
    return sorted(name for name in names if not API.match(name))
