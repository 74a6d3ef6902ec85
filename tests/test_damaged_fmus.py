"""Damaged and foreign FMU files: one line naming the file and what is wrong, exit 2, no
traceback, from `rdob info` and from `rdob run --fmu-dir`.

`rdob run` rebuilds an FMU of its own making (the digest its generationTool names gives its
GUID) that is damaged in a way its readable model description shows, names it on stderr and
runs; the rebuilt file is byte for byte the freshly built one (the builds are reproducible).
Every other damaged file, and any FMU that is not rdob-cosim's, it refuses and leaves
byte-identical. The damage is made here with zipfile and plain byte edits, without the
project's checks.
"""
import io
import re
import shutil
import subprocess
import sys
import zipfile

import pytest

MODEL = "CgLp"


def rewrite(data, name, edit):
    """The archive ``data`` with member ``name`` replaced by edit(its bytes), the rest copied as is."""
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as source, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as target:
        for info in source.infolist():
            member = source.read(info)
            target.writestr(info, edit(member) if info.filename == name else member)
    return out.getvalue()


def edit_description(data, pattern, replacement):
    def edit(xml):
        changed, count = re.subn(pattern.encode(), replacement.encode(), xml, count=1)
        assert count == 1, pattern
        return changed
    return rewrite(data, "modelDescription.xml", edit)


def flip_a_bit(data):
    """One bit flipped in the middle of the compressed bytes of the largest member (the binary)."""
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        info = max(archive.infolist(), key=lambda i: i.compress_size)
    header = data[info.header_offset:info.header_offset + 30]
    name_length, extra_length = int.from_bytes(header[26:28], "little"), int.from_bytes(header[28:30], "little")
    at = info.header_offset + 30 + name_length + extra_length + info.compress_size // 2
    damaged = bytearray(data)
    damaged[at] ^= 0x10
    return bytes(damaged)


# case -> (damage(good bytes) -> bad bytes, what the line says, what `rdob run` does)
CASES = {
    "truncated": (lambda d: d[:len(d) // 2], "truncated", "refuse"),
    "empty": (lambda d: b"", "empty file", "refuse"),
    "bit-flipped": (flip_a_bit, "fails its CRC check", "rebuild"),
    "not a zip": (lambda d: b"this is no zip archive\n" * 20, "not a ZIP archive", "refuse"),
    "malformed XML": (lambda d: rewrite(d, "modelDescription.xml", lambda x: x[:len(x) // 2]),
                      "malformed modelDescription.xml", "refuse"),
    "foreign GUID": (lambda d: edit_description(d, r'guid="\{[^}]*\}"',
                                                'guid="{0badc0de-0000-4000-8000-000000000001}"'),
                     "GUID {0badc0de-0000-4000-8000-000000000001} does not follow", "refuse"),
    "wrong modelIdentifier": (lambda d: edit_description(d, r'modelIdentifier="CgLp"', 'modelIdentifier="CgLpX"'),
                              "modelIdentifier 'CgLpX' names no binary", "rebuild"),
    "other tool": (lambda d: edit_description(d, r'generationTool="[^"]*"', 'generationTool="SomeOtherTool 1.0"'),
                   "generationTool 'SomeOtherTool 1.0' is not rdob-cosim's builder", "refuse"),
}
INFO_CASES = [c for c in CASES if c != "other tool"]     # another tool's sound FMU is fine to describe


def rdob(*args):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], capture_output=True,
                          text=True, timeout=300)


def one_stderr_line(proc):
    assert "Traceback" not in proc.stdout + proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


@pytest.mark.parametrize("case", INFO_CASES)
def test_rdob_info_names_the_file_and_the_damage(case, fmus, tmp_path):
    damage, says, _ = CASES[case]
    path = tmp_path / f"{MODEL}.fmu"
    path.write_bytes(damage(fmus[MODEL].read_bytes()))
    proc = rdob("info", str(path))
    assert proc.returncode == 2
    line = one_stderr_line(proc)
    assert line.startswith(f"rdob info: {path}: ") and says in line, line
    assert proc.stdout == ""


def test_rdob_info_describes_a_sound_fmu_of_another_tool(fmus, tmp_path):
    path = tmp_path / f"{MODEL}.fmu"
    path.write_bytes(CASES["other tool"][0](fmus[MODEL].read_bytes()))
    proc = rdob("info", str(path))
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert proc.stdout.startswith("CgLp  (FMI 2.0 co-simulation")


@pytest.fixture(params=[pytest.param("native", marks=pytest.mark.slow), "pythonfmu"])   # native: every platform
def kind(request):
    return request.param


@pytest.mark.parametrize("case", list(CASES))
def test_rdob_run_rebuilds_its_own_damaged_fmus_and_refuses_the_rest(case, kind, fmus, native_fmus, tmp_path):
    damage, says, policy = CASES[case]
    built = native_fmus if kind == "native" else fmus
    fmu_dir = tmp_path / "fmus"
    folder = fmu_dir / "native" if kind == "native" else fmu_dir
    folder.mkdir(parents=True)
    for path in built.values():
        shutil.copy(path, folder)
    path = folder / f"{MODEL}.fmu"
    good = path.read_bytes()
    bad = damage(good)
    path.write_bytes(bad)
    proc = rdob("run", "--topology", "hinf", "--stop-time", "0.01", "--fmu-dir", str(fmu_dir),
                "--out", str(tmp_path / "out"), "--kind", kind)
    line = one_stderr_line(proc)
    assert str(path) in line and says in line, line
    if policy == "rebuild":
        assert proc.returncode == 0
        assert line.startswith(f"rdob: rebuilding {path}: ")
        assert path.read_bytes() == good                  # rebuilt: the fresh build's bytes
        assert (tmp_path / "out" / "hinf.json").exists()
    else:
        assert proc.returncode == 2
        assert line.startswith(f"rdob run: {path}: ") and "left as it is" in line
        assert path.read_bytes() == bad                   # never overwritten
        assert not (tmp_path / "out" / "hinf.json").exists()
    others = {p.name: p.read_bytes() for p in folder.iterdir() if p.name != path.name}
    assert others == {p.name: p.read_bytes() for p in built.values() if p.name != path.name}


@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_an_earlier_build_of_ours_is_rebuilt_and_named(kind, fmus, native_fmus, tmp_path):
    """An FMU rdob-cosim built before its generationTool named the source digest (pythonfmu:
    'PythonFMU 0.7.0' with our slave module in resources/; native: 'rdob-cosim ... (C99)') is
    stale, not foreign: `rdob run` rebuilds it and says so."""
    from components.packaging.pythonfmu_build import build_plan
    from components.packaging.fmu_check import REBUILD
    from components.packaging.native_build import native_plan
    source = (fmus if kind == "pythonfmu" else native_fmus)[MODEL]
    old_tool = "PythonFMU 0.7.0" if kind == "pythonfmu" else "rdob-cosim components/packaging/native_build.py (C99)"
    for path in source.parent.glob("*.fmu"):
        (tmp_path / path.name).write_bytes(path.read_bytes())
    target = tmp_path / f"{MODEL}.fmu"
    target.write_bytes(edit_description(source.read_bytes(), r'generationTool="[^"]*"', f'generationTool="{old_tool}"'))
    plan = (build_plan if kind == "pythonfmu" else native_plan)(tmp_path)
    assert list(plan) == [MODEL]
    action, reason = plan[MODEL]
    assert action == REBUILD and "did not record its source digest" in reason
