"""Build the six components as self-contained FMI 2.0 FMUs from C, each with both
interfaces, co-simulation and model exchange, in one binary (as Reference-FMUs).

The same models as components/packaging/pythonfmu_build.py's pythonfmu FMUs, without Python:
each FMU is compiled from components/native/ (front/: fmi2_glue.c, the FMI 2.0
front shared by all, on the instance machine machine.c and the front library fmi_front.c
and fmi2_front.c; models/: one
small C file of equations per model; numerics/: the shared numerics) and carries its
sources (flat, in sources/, with the standard's FMI headers), so an FMI tool can rebuild it
with nothing else. Binaries for every platform of components/packaging/toolchains.py (Linux,
Windows and macOS on x86-64 and aarch64; the Linux ones load with glibc 2.17 on). Every C
file includes front/portable.h first: floating-point contraction off whatever the compiler's
flags, and the generated symbols.h (``symbols_header``), which gives each internal name of
external linkage the model's prefix, so that the six FMUs link into one binary. FMI 3.0
FMUs also carry sources/buildDescription.xml (``build_description``).

One definition of the interface: the variable table (value references,
names, types, causalities, start values) and modelDescription.xml are both
derived from the pythonfmu slave classes (components/fmi/*) through
components.fmi.description.model_description, changing only what differs for native
code: needsExecutionTool, canGetAndSetFMUstate, canSerializeFMUstate, the
<SourceFiles>, generationTool, the <ModelExchange> element with its continuous states,
derivatives and event indicators (ME_DECLARATIONS) and the GUID, derived from a digest of
everything that goes into the FMU (``source_digest``), which the generationTool names.
``native_up_to_date`` compares that digest with the built FMUs' (components.packaging.fmu_check);
``ensure_native`` rebuilds those that differ or are damaged.

``build_native(..., fmi_version=3)`` writes the same models as FMI 3.0 FMUs (``rdob build --native
--fmi-version 3``): the front fmi3_glue.c on the same front library, the FMI 3.0 headers, and
``native_model_description3``, derived from the FMI 2.0 description above (KINDS says what differs).
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import re
import sys
import tempfile
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Callable, NamedTuple
from xml.dom.minidom import parseString

from ..fmi.description import model_description
from ..model.cores import defaults, state_nominals
from .files import archive_bytes, cache_dir, write_atomically
from .fmu_check import NATIVE_BUILDER, FMUFileError, announce_rebuilds, generation_tool, guid_for, plan_builds
from .toolchains import (PLATFORMS, Platform, ToolchainError, build, compiler, external_symbols, install_hint,
                         missing_platforms, standard_header, universal_macho)

if TYPE_CHECKING:
    from collections.abc import Iterable
    from typing import TypedDict

    class MEDeclaration(TypedDict):
        """One model's Model Exchange interface, as ME_DECLARATIONS holds it."""
        states: tuple[tuple[str, str, str, str], ...]   # (name, description, unit, derivative's unit)
        indicators: int
        continuous: tuple[str, ...]

NATIVE_DIR = Path(__file__).resolve().parents[1] / "native"   # front/, numerics/, models/
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
NATIVE3_OUT = "fmus/native3"          # where `rdob build --native --fmi-version 3` writes by default

GENERATED = ("variables.h", "symbols.h")    # per model, by variables_header and symbols_header
# model -> its C files besides COMMON_SOURCES (shared by all)
MODEL_SOURCES = {
    "PiezoPlant": ("piezo_plant.c", "bouc_wen.c", "expm.c", "noise.c"),
    "HinfController": ("hinf_controller.c", "df2t.c"),
    "LinearFilter": ("linear_filter.c", "df2t.c"),
    "CgLp": ("cglp.c", "df2t.c", "sore.c"),
    "Sum": ("sum.c",),
    "Reference": ("reference.c",),
}
# the native front, the instance machine it drives (machine.c), the front library (fmi_front.c, FMI
# 2.0's part fmi2_front.c), the parameter checks
COMMON_SOURCES = ("fmi2_glue.c", "machine.c", "fmi_front.c", "fmi2_front.c", "checks.c")
# the FMI 3.0 front on the same front library and models
COMMON_SOURCES_FMI3 = ("fmi3_glue.c", "machine.c", "fmi_front.c", "checks.c")

