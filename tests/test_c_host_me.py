"""FMI 2.0 Model Exchange of the native FMUs in a C host (tests/hosts/fmi2_host.c), which integrates the
states itself: RK4, four steps per 1e-4 s, indicators watched for a sign change and the root located by
bisection, fmi2NewDiscreteStates at time and state events.

1. FMU states round-trip bit for bit: at a mid-run time the host takes fmi2GetFMUstate and its
   serialisation, runs to the end, restores the state (fmi2SetFMUstate; and fmi2DeSerializeFMUstate
   into a fresh instance) and runs the same rest again: outputs, reset_count, states, derivatives and
   indicators (printed with %a) are the same bits.
2. The run itself is right: CgLp's reset_count after every sample equals the number of sign changes of
   its input samples (zero is no sign), and its y is the exact continuous solution of the linearly
   interpolated sine input to the integrator's error.
3. Real-time safe: the host counts the heap allocations (malloc, calloc, realloc, free) made inside the
   calls of its loop (get/set values, fmi2SetTime, fmi2SetContinuousStates, fmi2GetDerivatives,
   fmi2GetEventIndicators, fmi2CompletedIntegratorStep, fmi2EnterEventMode, fmi2NewDiscreteStates,
   fmi2EnterContinuousTimeMode, fmi2GetContinuousStates; in co-simulation fmi2DoStep): none. The same
   counter counts fmi2GetFMUstate's and fmi2DeSerializeFMUstate's state copies, so it is on.
4. The win64 DLLs under wine, through the same host source cross-compiled, round-trip alike and give
   the linux64 binaries' numbers (wine: no counter, a DLL's C library cannot be interposed).
"""
import functools
import math
import sys
from pathlib import Path

import numpy as np
import pytest

import c_host
from c_host import CGLP_FREQUENCY, H, SNAPSHOT, STEPS, inputs_of, run_ok, sign_changes, text_rows
from helpers import MODELS, exact_cglp

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="Linux host (dlopen, malloc interposed; wine)")


def me_job(fmu, folder, interpolate=False, platform="linux64", steps=STEPS, snapshot=SNAPSHOT, logging=False,
           step=H):
    """A Model Exchange job of ``fmu`` (c_host.Unzipped): every Real input from inputs_of, every Real
    and Integer output read, the snapshot at t_SNAPSHOT."""
    md = fmu.md
    if platform == "win64":
        library = c_host.wine_path(fmu.binary("win64"))
        resources = "file:///" + c_host.wine_path(fmu.folder / "resources").replace("\\", "/")
    else:
        library, resources = fmu.binary(), fmu.resources
    integers = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Integer"]
    name = f"{fmu.model}-{platform}-{int(interpolate)}-{int(logging)}-{steps}.job"
    return c_host.write_job(Path(folder) / name, library, resources, fmu.guid, [fmu.vrs[n] for n in fmu.inputs],
                            [fmu.vrs[n] for n in fmu.outputs], inputs_of(fmu, steps, step), steps=steps,
                            step=step, logging=logging, interface="me", snapshot=snapshot,
                            states=md.numberOfContinuousStates, indicators=md.numberOfEventIndicators,
                            integers=integers, interpolate=int(interpolate))


def columns(fmu):
    """Names of the values of a host row: t, the Real and Integer outputs, states, derivatives, indicators."""
    md = fmu.md
    integers = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Integer"]
    states = [f"x{i + 1}" for i in range(md.numberOfContinuousStates)]
    return (["t", *fmu.outputs, *integers, *states, *(f"der({s})" for s in states),
             *(f"z{i + 1}" for i in range(md.numberOfEventIndicators))])


CASES = [(m, False) for m in MODELS] + [("CgLp", True)]     # CgLp interpolated: state events inside steps
IDS = [m + (" interpolated" if i else "") for m, i in CASES]


@pytest.fixture(scope="module")
def runs(unzipped, linux_host, tmp_path_factory):
    """(model, interpolate) -> the host's output of the ME job, each run once."""
    folder = tmp_path_factory.mktemp("me-jobs")

    @functools.cache
    def get(model, interpolate):
        return run_ok(linux_host, me_job(unzipped[model], folder, interpolate))
    return get


# --- 1. FMU states round-trip bit for bit ----------------------------------------------------------

