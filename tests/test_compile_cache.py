"""The compile cache ($RDOB_COMPILE_CACHE, components/packaging/compile_cache.py): a kept binary is the one a fresh
compile writes, and any change of a source, a header, a flag or the output's name compiles anew."""
import shutil

import pytest

from components.packaging.compile_cache import ENV, cached_compile
from components.packaging.toolchains import run_compiler

CC = shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None, reason="no cc")
SOURCE = '#include "gain.h"\n#include "part/offset.h"\ndouble scaled(double x) { return GAIN * x + OFFSET; }\n'


def folder_with(tmp_path, name, gain="2.0", offset="1.0"):
    folder = tmp_path / name
    (folder / "part").mkdir(parents=True)
    (folder / "gain.c").write_text(SOURCE)
    (folder / "gain.h").write_text(f"#define GAIN {gain}\n")
    (folder / "part" / "offset.h").write_text(f"#define OFFSET {offset}\n")     # a header in a subfolder
    return folder


def command(*flags, target="gain.so"):
    return [CC, "-O2", "-fPIC", "-shared", "-s", *flags, "-I", ".", "gain.c", "-o", target]


def compiles(monkeypatch, cache):
    """cached_compile with a compiler that counts its runs: (compile(folder, cmd) -> bytes, runs)."""
    monkeypatch.setenv(ENV, str(cache))
    runs = []

    def counted(cmd, folder):
        runs.append(cmd)
        run_compiler(cmd, folder)
    return lambda folder, cmd: cached_compile(cmd, folder, cmd[-1], counted), runs


def test_a_kept_binary_is_what_a_fresh_compile_writes(monkeypatch, tmp_path):
    compile_, runs = compiles(monkeypatch, tmp_path / "cache")
    first = compile_(folder_with(tmp_path, "a"), command())
    again = folder_with(tmp_path, "b")                     # another folder, the same sources
    assert compile_(again, command()) == first and len(runs) == 1
    assert (again / "gain.so").read_bytes() == first          # left in the folder, as a compile leaves it
    fresh = folder_with(tmp_path, "c")
    run_compiler(command(), fresh)                             # no cache at all
    assert (fresh / "gain.so").read_bytes() == first


def test_a_changed_header_flag_or_output_name_compiles_anew(monkeypatch, tmp_path):
    compile_, runs = compiles(monkeypatch, tmp_path / "cache")
    base = compile_(folder_with(tmp_path, "a"), command())
    other_header = compile_(folder_with(tmp_path, "b", gain="3.0"), command())
    other_subfolder = compile_(folder_with(tmp_path, "f", offset="5.0"), command())
    compile_(folder_with(tmp_path, "c"), command("-O0"))
    compile_(folder_with(tmp_path, "d"), command(target="other.so"))
    assert len(runs) == 5 and base != other_header != other_subfolder != base
    fresh = folder_with(tmp_path, "e", gain="3.0")
    run_compiler(command(), fresh)
    assert (fresh / "gain.so").read_bytes() == other_header


def test_without_the_variable_every_compile_runs_and_nothing_is_kept(monkeypatch, tmp_path):
    compile_, runs = compiles(monkeypatch, tmp_path / "cache")
    monkeypatch.delenv(ENV)
    compile_(folder_with(tmp_path, "a"), command())
    compile_(folder_with(tmp_path, "b"), command())
    assert len(runs) == 2 and not (tmp_path / "cache").exists()
