"""The loops as FMUs (rdob export-fmu): a whole topology, or its controller, as one FMI 2.0 Co-Simulation FMU.

Run by fmpy (another FMI importer than the orchestrator's), the loop FMU gives `rdob run --native`'s
signals bit for bit: for every topology, with parameters set in fmpy that the export did not set,
and with defaults changed by --set at the export; the controller FMU closed by hand around
PiezoPlant.fmu gives the run's y bit for bit. Bad requests are one line and exit 2, nothing written.
"""
import re
import shutil
import subprocess
import zipfile
import xml.etree.ElementTree as ET

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave

from orchestrator.cli import main
from orchestrator.experiment import Experiment, run
from orchestrator.topologies import choices
from helpers import PLAIN_PATH, SUMMARY, read_omsimulator_csv, tool

# the quick tier leaves these out: every loop FMU here is a zig -O3 -flto compile of the loop (4-5 s)
pytestmark = pytest.mark.slow

STOP = 0.1          # 1000 steps at Ts
TS = 1e-4


@pytest.fixture(scope="module")
def export(loop_fmu):
    """export(topology, *args) -> the path of the FMU `rdob export-fmu` wrote (args: more options), exported once
    for the whole test run (conftest.loop_fmu)."""
    return lambda topology, *args: loop_fmu(topology, *args, stop=STOP)


def native_run(native_fmu_dir, topology, **settings):
    result = run(topology, native=True, stop_time=STOP, fmu_dir=native_fmu_dir, **settings)
    assert result.status["status"] != "diverged", result.status        # 0.1 s: "too-short" for the metrics
    return result.signals


def simulate(path, start_values=None):
    return fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", use_event_mode=False, stop_time=STOP, step_size=TS,
                             output_interval=TS, start_values=start_values or {})


def assert_same_bits(fmu_result, signals):
    outputs = [n for n in fmu_result.dtype.names if n != "time"]
    assert np.array_equal(fmu_result["time"], np.arange(len(fmu_result)) * TS)
    assert "y" in outputs
    for name in outputs:
        got = np.asarray(fmu_result[name], dtype=float)
        assert len(got) == len(signals[name])
        assert np.array_equal(got, signals[name]), f"{name}: first difference at step " \
            f"{int(np.argmax(got != signals[name]))}"


@pytest.mark.parametrize("version", ["2", "3"])
def test_rdob1_with_parameters_set_in_fmpy_gives_the_runs_bits(export, native_fmu_dir, version):
    """cglp.gamma and plant.seed set by fmpy as start values, values no other test runs; FMI 2.0 and 3.0."""
    signals = native_run(native_fmu_dir, "rdob1", overrides={"cglp": {"gamma": 0.4375}}, seed=90210)
    result = simulate(export("rdob1", "--fmi-version", version), {"cglp.gamma": 0.4375, "plant.seed": 90210})
    assert_same_bits(result, signals)
    assert result["reset_count"][-1] > 0                  # the reset element did reset
    default = native_run(native_fmu_dir, "rdob1")
    assert not np.array_equal(default["y"], signals["y"])  # the parameters did reach the parts


def test_a_junctions_sign_is_a_parameter_too(export, native_fmu_dir):
    """up.sign2 = 0 takes d_hat out of u_p = u - d_hat: the run with --set up.sign2=0, bit for bit."""
    result = simulate(export("dob"), {"up.sign2": 0.0})
    signals = native_run(native_fmu_dir, "dob", overrides={"up": {"sign2": 0.0}})
    assert_same_bits(result, signals)
    assert np.array_equal(result["u_p"], result["u"]) and np.any(result["d_hat"] != 0)


def test_a_sign_the_sum_refuses_is_refused_with_its_name(export):
    messages = []
    with pytest.raises(Exception, match="fmi2ExitInitializationMode"):
        fmpy.simulate_fmu(str(export("dob")), fmi_type="CoSimulation", stop_time=STOP, step_size=TS,
                          start_values={"up.sign2": 0.5}, logger=lambda *a: messages.append(a[-1].decode()))
    assert "fmi2ExitInitializationMode: up.sign2 = 0.5 must be -1, 0 or +1" in messages


def test_set_at_the_export_changes_the_default(export, native_fmu_dir):
    path = export("rdob2", "--set", "cglp.gamma=0.3125", "--set", "plant.seed=31337")
    md = fmpy.read_model_description(str(path))
    starts = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    assert float(starts["cglp.gamma"]) == 0.3125 and int(starts["plant.seed"]) == 31337
    assert_same_bits(simulate(path), native_run(native_fmu_dir, "rdob2", overrides={"cglp": {"gamma": 0.3125}},
                                                seed=31337))


@pytest.mark.parametrize("version", ["2", "3"])
@pytest.mark.parametrize("topology", choices())
def test_every_topology_gives_the_runs_bits(export, native_fmu_dir, topology, version):
    path = export(topology, "--fmi-version", version)
    md = fmpy.read_model_description(str(path))
    assert not [v for v in md.modelVariables if v.causality == "input"]
    signals = native_run(native_fmu_dir, topology)
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    assert outputs == set(signals) - {"time"}             # the run's columns, no more, no fewer
    assert_same_bits(simulate(path), signals)