@pytest.mark.parametrize("model, interpolate", CASES, ids=IDS)
def test_me_state_round_trip_is_bit_for_bit(runs, unzipped, model, interpolate):
    stdout = runs(model, interpolate)
    run, restored, deserialized = (text_rows(stdout, p) for p in (0, 1, 2))
    assert sorted(run) == list(range(STEPS))
    rest = range(SNAPSHOT, STEPS)
    assert sorted(restored) == sorted(deserialized) == list(rest)
    for k in rest:
        assert restored[k] == run[k], (k, restored[k], run[k])
        assert deserialized[k] == run[k], (k, deserialized[k], run[k])
    # the rest the round trip covers moves: outputs and states change after the snapshot
    values = np.array([c_host.me_rows(stdout)[0][k] for k in rest])
    names = columns(unzipped[model])
    assert values.shape[1] == len(names), (values.shape, names)
    moving = [n for n, column in zip(names[1:], values.T[1:]) if np.ptp(column) > 0]
    print(f"{model}{' interpolated' if interpolate else ''}: rows {SNAPSHOT}..{STEPS - 1} bit for bit after "
          f"fmi2SetFMUstate and after fmi2DeSerializeFMUstate into a fresh instance; moving: {', '.join(moving)}")
    if unzipped[model].inputs:
        assert set(unzipped[model].outputs) & set(moving)
    if unzipped[model].md.numberOfContinuousStates:
        assert "x1" in moving
    if model == "CgLp":
        assert "reset_count" in moving                      # resets happen in the restored rest


# --- 2. the run is right ------------------------------------------------------------------------

@pytest.mark.parametrize("interpolate", [False, True], ids=["held", "interpolated"])
def test_cglp_resets_at_the_sign_changes_of_its_input(runs, unzipped, interpolate):
    fmu = unzipped["CgLp"]
    rows = c_host.me_rows(runs("CgLp", interpolate))[0]
    reset_count = np.array([rows[k][columns(fmu).index("reset_count")] for k in range(STEPS)])
    expected = sign_changes(inputs_of(fmu)[:STEPS, fmu.inputs.index("u")])
    print(f"CgLp {'interpolated' if interpolate else 'held'}: {reset_count[-1]:.0f} resets, "
          f"{expected[-1]} sign changes")
    assert expected[-1] == math.floor(STEPS * H * 2 * CGLP_FREQUENCY - 1e-9) == 5
    assert np.array_equal(reset_count, expected)


