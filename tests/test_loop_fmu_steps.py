"""Communication steps that are not a whole number of Ts, in a loop FMU (rdob export-fmu), as the discrete component
FMUs take them (docs/components.md, sampling and communication steps): the loop samples at its instants k Ts, each
instant with the inputs set before the step that contains it, and holds its outputs between instants.

The expectation is `rdob run --native` at Ts: at any communication point t, the outputs are the run's at the last
sample instant at or before t (within 1e-9 samples).
"""
import shutil

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

from orchestrator.experiment import run

# the quick tier leaves these out: every loop FMU here is a zig -O3 -flto compile of the loop (4-5 s)
pytestmark = pytest.mark.slow

STOP, TS = 0.05, 1e-4


@pytest.fixture(scope="module")
def export(loop_fmu):
    """The loop FMUs of conftest.loop_fmu, exported once for the whole test run: their default experiment's stop
    time is not STOP, but every run here is given its own."""
    return loop_fmu


def last_instant(t):
    """The index of the last sample instant at or before each time t [s] (1e-9 samples: the FMUs' tolerance)."""
    return np.floor(np.asarray(t) / TS + 1e-9).astype(int)


@pytest.mark.parametrize("version", ["2", "3"])
@pytest.mark.parametrize("step", [1.5e-4, 2.5e-5, 3.7e-4])
def test_the_whole_loop_at_any_step_holds_the_last_instants_outputs(export, native_fmu_dir, version, step):
    signals = run("rdob1", native=True, stop_time=STOP, fmu_dir=native_fmu_dir).signals
    result = fmpy.simulate_fmu(str(export("rdob1", "--fmi-version", version)), fmi_type="CoSimulation",
                               use_event_mode=False, stop_time=STOP - step, step_size=step, output_interval=step)
    index = last_instant(result["time"])
    assert len(result) > 100 and index[-1] < len(signals["y"])
    for name in ("y", "u_p", "d_hat", "reset_count", "displacement"):
        assert np.array_equal(np.asarray(result[name], dtype=float), signals[name][index]), name


def test_the_controller_at_half_steps_takes_the_inputs_of_its_instants_only(export, native_fmu_dir):
    """Half steps of Ts: r and y of the run set at the instants, other values (which must change nothing) between
    them; u_p is the run's at each instant and held between."""
    signals = run("rdob2", native=True, stop_time=STOP, fmu_dir=native_fmu_dir).signals
    path = export("rdob2", "--controller")
    md = fmpy.read_model_description(str(path))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = fmpy.extract(str(path))
    ctrl = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                     instanceName="controller")
    ctrl.instantiate()
    n = len(signals["y"])
    u_p = np.empty(2 * n - 1)
    try:
        ctrl.setupExperiment(startTime=0.0)
        ctrl.enterInitializationMode()
        ctrl.exitInitializationMode()
        for j in range(2 * n - 1):
            k, between = divmod(j, 2)
            r, y = (5.0, -3.0) if between else (signals["r"][k], signals["y"][k])
            ctrl.setReal([vrs["r"], vrs["y"]], [r, y])
            u_p[j] = ctrl.getReal([vrs["u_p"]])[0]
            ctrl.doStep(j * TS / 2, TS / 2)
    finally:
        ctrl.terminate()
        ctrl.freeInstance()
        shutil.rmtree(unzipped, ignore_errors=True)
    assert np.array_equal(u_p[0::2], signals["u_p"])
    assert np.array_equal(u_p[1::2], signals["u_p"][:-1])


def test_a_step_that_is_not_finite_or_skips_time_is_refused_in_one_line(export):
    messages = []
    path = export("dob")
    md = fmpy.read_model_description(str(path))
    unzipped = fmpy.extract(str(path))
    loop = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                     instanceName="loop")
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, text: messages.append(text.decode()))
    callbacks.allocateMemory, callbacks.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory
    loop.instantiate(callbacks=callbacks)
    try:
        loop.setupExperiment(startTime=0.0)
        loop.enterInitializationMode()
        loop.exitInitializationMode()
        loop.doStep(0.0, 1.5 * TS)
        for t, h in ((1.5 * TS, -TS), (1.5 * TS, float("nan")), (3 * TS, TS)):
            with pytest.raises(Exception):
                loop.doStep(t, h)
        loop.doStep(1.5 * TS, TS)                            # refused steps changed nothing
    finally:
        loop.terminate()
        loop.freeInstance()
        shutil.rmtree(unzipped, ignore_errors=True)
    assert messages == ["fmi2DoStep: communicationStepSize = -0.0001 s must be a finite number > 0",
                        "fmi2DoStep: communicationStepSize = nan s must be a finite number > 0",
                        "fmi2DoStep: communication point 0.00030000000000000003 s does not continue from "
                        "t = 0.00015000000000000001 s"]