def test_the_dob_on_the_clipped_amplifier_output_gives_the_runs_bits(export, native_fmu_dir):
    """--dob-input clipped: the estimator reads plant.u_amp, which depends on plant.u directly; the strictly
    proper u_b path closes no algebraic loop, and the loop FMU steps it as `rdob run --native` does."""
    path = export("dob", "--dob-input", "clipped")
    assert_same_bits(simulate(path), native_run(native_fmu_dir, "dob", dob_input="clipped"))


def test_a_variant_sets_its_own_values(export):
    md = fmpy.read_model_description(str(export("rdob2-gamma0.9-wf1250")))
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"}
    assert starts["cglp.gamma"] == 0.9 and starts["cglp.omega_f"] == 2 * np.pi * 1250.0


def test_a_step_of_many_ts_is_many_steps(export, native_fmu_dir):
    """A communication step of 10 Ts gives every 10th sample of the run."""
    result = fmpy.simulate_fmu(str(export("dob")), fmi_type="CoSimulation", stop_time=STOP, step_size=10 * TS,
                               output_interval=10 * TS)
    assert np.array_equal(result["y"], native_run(native_fmu_dir, "dob")["y"][::10])


@pytest.mark.parametrize("topology", ["rdob1", "rdob2"])
def test_controller_closed_by_hand_around_the_plant_gives_the_runs_y(export, native_fmu_dir, topology):
    """Plant output first, then the controller, then both step; r is the reference the run recorded."""
    signals = native_run(native_fmu_dir, topology)
    ctrl_path = export(topology, "--controller")
    md = fmpy.read_model_description(str(ctrl_path))
    assert {v.name for v in md.modelVariables if v.causality == "input"} == {"r", "y"}
    plant_path = native_fmu_dir / "native" / "PiezoPlant.fmu"
    slaves = []
    for path, name in ((plant_path, "plant"), (ctrl_path, "controller")):
        desc = fmpy.read_model_description(str(path))
        unzipped = fmpy.extract(str(path))
        slave = FMU2Slave(guid=desc.guid, unzipDirectory=unzipped,
                          modelIdentifier=desc.coSimulation.modelIdentifier, instanceName=name)
        slave.instantiate()
        slaves.append((slave, {v.name: v.valueReference for v in desc.modelVariables}, unzipped))
    (plant, pv, _), (ctrl, cv, _) = slaves
    try:
        for name, value in Experiment(topology).setup.parameters["plant"].items():   # as `rdob run` sets them
            setter = plant.setBoolean if type(value) is bool else plant.setInteger if type(value) is int \
                else plant.setReal
            setter([pv[name]], [value])
        for slave, _, _ in slaves:
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            slave.exitInitializationMode()
        n = len(signals["y"])
        y = np.empty(n)
        u_p = np.empty(n)
        for k in range(n):
            y[k] = plant.getReal([pv["y"]])[0]
            ctrl.setReal([cv["r"], cv["y"]], [signals["r"][k], y[k]])
            u_p[k] = ctrl.getReal([cv["u_p"]])[0]
            plant.setReal([pv["u"]], [u_p[k]])
            if k + 1 < n:
                ctrl.doStep(k * TS, TS)
                plant.doStep(k * TS, TS)
        assert np.array_equal(y, signals["y"])
        assert np.array_equal(u_p, signals["u_p"])
    finally:
        for slave, _, unzipped in slaves:
            slave.terminate()
            slave.freeInstance()
            shutil.rmtree(unzipped, ignore_errors=True)


@pytest.mark.parametrize("args, words", [
    (["--topology", "rdob9"], "invalid choice: 'rdob9'"),
    (["--topology", "rdob1", "--set", "cglp.gama=0.5"], "no parameter gama"),
    (["--topology", "rdob1", "--set", "qq.gamma=0.5"], "no instance 'qq'"),
    (["--topology", "rdob1", "--fmi-version", "4"], "invalid choice: 4"),
])
def test_a_bad_request_is_one_line_exit_2_nothing_written(native_fmu_dir, tmp_path, capsys, args, words):
    out = tmp_path / "x.fmu"
    try:
        code = main(["export-fmu", *args, "--out", str(out), "--fmu-dir", str(native_fmu_dir)])
    except SystemExit as exc:                     # argparse's refusal of a choice (one line: orchestrator.cli._Parser)
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_an_unwritable_out_is_one_line_exit_2(native_fmu_dir, tmp_path, capsys):
    """A missing folder, a file in place of the folder, a folder in place of the file (chmod would not stop
    root, who runs the tests in containers)."""
    (tmp_path / "a_file").write_text("kept")
    (tmp_path / "a_folder.fmu").mkdir()
    for out in (tmp_path / "missing" / "x.fmu", tmp_path / "a_file" / "x.fmu", tmp_path / "a_folder.fmu"):
        assert main(["export-fmu", "--topology", "rdob1", "--out", str(out), "--fmu-dir", str(native_fmu_dir)]) == 2
        err = capsys.readouterr().err
        assert str(out) in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a_file", "a_folder.fmu"]
    assert (tmp_path / "a_file").read_text() == "kept"


