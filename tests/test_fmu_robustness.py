"""Robustness of the built FMUs: standard conformance, reproducible builds,
the command line on good and bad files, module isolation between FMUs,
refusal of bad inputs, parameters and step sizes through FMI, and repeated
instantiation in one process.

Expectations come from the FMI standard (fmpy's validator, the XML read
here with ElementTree), from the components' documented contracts or from
the installed numeric cores, never from the FMU under test itself.
"""
import contextlib
import gc
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
import zipfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

import components
import components.model.cglp
from components.model import paper
from components.packaging.pythonfmu_build import build_all
from orchestrator.cosim.fmu import FMUError, Instance

TS = paper.TS
MODELS = ("PiezoPlant", "HinfController", "LinearFilter", "CgLp", "Sum", "Reference")
SIGNAL_INPUT = {"PiezoPlant": "u", "HinfController": "u", "LinearFilter": "u", "CgLp": "u",
                "Sum": "u1"}
"""The input each FMU's output follows (the Reference has none)."""

# Units the paper's quantities must carry; variables not listed are dimensionless.
SIGNAL = "V"
EXPECTED_UNITS = {
    "PiezoPlant": {"u": SIGNAL, "y": SIGNAL, "h": SIGNAL, "displacement": "um",
                   "u_max": "V", "noise_std": "V", "bw_beta": "1/V", "bw_gamma": "1/V"},
    "HinfController": {"u": SIGNAL, "y": SIGNAL, "Ts": "s"},
    "LinearFilter": {"u": SIGNAL, "u_b": SIGNAL, "y": SIGNAL, "Ts": "s"},
    "CgLp": {"u": SIGNAL, "y": SIGNAL, "omega_r": "rad/s", "omega_f": "rad/s", "Ts": "s"},
    "Sum": {**{f"u{i}": SIGNAL for i in range(1, 5)}, "y": SIGNAL, "Ts": "s"},
    "Reference": {"y": SIGNAL, "amplitude": "V", "offset": "V", "step_height": "V",
                  "frequency": "Hz", "phase": "rad", "step_time": "s", "Ts": "s"},
}


# --- helpers -------------------------------------------------------------------
def model_xml(path):
    """Root element of the FMU's modelDescription.xml."""
    with zipfile.ZipFile(path) as archive:
        return ET.fromstring(archive.read("modelDescription.xml"))


def scalar_variables(root):
    """[{index (1-based), name, causality, type, start, unit}] in declaration order."""
    result = []
    for index, sv in enumerate(root.find("ModelVariables"), start=1):
        typed = sv[0]
        result.append(dict(index=index, name=sv.get("name"), causality=sv.get("causality"),
                           type=typed.tag, start=typed.get("start"), unit=typed.get("unit")))
    return result


def slave_module(path):
    """Entry module name from an FMU archive or an unzipped FMU directory."""
    path = Path(path)
    if path.is_dir():
        return (path / "resources" / "slavemodule.txt").read_text().strip()
    with zipfile.ZipFile(path) as archive:
        return archive.read("resources/slavemodule.txt").decode().strip()


def inside(file, directory):
    return Path(file).resolve().is_relative_to(Path(directory).resolve())


def module_files(module):
    """Where a module lives: its file, or the folders of a namespace package
    (``components`` and its bundled copies have no __init__.py)."""
    return [module.__file__] if module.__file__ else list(module.__path__)


def snapshot(directory):
    """{file name: bytes} of a folder."""
    return {p.name: p.read_bytes() for p in sorted(Path(directory).iterdir())}


def rdob(*args):
    """Run the installed `rdob` command; returns the CompletedProcess."""
    exe = shutil.which("rdob", path=str(Path(sys.executable).parent))
    command = [exe] if exe else [sys.executable, "-m", "orchestrator.cli"]
    return subprocess.run(command + [str(a) for a in args], capture_output=True, text=True,
                          timeout=300)


