"""FMU files: rebuilt exactly when missing or stale by
source digest (a stale one named on stderr), a failing compile of the C front shows the compiler's message,
written files follow the umask."""
import hashlib
import os
import shutil
import stat
import zipfile

import pytest

from components.packaging import pythonfmu_build as build
from components.packaging.files import write_atomically


def test_a_missing_fmu_is_rebuilt_alone_and_a_stale_one_is_detected(fmus, tmp_path, monkeypatch):
    out = tmp_path / "fmus"
    out.mkdir()
    for path in fmus.values():
        shutil.copy(path, out / path.name)
    assert build.stale_models(out) == []
    (out / "Sum.fmu").unlink()
    built = []
    real = build.build_all
    monkeypatch.setattr(build, "build_all", lambda d, models=None: built.append(models) or real(d, models))
    paths = build.ensure_built(out)
    assert built == [["Sum"]] and all(p.exists() for p in paths)
    # a source edit changes the digest: every FMU that bundles the source is stale
    monkeypatch.setattr(build, "_digest", lambda model: "edited" if model == "CgLp" else real_digest(model))
    assert build.stale_models(out) == ["CgLp"]


real_digest = build._digest


def test_a_stale_fmu_is_rebuilt_and_named(fmus, tmp_path, monkeypatch, capsys):
    out = tmp_path / "fmus"
    out.mkdir()
    for path in fmus.values():
        shutil.copy(path, out / path.name)
    edited = hashlib.sha256(b"edited sources").hexdigest()
    monkeypatch.setattr(build, "_digest", lambda model: edited if model == "Sum" else real_digest(model))
    build.ensure_built(out)
    assert capsys.readouterr().err == f"rdob: rebuilding {out / 'Sum.fmu'}: stale (built from other sources)\n"
    with zipfile.ZipFile(out / "Sum.fmu") as archive:
        assert f"sources sha256:{edited}" in archive.read("modelDescription.xml").decode()
    assert build.stale_models(out) == []
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != "Sum.fmu"} == \
        {p.name: p.read_bytes() for p in fmus.values() if p.name != "Sum.fmu"}


def test_a_failing_compile_shows_the_compiler_output(tmp_path, monkeypatch):
    broken = tmp_path / "fmi2_shim.c"
    broken.write_text(build.SHIM_SOURCE.read_text() + "\nthis is not C;\n")
    monkeypatch.setattr(build, "SHIM_SOURCE", broken)
    with pytest.raises(build.BuildError) as failed:
        build.compile_shim(tmp_path, "Sum")
    assert "error" in str(failed.value) and "this is not C" in str(failed.value)


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_written_files_follow_the_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        write_atomically(tmp_path / "f.bin", b"x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "f.bin").st_mode) == 0o666 & ~mask
