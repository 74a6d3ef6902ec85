"""The controller FMU of a DOB on the clipped amplifier output (rdob export-fmu --controller --dob-input clipped): a
third input, u_amp, takes what the plant's u_amp gives in the whole loop.

Closed by hand around PiezoPlant.fmu in fmpy (the plant's y, then the controller's u_p, then the plant's u_amp
back to the controller, then both step), it gives `rdob run --native --dob-input clipped`'s y and u_p bit for bit.
Its ModelStructure says that u_p does not depend on u_amp (the estimator's filter is strictly proper), so an
importer that closes the loop finds no algebraic loop through the plant's u_amp.
"""
import re
import shutil
import subprocess

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave

from orchestrator.experiment import Experiment, run

# the quick tier leaves these out: every loop FMU here is a zig -O3 -flto compile of the loop (4-5 s)
pytestmark = pytest.mark.slow

STOP, TS = 0.1, 1e-4
AMPLIFIER = {"u_max": 100.0}         # [V] u peaks at 134 V in 0.1 s: the amplifier clips, the DOB sees it


def slave(path, name):
    md = fmpy.read_model_description(str(path))
    unzipped = fmpy.extract(str(path))
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    s.instantiate()
    return s, md, unzipped


@pytest.mark.parametrize("topology", ["dob", "rdob1"])
def test_the_controller_with_u_amp_closed_around_the_plant_gives_the_runs_bits(loop_fmu, native_fmu_dir, topology):
    path = loop_fmu(topology, "--controller", "--dob-input", "clipped", stop=STOP)
    signals = run(topology, native=True, stop_time=STOP, fmu_dir=native_fmu_dir, dob_input="clipped",
                  overrides={"plant": AMPLIFIER}).signals
    commanded = run(topology, native=True, stop_time=STOP, fmu_dir=native_fmu_dir,
                    overrides={"plant": AMPLIFIER}).signals
    assert not np.array_equal(signals["y"], commanded["y"])          # the DOB's input does matter
    (ctrl, cmd, cdir), (plant, pmd, pdir) = slave(path, "controller"), slave(
        native_fmu_dir / "native" / "PiezoPlant.fmu", "plant")
    c = {v.name: v.valueReference for v in cmd.modelVariables}
    p = {v.name: v.valueReference for v in pmd.modelVariables}
    assert {v.name for v in cmd.modelVariables if v.causality == "input"} == {"r", "y", "u_amp"}
    depends = {o.variable.name: {d.name for d in o.dependencies} for o in cmd.outputs}
    assert depends["u_p"] == {"r", "y"}
    n = len(signals["y"])
    y, u_p = np.empty(n), np.empty(n)
    try:
        for name, value in {**Experiment(topology).setup.parameters["plant"], **AMPLIFIER}.items():
            setter = plant.setBoolean if type(value) is bool else plant.setInteger if type(value) is int \
                else plant.setReal
            setter([p[name]], [value])
        for s in (plant, ctrl):
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.exitInitializationMode()
        for k in range(n):
            y[k] = plant.getReal([p["y"]])[0]
            ctrl.setReal([c["r"], c["y"]], [signals["r"][k], y[k]])
            u_p[k] = ctrl.getReal([c["u_p"]])[0]
            plant.setReal([p["u"]], [u_p[k]])
            ctrl.setReal([c["u_amp"]], plant.getReal([p["u_amp"]]))
            if k + 1 < n:
                ctrl.doStep(k * TS, TS)
                plant.doStep(k * TS, TS)
    finally:
        for s, folder in ((ctrl, cdir), (plant, pdir)):
            s.terminate()
            s.freeInstance()
            shutil.rmtree(folder, ignore_errors=True)
    assert np.array_equal(y, signals["y"])
    assert np.array_equal(u_p, signals["u_p"])


def test_omsimulator_closes_the_controller_with_u_amp_around_the_plant(loop_fmu, native_fmu_dir, omsimulator,
                                                                       tmp_path):
    """The SSP of loop_fmu.closed_loop_ssp wires plant.u_amp -> controller.u_amp too; OMSimulator's own master runs
    its 1000 whole steps (the stop time they reach, helpers.omsimulator_stop_time) without a warning or an error,
    and the plant's y in its .mat result is the run's bit for bit."""
    from helpers import PLAIN_PATH, omsimulator_stop_time, read_omsimulator_mat
    from orchestrator.experiment import Kind
    from orchestrator.export.loop_fmu import closed_loop_ssp
    path = loop_fmu("dob", "--controller", "--dob-input", "clipped", stop=STOP)
    experiment = Experiment("dob", kind=Kind(native=True), stop_time=STOP, fmu_dir=native_fmu_dir,
                            dob_input="clipped", overrides={"plant": AMPLIFIER})
    ssp = closed_loop_ssp(experiment, path, tmp_path / "closed.ssp")
    result = tmp_path / "closed.mat"
    proc = subprocess.run([str(omsimulator), str(ssp), f"--stopTime={omsimulator_stop_time(1000)!r}",
                           f"--resultFile={result}"], env=PLAIN_PATH, capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0 and not re.search(r"^(warning|error):", text, re.M), text[-3000:]
    values = read_omsimulator_mat(result)
    y = next(v for name, v in values.items() if name.endswith(".plant.y"))
    signals = run("dob", native=True, stop_time=STOP, fmu_dir=native_fmu_dir, dob_input="clipped",
                  overrides={"plant": AMPLIFIER}).signals
    assert np.array_equal(y, signals["y"])