@contextlib.contextmanager
def opened(path, name, parameters=None):
    """An instantiated, not yet initialised FMU, closed on exit."""
    inst = Instance(path, name, parameters)
    try:
        yield inst
    finally:
        inst.close()


def resident_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


def mapped_fmu_binaries():
    """Shared libraries from unzipped FMUs currently mapped into this process."""
    with open("/proc/self/maps") as f:
        return {" ".join(line.split()[5:]) for line in f if "/binaries/linux64/" in line}


# --- 1. conformance of the model descriptions ------------------------------------------
@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validation_finds_no_problem(fmus, model):
    assert validate_fmu(str(fmus[model])) == []


@pytest.mark.parametrize("model", MODELS)
def test_model_structure_lists_every_output(fmus, model):
    root = model_xml(fmus[model])
    outputs = {v["index"] for v in scalar_variables(root) if v["causality"] == "output"}
    structure = root.find("ModelStructure")
    for section in ("Outputs", "InitialUnknowns"):
        listed = [int(u.get("index")) for u in structure.find(section)]
        assert sorted(listed) == sorted(outputs), section


@pytest.mark.parametrize("model", MODELS)
def test_physical_variables_carry_units(fmus, model):
    root = model_xml(fmus[model])
    variables = {v["name"]: v for v in scalar_variables(root)}
    found = {name: variables[name]["unit"] for name in EXPECTED_UNITS[model]}
    assert found == EXPECTED_UNITS[model]
    # every Real signal (input or output) is a voltage or a displacement
    unitless = [v["name"] for v in variables.values()
                if v["type"] == "Real" and v["causality"] in ("input", "output") and not v["unit"]]
    assert unitless == []
    defined = {u.get("name") for u in root.find("UnitDefinitions")}
    assert {v["unit"] for v in variables.values() if v["unit"]} <= defined


# --- 2. reproducible builds -------------------------------------------------------
@pytest.mark.slow
def test_build_all_is_byte_reproducible(tmp_path):
    out = tmp_path / "fresh"
    build_all(out)
    once = snapshot(out)
    build_all(out)
    assert sorted(once) == sorted(f"{m}.fmu" for m in MODELS)   # no temporary files left
    assert snapshot(out) == once
    build_all(tmp_path / "other")                             # the folder does not matter
    assert snapshot(tmp_path / "other") == once


@pytest.mark.slow
def test_cli_build_writes_six_fmus(tmp_path):
    out = tmp_path / "cli"
    proc = rdob("build", "--kind", "pythonfmu", "--out", out)
    assert proc.returncode == 0, proc.stderr
    built = [line.split(" ", 1)[1] for line in proc.stdout.splitlines()]
    assert sorted(Path(p).name for p in built) == sorted(f"{m}.fmu" for m in MODELS)
    build_all(tmp_path / "api")
    assert snapshot(out) == snapshot(tmp_path / "api")        # same bytes as build_all


# --- 3. rdob info -------------------------------------------------------------------
INFO_ROW = re.compile(r"^\s+(?P<name>\S+)\s+(?P<type>Real|Integer|Boolean)\s+"
                      r"(?:= (?P<start>\S+)\s+)?(?:\[(?P<unit>[^\]]+)\])?")


def same_start(printed, declared, kind):
    if declared is None:
        return printed is None
    if kind == "Boolean":
        return printed.lower() == declared.lower()
    return printed is not None and float(printed) == float(declared)


@pytest.mark.parametrize("model", MODELS)
def test_cli_info_prints_the_interface(fmus, model):
    proc = rdob("info", fmus[model])
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    rows = {m["name"]: m for m in map(INFO_ROW.match, proc.stdout.splitlines()) if m}
    interface = [v for v in scalar_variables(model_xml(fmus[model]))
                 if v["causality"] in ("input", "output", "parameter")]
    for causality in {v["causality"] for v in interface}:
        assert f"\n{causality}s:\n" in proc.stdout
    for v in interface:
        row = rows[v["name"]]
        assert row["type"] == v["type"], v["name"]
        assert row["unit"] == v["unit"], v["name"]
        assert same_start(row["start"], v["start"], v["type"]), (v["name"], row["start"], v["start"])


