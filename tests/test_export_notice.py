"""`rdob export-fmu` on a machine whose compilers build only some platforms: one notice a missing platform, as
`rdob build --native` gives (tests/test_portable.py), and an FMU with the binaries that could be built."""
import zipfile
from pathlib import Path

from components.packaging import toolchains
from orchestrator.cli import main
from orchestrator.export.loop_fmu import this_platform


def test_a_platform_no_compiler_builds_is_named_in_a_notice(native_fmu_dir, tmp_path, monkeypatch, capsys):
    here = this_platform()
    real = toolchains.compiler
    monkeypatch.setattr(toolchains, "compiler", lambda p: real(p) if p.name == here else None)
    missing = [p.name for p in toolchains.PLATFORMS if p.name != here]
    out = tmp_path / "hinf.fmu"
    assert main(["export-fmu", "--topology", "hinf", "--out", str(out), "--fmu-dir", str(native_fmu_dir),
                 "--fmi-version", "3"]) == 0
    captured = capsys.readouterr()
    assert [line for line in captured.err.splitlines() if "no C compiler" in line] == [
        f"rdob export-fmu: no C compiler for {name}: the FMU carries no {name} binary ({toolchains.install_hint()})"
        for name in missing]
    assert captured.out.strip() == f"wrote {out}"
    folders = {Path(n).parent.name for n in zipfile.ZipFile(out).namelist() if n.startswith("binaries/")}
    assert folders == {here}


def test_this_platform_alone_gives_no_notice(native_fmu_dir, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(toolchains, "compiler", lambda p, real=toolchains.compiler: real(p)
                        if p.name == this_platform() else None)
    out = tmp_path / "hinf.fmu"
    assert main(["export-fmu", "--topology", "hinf", "--out", str(out), "--fmu-dir", str(native_fmu_dir),
                 "--this-platform"]) == 0
    assert "no C compiler" not in capsys.readouterr().err
