"""FMU states of the loop FMUs (rdob export-fmu), FMI 2.0 and 3.0: the loop's own values and each part's state.

Taken at step K, the run goes on; set back, the same steps give the same outputs again, bit for bit, and they are
`rdob run --native`'s; a state serialised and deserialised into a fresh instance (instantiated, nothing else) goes
on from step K as the first one did. The model description says so (canGetAndSetFMUstate, canSerializeFMUstate),
and a damaged or foreign serialised state is refused in one line.
"""
import shutil

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi3 import FMU3Slave

from orchestrator.experiment import run

# the quick tier leaves these out: every loop FMU here is a zig -O3 -flto compile of the loop (4-5 s)
pytestmark = pytest.mark.slow

STOP, TS, K = 0.05, 1e-4, 200          # 500 steps, the state taken at step 200
OUTPUTS = ("y", "u_p", "d_hat", "reset_count")


@pytest.fixture(scope="module")
def export(loop_fmu):
    """The loop FMUs of conftest.loop_fmu, exported once for the whole test run: their default experiment's stop
    time is not STOP, but every run here is given its own."""
    return loop_fmu


class Loop:
    """One instance of a loop FMU in fmpy, FMI 2.0 or 3.0, with the calls of both versions alike."""

    def __init__(self, path, name="loop", messages=None):
        self.md = fmpy.read_model_description(str(path))
        self.unzipped = fmpy.extract(str(path))
        self.v3 = self.md.fmiVersion.startswith("3")
        kind = FMU3Slave if self.v3 else FMU2Slave
        self.slave = kind(guid=self.md.guid, unzipDirectory=self.unzipped,
                          modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        keep = [] if messages is None else messages
        if self.v3:
            self.slave.instantiate(logMessage=lambda env, status, category, message: keep.append(message.decode()))
        else:
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = fmi2CallbackLoggerTYPE(
                lambda env, name, status, category, message: keep.append(message.decode()))
            self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
            self._callbacks.freeMemory = defaultCallbacks.freeMemory
            self.slave.instantiate(callbacks=self._callbacks)
        self.vrs = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}

    def initialize(self):
        if self.v3:
            self.slave.enterInitializationMode(startTime=0.0)
        else:
            self.slave.setupExperiment(startTime=0.0)
            self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()

    def read(self, names=OUTPUTS):
        values = []
        for name in names:
            if self.types[name] in ("Integer", "Int32"):
                getter = self.slave.getInt32 if self.v3 else self.slave.getInteger
            else:
                getter = self.slave.getFloat64 if self.v3 else self.slave.getReal
            values.append(float(getter([self.vrs[name]])[0]))
        return values

    def steps(self, k0, k1):
        """The outputs at points k0 .. k1 - 1, each read, then a step of Ts."""
        rows = []
        for k in range(k0, k1):
            rows.append(self.read())
            self.slave.doStep(k * TS, TS)
        return np.array(rows)

    def close(self):
        self.slave.terminate()
        self.slave.freeInstance()
        shutil.rmtree(self.unzipped, ignore_errors=True)


@pytest.mark.parametrize("version", ["2", "3"])
def test_a_state_set_back_reruns_the_same_bits_and_a_fresh_instance_goes_on_from_it(export, native_fmu_dir,
                                                                                     version):
    path = export("rdob1", "--fmi-version", version)
    cs = fmpy.read_model_description(str(path)).coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    signals = run("rdob1", native=True, stop_time=STOP, fmu_dir=native_fmu_dir).signals
    expected = np.column_stack([signals[name] for name in OUTPUTS])
    n = len(expected)
    loop = Loop(path)
    try:
        loop.initialize()
        first = loop.steps(0, K)
        state = loop.slave.getFMUState()
        serialized = loop.slave.serializeFMUState(state)
        on = loop.steps(K, n)
        loop.slave.setFMUState(state)
        again = loop.steps(K, n)
        loop.slave.freeFMUState(state)
    finally:
        loop.close()
    assert np.array_equal(np.vstack([first, on]), expected)          # the run's bits
    assert np.array_equal(again, on)
    assert expected[K:, OUTPUTS.index("reset_count")].max() > expected[K, OUTPUTS.index("reset_count")]
    fresh = Loop(path, "fresh")
    try:
        restored = fresh.slave.deserializeFMUState(serialized)
        fresh.slave.setFMUState(restored)
        fresh.slave.freeFMUState(restored)
        assert np.array_equal(fresh.steps(K, n), on)
    finally:
        fresh.close()


def test_the_controllers_state_holds_its_inputs_and_parameters(export, native_fmu_dir):
    """The controller FMU with cglp.gamma set before initialization: a fresh instance that never had it set, given
    the serialised state, reads the same u_p for the same inputs, and goes on alike."""
    path = export("rdob1", "--controller")
    rng = np.random.default_rng(5)
    inputs = rng.normal(0.0, 0.5, (300, 2))                # r, y [V]: data, not a run
    a = Loop(path, "a")
    try:
        a.slave.setReal([a.vrs["cglp.gamma"]], [0.375])
        a.initialize()
        u_p = []
        for k, (r, y) in enumerate(inputs):
            a.slave.setReal([a.vrs["r"], a.vrs["y"]], [r, y])
            u_p.append(a.read(["u_p"])[0])
            if k == 150:
                serialized = a.slave.serializeFMUState(a.slave.getFMUState())
            a.slave.doStep(k * TS, TS)
    finally:
        a.close()
    b = Loop(path, "b")
    try:
        b.slave.setFMUState(b.slave.deserializeFMUState(serialized))
        assert b.read(["u_p", "r", "y"]) == [u_p[150], *inputs[150]]
        b.slave.doStep(150 * TS, TS)
        again = []
        for k, (r, y) in enumerate(inputs[151:], start=151):
            b.slave.setReal([b.vrs["r"], b.vrs["y"]], [r, y])
            again.append(b.read(["u_p"])[0])
            b.slave.doStep(k * TS, TS)
    finally:
        b.close()
    assert again == u_p[151:]
    assert len(set(u_p)) > 100                              # the controller did answer its inputs


def test_a_damaged_or_foreign_state_is_refused_in_one_line(export):
    messages = []
    loop = Loop(export("dob"), messages=messages)
    try:
        loop.initialize()
        for k in range(3):
            loop.slave.doStep(k * TS, TS)
        good = loop.slave.serializeFMUState(loop.slave.getFMUState())
        with pytest.raises(Exception):
            loop.slave.deserializeFMUState(good[:-1])
        assert messages[-1].endswith("the state's size is not its own")
        damaged = bytearray(good)
        assert damaged[16:17] == b"{"                        # after magic, version and size: the GUID
        damaged[16:17] = b"("
        with pytest.raises(Exception):
            loop.slave.deserializeFMUState(bytes(damaged))
        assert "the FMU state is of another FMU" in messages[-1]
        assert all("\n" not in m for m in messages)
    finally:
        loop.close()