def _text_file(path):
    path.write_text("this is not an FMU\n")


def _zip_without_description(path):
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("resources/readme.txt", "no model description here")


def _zip_with_garbage_description(path):
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("modelDescription.xml", b"<<garbage \x00\xff not xml")


BAD_FILES = {                    # case: (make the file or not, what the message says)
    "text_file": (_text_file, "not a ZIP"),
    "no_model_description": (_zip_without_description, "no modelDescription.xml"),
    "garbage_model_description": (_zip_with_garbage_description, "invalid FMU"),
    "missing_path": (None, "no such file"),
}


@pytest.mark.parametrize("case", BAD_FILES)
def test_cli_info_reports_a_bad_file_in_one_line(tmp_path, case):
    make, reason = BAD_FILES[case]
    path = tmp_path / f"{case}.fmu"
    if make:
        make(path)
    proc = rdob("info", path)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stdout + proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("rdob info:")
    assert str(path) in lines[0] and reason in lines[0]


# --- 4. module isolation ------------------------------------------------------------
def test_each_fmu_runs_its_own_bundled_code(fmus, monkeypatch):
    models = ("CgLp", "CgLp", "LinearFilter", "PiezoPlant")
    names = {m: slave_module(fmus[m]) for m in set(models)}
    assert len(set(names.values())) == len(names)             # different FMUs, different names
    # Forget copies imported by earlier tests from since-deleted folders, so the
    # modules found below were imported for the instances of this test.
    roots = {n for name in names.values() for n in (name, f"{name}_core")}
    for key in [k for k in sys.modules if k.split(".")[0] in roots]:
        del sys.modules[key]
    installed = module_files(components)
    assert installed

    with contextlib.ExitStack() as stack:
        instances = [stack.enter_context(opened(fmus[m], f"{m.lower()}{i}"))
                     for i, m in enumerate(models)]
        for inst in instances:
            inst.initialize()
        for model, inst in zip(models, instances):
            unzipped = [i._unzipped for m, i in zip(models, instances) if m == model]
            module = slave_module(inst._unzipped)
            assert module == names[model]
            entry, core = sys.modules[module], sys.modules[f"{module}_core"]
            slave_base = getattr(entry, model).__mro__[1]
            base_file = sys.modules[slave_base.__module__].__file__
            for file in [entry.__file__, base_file, *module_files(core)]:
                assert any(inside(file, d) for d in unzipped), (model, file)
                assert not any(inside(file, d) for d in installed), (model, file)
            assert slave_base.__module__.startswith(f"{module}_core.")

        # Behaviour: sabotage the installed CgLp; the FMUs must not notice.
        expected = components.model.cglp.CgLp().output(1.0)   # FMU defaults = core defaults
        monkeypatch.setattr(components.model.cglp.CgLp, "output", lambda self, e: 42.0)
        assert components.model.cglp.CgLp().output(1.0) == 42.0
        for model, inst in zip(models, instances):
            if model == "CgLp":
                inst.set({"u": 1.0})
                y = inst.get("y")
                assert y != 42.0
                assert y == pytest.approx(expected, rel=1e-12)
        monkeypatch.undo()
    assert components.model.cglp.CgLp().output(1.0) == expected


