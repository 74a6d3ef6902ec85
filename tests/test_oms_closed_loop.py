"""OMSimulator (another FMI importer, its own master) runs the controller FMU closed around PiezoPlant.fmu as an
SSP (loop_fmu.closed_loop_ssp): a two-FMU SSP of the controller exported --with-reference and the plant, or a
three-FMU one with Reference.fmu giving r. Its plant.y is `rdob run --native`'s bit for bit, rdob1 and rdob2,
read from its .mat result (the doubles it computed; its CSV prints 12 significant digits), over the whole
steps it takes: OMSimulator sums its steps (t += h) and cuts the one that would pass the stop time, so the
tests give it the stop time that its 1000 steps reach (helpers.omsimulator_stop_time). At --stopTime=0.1
its last step is 1.8e-15 s short, and its last y is what PiezoPlant.fmu in fmpy gives for that step.
"""
import re
import subprocess
import zipfile

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave

from orchestrator.cli import main
from orchestrator.experiment import Experiment, Kind, run
from orchestrator.export.loop_fmu import closed_loop_ssp
from helpers import PLAIN_PATH, omsimulator_stop_time, read_omsimulator_csv, read_omsimulator_mat

# the quick tier leaves these out: every loop FMU here is a zig -O3 -flto compile of the loop (4-5 s)
pytestmark = pytest.mark.slow

TS = 1e-4
STEPS = 1000
STOP = STEPS * TS
PORTS = {"y": "plant.y", "u_p": "controller.u_p", "e": "controller.e", "d_hat": "controller.d_hat"}


@pytest.fixture(scope="module")
def closed(loop_fmu, native_fmu_dir, tmp_path_factory):
    """closed(topology, with_reference, fmi_version) -> (the closed-loop SSP, the experiment), each written once;
    the controller FMUs exported once for the whole test run (conftest.loop_fmu)."""
    folder = tmp_path_factory.mktemp("oms_closed")
    made = {}

    def make(topology, with_reference, fmi_version=2):
        key = (topology, with_reference, fmi_version)
        if key not in made:
            extra = ["--with-reference"] if with_reference else []
            fmu = loop_fmu(topology, "--controller", *extra, "--fmi-version", str(fmi_version), stop=STOP)
            experiment = Experiment(topology, kind=Kind(native=True), stop_time=STOP, fmu_dir=native_fmu_dir)
            made[key] = closed_loop_ssp(experiment, fmu, folder / f"{topology}-{len(made)}.ssp"), experiment
        return made[key]
    return make


def omsimulate(omsimulator, model, folder, stop, result, *options):
    """OMSimulator's command line on ``model`` (an SSP, or an FMU with ``options``), without a warning or an
    error; the path of its result file (``result``: its name, .mat or .csv)."""
    out = folder / result
    proc = subprocess.run([str(omsimulator), str(model), *options, f"--stopTime={stop!r}", f"--resultFile={out}"],
                          env=PLAIN_PATH, capture_output=True, text=True, timeout=300, cwd=folder)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0 and out.exists() and not re.search(r"^(warning|error):", text, re.M), text[-3000:]
    return out


def column(values, port):
    """The result's ``port`` (plant.y, controller.u_p, ...), whatever system path prefixes it."""
    return next(v for name, v in values.items() if name.endswith(f".{port}"))


def the_runs(experiment):
    return run(experiment.topology, native=True, stop_time=STOP, fmu_dir=experiment.fmu_dir).signals


@pytest.mark.parametrize("topology, with_reference, fmi_version", [
    ("rdob1", True, 2), ("rdob2", True, 2), ("rdob1", False, 2), ("rdob2", False, 2), ("rdob2", True, 3)],
    ids=["rdob1-two-fmus", "rdob2-two-fmus", "rdob1-three-fmus", "rdob2-three-fmus", "rdob2-two-fmus-fmi3"])
def test_omsimulator_closes_the_controller_around_the_plant_to_the_runs_bits(closed, omsimulator, tmp_path,
                                                                             topology, with_reference, fmi_version):
    """1000 whole steps of OMSimulator's master: plant.y, u_p, e and d_hat at each of the 1001 communication
    points are the run's bits, with an FMI 3.0 controller FMU beside the FMI 2.0 plant too. (rdob2 saturates:
    in fmpy's hand-closed loop one ulp added to the y the controller reads at 0.1 ms grows to 2e-12 V at
    10 ms and 4.7e-11 V at 30 ms; rdob1's to 2.3e-13 V at 30 ms.)"""
    ssp, experiment = closed(topology, with_reference, fmi_version)
    fmus = [n for n in zipfile.ZipFile(ssp).namelist() if n.endswith(".fmu")]
    assert len(fmus) == (2 if with_reference else 3), fmus
    values = read_omsimulator_mat(omsimulate(omsimulator, ssp, tmp_path, omsimulator_stop_time(STEPS), "r.mat"))
    signals = the_runs(experiment)
    assert len(values["time"]) == STEPS + 1
    for signal, port in PORTS.items():
        got = column(values, port)
        assert np.array_equal(got, signals[signal]), f"{signal}: first difference at step " \
            f"{int(np.argmax(got != signals[signal]))}, max {float(np.max(np.abs(got - signals[signal]))):.3g}"