def test_the_archive_carries_its_sources_and_one_binary(export):
    with zipfile.ZipFile(export("hinf")) as z:
        names = z.namelist()
        root = ET.fromstring(z.read("modelDescription.xml"))
    assert "binaries/linux64/hinf.so" in names and "sources/loop_plan.h" in names and "sources/portable.h" in names
    assert "sources/HinfController/hinf_controller.c" in names
    assert root.find("CoSimulation").get("modelIdentifier") == "hinf"


@pytest.mark.parametrize("topology, args", [(t, ()) for t in choices()] + [(t, ("--controller",))
                                                                            for t in ("rdob1", "rdob2")])
def test_the_compliance_checker_reports_nothing(export, tmp_path, topology, args):
    """The FMU Compliance Checker at its defaults but the step: 0 warnings, 0 errors, from it and from the FMU."""
    binary = tool("fmuCheck.linux64")
    (tmp_path / "unpack").mkdir()
    proc = subprocess.run([str(binary), "-h", str(TS), "-s", str(STOP), "-t", str(tmp_path / "unpack"),
                           "-o", str(tmp_path / "out.csv"), str(export(topology, *args))],
                          env=PLAIN_PATH, capture_output=True, text=True, timeout=300)
    text = proc.stdout + proc.stderr
    match = SUMMARY.search(text)
    assert match and proc.returncode == 0, text[-3000:]
    bad = [line for line in text.splitlines() if re.search(r"\[(WARNING|ERROR|FATAL)\]", line)]
    assert tuple(map(int, match.groups())) == (0, 0, 0), bad


@pytest.mark.parametrize("version", ["2", "3"])
def test_omsimulator_runs_the_whole_loop_to_the_runs_bits(export, native_fmu_dir, omsimulator,  # noqa: F811
                                                          tmp_path, version):
    """OMSimulator (another FMI importer, its own master) on the rdob1 loop FMU, FMI 2.0 and 3.0: its y is the
    run's, to the 12 significant digits its result file prints."""
    result = tmp_path / "rdob1.csv"
    proc = subprocess.run([str(omsimulator), str(export("rdob1", "--fmi-version", version)), "--mode=cs",
                           f"--stopTime={STOP}", f"--stepSize={TS}", f"--resultFile={result}"], env=PLAIN_PATH,
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0 and result.exists(), (proc.stdout + proc.stderr)[-3000:]
    names, rows = read_omsimulator_csv(result)
    signals = native_run(native_fmu_dir, "rdob1")
    y = rows[:, names.index("y")]
    assert len(y) == len(signals["y"])
    printed = np.array([float(f"{v:.12g}") for v in signals["y"]])
    assert np.array_equal(y, printed), float(np.max(np.abs(y - printed)))


def test_a_c_host_steps_the_loop_100000_times_without_a_heap_call(export, native_fmu_dir, tmp_path):
    """tests/hosts/fmi2_host.c, its malloc/calloc/realloc/free counted (alloc_count.h) around every fmi2GetReal
    and fmi2DoStep: none in 100 000 steps of the rdob1 loop FMU; its y is the run's (printed with %.17g)."""
    import c_host
    host = c_host.build_host(tmp_path)
    fmu = c_host.Unzipped(export("rdob1"), tmp_path / "rdob1")
    steps = 100_000
    job = c_host.write_job(tmp_path / "loop.job", fmu.binary(), fmu.resources, fmu.guid, (), [fmu.vrs["y"]],
                           steps=steps, step=TS)
    proc = c_host.run(host, job, PLAIN_PATH, timeout=300)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    assert c_host.allocations(proc.stdout)["0"] == (0, 0)
    y = c_host.outputs(proc.stdout)[:, 0]
    result = run("rdob1", native=True, stop_time=steps * TS, fmu_dir=native_fmu_dir)
    assert len(y) == steps and np.array_equal(y, result.signals["y"][:steps])


def test_fmusim_runs_the_fmi3_loop_to_fmpys_digits(export, tmp_path):
    """fmusim (Reference-FMUs) on the FMI 3.0 rdob1 loop FMU with cglp.gamma and plant.seed set: its CSV is fmpy's
    run of the same FMU to the 16 significant digits it prints."""
    out = tmp_path / "out.csv"
    path = export("rdob1", "--fmi-version", "3")
    proc = subprocess.run([str(tool("fmusim.linux64")), "--interface-type", "cs", "--stop-time", repr(STOP),
                           "--output-interval", repr(TS), "--start-value", "cglp.gamma", "0.4375",
                           "--start-value", "plant.seed", "90210", "--output-file", str(out), str(path)],
                          capture_output=True, text=True, timeout=300, env=PLAIN_PATH)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    rows = np.genfromtxt(out, delimiter=",", names=True)
    reference = simulate(path, {"cglp.gamma": 0.4375, "plant.seed": 90210})
    assert len(rows) == len(reference)
    for name in ("y", "u_p", "d_hat", "reset_count"):
        printed = np.array([float(f"{v:.16g}") for v in reference[name]])
        assert np.array_equal(rows[name], printed), name