# --- 5. bad input, parameters and step sizes through FMI ----------------------------------
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("model", SIGNAL_INPUT)
def test_non_finite_input_is_refused_and_instance_survives(instance, model, value):
    inst, u = instance(model), SIGNAL_INPUT[model]
    # Repeated refusals: pythonfmu 0.7.0 drops object references on each one
    # (see components.fmi.base); three in a row used to crash the process.
    for k in range(3):
        with pytest.raises(FMUError) as refused:
            inst.set({u: value})
        message = str(refused.value)
        assert f"'{u}'" in message and "t = " in message
        assert f"t = {k * TS:.6g} s" in message            # the time of the refusal
        inst.set({u: 0.5})
        inst.step(k * TS, TS)
        assert math.isfinite(inst.get("y"))
        assert inst.get(u) == 0.5                           # the bad value was not kept


OMEGA_R = paper.CGLP_CONFIG1["omega_r"]
UNSTABLE_A = {f"a[{i}]": c for i, c in enumerate([1.0, -2.5, 1.2] + [0.0] * 6)}
INVALID_PARAMETERS = [     # (model, parameters, pattern the message must match)
    ("CgLp", {"omega_r": 0.0}, r"\bomega_r\b"),
    ("CgLp", {"omega_r": -1.0}, r"\bomega_r\b"),
    ("CgLp", {"zeta_r": 0.0}, r"\bzeta_r\b"),
    ("CgLp", {"alpha": 0.0}, r"\balpha\b"),
    ("CgLp", {"omega_f": OMEGA_R / 2}, r"\bomega_f\b"),
    ("CgLp", {"gamma": 1.5}, r"\bgamma\b"),
    ("CgLp", {"gamma": -1.5}, r"\bgamma\b"),
    ("LinearFilter", UNSTABLE_A, r"unstable|unit circle"),
    ("LinearFilter", {"a[0]": 0.0}, r"a\[0\]"),
    ("LinearFilter", {"b_b[0]": 0.5}, r"b_b\[0\]"),
    ("PiezoPlant", {"noise_std": -1.0}, r"\bnoise_std\b"),
    ("PiezoPlant", {"bw_alpha": 0.0}, r"\bbw_alpha\b"),
    ("PiezoPlant", {"u_max": 0.0}, r"\bu_max\b"),
    ("Sum", {"sign1": 2.0}, r"\bsign1\b"),
]


def test_unstable_case_has_a_pole_outside_the_unit_circle():
    """Check of the test data: z^2 - 2.5 z + 1.2 has a root near 1.85."""
    a = np.trim_zeros(np.array(list(UNSTABLE_A.values())), "b")
    assert max(abs(np.roots(a))) > 1.0


def _case_id(case):
    model, parameters, _ = case
    if parameters is UNSTABLE_A:
        return f"{model}-unstable"
    return f"{model}-" + ",".join(f"{k}={v:g}" for k, v in parameters.items())


@pytest.mark.parametrize("model, parameters, pattern", INVALID_PARAMETERS,
                         ids=map(_case_id, INVALID_PARAMETERS))
def test_invalid_parameter_is_refused_at_initialisation(fmus, model, parameters, pattern):
    with opened(fmus[model], model.lower(), parameters) as inst:
        with pytest.raises(FMUError) as refused:
            inst.initialize()
        assert re.search(pattern, str(refused.value)), str(refused.value)


@pytest.mark.parametrize("model", ("Sum", "Reference"))
def test_a_step_between_instants_is_taken(instance, model):
    """Sum and Reference take any step, as the other discrete blocks (tests/test_any_step.py):
    a step of 1.5 Ts reaches instant 1, the next of 1.5 Ts instant 3."""
    inst = instance(model)
    if model in SIGNAL_INPUT:
        inst.set({SIGNAL_INPUT[model]: 1.0})
    inst.step(0.0, 1.5 * TS)
    inst.step(1.5 * TS, 1.5 * TS)
    if model == "Reference":
        assert inst.get("y") == pytest.approx(0.2 * math.sin(2 * math.pi * 30.0 * 3 * TS), rel=1e-12)


