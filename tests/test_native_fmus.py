"""The native (C) FMUs: same interface and same numbers as the pythonfmu FMUs,
self-contained binaries, FMI behaviour (refusals, state machine, FMU states),
and the Python closed forms both kinds share, against independent references."""
import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import c_host
from helpers import source_files
import scipy.linalg
import scipy.signal as sg
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.validation import validate_fmu

from components.model import paper
from components.packaging.files import archive_bytes
from components.model.cglp import lead_tf, lead_tustin
from components.model.lti import companion_ss, expm
from components.packaging.native_build import (FMI_HEADERS, NativeBuildError, fmi_include_dir, me_declaration,
                                     native_up_to_date)
from components.model.plant import nominal_tf, splitmix64, standard_normal, standard_normal_block
from orchestrator.export.crosscheck import STEP, _structured, _time, reference_inputs

MODELS = ("PiezoPlant", "HinfController", "LinearFilter", "CgLp", "Sum", "Reference")
ERROR = 3


def simulate(path, model, parameters=None):
    """The cross-check run of one FMU (orchestrator/export/crosscheck.py inputs) through fmpy."""
    stop, inputs, _ = reference_inputs(model)
    signals = _structured(_time(stop), inputs) if inputs else None
    return simulate_fmu(str(path), start_time=0.0, stop_time=stop, step_size=STEP,
                        output_interval=STEP, input=signals, start_values=parameters or {})


def max_relative(a, b):
    worst = 0.0
    for name in a.dtype.names[1:]:
        x, y = a[name].astype(float), b[name].astype(float)
        worst = max(worst, float(np.max(np.abs(x - y))) / max(float(np.max(np.abs(x))), 1e-300))
    return worst


# --- same interface, same numbers ---------------------------------------------------

@pytest.mark.parametrize("model", MODELS)
def test_native_interface_equals_pythonfmu_except_what_must_differ(model, fmus, native_fmus):
    py, nat = read_model_description(str(fmus[model])), read_model_description(str(native_fmus[model]))
    assert nat.modelName == py.modelName == nat.coSimulation.modelIdentifier == model
    assert nat.guid != py.guid
    fields = ("name", "valueReference", "type", "causality", "variability", "initial", "start",
              "unit", "description")
    # what must differ: Model Exchange's continuous-time variables and states (native_build.py)
    me = me_declaration(model)
    states = [name for name, *_ in me["states"]]
    n = len(py.modelVariables)
    expected = [[getattr(v, f) for f in fields] for v in py.modelVariables]
    for row in expected:
        if row[0] in me["continuous"]:
            row[4] = "continuous"
    assert [[getattr(v, f) for f in fields] for v in nat.modelVariables[:n]] == expected
    assert [v.name for v in nat.modelVariables[n:]] == states + [f"der({s})" for s in states]
    assert [(u.variable.name, [d.name for d in u.dependencies]) for u in nat.outputs] == \
           [(u.variable.name, [d.name for d in u.dependencies] + states) for u in py.outputs]
    assert nat.modelExchange.modelIdentifier == model
    assert nat.numberOfEventIndicators == me["indicators"]
    cs = nat.coSimulation
    assert not cs.needsExecutionTool and cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    files = source_files(native_fmus[model])
    assert files and all(name.endswith(".c") for name in files) and "fmi2_glue.c" in files


CASES = [
    ("PiezoPlant", {"seed": 7, "noise_std": 2e-4, "asymmetry": 0.2}),   # hysteresis on
    ("PiezoPlant", {"hysteresis": False, "noise_std": 0.0, "Pn_K": 6.1e4, "Pn_a1": 900.0}),
    ("HinfController", None),
    ("LinearFilter", {"b_b[1]": 0.3, "a_b[1]": -0.5}),
    ("CgLp", {"gamma": 0.0}),
    ("CgLp", {"gamma": 0.5}),
    ("Sum", {"sign3": 1.0}),
    ("Reference", {"step_height": 0.1, "step_time": 0.03}),
]


@pytest.mark.parametrize("model,parameters", CASES)
def test_native_equals_pythonfmu(model, parameters, fmus, native_fmus):
    py = simulate(fmus[model], model, parameters)
    nat = simulate(native_fmus[model], model, parameters)
    assert len(nat) == len(py) > 100
    assert max_relative(py, nat) <= 1e-12
    if model == "CgLp":
        assert nat["reset_count"][-1] >= 10


# --- self-contained binaries -------------------------------------------------------

@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validation_reports_nothing(model, native_fmus):
    assert validate_fmu(str(native_fmus[model])) == []