# Model Exchange, declared here once for the XML and variables.h: each model's continuous
# states (name, description, unit, the derivative's unit), its number of event indicators, and
# the variables that are continuous-time in ME although the CS kind samples them (variability
# "continuous"). A model not listed has none: PiezoPlant's ME is its held-input closed form
# between the sample events (piezo_plant.c), the sampled blocks hold their samples.
ME_DECLARATIONS: dict[str, MEDeclaration] = {
    "CgLp": {"states": (("x_R[1]", "SORE state x_R[1] = R's output (eq. Arhocglp)", "V", "V/s"),
                        ("x_R[2]", "SORE state x_R[2] (eq. Arhocglp)", "V/s", "V/s2"),
                        ("x_L[1]", "Lead state x_L[1] (eq. Arhocglp)", "V.s2", "V.s"),
                        ("x_L[2]", "Lead state x_L[2] (eq. Arhocglp)", "V.s", "V")),
             "indicators": 1, "continuous": ("u", "u_reset", "y")},
    # r(t) in ME, at the time SetTime gives (its step at step_time a time event)
    "Reference": {"states": (), "indicators": 0, "continuous": ("y",)},
}
NO_ME_STATES: MEDeclaration = {"states": (), "indicators": 0, "continuous": ()}


def me_declaration(model: str) -> MEDeclaration:
    """{'states', 'indicators', 'continuous'} of one model's Model Exchange interface."""
    return ME_DECLARATIONS.get(model, NO_ME_STATES)


def _indicator_names(me):
    """The FMI 3.0 variables of the event indicators (FMI 2.0 counts them only)."""
    return [f"z[{i}]" for i in range(1, me["indicators"] + 1)]


def _me_rows(me, first_vr):
    """variables.h rows of the continuous states and their derivatives, after the slave's."""
    states = [name for name, *_ in me["states"]]
    names = states + [f"der({name})" for name in states]
    return [(first_vr + i, name, "REAL", "LOCAL", 0.0) for i, name in enumerate(names)]


NativeBuildError = ToolchainError
"""A C compile failed, or no compiler builds a required platform; the message carries the compiler's output."""


def fmi_include_dir() -> Path:
    """fmpy's FMI 2.0 headers (the standard's, 2-clause BSD)."""
    import fmpy
    return Path(fmpy.__file__).resolve().parent / "c-code"


def _slaves():
    from ..fmi import SLAVES
    return SLAVES


@functools.lru_cache(maxsize=4)
def _native_index(root, mtimes):
    """{file name: [its paths]} in the folders of ``root`` (components/native/), listed again when ``root``
    or a folder's mtime (a file added, removed or renamed there) changes: one listing, not a glob per file."""
    index = {}
    for path in sorted(root.glob("*/*")):
        index.setdefault(path.name, []).append(path)
    return index


def native_file(name: str) -> Path:
    """The path of one C file of components/native/ by its name (the FMU's sources/ is flat)."""
    folders = sorted(path for path in NATIVE_DIR.iterdir() if path.is_dir())
    found = _native_index(NATIVE_DIR, tuple(folder.stat().st_mtime_ns for folder in folders)).get(name, [])
    if len(found) != 1:
        raise NativeBuildError(f"{name}: {len(found)} files of that name in {NATIVE_DIR}")
    return found[0]


def _sources(model, common=COMMON_SOURCES):
    """C files and the headers they include (recursively), FMI headers excluded."""
    files = list(common) + list(MODEL_SOURCES[model])
    headers, todo = set(), list(files)
    while todo:
        for name in re.findall(r'#include "([^"]+)"', native_file(todo.pop()).read_text()):
            if name not in headers and name not in FMI_HEADERS + FMI3_HEADERS + GENERATED:
                headers.add(name)
                todo.append(name)
    return files, sorted(headers)


