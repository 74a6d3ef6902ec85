"""The paper's loops on the self-contained (C) FMUs: the same co-simulation as on the
pythonfmu FMUs, and the exported native SSP in engines that have no Python at all."""
import json
import re
import subprocess
import sys
import zipfile
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from orchestrator import run
from orchestrator.export.ssp import export_ssp
from orchestrator.topologies import choices
from helpers import PLAIN_PATH, ecos_binary, ecos_csv, ecos_like_reference, read_omsimulator_csv

COLUMNS = ("y", "u", "u_p", "d_hat", "e", "displacement")


@pytest.fixture(scope="module")
def fmu_dir(fmus, native_fmus, tmp_path_factory):
    """One folder with the pythonfmu FMUs and, under native/, the C FMUs (as `rdob run --native` expects)."""
    import shutil
    folder = tmp_path_factory.mktemp("both")
    for path in fmus.values():
        shutil.copy(path, folder)
    (folder / "native").mkdir()
    for path in native_fmus.values():
        shutil.copy(path, folder / "native")
    return folder


def agreement(a, b, tol=1e-10):
    """(max relative difference, time up to which every column agrees to tol) of two runs."""
    worst, first = 0.0, len(a.signals["time"])
    for column in COLUMNS:
        x, y = a.signals[column], b.signals[column]
        scale = np.max(np.abs(x)) or 1.0
        deviation = np.abs(x - y) / scale
        worst = max(worst, float(deviation.max()))
        bad = np.nonzero(deviation > tol)[0]
        if bad.size:
            first = min(first, int(bad[0]))
    return worst, a.signals["time"][first - 1] if first else 0.0


@pytest.mark.parametrize("topology", choices())
def test_native_loop_equals_the_pythonfmu_loop(fmu_dir, topology):
    """1 s, hysteresis and noise on, seed 3: published and partial-reset settings alike. The C
    models keep the Python cores' order of operations (compiled without FP contraction), so
    even RDOB-2's saturated limit cycle, which amplifies any last-bit difference, agrees to
    the end of the run."""
    a = run(topology, seed=3, fmu_dir=fmu_dir)
    b = run(topology, seed=3, fmu_dir=fmu_dir, native=True)
    assert (a.status["fmu_kind"], b.status["fmu_kind"]) == ("pythonfmu", "native")
    assert a.status["status"] == b.status["status"]
    worst, agreed_until = agreement(a, b)
    print(f"{topology}: {a.status['status']}, max relative difference {worst:.3g}, "
          f"agree to 1e-10 up to t = {agreed_until:.4f} s")
    assert worst <= 1e-10 and agreed_until == a.signals["time"][-1]
    assert a.metrics == b.metrics


@pytest.mark.slow
def test_rdob_run_native_builds_what_is_missing_and_records_the_kind(fmus, tmp_path):
    fresh = tmp_path / "fmus"
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", "--native", "--topology", "dob",
                           "--stop-time", "0.05", "--fmu-dir", str(fresh), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in (fresh / "native").glob("*.fmu")) == sorted(f"{m}.fmu" for m in fmus)
    assert not list(fresh.glob("*.fmu"))                 # the pythonfmu kind was not needed
    record = json.loads((tmp_path / "out" / "dob.json").read_text())
    assert record["fmu_kind"] == "native" and record["status"] == "too-short"   # 0.05 s: no metric window


def test_native_ssp_packs_the_c_fmus_with_the_openmodelica_master(fmu_dir, tmp_path):
    ssp = export_ssp("dob", tmp_path / "dob.ssp", fmu_dir=fmu_dir, native=True)
    with zipfile.ZipFile(ssp) as archive:
        ssd = ET.fromstring(archive.read("SystemStructure.ssd"))
        for name in archive.namelist():
            if name.endswith(".fmu"):
                with zipfile.ZipFile(archive.open(name)) as fmu:
                    md = ET.fromstring(fmu.read("modelDescription.xml"))
                    assert md.find("CoSimulation").get("needsExecutionTool") == "false"
    system = ssd.find("{http://ssp-standard.org/SSP1/SystemStructureDescription}System")
    master = system.find(".//{https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd}"
                         "FixedStepMaster")
    assert float(master.get("stepSize")) == 1e-4


def test_omsimulator_runs_the_native_dob_ssp_as_exported(omsimulator, fmu_dir, tmp_path):
    """Under env -i PATH=..., OMSimulator's command line on the archive as written; its
    plant.y (12 significant digits) equals `rdob run --native` to 1e-10."""
    ssp = export_ssp("dob", tmp_path / "dob.ssp", stop_time=0.1, fmu_dir=fmu_dir, native=True)
    proc = subprocess.run([str(omsimulator), ssp.name, "--stopTime=0.1", "--resultFile=dob.csv"],
                          cwd=tmp_path, env=PLAIN_PATH, capture_output=True, text=True, timeout=300)
    text = proc.stdout + proc.stderr                      # no summary line where it has nothing to report
    assert proc.returncode == 0 and not re.search(r"^(warning|error):", text, re.M), text[-3000:]
    names, rows = read_omsimulator_csv(tmp_path / "dob.csv")
    y = rows[:, names.index("dob.dob.plant.y")]
    ours = run("dob", stop_time=0.1, fmu_dir=fmu_dir, native=True).signals["y"]
    assert len(y) == len(ours) == 1001
    relative = np.max(np.abs(y - ours)) / np.max(np.abs(ours))
    print(f"OMSimulator vs rdob run --native, dob plant.y: {relative:.3g} relative")
    assert relative <= 1e-10


def test_ecos_cli_runs_the_native_ssp_without_python(fmu_dir, tmp_path):
    """No host-env lines: the native FMUs need nothing but libc and libm."""
    ecos = ecos_binary(tmp_path)
    ssp = export_ssp("hinf", tmp_path / "hinf.ssp", stop_time=0.05, fmu_dir=fmu_dir, native=True)
    proc = subprocess.run([str(ecos), "simulate", "--path", str(ssp), "--stepSize", "1e-4", "--stopTime", "0.05"],
                          cwd=tmp_path, env={**PLAIN_PATH, "TMPDIR": str(tmp_path)},
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    y = ecos_csv(tmp_path / "hinf.csv")["plant::y"]
    assert len(y) == 500
    # the CSV has 6 decimals: equal to an ecos-style master driving the same native FMUs from Python
    np.testing.assert_allclose(y, ecos_like_reference(fmu_dir / "native", 0.05), rtol=0, atol=1e-6)