@pytest.mark.skipif(shutil.which("readelf") is None, reason="needs binutils' readelf")
@pytest.mark.parametrize("model", MODELS)
def test_linux_binary_needs_only_libc_and_libm(model, native_fmus, tmp_path):
    with zipfile.ZipFile(native_fmus[model]) as archive:
        (tmp_path / "x.so").write_bytes(archive.read(f"binaries/linux64/{model}.so"))
    dynamic = subprocess.run(["readelf", "-d", str(tmp_path / "x.so")], capture_output=True,
                             text=True, check=True).stdout
    needed = {line.split("[")[1].split("]")[0] for line in dynamic.splitlines() if "(NEEDED)" in line}
    assert needed <= {"libc.so.6", "libm.so.6"} and "libc.so.6" in needed
    symbols = subprocess.run(["nm", "-D", "--defined-only", str(tmp_path / "x.so")],
                             capture_output=True, text=True).stdout.split()
    assert all(s.startswith("fmi2") for s in symbols[2::3])       # only the FMI functions exported


@pytest.mark.parametrize("model", ["CgLp", "PiezoPlant", "LinearFilter"])
def test_rebuilt_from_its_sources_with_only_fmi_headers_gives_the_same_outputs(model, native_fmus, tmp_path):
    with zipfile.ZipFile(native_fmus[model]) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    src = tmp_path / "sources"
    src.mkdir()
    for name, data in entries.items():
        if name.startswith("sources/") and Path(name).name not in FMI_HEADERS:   # the tool's own headers
            (src / name[len("sources/"):]).write_bytes(data)
    cfiles = source_files(native_fmus[model])
    subprocess.run(["cc", "-shared", "-fPIC", "-O2", "-ffp-contract=off", "-I", str(fmi_include_dir()),
                    *cfiles, "-o", "rebuilt.so", "-lm"], cwd=src, check=True)
    entries[f"binaries/linux64/{model}.so"] = (src / "rebuilt.so").read_bytes()
    (tmp_path / f"{model}.fmu").write_bytes(archive_bytes(entries))
    parameters = {"seed": 3} if model == "PiezoPlant" else None
    assert max_relative(simulate(native_fmus[model], model, parameters),
                        simulate(tmp_path / f"{model}.fmu", model, parameters)) == 0.0


def test_up_to_date_check(native_fmus, tmp_path):
    assert native_up_to_date(native_fmus["CgLp"].parent)
    assert not native_up_to_date(tmp_path)


def test_a_failing_compile_shows_the_compiler_output(monkeypatch, tmp_path):
    import components.packaging.native_build as nb
    shutil.copytree(nb.NATIVE_DIR, tmp_path / "native")
    (tmp_path / "native" / "models" / "sum.c").write_text("int model_setup(void) { return syntax error; }\n")
    monkeypatch.setattr(nb, "NATIVE_DIR", tmp_path / "native")
    with pytest.raises(NativeBuildError, match=r"(?s)sum\.c.*error"):
        nb.fmu_entries("Sum")


# --- FMI behaviour ---------------------------------------------------------------

class Raw:
    """One native FMU instance through fmpy, with a logger that keeps every message."""

    def __init__(self, path, logging_on=False, name="raw"):
        self.md = read_model_description(str(path))
        self.vrs = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages = []
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(str(path)),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(
            lambda env, inst, status, category, message: self.messages.append(
                (status, category.decode(), message.decode())))
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)

    def status(self, call, *args):
        """FMI status of one call (0 = OK)."""
        try:
            call(*args)
            return 0
        except FMICallException as exc:
            return exc.status

    def init(self, parameters=()):
        for name, value in dict(parameters).items():
            self.fmu.setReal([self.vrs[name]], [value])
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        return self

    def run(self, model, steps, k0=0):
        """Drive with the model's cross-check input; returns the outputs per step."""
        _, inputs, _ = reference_inputs(model)
        outs = [v.valueReference for v in self.md.modelVariables if v.causality == "output" and v.type == "Real"]
        rows = []
        for k in range(k0, k0 + steps):
            for name, values in (inputs or {}).items():
                self.fmu.setReal([self.vrs[name]], [float(values[k])])
            rows.append(self.fmu.getReal(outs))
            self.fmu.doStep(k * STEP, STEP)
        return np.array(rows)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def test_refusals_with_logging_off_return_error_and_reach_the_logger(native_fmus):
    cases = [("CgLp", lambda r: r.fmu.setReal([r.vrs["u"]], [math.nan]), "input 'u' = nan"),
             ("LinearFilter", lambda r: r.fmu.setReal([r.vrs["u"]], [math.inf]), "input 'u' = inf"),
             ("Sum", lambda r: r.fmu.doStep(0.0, math.nan), "step size dt = nan must be a finite number > 0"),
             ("PiezoPlant", lambda r: r.fmu.doStep(0.0, -1e-4), "step size dt = -0.0001")]
    for model, call, text in cases:
        raw = Raw(native_fmus[model], logging_on=False).init()
        assert raw.status(call, raw) == ERROR
        assert any(s == ERROR and text in m and "t = 0 s" in m for s, _, m in raw.messages), raw.messages
        raw.run(model, 5)                           # still usable after the refusal
        raw.close()
    # an invalid parameter: refused when initialisation ends, named with its value
    raw = Raw(native_fmus["CgLp"], logging_on=False)
    raw.fmu.setReal([raw.vrs["omega_f"]], [100.0])
    raw.fmu.setupExperiment(startTime=0.0)
    assert raw.status(raw.fmu.enterInitializationMode) == ERROR
    assert raw.messages[-1][0] == ERROR and "omega_f = 100 must be > omega_r = 628.319" in raw.messages[-1][2]
    raw.fmu.setReal([raw.vrs["omega_f"]], [3e4])   # corrected, it initialises
    raw.fmu.enterInitializationMode()
    raw.fmu.exitInitializationMode()
    raw.close()


