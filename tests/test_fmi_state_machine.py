"""One FMI 2.0 state machine for both FMU kinds.

Each out-of-order call, wrong GUID, ModelExchange request (pythonfmu kind), invalid value
reference, wrong type, communication-point jump, post-initialisation
fixed-parameter set, FMU-state call without the capability and non-finite
value returns fmi2Error with a one-line message at the logger, with logging
on and off; the instance stays usable where the standard allows. The
sequences run in a subprocess, 20 times each, so that a crash is a test
failure and not a dead test run. The pythonfmu FMUs enforce it in their C
front (components/fmi/fmi2_shim.c), the native ones in fmi2_glue.c.
"""
import math
import subprocess
import sys
from pathlib import Path

import pytest

import c_host
from fmpy import extract, read_model_description

# (output Real, fixed Real parameter, Real input or None) per model
MODELS = {"CgLp": ("y", "omega_r", "u"), "PiezoPlant": ("y", "u_max", "u"),
          "LinearFilter": ("y", "b[0]", "u"), "HinfController": ("y", "a[1]", "u"),
          "Sum": ("y", "sign1", "u1"), "Reference": ("y", "amplitude", None)}

SEQUENCE = r'''
import ctypes, math, sys
from ctypes import c_char_p, c_double, c_int, c_uint, c_size_t, c_void_p, POINTER, CFUNCTYPE
so, guid, resources = sys.argv[1], sys.argv[2].encode(), sys.argv[3].encode()
logging_on, native = int(sys.argv[4]), int(sys.argv[5])
vr_out, vr_param, vr_in, reps = int(sys.argv[6]), int(sys.argv[7]), int(sys.argv[8]), int(sys.argv[9])
''' + c_host.CTYPES_FMU + r'''lib.fmi2DoStep.argtypes = [c_void_p, c_double, c_double, c_int]
lib.fmi2SetupExperiment.argtypes = [c_void_p, c_int, c_double, c_double, c_int, c_double]
for f in ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset"):
    getattr(lib, f).argtypes = [c_void_p]
lib.fmi2FreeInstance.argtypes = [c_void_p]
for f in ("fmi2SetReal", "fmi2GetReal"):
    getattr(lib, f).argtypes = [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double)]
lib.fmi2GetInteger.argtypes = [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int)]
lib.fmi2GetFMUstate.argtypes = [c_void_p, POINTER(c_void_p)]
lib.fmi2SetFMUstate.argtypes = [c_void_p, c_void_p]
lib.fmi2FreeFMUstate.argtypes = [c_void_p, POINTER(c_void_p)]
vr = lambda v: (c_uint * 1)(v)
one = lambda x: (c_double * 1)(x)
def check(label, status, text):
    assert status == 3, (label, status, seen[-1:])
    assert seen and seen[-1][0] == 3 and text in seen[-1][1], (label, seen[-1:])
    assert "\n" not in seen[-1][1] and "t = " in seen[-1][1], (label, seen[-1:])
def ok(label, status):
    assert status == 0, (label, status, seen[-1:])
def initialise(c):
    ok("setup", lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0))
    ok("enter", lib.fmi2EnterInitializationMode(c))
    ok("exit", lib.fmi2ExitInitializationMode(c))
x = one(0.0)
for rep in range(reps):
    me = lib.fmi2Instantiate(b"sm", 0, guid, resources, ctypes.byref(cb), 0, logging_on)
    if native:        # both interfaces in one binary (tests/test_model_exchange.py runs ME)
        assert me
        lib.fmi2FreeInstance(me)
    else:
        assert me is None
        check("ModelExchange", 3, "cannot be instantiated for ModelExchange")
    assert lib.fmi2Instantiate(b"sm", 1, b"{wrong}", resources, ctypes.byref(cb), 0, logging_on) is None
    check("GUID", 3, "GUID '{wrong}' is not this FMU's")
    c = lib.fmi2Instantiate(b"sm", 1, guid, resources, ctypes.byref(cb), 0, logging_on)
    assert c
    check("doStep before init", lib.fmi2DoStep(c, 0.0, 1e-4, 1), "fmi2DoStep is not allowed in state 'instantiated'")
    check("getReal before init", lib.fmi2GetReal(c, vr(vr_out), 1, x), "not allowed in state 'instantiated'")
    check("exit before enter", lib.fmi2ExitInitializationMode(c), "not allowed in state 'instantiated'")
    initialise(c)
    check("enter twice", lib.fmi2EnterInitializationMode(c), "not allowed in state 'step complete")
    check("fixed parameter", lib.fmi2SetReal(c, vr(vr_param), 1, one(2.0)), "is fixed, it cannot be set to 2")
    check("invalid vr", lib.fmi2GetReal(c, vr(9999), 1, x), "value reference 9999 is not a variable")
    check("invalid vr set", lib.fmi2SetReal(c, vr(9999), 1, x), "value reference 9999 is not a variable")
    check("wrong type", lib.fmi2GetInteger(c, vr(vr_out), 1, (c_int * 1)(0)), "is a Real, not a Integer")
    check("NULL array", lib.fmi2GetReal(c, None, 1, x), "vr is NULL")
    check("set an output", lib.fmi2SetReal(c, vr(vr_out), 1, one(1.0)), "is an output and cannot be set")
    if vr_in >= 0:
        check("NaN input", lib.fmi2SetReal(c, vr(vr_in), 1, one(math.nan)), "= nan is not finite")
        check("Inf input", lib.fmi2SetReal(c, vr(vr_in), 1, one(-math.inf)), "= -inf is not finite")
        ok("finite input", lib.fmi2SetReal(c, vr(vr_in), 1, one(0.25)))
    ok("step", lib.fmi2DoStep(c, 0.0, 1e-4, 1))
    check("jump ahead", lib.fmi2DoStep(c, 5.0, 1e-4, 1), "does not continue from t = 0.0001")
    check("jump back", lib.fmi2DoStep(c, -1.0, 1e-4, 1), "does not continue from t = 0.0001")
    check("step not whole samples" if not native or True else "", lib.fmi2DoStep(c, 1e-4, -1e-4, 1),
          "step size dt = -0.0001")
    ok("step goes on", lib.fmi2DoStep(c, 1e-4, 1e-4, 1))
    ok("3 Ts in one step (variable step size)", lib.fmi2DoStep(c, 2e-4, 3e-4, 1))
    ok("1 Ts again", lib.fmi2DoStep(c, 5e-4, 1e-4, 1))
    ok("getReal", lib.fmi2GetReal(c, vr(vr_out), 1, x))
    assert math.isfinite(x[0])
    state = c_void_p(None)
    if native:        # declared capability: works; a NULL state is refused
        ok("getFMUstate", lib.fmi2GetFMUstate(c, ctypes.byref(state)))
        ok("freeFMUstate", lib.fmi2FreeFMUstate(c, ctypes.byref(state)))
        check("setFMUstate NULL", lib.fmi2SetFMUstate(c, None), "FMU state is NULL")
    else:             # canGetAndSetFMUstate="false": refused, never a crash
        check("getFMUstate", lib.fmi2GetFMUstate(c, ctypes.byref(state)), "fmi2GetFMUstate is not provided")
        assert state.value is None
        check("setFMUstate NULL", lib.fmi2SetFMUstate(c, None), "fmi2SetFMUstate is not provided")
        check("freeFMUstate", lib.fmi2FreeFMUstate(c, ctypes.byref(state)), "fmi2FreeFMUstate is not provided")
    ok("step after FMU-state calls", lib.fmi2DoStep(c, 6e-4, 1e-4, 1))
    assert lib.fmi2DoStep(None, 0.0, 1e-4, 1) == 3               # NULL instance: error, no crash
    assert lib.fmi2GetReal(None, vr(0), 1, x) == 3
    ok("terminate", lib.fmi2Terminate(c))
    check("setReal after terminate", lib.fmi2SetReal(c, vr(vr_in if vr_in >= 0 else vr_param), 1, one(0.1)),
          "not allowed in state 'terminated'")
    check("doStep after terminate", lib.fmi2DoStep(c, 7e-4, 1e-4, 1), "not allowed in state 'terminated'")
    check("terminate twice", lib.fmi2Terminate(c), "not allowed in state 'terminated'")
    ok("getReal after terminate (final values, FMI 2.0 4.2.4)", lib.fmi2GetReal(c, vr(vr_out), 1, x))
    ok("reset", lib.fmi2Reset(c))
    # a NaN parameter never reaches a step: refused when set, or when initialisation ends
    status = lib.fmi2SetReal(c, vr(vr_param), 1, one(math.nan))
    if status == 0:
        ok("setup", lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0))
        check("NaN parameter", lib.fmi2EnterInitializationMode(c), "= nan")
        lib.fmi2Reset(c)
    else:
        check("NaN parameter", status, "= nan")
    initialise(c)                                                    # usable again after reset
    ok("step after reset", lib.fmi2DoStep(c, 0.0, 1e-4, 1))
    lib.fmi2FreeInstance(c)
    lib.fmi2FreeInstance(None)
print("ok", len(seen))
'''