def test_cglp_interpolated_equals_the_exact_continuous_solution(unzipped, linux_host, tmp_path):
    """y of a 50 Hz sine sampled every 2.5e-5 s and interpolated linearly, against the closed form for
    the sine itself (helpers.exact_cglp, resets at k pi / w), away from the resets (where
    the sample that holds the sine's zero decides the side). The difference is the interpolation's: the
    lead (omega_f = 31416 rad/s) passes the slope error of the straight segments, 2.7e-5 of max |y|
    in the samples just after a reset and 6.4e-6 elsewhere; RK4's and the root's are below it (16 RK4
    steps per sample give the same error as 4; samples of 1e-4 s, 2.9e-3)."""
    from fmpy import read_model_description
    fmu, step = unzipped["CgLp"], H / 4
    steps = 4 * STEPS
    start = {v.name: float(v.start) for v in read_model_description(str(fmu.fmu)).modelVariables
             if v.type == "Real" and v.causality == "parameter"}
    stdout = run_ok(linux_host, me_job(fmu, tmp_path, True, steps=steps, snapshot=steps // 2, step=step))
    rows = c_host.me_rows(stdout)[0]
    t = np.array([rows[k][0] for k in range(steps)])
    y = np.array([rows[k][columns(fmu).index("y")] for k in range(steps)])
    w = 2 * math.pi * CGLP_FREQUENCY
    resets = [k * math.pi / w for k in range(1, 6)]
    exact = exact_cglp(t, start["gamma"], (start["omega_r"], start["zeta_r"], start["omega_f"], start["alpha"]),
                       resets, amplitude=1.0, frequency=CGLP_FREQUENCY)
    away = np.min(np.abs(t[:, None] - np.array(resets)[None, :]), axis=1) > step   # y jumps at a reset
    error = float(np.max(np.abs(y - exact)[away]) / np.max(np.abs(exact)))
    print(f"CgLp, sine interpolated every {step:g} s, RK4 4 steps per sample: max |y - exact| / max |y| = {error:.3g}")
    assert error <= 5e-5
    assert rows[steps - 1][columns(fmu).index("reset_count")] == len(resets)


# --- 3. no allocation in the real-time calls ------------------------------------------------------

@pytest.mark.parametrize("model, interpolate", CASES, ids=IDS)
def test_me_real_time_calls_allocate_nothing(runs, model, interpolate):
    counts = c_host.allocations(runs(model, interpolate))
    print(f"{model}{' interpolated' if interpolate else ''}: (allocations, frees) run {counts['0']}, "
          f"after fmi2SetFMUstate {counts['1']}, in the deserialised instance {counts['2']}; "
          f"control (fmi2GetFMUstate, fmi2DeSerializeFMUstate) {counts['control']}")
    assert counts["0"] == counts["1"] == counts["2"] == (0, 0)
    assert counts["control"][0] >= 2                       # one state copy each: the counter counts


def test_me_real_time_calls_allocate_nothing_with_logging_on(unzipped, linux_host, tmp_path):
    """CgLp logs every reset when logging is on; formatting the message allocates nothing either
    (the host's logger, which prints, is not counted)."""
    stdout = run_ok(linux_host, me_job(unzipped["CgLp"], tmp_path, logging=True))
    assert stdout.count("reset #") >= 5
    counts = c_host.allocations(stdout)
    print(f"CgLp, logging on: (allocations, frees) {counts}")
    assert counts["0"] == counts["1"] == counts["2"] == (0, 0) and counts["control"][0] >= 2


@pytest.mark.parametrize("model", MODELS)
def test_cs_real_time_calls_allocate_nothing_and_states_round_trip(unzipped, linux_host, tmp_path, model):
    """Co-simulation in the same host and counter: fmi2SetReal, fmi2GetReal and fmi2DoStep allocate
    nothing, and the rest after the snapshot gives the same outputs."""
    fmu = unzipped[model]
    job = c_host.write_job(tmp_path / "cs.job", fmu.binary(), fmu.resources, fmu.guid,
                           [fmu.vrs[n] for n in fmu.inputs], [fmu.vrs[n] for n in fmu.outputs], inputs_of(fmu),
                           steps=STEPS, step=H, snapshot=SNAPSHOT)
    stdout = run_ok(linux_host, job)
    counts = c_host.allocations(stdout)
    print(f"{model} co-simulation: (allocations, frees) {counts}")
    assert counts["0"] == counts["1"] == counts["2"] == (0, 0) and counts["control"][0] >= 2
    lines = {tag: [line.split(" ", 3)[2:] for line in stdout.splitlines() if line.startswith(tag + " ")]
             for tag in ("y", "y1", "y2")}
    assert len(lines["y"]) == STEPS
    assert lines["y1"] == lines["y2"] == lines["y"][SNAPSHOT:]


# --- 4. the win64 DLLs under wine ----------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("model, interpolate", CASES, ids=IDS)
def test_me_win64_dll_under_wine(wine, windows_host, runs, unzipped, tmp_path, model, interpolate):
    fmu = unzipped[model]
    assert fmu.binary("win64").is_file(), f"no binaries/win64/{model}.dll in the FMU"
    command, env = wine
    stdout = run_ok(windows_host, me_job(fmu, tmp_path, interpolate, "win64"), env, command)
    assert c_host.allocations(stdout) is None               # no counter on Windows
    windows, linux = c_host.me_rows(stdout), c_host.me_rows(runs(model, interpolate))
    for p in (1, 2):                                        # bit for bit, as float64
        assert all(np.array(windows[p][k]).view(np.int64).tolist() == np.array(windows[0][k]).view(np.int64).tolist()
                   for k in range(SNAPSHOT, STEPS)), p
    a = np.array([windows[0][k] for k in range(STEPS)])
    b = np.array([linux[0][k] for k in range(STEPS)])
    scale = np.maximum(np.abs(b).max(axis=0), 1e-300)
    difference = (np.abs(a - b) / scale).max(axis=0)
    print(f"{model}{' interpolated' if interpolate else ''}: max |wine - linux64| / max |linux64| per value: "
          + ", ".join(f"{n} {d:.2g}" for n, d in zip(columns(fmu), difference)))
    assert a.shape == b.shape and difference.max() <= 1e-9