@pytest.mark.parametrize("parameter,value,text", [
    ("a[1]", -1.2, "a pole of a is on or outside the unit circle"),
    ("a[0]", 0.0, "leading denominator coefficient a[0] must be non-zero"),
    ("b[2]", math.nan, "b[2] = nan is not finite")])
def test_unstable_or_invalid_filter_is_refused(native_fmus, parameter, value, text):
    raw = Raw(native_fmus["HinfController"])
    if parameter == "a[1]":        # a = 1 - 1.2 z^-1 + 0.5 z^-2 ... pole radius > 1
        for i in range(9):
            raw.fmu.setReal([raw.vrs[f"a[{i}]"]], [[1.0, -2.5, 1.5][i] if i < 3 else 0.0])
    else:
        raw.fmu.setReal([raw.vrs[parameter]], [value])
    raw.fmu.setupExperiment(startTime=0.0)
    assert raw.status(raw.fmu.enterInitializationMode) == ERROR
    assert text in raw.messages[-1][2], raw.messages


def test_cglp_resets_are_logged_as_events_only_when_logging_is_on(native_fmus):
    for on in (False, True):
        raw = Raw(native_fmus["CgLp"], logging_on=on).init()
        raw.run("CgLp", 300)
        events = [m for _, c, m in raw.messages if c == "logEvents"]
        assert (len(events) >= 5) if on else not events
        if on:
            assert events[0].startswith("raw: reset #1 at t = ")
        raw.close()


