"""A get or set that mixes values the native FMI front takes inline with one it refuses: the call's
result is FMI 2.0's (fmi2Error, one line naming the value; the values set before it stay set, as the
front documents), whatever path each value takes (components/native/front/machine.h read_values,
set_value)."""
import math

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

ERROR = 3


def _instance(path, parameters=()):
    md = read_model_description(str(path))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    messages = []
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="paths")
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, category, message: messages.append(
        (status, message.decode())))
    fmu.instantiate(callbacks=callbacks, loggingOn=False)
    for name, value in dict(parameters).items():
        fmu.setReal([vrs[name]], [value])
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu, vrs, messages, callbacks


def _refused(call, messages, text):
    try:
        call()
    except FMICallException as exc:
        assert exc.status == ERROR
        assert messages and messages[-1][0] == ERROR and text in messages[-1][1], messages[-1:]
        return
    raise AssertionError(f"not refused: {text}")


def test_a_refused_value_after_taken_ones_keeps_them_and_names_itself(native_fmus):
    # y = b[0] / a[0] u + b_b[0] u_b from the zero state (transposed direct form II), b_b[0] = 0
    fmu, vrs, messages, _ = _instance(native_fmus["LinearFilter"], {"b[0]": 0.5, "a[0]": 1.0})
    _refused(lambda: fmu.setReal([vrs["u"], vrs["u_b"]], [2.0, math.nan]), messages, "input 'u_b' = nan is not finite")
    assert fmu.getReal([vrs["y"]]) == [1.0]
    _refused(lambda: fmu.getReal([vrs["y"], 9999]), messages, "value reference 9999 is not a variable of LinearFilter")
    _refused(lambda: fmu.getReal([vrs["y"], vrs["b[0]"], vrs["u"] + 10_000]), messages, "is not a variable")
    assert fmu.getReal([]) == []
    _refused(lambda: fmu.setReal([vrs["u"], vrs["y"]], [3.0, 1.0]), messages, "'y' is an output and cannot be set")
    assert fmu.getReal([vrs["u"], vrs["y"]]) == [3.0, 1.5]
    fmu.terminate()
    fmu.freeInstance()


def test_integer_reads_and_a_wrong_type_among_them(native_fmus):
    fmu, vrs, messages, _ = _instance(native_fmus["CgLp"])
    assert fmu.getInteger([vrs["reset_count"]]) == [0]
    _refused(lambda: fmu.getInteger([vrs["reset_count"], vrs["y"]]), messages, "'y' (value reference")
    assert "is a Real, not a Integer" in messages[-1][1]
    _refused(lambda: fmu.getReal([vrs["y"], vrs["reset_count"]]), messages, "is a Integer, not a Real")
    fmu.terminate()
    fmu.freeInstance()
