"""FMI-level behaviour that the importer sees: status codes of refusals,
reset events in the log, the paper's plant coefficients as parameters."""
import ctypes

import numpy as np
import pytest
import scipy.signal as sg

from helpers import drive

FMI2_ERROR = 3


def raw_status(inst, function, *args):
    """Call an FMI function through ctypes, bypassing fmpy's exception."""
    return getattr(inst.fmu.dll, function)(inst.fmu.component, *args)


def test_refusals_return_fmi2error_and_leave_the_instance_usable(instance):
    cglp = instance("CgLp")
    vr = (ctypes.c_uint * 1)(cglp.vr("u"))
    assert raw_status(cglp, "fmi2SetReal", vr, 1, (ctypes.c_double * 1)(float("nan"))) == FMI2_ERROR
    assert raw_status(cglp, "fmi2DoStep", 1e-3, 1e-4, 1) == FMI2_ERROR     # skips time
    assert raw_status(cglp, "fmi2SetReal", vr, 1, (ctypes.c_double * 1)(0.3)) == 0
    assert raw_status(cglp, "fmi2DoStep", 0.0, 1e-4, 1) == 0
    assert np.isfinite(cglp.get("y"))


def test_invalid_parameter_refused_with_fmi2error(fmus):
    from orchestrator.cosim.fmu import Instance
    with Instance(fmus["CgLp"], "bad", {"zeta_r": 0.0}) as inst:
        inst.fmu.setupExperiment(startTime=0.0)
        assert raw_status(inst, "fmi2EnterInitializationMode") == FMI2_ERROR
        assert any("zeta_r" in m for _, _, m in inst.messages)


@pytest.mark.parametrize("logging", [True, False])
def test_each_reset_is_logged_under_logevents_when_logging_is_on(instance, logging):
    cglp = instance("CgLp", logging=logging, name=f"cglp_{logging}")
    drive(cglp, np.sin(2 * np.pi * 100 * np.arange(2000) * 1e-4 + 0.2))
    events = [m for _, category, m in cglp.messages if category == "logEvents"]
    assert len(events) == (cglp.get("reset_count") if logging else 0)
    if logging:
        assert cglp.get("reset_count") == 40 and "reset #1 at t = " in events[0]


def test_plant_coefficients_are_parameters(instance):
    """Changing the FMU's P_n parameters changes the model exactly as scipy says."""
    params = {"hysteresis": False, "noise_std": 0.0, "Pn_K": 2 * 5.8e4, "Pn_a1": 1000.0}
    u = np.repeat(np.random.default_rng(1).uniform(-50, 50, 40), 50)
    y = drive(instance("PiezoPlant", params), u)[:, 0]
    num = 2 * 5.8e4 * np.array([1, 439.8, 1.934e7])
    den = np.polymul([1, 1000.0, 1.421e7], [1, 638.3, 3.948e7])
    bd, ad, _ = sg.cont2discrete((num, den), 1e-4, "zoh")
    ref = sg.lfilter(np.squeeze(bd), ad, u)
    assert np.max(np.abs(y - ref)) / np.max(np.abs(ref)) < 1e-9


def test_messages_reach_the_instance_that_logged_them(fmus):
    """fmpy's native log formatter keeps one callback per process; messages
    must still land on the right instance (the last one created is not it)."""
    from orchestrator.cosim.fmu import FMUError, Instance
    with Instance(fmus["CgLp"], "first", {"gamma": 2.0}) as bad, Instance(fmus["PiezoPlant"], "second") as good:
        with pytest.raises(FMUError, match="first: gamma = 2 must be in"):
            bad.initialize()
        good.initialize()
        assert not [m for m in good.messages if m[0] != "OK"]


def test_parameters_set_in_initialisation_mode_take_effect(fmus):
    """Engines such as ecos set parameters inside initialisation mode and read
    outputs there; the core must follow (it is rebuilt when a parameter changed)."""
    from orchestrator.cosim.fmu import Instance
    with Instance(fmus["Reference"], "ref") as ref:
        ref.fmu.setupExperiment(startTime=0.0)
        ref.fmu.enterInitializationMode()
        ref.set({"offset": 0.5})
        assert ref.get("y") == 0.5
        ref.fmu.exitInitializationMode()
        assert ref.get("y") == 0.5


def test_start_values_keep_every_digit(fmus):
    """modelDescription start values round-trip exactly (pythonfmu writes 16 digits)."""
    from components.model import paper
    from components.model.lti import z_inverse
    from orchestrator.cosim.info import read_description
    md = read_description(fmus["HinfController"])
    start = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    b, a = z_inverse(*paper.hinf_controller())
    assert [start[f"a[{i}]"] for i in range(len(a))] == [float(x) for x in a]