STATE_MACHINE = r'''
import ctypes, sys
from ctypes import c_char_p, c_double, c_int, c_uint, c_size_t, c_void_p, POINTER, CFUNCTYPE
so, guid, vr_real, vr_param = sys.argv[1], sys.argv[2].encode(), int(sys.argv[3]), int(sys.argv[4])
''' + c_host.CTYPES_FMU + r'''for f in ("fmi2DoStep",):
    getattr(lib, f).argtypes = [c_void_p, c_double, c_double, c_int]
lib.fmi2SetupExperiment.argtypes = [c_void_p, c_int, c_double, c_double, c_int, c_double]
for f in ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset"):
    getattr(lib, f).argtypes = [c_void_p]
lib.fmi2FreeInstance.argtypes = [c_void_p]
lib.fmi2SetReal.argtypes = [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double)]
lib.fmi2GetReal.argtypes = [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double)]
lib.fmi2GetInteger.argtypes = [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int)]
vr = lambda v: (c_uint * 1)(v)
def check(label, status, text):
    assert status == 3, (label, status)
    assert seen and seen[-1][0] == 3 and text in seen[-1][1], (label, seen[-1:])
for rep in range(20):
    me = lib.fmi2Instantiate(b"sm", 0, guid, b"", ctypes.byref(cb), 0, 0)   # Model Exchange too
    assert me
    check("doStep in ME", lib.fmi2DoStep(me, 0.0, 1e-4, 1), "fmi2DoStep is not allowed in state 'instantiated'")
    lib.fmi2FreeInstance(me)
    assert lib.fmi2Instantiate(b"sm", 2, guid, b"", ctypes.byref(cb), 0, 0) is None
    check("fmuType 2", 3, "fmuType 2 is neither ModelExchange (0) nor CoSimulation (1)")
    assert lib.fmi2Instantiate(b"sm", 1, b"{wrong}", b"", ctypes.byref(cb), 0, 0) is None
    check("GUID", 3, "GUID '{wrong}' is not this FMU's")
    c = lib.fmi2Instantiate(b"sm", 1, guid, b"", ctypes.byref(cb), 0, 0)
    assert c
    check("doStep before init", lib.fmi2DoStep(c, 0.0, 1e-4, 1), "fmi2DoStep is not allowed in state 'instantiated'")
    check("exit before enter", lib.fmi2ExitInitializationMode(c), "not allowed in state 'instantiated'")
    assert lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == 0
    assert lib.fmi2EnterInitializationMode(c) == 0 and lib.fmi2ExitInitializationMode(c) == 0
    x = (c_double * 1)(0.0)
    check("fixed parameter", lib.fmi2SetReal(c, vr(vr_param), 1, (c_double * 1)(2.0)),
          "is fixed, it cannot be set to 2")
    check("invalid vr", lib.fmi2GetReal(c, vr(9999), 1, x), "value reference 9999 is not a variable")
    check("wrong type", lib.fmi2GetInteger(c, vr(vr_real), 1, (c_int * 1)(0)), "is a Real, not a Integer")
    check("NULL array", lib.fmi2GetReal(c, None, 1, x), "vr is NULL")
    assert lib.fmi2DoStep(c, 0.0, 1e-4, 1) == 0
    check("time jump", lib.fmi2DoStep(c, 5e-4, 1e-4, 1), "does not continue from t = 0.0001")
    assert lib.fmi2DoStep(c, 1e-4, 1e-4, 1) == 0                  # still usable
    assert lib.fmi2GetReal(c, vr(vr_real), 1, x) == 0
    assert lib.fmi2DoStep(None, 0.0, 1e-4, 1) == 3               # NULL instance: error, no crash
    assert lib.fmi2GetReal(None, vr(0), 1, x) == 3
    assert lib.fmi2Terminate(c) == 0 and lib.fmi2Reset(c) == 0
    assert lib.fmi2EnterInitializationMode(c) == 0               # usable again after reset
    lib.fmi2FreeInstance(c)
    lib.fmi2FreeInstance(None)
print("ok", len(seen))
'''


@pytest.mark.parametrize("model,real,param", [("CgLp", "y", "omega_r"), ("PiezoPlant", "y", "u_max"),
                                              ("Sum", "u1", "sign1")])