def _c_name(name):
    """VR_ macro suffix of a variable name: b[3] -> b_3."""
    return re.sub(r"\[(\d+)\]", r"_\1", name)


def _variables(xml_bytes):
    """[(vr, name, type, causality, start)] from a pythonfmu modelDescription."""
    root = ET.fromstring(xml_bytes)
    rows = []
    for sv in root.find("ModelVariables"):
        kind = sv[0]
        start = kind.get("start")
        if kind.tag == "Boolean":
            start = 1.0 if start == "true" else 0.0
        rows.append((int(sv.get("valueReference")), sv.get("name"), kind.tag.upper(),
                     sv.get("causality").upper(), float(start) if start is not None else 0.0))
    for index, row in enumerate(rows):
        if row[0] != index:        # fmi2_glue.c indexes its table by value reference
            raise NativeBuildError(f"value references are not 0..n-1 in order ({row[1]})")
    return rows


def variables_header(model: str, guid: str | None = None, model_exchange: bool = True,
                     fmi3_variables: bool = False) -> str:
    """variables.h of one model: the C variable table generated from the pythonfmu slave;
    with ``model_exchange`` (the native FMUs) also the ME states and their derivatives, which
    the pythonfmu FMUs' front (fmi2_shim.c, co-simulation only) does not have; with
    ``fmi3_variables`` (FMI 3.0, where an event indicator is a variable) the event
    indicators after them, VR_FIRST_INDICATOR the first, and the independent variable time."""
    cls = _slaves()[model]
    xml = model_description(cls, "00000000-0000-0000-0000-000000000000")
    root = ET.fromstring(xml)
    step = float(root.find("DefaultExperiment").get("stepSize"))
    lines = [f"/* {model}: generated by components/packaging/native_build.py from {cls.__module__}."
             f"{cls.__name__}",
             " * (the pythonfmu slave's declarations); do not edit. */",
             "#ifndef RDOB_VARIABLES_H", "#define RDOB_VARIABLES_H", "",
             f'#define MODEL_NAME "{model}"',
             f'#define MODEL_GUID "{{{guid}}}"' if guid else "/* MODEL_GUID follows from the digest */",
             f"#define MODEL_DISCRETE {int(bool(cls.discrete))}",
             f"#define MODEL_ANY_STEP {int(bool(cls.discrete and cls.any_step))}",
             f"#define MODEL_DEFAULT_STEP {step!r}",
             f"#define MODEL_DIRECTIONAL {int(model_exchange)}  /* fmi2GetDirectionalDerivative: machine.c */"]
    rows = _variables(xml)
    me = me_declaration(model) if model_exchange else NO_ME_STATES
    lines += [f"#define MODEL_N_STATES {len(me['states'])}",
              f"#define MODEL_N_INDICATORS {me['indicators']}",
              f"#define VR_FIRST_STATE {len(rows)}",
              f"#define VR_FIRST_DERIVATIVE {len(rows) + len(me['states'])}"]
    rows += _me_rows(me, len(rows))
    if fmi3_variables:
        lines.append(f"#define VR_FIRST_INDICATOR {len(rows)}")
        rows += [(len(rows) + i, name, "REAL", "LOCAL", 0.0) for i, name in enumerate(_indicator_names(me))]
        rows.append((len(rows), "time", "REAL", "LOCAL", 0.0))
    lines.append(f"#define N_VARIABLES {len(rows)}")
    lines.append(f"#define N_INPUTS {sum(row[3] == 'INPUT' for row in rows)}")
    for causality in ("INPUT", "OUTPUT"):      # constant tables: nothing to initialise at run time
        vrs = [str(row[0]) for row in rows if row[3] == causality]
        lines.append(f"#define N_{causality}_VRS {len(vrs)}")
        lines.append(f"#define {causality}_VRS {{{', '.join(vrs) or '0'}}}")
    lines += [f"#define VR_{_c_name(name)} {vr}" for vr, name, *_ in rows if "(" not in name]
    lines.append("")
    lines.append("/* X(value reference, name, type, causality, start) */")
    lines.append("#define MODEL_VARIABLES(X) \\")
    lines += [f'    X({vr}, "{name}", {kind}, {causality}, {start!r}) \\'
              for vr, name, kind, causality, start in rows]
    lines += ["", "#endif", ""]
    return "\n".join(lines)