@pytest.mark.parametrize("model", ["HinfController", "LinearFilter", "CgLp"])
def test_long_step_equals_samples_with_input_held(instance, model):
    one, three = instance(model, name="one"), instance(model, name="three")
    for inst in (one, three):
        inst.set({"u": 0.3})
    start = one.get("y")
    one.step(0.0, 3 * TS)
    for k in range(3):
        three.step(k * TS, TS)
    assert one.get("y") == pytest.approx(three.get("y"), rel=1e-12, abs=1e-15)
    assert one.get("y") != pytest.approx(start)             # the state did move


# --- 6. repeated instantiation ----------------------------------------------------------
CYCLES_SCRIPT = r"""
import gc, json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

def resident_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2 ** 20

growth = {}
for path in sys.argv[2:]:
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), instanceName="cycled",
                    modelIdentifier=md.coSimulation.modelIdentifier)   # loaded once, as a host does

    def cycle():
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 1e-4)
        fmu.terminate()
        fmu.fmi2FreeInstance(fmu.component)

    cycles = int(sys.argv[1])
    for _ in range(cycles):          # warm-up: caches, lazily touched pages
        cycle()
    gc.collect()
    before = resident_mb()
    for _ in range(cycles):
        cycle()
    gc.collect()
    growth[md.modelName] = resident_mb() - before
print(json.dumps(growth))
"""


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_instantiate_free_cycles_add_less_than_a_megabyte(kind, request):
    """1000 fmi2Instantiate/fmi2FreeInstance cycles of each FMU, after 1000 of warm-up,
    in a fresh process with the FMU's binary loaded once: < 1 MB resident memory each.
    Before the entry file stopped defining a class per instantiation (components/packaging/pythonfmu_build.py
    ENTRY), pythonfmu's runtime kept ~6.3 MB per 1000 cycles."""
    paths = request.getfixturevalue("fmus" if kind == "pythonfmu" else "native_fmus")
    proc = subprocess.run([sys.executable, "-c", CYCLES_SCRIPT, "1000", *map(str, paths.values())],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    growth = json.loads(proc.stdout.splitlines()[-1])
    print(f"\n{kind}: resident memory added by 1000 cycles [MB]: "
          + ", ".join(f"{m} {g:.2f}" for m, g in growth.items()))
    assert set(growth) == set(MODELS)
    assert all(g < 1.0 for g in growth.values()), growth


@pytest.mark.slow
def test_many_lifecycles_in_one_process(fmus):
    def cycle():
        for model, path in fmus.items():
            with Instance(path, model.lower()) as inst:
                inst.initialize()
                if model in SIGNAL_INPUT:
                    inst.set({SIGNAL_INPUT[model]: 0.1})
                inst.step(0.0, TS)
                assert math.isfinite(inst.get("y"))

    started = time.perf_counter()
    for _ in range(10):
        cycle()
    gc.collect()
    warm, warm_libraries = resident_mb(), len(mapped_fmu_binaries())
    for _ in range(90):
        cycle()
    gc.collect()
    growth, libraries = resident_mb() - warm, len(mapped_fmu_binaries())
    print(f"\n100 cycles x {len(fmus)} FMUs: {time.perf_counter() - started:.1f} s, "
          f"resident memory +{growth:.1f} MB after warm-up, "
          f"FMU binaries mapped {warm_libraries} -> {libraries}")
    # a freed instance must not leave its binaries loaded (pythonfmu pins one runtime)
    assert libraries <= warm_libraries
    assert growth < 50.0


def test_releasing_the_runtime_leaks_leaves_other_young_lists_alone():
    """The slave's __init__ frees findClass's [marker, base] list (components.fmi.base); any
    other young two-element list, hashable or not, is left as it was."""
    from components.fmi import base
    base.EntryNamespace({})
    others = [[[1], [2]], [{}, set()], ["a", "b"]]
    before = [sys.getrefcount(o) for o in others]
    base._release_runtime_leaks(None)
    assert [sys.getrefcount(o) for o in others] == before
    assert others == [[[1], [2]], [{}, set()], ["a", "b"]]