def test_state_machine_refusals_in_a_subprocess(model, real, param, native_fmus, tmp_path):
    md = read_model_description(str(native_fmus[model]))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    with zipfile.ZipFile(native_fmus[model]) as archive:
        (tmp_path / "m.so").write_bytes(archive.read(f"binaries/linux64/{model}.so"))
    proc = subprocess.run([sys.executable, "-c", STATE_MACHINE, str(tmp_path / "m.so"), md.guid,
                           str(vrs[real]), str(vrs[param])], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.startswith("ok"), proc.stderr[-3000:]


@pytest.mark.parametrize("model", ["CgLp", "PiezoPlant", "LinearFilter"])
def test_fmu_state_get_set_and_serialise_reproduce_bit_for_bit(model, native_fmus):
    parameters = {"gamma": 0.5} if model == "CgLp" else {}
    raw = Raw(native_fmus[model]).init(parameters)
    raw.run(model, 37)
    state = raw.fmu.getFMUstate()
    first = raw.run(model, 100, k0=37)
    raw.fmu.setFMUstate(state)
    assert np.array_equal(raw.run(model, 100, k0=37), first)
    blob = raw.fmu.serializeFMUstate(state)
    fresh = Raw(native_fmus[model], name="fresh").init(parameters)
    restored = fresh.fmu.deSerializeFMUstate(blob)
    fresh.fmu.setFMUstate(restored)
    assert np.array_equal(fresh.run(model, 100, k0=37), first)
    # a corrupted or foreign state is refused
    assert fresh.status(fresh.fmu.deSerializeFMUstate, b"x" + blob[1:]) == ERROR
    assert "not an rdob-cosim FMU state" in fresh.messages[-1][2]
    other = Raw(native_fmus["Sum"]).init()
    assert other.status(other.fmu.deSerializeFMUstate, blob) == ERROR
    for r, s in ((raw, state), (fresh, restored)):
        r.fmu.freeFMUstate(s)
    for r in (raw, fresh, other):
        r.close()


# --- the shared Python closed forms against independent references -------------------

@pytest.mark.parametrize("design", [paper.CGLP_CONFIG1, paper.CGLP_CONFIG2])
def test_closed_form_tustin_lead_equals_scipy_bilinear(design):
    args = (design["omega_r"], design["zeta_r"], design["omega_f"], paper.CGLP_ALPHA)
    b, a = lead_tustin(*args, paper.TS)
    bs, as_, _ = sg.cont2discrete(lead_tf(*args), paper.TS, method="bilinear")
    assert np.allclose(np.array(b) / a[0], bs[0], rtol=0, atol=1e-12 * np.max(np.abs(bs)))
    assert np.allclose(np.array(a) / a[0], as_, rtol=0, atol=1e-12)


def test_companion_form_and_expm_equal_scipy():
    num, den = paper.plant_nominal()
    A, B, C, D = companion_ss(num, den)
    As, Bs, Cs, Ds = sg.tf2ss(num, den)
    assert np.array_equal(A, As) and np.array_equal(B, Bs[:, 0]) and np.array_equal(C, Cs[0]) and D == Ds[0, 0]
    assert np.array_equal(nominal_tf(paper.P_N_GAIN, *paper.P_N_ZEROS[0][1:], *paper.P_N_POLES[0][1:],
                                     *paper.P_N_POLES[1][1:])[0], num)
    assert np.allclose(nominal_tf(paper.P_N_GAIN, *paper.P_N_ZEROS[0][1:], *paper.P_N_POLES[0][1:],
                                  *paper.P_N_POLES[1][1:])[1], den, rtol=1e-15, atol=0)
    for dt in (1e-4, 3.7e-5, 1e-6, 1e-3):
        M = np.zeros((5, 5))
        M[:4, :4], M[:4, 4] = As * dt, Bs[:, 0] * dt
        mine, ref = np.array(expm(M.tolist())), scipy.linalg.expm(M)
        # relative to each row's scale (the companion form spans 14 decades)
        assert np.max(np.abs(mine - ref) / np.abs(ref).max(axis=1, keepdims=True)) < 1e-13
    R = np.random.default_rng(5).standard_normal((5, 5))
    assert np.max(np.abs(np.array(expm(R.tolist())) - scipy.linalg.expm(R))) < 1e-14


def _splitmix64_sequential(seed, count):
    """Vigna's splitmix64.c next(), stateful: the reference the counter form must match."""
    state, out = seed, []
    for _ in range(count):
        state = (state + 0x9E3779B97F4A7C15) & (2 ** 64 - 1)
        z = state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & (2 ** 64 - 1)
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & (2 ** 64 - 1)
        out.append(z ^ (z >> 31))
    return out


def test_noise_stream_is_splitmix64_box_muller_and_pure():
    words = _splitmix64_sequential(12345, 20)
    for k in range(10):
        u1 = ((words[2 * k] >> 11) + 1) / 2.0 ** 53
        u2 = (words[2 * k + 1] >> 11) / 2.0 ** 53
        assert standard_normal(12345, k) == math.sqrt(-2 * math.log(u1)) * math.cos(2 * math.pi * u2)
    assert splitmix64(0) == _splitmix64_sequential(0, 1)[0] == 0xE220A8397B1DCDAF   # Vigna's first output
    z = np.array(standard_normal_block(3, 0, 100_000))
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01
    assert abs(np.mean(z ** 4) - 3.0) < 0.1                                  # Gaussian kurtosis
    ks = [99_999, 5, 70_000, 0, 4096, 4095]
    assert [standard_normal(3, k) for k in ks] == [z[k] for k in ks]          # any order, same samples
    assert standard_normal_block(4, 0, 10) != standard_normal_block(3, 0, 10)


@pytest.mark.parametrize("model,parameters", [("CgLp", {"gamma": 0.5}), ("LinearFilter", None),
                                              ("PiezoPlant", {"seed": 11})])
def test_steps_of_several_samples_equal_pythonfmu(model, parameters, fmus, native_fmus):
    """Communication step 3 Ts: the discrete blocks hold the input over 3 samples, the plant over 3e-4 s."""
    t = np.arange(0, 600) * 3 * STEP
    u = np.sin(2 * math.pi * 100.0 * t + 0.3)
    names = ["u"] + (["u_b"] if model == "LinearFilter" else [])
    signals = _structured(t, {name: u for name in names})
    runs = [simulate_fmu(str(path), start_time=0.0, stop_time=t[-1], step_size=3 * STEP,
                         output_interval=3 * STEP, input=signals, start_values=parameters or {})
            for path in (fmus[model], native_fmus[model])]
    assert max_relative(*runs) <= 1e-12
