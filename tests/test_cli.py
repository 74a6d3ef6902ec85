"""`rdob run` from the command line: results, divergence, bad input."""
import json
import subprocess
import sys
import zipfile

import pytest


def rdob(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


def one_line_error(proc):
    assert proc.returncode != 0
    assert "Traceback" not in proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


def _refuse_constant(name):
    raise ValueError(f"{name} is not JSON")


def test_run_writes_csv_and_json(fmu_dir, tmp_path):
    out = tmp_path / "out"
    proc = rdob("run", "--topology", "rdob1", "--stop-time", "0.05", "--fmu-dir", str(fmu_dir), "--kind", "pythonfmu",
                "--out", str(out))
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    header = (out / "rdob1.csv").read_text().splitlines()[0]
    assert header == "time,r,y,e,u,u_p,d_hat,displacement,reset_count"
    assert len((out / "rdob1.csv").read_text().splitlines()) == 1 + 501
    record = json.loads((out / "rdob1.json").read_text(), parse_constant=_refuse_constant)   # strict JSON
    # 0.05 s < 0.1 s + 1/30 s
    assert record["status"] == "too-short" and "--stop-time >= 0.1333 s" in record["too_short"]
    assert record["metrics"]["rms_error_nm"] is None and record["metrics"]["clip_fraction"] == 0.0
    assert record["seed"] == 0 and record["instances"]["cglp"]["parameters"]["omega_r"] == pytest.approx(628.3185307)
    assert record["instances"]["plant"]["guid"].startswith("{")
    assert record["versions"]["fmpy"] and "wall_time" in record
    assert not list(out.glob(".*"))                  # no temporary files left


def test_partial_reset_run_prints_the_table(fmu_dir, tmp_path):
    proc = rdob("run", "--topology", "rdob2-gamma0.9-wf1250", "--stop-time", "0.2", "--fmu-dir", str(fmu_dir),
                "--kind", "pythonfmu", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    header, row = proc.stdout.splitlines()[:2]
    assert header.split()[:4] == ["topology", "status", "RMS", "e"]
    assert row.split()[:2] == ["rdob2-gamma0.9-wf1250", "ok"]


def test_corrupt_and_unsafe_fmus_give_one_line(fmu_dir, tmp_path):
    """An FMU file handed to rdob is refused in one line; so is one in the FMU folder that
    cannot be told to be rdob-cosim's (tests/test_damaged_fmus.py has every case): it is left
    as it is, and so are the others."""
    corrupt = tmp_path / "HinfController.fmu"
    corrupt.write_bytes(b"this is no zip")
    assert "HinfController.fmu: not an FMU" in one_line_error(rdob("info", str(corrupt)))
    evil = tmp_path / "evil.fmu"
    with zipfile.ZipFile(evil, "w") as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription/>")
        z.writestr("../../escaped.txt", "gotcha")
    assert "unsafe path in archive" in one_line_error(rdob("info", str(evil)))
    assert not (tmp_path.parent / "escaped.txt").exists()
    plant = (fmu_dir / "PiezoPlant.fmu").stat().st_mtime_ns
    (fmu_dir / "HinfController.fmu").write_bytes(b"this is no zip")
    proc = rdob("run", "--topology", "hinf", "--stop-time", "0.01", "--fmu-dir", str(fmu_dir),
                "--kind", "pythonfmu", "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    assert f"{fmu_dir / 'HinfController.fmu'}: not an FMU (not a ZIP archive)" in one_line_error(proc)
    assert (fmu_dir / "HinfController.fmu").read_bytes() == b"this is no zip"
    assert (fmu_dir / "PiezoPlant.fmu").stat().st_mtime_ns == plant


@pytest.mark.slow
def test_missing_fmus_are_built_and_an_unwritable_folder_is_one_line(tmp_path):
    fresh = tmp_path / "fresh"
    proc = rdob("run", "--topology", "hinf", "--stop-time", "0.01", "--fmu-dir", str(fresh),
                "--kind", "pythonfmu", "--out", str(tmp_path / "o"))
    assert proc.returncode == 0, proc.stderr
    assert len(list(fresh.glob("*.fmu"))) == 6
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    line = one_line_error(rdob("run", "--topology", "hinf", "--stop-time", "0.01",
                               "--fmu-dir", str(blocker / "fmus")))
    assert line.startswith("rdob run:")


def test_set_on_an_instance_the_main_job_lacks_suggests_topology(tmp_path):
    proc = rdob("run", "--set", "cglp.gamma=0.5", "--out", str(tmp_path / "out"))
    line = one_line_error(proc)
    assert proc.returncode == 2 and "hinf, dob have no instance 'cglp'" in line
    assert "--topology (with 'cglp': rdob1, rdob2, rdob1-gamma0.9, rdob2-gamma0.9-wf1250)" in line
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())