def test_its_csv_is_the_runs_y_printed_to_12_digits(closed, omsimulator, tmp_path):
    """OMSimulator's CSV prints %.12g: rdob2's y (above 1 V) is the run's to that print, row for row, which
    leaves up to 5e-12 of |y| unseen; the .mat result carries the bits."""
    ssp, experiment = closed("rdob2", True)
    names, rows = read_omsimulator_csv(omsimulate(omsimulator, ssp, tmp_path, omsimulator_stop_time(STEPS),
                                                  "r.csv"))
    y = rows[:, next(i for i, n in enumerate(names) if n.endswith(".plant.y"))]
    run_y = the_runs(experiment)["y"]
    printed = np.array([float(f"{v:.12g}") for v in run_y])
    assert len(y) == STEPS + 1 and np.array_equal(y, printed)
    print(f"rdob2: the CSV's y against the run's: max {float(np.max(np.abs(y - run_y))):.3g} V, "
          f"{float(np.max(np.abs(y - run_y) / np.maximum(np.abs(run_y), 1.0))):.3g} of max(1 V, |y|)")


def test_at_stop_time_0_1_its_last_step_is_cut_short(closed, omsimulator, tmp_path):
    """--stopTime=0.1: OMSimulator's 999 summed steps end at 0.09990000000000183 s, so it cuts its 1000th to
    9.9999999998171e-05 s. The 1000 rows before are the run's bits; the last y is not the run's, and it is
    what PiezoPlant.fmu in fmpy gives, driven by OMSimulator's u_p over OMSimulator's own steps."""
    ssp, experiment = closed("rdob1", True)
    values = read_omsimulator_mat(omsimulate(omsimulator, ssp, tmp_path, STOP, "r.mat"))
    time, y, u = values["time"], column(values, "plant.y"), column(values, "controller.u_p")
    run_y = the_runs(experiment)["y"]
    assert len(time) == STEPS + 1 and time[-1] == STOP and time[-1] - time[-2] < TS
    assert np.array_equal(y[:-1], run_y[:-1]) and y[-1] != run_y[-1]
    assert np.array_equal(fmpy_plant(experiment, u, time), y)
    print(f"rdob1: last step {float(time[-1] - time[-2])!r} s, its y {float(y[-1])!r} against the run's "
          f"{float(run_y[-1])!r}")


def fmpy_plant(experiment, u, time):
    """PiezoPlant.fmu in fmpy with the experiment's plant parameters: y at each of ``time``, u[k] set before the
    step from time[k] to time[k + 1]."""
    path = experiment.fmu_dir / "native" / "PiezoPlant.fmu"
    md = fmpy.read_model_description(str(path))
    variables = {v.name: v for v in md.modelVariables}
    plant = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
    plant.instantiate()
    plant.setupExperiment(startTime=0.0)
    plant.enterInitializationMode()
    for name, value in experiment.setup.parameters.get("plant", {}).items():
        v = variables[name]
        setter = {"Real": plant.setReal, "Integer": plant.setInteger, "Boolean": plant.setBoolean}[v.type]
        setter([v.valueReference], [{"Real": float, "Integer": int, "Boolean": bool}[v.type](value)])
    plant.exitInitializationMode()
    vy, vu = variables["y"].valueReference, variables["u"].valueReference
    y = [plant.getReal([vy])[0]]
    for k in range(len(time) - 1):
        plant.setReal([vu], [float(u[k])])
        plant.doStep(float(time[k]), float(time[k + 1] - time[k]))
        y.append(plant.getReal([vy])[0])
    plant.terminate()
    plant.freeInstance()
    return np.array(y)


def test_with_reference_without_controller_is_one_line(native_fmu_dir, tmp_path, capsys):
    out = tmp_path / "x.fmu"
    assert main(["export-fmu", "--topology", "rdob1", "--with-reference", "--out", str(out),
                 "--fmu-dir", str(native_fmu_dir)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--controller" in err, err
    assert not out.exists()


def test_omsimulator_reaches_stop_time_1_with_a_step_that_advances_no_loop(closed, loop_fmu, native_fmu_dir,
                                                                             omsimulator, tmp_path):
    """--stopTime=1: OMSimulator's 10 000 summed steps end at 0.9999999999999062 s and it adds a step of
    9.4e-14 s. The loop FMUs take it as no step: no error, the whole-loop rdob1 FMU's
    y and the two-FMU rdob2 SSP's plant.y at the 10 001 whole steps are the run's bits, and the whole loop's
    extra row at 1 s is its last one again."""
    steps = 10_000
    whole = loop_fmu("rdob1", stop=None)
    cases = (("rdob1", whole, ("--mode=cs", f"--stepSize={TS}"), "y"), ("rdob2", closed("rdob2", True)[0], (),
                                                                        "plant.y"))
    for topology, model, options, port in cases:
        values = read_omsimulator_mat(omsimulate(omsimulator, model, tmp_path, 1.0, f"{topology}.mat", *options))
        time = values["time"]
        y = values["y"] if port == "y" else column(values, port)
        run_y = run(topology, native=True, stop_time=steps * TS, fmu_dir=native_fmu_dir).signals["y"]
        assert len(time) == steps + 2 and time[-2] == omsimulator_stop_time(steps) and time[-1] == 1.0
        assert np.array_equal(y[:-1], run_y), topology
        if port == "y":
            assert y[-1] == y[-2]