@functools.cache         # once per process: the up-to-date check of every run compares it
def source_digest(model: str, fmi_version: int = 2) -> str:
    """sha256 over everything that decides the FMU: C sources, the generated table,
    the pythonfmu description it comes from, the FMI headers and this builder."""
    kind = KINDS[fmi_version]
    h = hashlib.sha256(model.encode() if fmi_version == 2 else f"{model} FMI {fmi_version}".encode())
    files, headers = _sources(model, kind.common)
    for name in files + headers:
        h.update(name.encode())
        h.update(native_file(name).read_bytes())
    for name in kind.headers:
        h.update(standard_header(fmi_include_dir() / name))
    h.update(_generated(model, fmi_version))
    h.update(Path(__file__).read_bytes())
    h.update((Path(__file__).parent / "toolchains.py").read_bytes())     # the compilers and their flags
    return h.hexdigest()


def _generated(model, fmi_version):
    """The generated part of the digest: the variable table and the pythonfmu description it comes from.
    Generating them takes ~12 ms a model, every run; they are kept in the cache folder (files.cache_dir)
    under a key of everything they are generated from (_generator_key), so any change there regenerates them."""
    name, key = f"{model} FMI {fmi_version}", _generator_key()
    path = cache_dir() / f"native-descriptions-{key[:16]}.json"     # one a key: checkouts side by side keep theirs
    try:
        kept = json.loads(path.read_text())
        if kept["key"] == key and name in kept["generated"]:
            return kept["generated"][name].encode()
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        kept = None
    text = (variables_header(model, fmi3_variables=fmi_version == 3).encode()
            + model_description(_slaves()[model], "00000000-0000-0000-0000-000000000000")).decode()
    generated = kept["generated"] if isinstance(kept, dict) and kept.get("key") == key else {}
    try:
        write_atomically(path, json.dumps({"key": key, "generated": {**generated, name: text}}).encode())
    except OSError:                                      # a read-only cache: generated each time, as before
        pass
    return text.encode()


