"""FMI Cross-Check files (`rdob build --cross-check`): layout, formats, and that the
reference is reproduced from the files alone."""
import subprocess
import sys

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.cross_check import validate_result
from fmpy.cross_check.validate_vendor_repo import validate_repo
from fmpy.util import read_csv, read_ref_opt_file
from scipy.signal import lfilter

from components.model import paper
from orchestrator.export.crosscheck import FMI_DIR, TOOL, _tool_version, write_all
from components.fmi import SLAVES
from components.model.lti import z_inverse


@pytest.fixture(scope="module", params=["pythonfmu", "native"])
def xc(request, tmp_path_factory):
    """The cross-check repository root and {model: folder}, for each FMU kind."""
    kind_fmus = request.getfixturevalue("fmus" if request.param == "pythonfmu" else "native_fmus")
    out = tmp_path_factory.mktemp("xc")
    folders = write_all(list(kind_fmus.values()), out)
    return out / "cross-check", {f.name: f for f in folders}


def files(folder):
    model = folder.name
    return {kind: folder / f"{model}{suffix}" for kind, suffix in
            (("fmu", ".fmu"), ("in", "_in.csv"), ("ref", "_ref.csv"), ("opt", "_ref.opt"))}


def test_layout_follows_the_cross_check_rules(xc):
    root, folders = xc
    assert set(folders) == set(SLAVES)
    for model, folder in folders.items():
        assert folder == root / FMI_DIR / TOOL / _tool_version() / model
        f = files(folder)
        assert f["fmu"].is_file() and f["ref"].is_file() and f["opt"].is_file()
        assert (folder / "README.md").is_file()
        assert f["in"].is_file() == (model != "Reference")       # Reference has no inputs
        for path in folder.iterdir():
            assert path.stat().st_size < (10e6 if path.suffix == ".fmu" else 1e6)
        header = f["ref"].read_text().splitlines()[0]
        assert header.startswith('"time",') and all(n.startswith('"') and n.endswith('"')
                                                     for n in header.split(","))
    # fmpy's validator of cross-check repositories (reads every FMU, .opt and CSV)
    count, _, problems = validate_repo(str(root))
    assert count == len(SLAVES) and problems == []


def test_opt_files_hold_the_required_settings(xc):
    for folder in xc[1].values():
        opt = read_ref_opt_file(str(files(folder)["opt"]))
        assert opt["StartTime"] == 0.0 and opt["StepSize"] == paper.TS and opt["RelTol"] > 0
        assert opt["StopTime"] >= 0.05


def resimulate(folder):
    """Simulate from the folder's files only, as an importer would; (result, reference, opt)."""
    f = files(folder)
    opt = read_ref_opt_file(str(f["opt"]))
    signals = read_csv(str(f["in"])) if f["in"].exists() else None
    result = simulate_fmu(str(f["fmu"]), start_time=opt["StartTime"], stop_time=opt["StopTime"],
                          step_size=opt["StepSize"], output_interval=opt["StepSize"], input=signals)
    return result, read_csv(str(f["ref"])), opt


@pytest.mark.filterwarnings("ignore:Please import:DeprecationWarning")   # fmpy's scipy import
@pytest.mark.parametrize("model", sorted(SLAVES))
def test_reference_is_reproduced_from_the_files(xc, model):
    result, reference, opt = resimulate(xc[1][model])
    assert reference["time"][0] == opt["StartTime"]
    assert np.isclose(reference["time"][-1], opt["StopTime"])
    assert np.array_equal(result["time"], reference["time"])
    assert validate_result(result, reference, opt["StartTime"], opt["StopTime"]) is None
    for name in reference.dtype.names[1:]:
        ref = reference[name]
        assert np.isfinite(ref).all()
        scale = max(np.max(np.abs(ref)), 1e-300)
        assert np.max(np.abs(result[name] - ref)) <= opt["RelTol"] * scale, name


def test_cglp_reference_resets(xc):
    reference = read_csv(str(files(xc[1]["CgLp"])["ref"]))
    inputs = read_csv(str(files(xc[1]["CgLp"])["in"]))
    crossings = np.count_nonzero(np.diff(np.sign(inputs["u"])))
    assert reference["reset_count"][-1] == crossings == 10
    assert np.all(np.diff(reference["reset_count"]) >= 0)


def test_reference_rows_are_the_left_limits_the_readme_describes(xc):
    """Row k >= 1 is read after doStep, before u(t_k) is set: C x_k + D u_(k-1)."""
    f = files(xc[1]["HinfController"])
    u, ref = read_csv(str(f["in"]))["u"], read_csv(str(f["ref"]))["y"]
    b, a = z_inverse(*paper.hinf_controller())
    y = lfilter(b, a, u)                       # y_k = C x_k + D u_k
    D = b[0] / a[0]
    left = np.concatenate(([y[0]], y[1:] - D * (u[1:] - u[:-1])))
    np.testing.assert_allclose(ref, left, rtol=0, atol=1e-9 * np.max(np.abs(y)))
    f = files(xc[1]["Sum"])
    s, ref = read_csv(str(f["in"])), read_csv(str(f["ref"]))["y"]
    total = s["u1"] - s["u2"]
    assert np.array_equal(ref, np.concatenate(([total[0]], total[:-1])))
    assert "left limit" in (xc[1]["Sum"] / "README.md").read_text()


def test_plant_reference_shows_the_hysteresis(xc):
    f = files(xc[1]["PiezoPlant"])
    u, ref = read_csv(str(f["in"]))["u"], read_csv(str(f["ref"]))
    assert np.max(np.abs(u)) == pytest.approx(100.0, rel=1e-3)
    assert np.max(np.abs(ref["h"])) > 5.0                      # Bouc-Wen on (default)
    # about 0.8 um peak for 100 V (P_n's DC gain 1 um per 100 V, less the hysteresis)
    assert 0.5 < np.max(np.abs(ref["displacement"])) < 1.2


@pytest.mark.parametrize("native", [False, True])
def test_cli_build_cross_check(tmp_path, native):
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "build", "--out", str(tmp_path),
                           "--cross-check", "--kind", "native" if native else "pythonfmu"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "cross-check" in proc.stdout
    assert sorted(p.name for p in tmp_path.glob("*.fmu")) == sorted(f"{m}.fmu" for m in SLAVES)
    base = tmp_path / "cross-check" / FMI_DIR / TOOL / _tool_version()
    assert sorted(p.name for p in base.iterdir()) == sorted(SLAVES)
    readme = (base / "CgLp" / "README.md").read_text()
    assert ("need only libc and libm" in readme) == native and ("pythonfmu" in readme) != native