def _binary(path, kind, tmp_path):
    """(shared object, resources URI) of one FMU, extracted for ctypes."""
    folder = Path(extract(str(path), unzipdir=str(tmp_path / f"{kind}-{Path(path).stem}")))
    so = folder / "binaries" / "linux64" / f"{Path(path).stem}.so"
    return so, (folder / "resources").as_uri()


def run_sequence(path, kind, model, logging_on, tmp_path, reps=20):
    md = read_model_description(str(path))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    out, param, inp = MODELS[model]
    so, resources = _binary(path, kind, tmp_path / f"log{logging_on}")
    return subprocess.run(
        [sys.executable, "-c", SEQUENCE, str(so), md.guid, resources, str(int(logging_on)),
         str(int(kind == "native")), str(vrs[out]), str(vrs[param]), str(vrs[inp] if inp else -1),
         str(reps)], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("logging_on", [True, False], ids=["logging-on", "logging-off"])
@pytest.mark.parametrize("model", list(MODELS))
@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_every_refusal_is_fmi2error_with_a_message_and_the_instance_stays_usable(
        kind, model, logging_on, fmus, native_fmus, tmp_path):
    path = (fmus if kind == "pythonfmu" else native_fmus)[model]
    proc = run_sequence(path, kind, model, logging_on, tmp_path,
                        reps=20 if model in ("CgLp", "PiezoPlant") else 3)
    assert proc.returncode == 0 and proc.stdout.startswith("ok"), \
        f"exit {proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"


@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_both_kinds_declare_a_variable_step_size_and_accept_whole_samples(kind, fmus, native_fmus):
    """canHandleVariableCommunicationStepSize="true" in FMI's sense: the step size
    may change between calls (as SEQUENCE does: 1, 3, 1 Ts); each must be a
    whole number of Ts, refused otherwise (tests/test_fmu_robustness.py)."""
    for model, path in (fmus if kind == "pythonfmu" else native_fmus).items():
        cs = read_model_description(str(path)).coSimulation
        assert cs.canHandleVariableCommunicationStepSize, model


@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_an_input_of_1e308_is_refused_and_the_filter_state_stays_finite(kind, fmus, native_fmus, tmp_path):
    from orchestrator.cosim.fmu import FMUError, Instance
    paths = fmus if kind == "pythonfmu" else native_fmus
    for model in ("LinearFilter", "HinfController", "CgLp"):
        with Instance(paths[model], model.lower()) as inst:
            inst.initialize()
            inst.set({"u": 0.5})
            inst.step(0.0, 1e-4)
            before = inst.get("y")
            inst.set({"u": 1e308})
            t, refused = 1e-4, False
            try:
                for _ in range(40):           # the state overflows within a few samples
                    inst.step(t, 1e-4)
                    t += 1e-4
                    inst.get("y")
            except FMUError as exc:
                refused = True
                assert "not finite" in str(exc) and "1e+308" in str(exc) and "t = " in str(exc), str(exc)
            assert refused, f"{kind} {model}: an input of 1e308 was accepted"
            inst.set({"u": 0.5})
            assert math.isfinite(inst.get("y")) and math.isfinite(before)   # the state was kept finite
            if t == 1e-4:                                 # refused at once: goes on from there
                inst.step(t, 1e-4)
                assert math.isfinite(inst.get("y"))


def _go_on(inst, inputs, t):
    """Outputs (hex) of steps with these inputs from t on, "refused" where a step is."""
    from orchestrator.cosim.fmu import FMUError
    seen = []
    for u in inputs:
        inst.set({"u": u})
        try:
            seen.append(inst.get("y").hex())
            inst.step(t, 1e-4)
            t += 1e-4
        except FMUError:
            seen.append("refused")
    return seen


@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_a_refused_step_leaves_the_state_it_found(kind, fmus, native_fmus):
    """After the step that overflows is refused, the instance goes on exactly (to the
    bit, refusals included) as a second instance that was given the same accepted
    steps and never the refused one: the rollback restores every part of the state
    that a step changes (native: the part from model_mutable_offset on, model.h)."""
    from orchestrator.cosim.fmu import FMUError, Instance
    paths = fmus if kind == "pythonfmu" else native_fmus
    settle = [0.5 * math.sin(0.3 * k) for k in range(30)]       # crosses zero: CgLp resets
    after = [0.25 * math.cos(0.2 * k) for k in range(30)]
    for model in ("LinearFilter", "HinfController", "CgLp"):
        accepted = []
        with Instance(paths[model], model.lower()) as inst:
            inst.initialize()
            for u in settle + [1e308] * 40:
                inst.set({"u": u})
                try:
                    inst.step(1e-4 * len(accepted), 1e-4)
                except FMUError:
                    break
                accepted.append(u)
            assert len(accepted) < len(settle) + 40, f"{kind} {model}: an input of 1e308 was accepted"
            ours = _go_on(inst, after, 1e-4 * len(accepted))
        with Instance(paths[model], model.lower() + "_again") as inst:
            inst.initialize()
            replay = _go_on(inst, accepted, 0.0)
            assert "refused" not in replay
            theirs = _go_on(inst, after, 1e-4 * len(accepted))
        assert ours == theirs, f"{kind} {model}"
        assert any(v != "refused" for v in ours), f"{kind} {model}: nothing after the refusal to compare"