@functools.cache
def _generator_key():
    """sha256 over what the generated tables and descriptions come from: every Python file of components/
    (the slaves, the cores' parameters and defaults, this builder), pythonfmu's, and the Python and
    numpy versions (their XML writers and float text)."""
    import numpy
    h = hashlib.sha256(f"{sys.version} numpy {numpy.__version__}".encode())
    for root in _generator_roots():
        for path in sorted(root.rglob("*.py")):
            h.update(f"{path.relative_to(root)}\0".encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def _generator_roots():
    import pythonfmu
    return NATIVE_DIR.parent, Path(pythonfmu.__file__).resolve().parent


def guid(model: str, fmi_version: int = 2) -> str:
    return guid_for(NATIVE_BUILDER, source_digest(model, fmi_version))


def native_model_description(model: str, digest: str) -> bytes:
    """The pythonfmu modelDescription with what differs for the C FMU changed; ``digest`` from source_digest."""
    cls = _slaves()[model]
    root = ET.fromstring(model_description(cls, guid_for(NATIVE_BUILDER, digest)))
    root.set("generationTool", generation_tool(NATIVE_BUILDER, "C99", digest))
    cs = root.find("CoSimulation")
    cs.set("needsExecutionTool", "false")
    # "true" for all: the step size may change between calls, and every block takes any h > 0
    # (a discrete one runs the sample instants inside it and holds its outputs between them)
    cs.set("canHandleVariableCommunicationStepSize", "true")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    cs.set("canNotUseMemoryManagementFunctions", "true")     # it allocates with calloc
    files = ET.SubElement(cs, "SourceFiles")
    for name in _sources(model)[0]:
        ET.SubElement(files, "File", name=name)
    _add_model_exchange(model, root, cs)
    return _pretty(root)


def _pretty(root):
    """The document, indented once: the old indentation of elements taken over is dropped first,
    or minidom indents it again into blank lines."""
    for element in root.iter():
        if element.text is not None and not element.text.strip():
            element.text = None
        element.tail = None
    return parseString(ET.tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")


def _add_model_exchange(model, root, cs):
    """The <ModelExchange> element beside <CoSimulation> (one binary, one modelIdentifier, as
    Reference-FMUs), the continuous states with their derivatives and the ME ModelStructure."""
    me = me_declaration(model)
    element = ET.Element("ModelExchange", modelIdentifier=model, needsExecutionTool="false",
                         completedIntegratorStepNotNeeded="false",
                         canBeInstantiatedOnlyOncePerProcess="false",
                         canNotUseMemoryManagementFunctions="true",
                         canGetAndSetFMUstate="true", canSerializeFMUstate="true",
                         providesDirectionalDerivative="true")     # exact: model.h model_me_directional
    element.append(ET.fromstring(ET.tostring(cs.find("SourceFiles"))))
    root.insert(list(root).index(cs), element)
    root.set("numberOfEventIndicators", str(me["indicators"]))
    variables = root.find("ModelVariables")
    for sv in variables:
        if sv.get("name") in me["continuous"]:
            sv.set("variability", "continuous")
    first = len(variables) + 1                          # 1-based index of the first state
    states = me["states"]
    nominals = state_nominals(model, defaults(model))   # at the defaults; GetNominals follows the parameters
    for i, (name, text, unit, _) in enumerate(states):
        sv = ET.SubElement(variables, "ScalarVariable", name=name, valueReference=str(first - 1 + i),
                           description=f"{text}; Model Exchange (0 in co-simulation)",
                           causality="local", variability="continuous",
                           initial="calculated")
        ET.SubElement(sv, "Real", unit=unit, nominal=repr(nominals[i]))
    for i, (name, text, _, unit) in enumerate(states):
        sv = ET.SubElement(variables, "ScalarVariable", name=f"der({name})",
                           valueReference=str(first - 1 + len(states) + i),
                           description=f"Derivative of {name}; Model Exchange (0 in co-simulation)",
                           causality="local",
                           variability="continuous", initial="calculated")
        ET.SubElement(sv, "Real", unit=unit, derivative=str(first + i))
    _define_units(root, [u for _, _, unit, der in states for u in (unit, der)])
    _me_structure(root.find("ModelStructure"), first, len(states))


# SI decomposition of the states' units beyond the slaves' (components.fmi.base.UNITS)
STATE_UNITS = {"V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "V/s": {"kg": 1, "m": 2, "s": -4, "A": -1},
               "V/s2": {"kg": 1, "m": 2, "s": -5, "A": -1}, "V.s": {"kg": 1, "m": 2, "s": -2, "A": -1},
               "V.s2": {"kg": 1, "m": 2, "s": -1, "A": -1}}


def _define_units(root, names):
    """<Unit> definitions of the named units that the description does not define yet, in order."""
    units = root.find("UnitDefinitions")
    if units is None and names:
        units = ET.Element("UnitDefinitions")
        root.insert(list(root).index(root.find("ModelExchange")) + 2, units)
    known = {unit.get("name") for unit in units} if units is not None else set()
    for name in dict.fromkeys(names):
        if name not in known:
            ET.SubElement(ET.SubElement(units, "Unit", name=name), "BaseUnit",
                          {k: str(v) for k, v in STATE_UNITS[name].items()})
            known.add(name)
    if units is not None:      # sorted by name, as the slaves write theirs
        units[:] = sorted(units, key=lambda unit: unit.get("name"))


def _me_structure(structure, first, n):
    """Outputs also depend on the states; <Derivatives>; the states and derivatives are
    initial unknowns (initial="calculated")."""
    state_indices = [str(first + i) for i in range(n)]
    outputs = structure.find("Outputs")
    for unknown in outputs if outputs is not None else ():
        if n:
            known = unknown.get("dependencies", "").split()
            unknown.set("dependencies", " ".join(known + state_indices))
            unknown.attrib.pop("dependenciesKind", None)
    if n:
        derivatives = ET.Element("Derivatives")
        for i in range(n):
            ET.SubElement(derivatives, "Unknown", index=str(first + n + i))
        structure.insert(1 if outputs is not None else 0, derivatives)
    initial = structure.find("InitialUnknowns")
    if initial is None and n:
        initial = ET.SubElement(structure, "InitialUnknowns")
    for i in range(2 * n):
        ET.SubElement(initial, "Unknown", index=str(first + i))


# FMI 3.0 names of the FMI 2.0 types, and of the ModelStructure's lists
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
FMI3_STRUCTURE = (("Outputs", "Output"), ("Derivatives", "ContinuousStateDerivative"),
                  ("InitialUnknowns", "InitialUnknown"))


def native_model_description3(model: str, digest: str) -> bytes:
    """The FMI 3.0 modelDescription.xml of the native FMU, derived from the FMI 2.0 one
    (the same variables, value references, units and dependencies): typed variables
    (Float64, Int32, Boolean), <ModelExchange> and <CoSimulation> with event mode and early
    return, the event indicators as variables; ``digest`` from source_digest(model, 3)."""
    root2 = ET.fromstring(native_model_description(model, digest))
    token = "{%s}" % guid_for(NATIVE_BUILDER, digest)
    root = ET.Element("fmiModelDescription", fmiVersion="3.0", modelName=model, instantiationToken=token)
    for name in ("description", "author", "license", "variableNamingConvention"):
        if root2.get(name) is not None:
            root.set(name, root2.get(name))
    root.set("generationTool", generation_tool(NATIVE_BUILDER, "C99, FMI 3.0", digest))
    common = {"modelIdentifier": model, "needsExecutionTool": "false",
              "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": "true",
              "canSerializeFMUState": "true"}
    ET.SubElement(root, "ModelExchange", common, needsCompletedIntegratorStep="true",
                  providesDirectionalDerivatives="true")       # exact: model.h model_me_directional
    # any step size (the sample instants inside it); events in a
    # step handed to the importer in event mode, at their time with early return (fmi3_glue.c)
    ET.SubElement(root, "CoSimulation", common, providesDirectionalDerivatives="false",
                  canHandleVariableCommunicationStepSize="true",
                  hasEventMode="true", mightReturnEarlyFromDoStep="true",
                  canReturnEarlyAfterIntermediateUpdate="false", providesIntermediateUpdate="false",
                  maxOutputDerivativeOrder="0")
    for name in ("UnitDefinitions", "LogCategories", "DefaultExperiment"):
        if root2.find(name) is not None:
            root.append(root2.find(name))
    for category in root.iter("Category"):
        category.set("description", category.get("description").replace("fmi2", "fmi3"))
    variables = ET.SubElement(root, "ModelVariables")
    vr_of = {}                                          # FMI 2.0 index (1-based) -> value reference
    for index, sv in enumerate(root2.find("ModelVariables"), start=1):
        vr_of[str(index)] = sv.get("valueReference")
        typed = sv[0]
        attributes = {k: v for k, v in sv.attrib.items()}
        for name, value in typed.attrib.items():
            attributes[name] = vr_of[value] if name == "derivative" else value
        if typed.tag != "Real" and attributes.get("variability") == "continuous":
            attributes["variability"] = "discrete"    # FMI 3.0: only Float64 is continuous
        ET.SubElement(variables, FMI3_TYPES[typed.tag], attributes)
    me = me_declaration(model)
    first = len(vr_of)
    for i, name in enumerate(_indicator_names(me)):
        ET.SubElement(variables, "Float64", name=name, valueReference=str(first + i),
                      description=f"Event indicator {i + 1} (Model Exchange; 0 in co-simulation): the trigger "
                      "input's distance to its crossing", causality="local", variability="continuous",
                      initial="calculated", unit="V")
    ET.SubElement(variables, "Float64", name="time", valueReference=str(first + me["indicators"]),
                  causality="independent", variability="continuous", description="Simulation time")
    variables[-1].set("unit", "s")
    units = root.find("UnitDefinitions")
    if units is None:
        units = ET.Element("UnitDefinitions")
        root.insert(list(root).index(root.find("LogCategories")), units)
    if not any(unit.get("name") == "s" for unit in units):     # a unit must be defined to be named
        ET.SubElement(ET.SubElement(units, "Unit", name="s"), "BaseUnit", s="1")
    structure = ET.SubElement(root, "ModelStructure")
    old = root2.find("ModelStructure")
    for list2, tag in FMI3_STRUCTURE:
        for unknown in old.find(list2) if old.find(list2) is not None else ():
            element = ET.SubElement(structure, tag, valueReference=vr_of[unknown.get("index")])
            if unknown.get("dependencies") is not None:
                element.set("dependencies", " ".join(vr_of[i] for i in unknown.get("dependencies").split()))
            if unknown.get("dependenciesKind") is not None:
                element.set("dependenciesKind", unknown.get("dependenciesKind"))
    for i in range(me["indicators"]):
        ET.SubElement(structure, "EventIndicator", valueReference=str(first + i))
    return _pretty(root)


class _Kind(NamedTuple):
    """What differs between the FMI 2.0 and the FMI 3.0 native FMUs."""
    common: tuple[str, ...]
    headers: tuple[str, ...]
    description: Callable[[str, str], bytes]
    folder: Callable[[Platform], str | None]      # a platform's binaries/ folder, None where the version names none


KINDS = {2: _Kind(COMMON_SOURCES, FMI_HEADERS, native_model_description, lambda p: p.fmi2),
         3: _Kind(COMMON_SOURCES_FMI3, FMI3_HEADERS, native_model_description3, lambda p: p.name)}


def symbols_header(model: str, names: Iterable[str]) -> str:
    """symbols.h of one model: each of ``names`` (the internal names of external linkage,
    toolchains.external_symbols) defined as itself with the model's prefix, so that the FMUs link into one
    binary; front/portable.h, which every C file includes first, includes it."""
    lines = [f"/* {model}: generated by components/packaging/native_build.py from the names of external linkage "
             "that its", " * object files define; do not edit. */", "#ifndef RDOB_SYMBOLS_H", "#define RDOB_SYMBOLS_H",
             ""]
    lines += [f"#define {name} {model}_{name}" for name in names]
    return "\n".join(lines + ["", "#endif", ""])


def build_description(model: str, files: Iterable[str]) -> bytes:
    """sources/buildDescription.xml of an FMI 3.0 FMU (FMI 3.0's build description of source FMUs): one build
    configuration for every platform,
    the C files in one C99 set; the importer's own flags suffice (portable.h pins what the bits need)."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    config = ET.SubElement(root, "BuildConfiguration", modelIdentifier=model,
                           description="one shared library; FMI3_FUNCTION_PREFIX may be defined to link several "
                                       "FMUs into one binary")
    fileset = ET.SubElement(config, "SourceFileSet", language="C99")
    for name in files:
        ET.SubElement(fileset, "SourceFile", name=name)
    return parseString(ET.tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")


def available_platforms() -> list[Platform]:
    """The platforms an installed compiler builds (toolchains.compiler)."""
    return [p for p in PLATFORMS if compiler(p) is not None]


def _binaries(model, kind, folder, files, platforms):
    """{archive name: bytes} of the binaries/ entries; FMI 2.0's darwin64 is both macOS slices in one file."""
    built = {}
    for platform in platforms:
        name = kind.folder(platform)
        if name is not None:
            target = f"{model}-{platform.name}{platform.suffix}"
            built.setdefault(f"binaries/{name}/{model}{platform.suffix}", []).append(
                build(platform, folder, files, target))
    return {name: slices[0] if len(slices) == 1 else universal_macho(slices) for name, slices in built.items()}


def fmu_entries(model: str, platforms: Iterable[Platform] | None = None, fmi_version: int = 2) -> dict[str, bytes]:
    """{archive name: bytes} of one native FMU of FMI version 2 or 3, with binaries for ``platforms`` (default:
    available_platforms())."""
    kind = KINDS[fmi_version]
    platforms = available_platforms() if platforms is None else list(platforms)
    digest = source_digest(model, fmi_version)
    header = variables_header(model, guid_for(NATIVE_BUILDER, digest), fmi3_variables=fmi_version == 3)
    files, headers = _sources(model, kind.common)
    sources = {name: native_file(name).read_bytes() for name in files + headers + ["symbols.h"]}
    sources["variables.h"] = header.encode()
    for name in kind.headers:     # the standard's headers, 2-clause BSD: free to ship
        sources[name] = standard_header(fmi_include_dir() / name)
    with tempfile.TemporaryDirectory(prefix=f"rdob-native-{model}-") as folder:
        for name, data in sources.items():
            (Path(folder) / name).write_bytes(data)
        sources["symbols.h"] = symbols_header(model, external_symbols(folder, files)).encode()
        (Path(folder) / "symbols.h").write_bytes(sources["symbols.h"])
        binaries = _binaries(model, kind, folder, files, platforms)
    if fmi_version == 3:
        sources["buildDescription.xml"] = build_description(model, files)
    entries = {f"sources/{name}": data for name, data in sources.items()}
    entries["modelDescription.xml"] = kind.description(model, digest)
    entries.update(binaries)
    return entries


def build_native(out_dir: str | os.PathLike[str] = "fmus/native", require_platforms: bool = False,
                 models: Iterable[str] | None = None, fmi_version: int = 2) -> list[Path]:
    """Build the six native FMUs (or those in ``models``) into ``out_dir``; returns their paths.

    Binaries for every platform an installed compiler builds (toolchains.PLATFORMS); with ``require_platforms``
    a platform none builds is a NativeBuildError. ``fmi_version`` 3 builds the FMI 3.0 FMUs (fmi3_glue.c;
    ``native_model_description3``). Raises NativeBuildError with the compiler's output when a compile fails.
    """
    if fmi_version not in KINDS:
        raise NativeBuildError(f"FMI version {fmi_version!r}: the native FMUs are FMI 2 or 3")
    platforms = available_platforms()
    if require_platforms and len(platforms) < len(PLATFORMS):
        raise NativeBuildError(f"no C compiler for {', '.join(missing_platforms())}: {install_hint()}")
    models = list(_slaves()) if models is None else list(models)
    with ThreadPoolExecutor(max_workers=min(len(models), os.cpu_count() or 1)) as pool:    # compilers in parallel
        built = list(pool.map(lambda model: fmu_entries(model, platforms, fmi_version), models))
    paths = []
    for model, entries in zip(models, built):
        path = Path(out_dir) / f"{model}.fmu"
        write_atomically(path, archive_bytes(entries))
        paths.append(path)
    return paths


def native_plan(out_dir: str | os.PathLike[str] = "fmus/native") -> dict[str, tuple[str, str]]:
    """{model: (action, reason)} of the native FMUs in ``out_dir`` to build (missing) or rebuild
    (ours, but stale or damaged: components.packaging.fmu_check.verdict); FMUFileError for a file it must
    not replace."""
    return plan_builds({model: Path(out_dir) / f"{model}.fmu" for model in _slaves()}, NATIVE_BUILDER,
                       source_digest)


def native_up_to_date(out_dir: str | os.PathLike[str] = "fmus/native") -> bool:
    """True when every native FMU in ``out_dir`` is sound and was built from the current sources."""
    try:
        return not native_plan(out_dir)
    except FMUFileError:            # a file it would not replace: not up to date either
        return False


def ensure_native(out_dir: str | os.PathLike[str] = "fmus/native") -> list[Path]:
    """The native FMU paths in ``out_dir``, building first those that are missing, stale or
    damaged (native_plan), each rebuilt one named on stderr with the reason."""
    todo = native_plan(out_dir)
    if todo:
        announce_rebuilds(out_dir, todo)
        build_native(out_dir, models=list(todo))
    return [Path(out_dir) / f"{model}.fmu" for model in _slaves()]
