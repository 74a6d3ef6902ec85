"""A topology as one FMI 2.0 Co-Simulation FMU: the loop FMU of ``rdob export-fmu``.

One wiring: the loop is not wired again here. ``loop_plan`` asks the master of ``rdob run``
(orchestrator.cosim.master.CoSimulation, Gauss-Seidel, junctions computed by the master) for the
StepPlan of the experiment and writes that plan down in C: tables (``plan_header``: loop_plan.h) and the
stages and doSteps of one sample instant as straight-line calls of the parts' functions with the plan's value
references and signal slots as constants (``calls_header``: loop_calls.h), the calls step_executor.c, the
compiled loop of ``rdob run``, makes from the same plan. loop_front.c, the FMU's FMI front, runs them over
the component FMUs' own C sources linked statically into the same binary, each
model's fmi2 functions under the model's name as FMI2_FUNCTION_PREFIX (a wrapper of each C file sets it)
and its other names of external linkage prefixed alike (its symbols.h, or ``prefixed_symbols``). Same
calls in the same order with the same arithmetic: the loop FMU's outputs are ``rdob run --native``'s bits.
The binaries are the component FMUs' platforms, from their compilers and flags
(components/packaging/toolchains.py), in one compile each.

The whole-loop FMU has no inputs; its outputs are the run's columns, its parameters every instance
parameter of the components, named ``instance.parameter`` as ``rdob run --set`` names them, with the
experiment's values (topology, variant, experiment settings, ``--set``) as start values. The
controller FMU (``controller=True``) leaves out the plant and the reference: inputs r and y (and u_amp
where the DOB takes the clipped amplifier output), outputs u_p, e, d_hat and reset_count where the
topology has them; with ``with_reference`` it keeps the reference (its parameters ``reference.*``) and r is
no input. The junctions' signs are parameters too
(``err.sign1`` .. ``sign4``, as Sum's), the loop keeping the terms of non-zero sign as the master does.
"""
from __future__ import annotations

import hashlib
import os
from platform import machine as _machine
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING
from xml.dom.minidom import parseString

from components.packaging.files import archive_bytes, write_atomically

from ..cosim.master import CoSimulation
from ..cosim.plan import Junction
from ..topologies import COLUMNS

if TYPE_CHECKING:
    from ..experiment import Experiment

HERE = Path(__file__).resolve().parent
FRONT = HERE / "loop_front.c"
FRONT3 = HERE / "loop_front3.c"
PORTABLE = ("portable.h", "symbols.h")    # of components/native/front: symbols.h empty, the loop's names are its own
FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
KINDS = {"fmi2SetReal": "SET_REAL", "fmi2GetReal": "GET_REAL", "fmi2GetInteger": "GET_INTEGER"}
TYPES = {"Real": "PARAM_REAL", "Integer": "PARAM_INTEGER", "Boolean": "PARAM_BOOLEAN"}
OUTSIDE = ("plant", "reference")          # what the controller FMU leaves to its importer
INPUTS = {"r": "reference.y", "y": "plant.y", "u_amp": "plant.u_amp"}
INPUT_DESCRIPTIONS = {"r": "the reference: what reference.y gives in the whole loop",
                      "y": "the sensor voltage: what plant.y gives in the whole loop",
                      "u_amp": "the amplifier output the DOB takes (--dob-input clipped): what plant.u_amp gives in "
                               "the whole loop"}
CONTROLLER_OUTPUTS = ("u_p", "e", "d_hat", "reset_count")


class LoopFMUError(RuntimeError):
    """A loop FMU cannot be made as asked; the message says why in one line."""


@dataclass(frozen=True)
class Part:
    name: str                  # the instance name in the topology
    model: str
    guid: str
    fmu: Path                  # the component FMU whose sources are linked in


@dataclass(frozen=True)
class Variable:
    name: str
    type: str                  # Real, Integer, Boolean
    causality: str             # output, input, parameter
    unit: str | None = None
    description: str | None = None
    slot: int = -1             # output, input: its signal slot
    part: int = -1             # parameter: the part it is set on, its value reference there and its start
    vr: int = -1
    start: float | int | bool = 0.0


@dataclass(frozen=True)
class LoopPlan:
    """What loop_plan.h holds: the parts, one communication point's stages, the doStep order, the
    signal count and the variables (outputs, then inputs, then parameters: their value references)."""
    identifier: str
    description: str
    parts: tuple[Part, ...]
    stages: tuple[dict, ...]
    step_order: tuple[int, ...]
    n_sig: int
    variables: tuple[Variable, ...]
    step: float
    stop_time: float


def model_identifier(topology: str, controller: bool) -> str:
    """'rdob2_gamma0_9_wf1250' for the variant rdob2-gamma0.9-wf1250: a C name, as FMI 2.0 asks."""
    name = re.sub(r"\W", "_", topology)
    return f"{name}_controller" if controller else name


def loop_plan(experiment: Experiment, controller: bool = False, with_reference: bool = False) -> LoopPlan:
    """The LoopPlan of ``experiment`` (its topology, parameters, step), from the master of ``rdob run``;
    ``with_reference``: the controller's reference is computed inside, not an input."""
    from ..experiment import ensure_fmus
    setup = experiment.setup
    if with_reference and not controller:
        raise LoopFMUError("the reference is kept inside the controller FMU only (with --controller)")
    if experiment.master.mode != "gauss-seidel":
        raise LoopFMUError(f"the loop FMU runs the Gauss-Seidel master, not '{experiment.master.mode}'")
    paths = ensure_fmus(experiment.fmu_dir, native=True)
    sim = CoSimulation(setup.topology, paths, overrides=setup.parameters)
    try:
        return _plan(experiment, sim, paths, controller, with_reference)
    finally:
        sim.close()


def _plan(experiment, sim, paths, controller, with_reference=False):
    topo = experiment.setup.topology
    outside = set(OUTSIDE) - ({"reference"} if with_reference else set()) if controller else set()
    if controller and "plant" not in sim.instances:
        raise LoopFMUError(f"topology '{topo.name}' has no plant to leave out")
    names = [n for n in sim.instances if n not in outside]
    part_of = {n: i for i, n in enumerate(names)}
    parts = tuple(Part(n, sim.instances[n].description.modelName, sim.instances[n].description.guid,
                       Path(paths[sim.instances[n].description.modelName])) for n in names)
    plan = sim.plan()
    items = list(plan.free) + [x for stage in plan.ordered for x in ([stage] if type(stage) is Junction else stage)]
    stages = []
    for item in items + list(plan.late):
        if type(item) is Junction:
            stages.append(_junction_stage(sim, item))
        elif item.instance.name not in outside:
            stages.append({"kind": KINDS[item.function.__name__], "part": part_of[item.instance.name],
                           "vrs": list(item.vrs), "index": [i for i, _ in item.pairs],
                           "slot": [s for _, s in item.pairs]})
    step_order = tuple(part_of[s.name] for s in plan.steps if s.name not in outside)
    variables = _outputs(sim, controller) + _inputs(sim, stages, outside) + _parameters(experiment, sim, names) \
        + _signs(sim)
    return LoopPlan(model_identifier(experiment.topology, controller),
                    f"{topo.description}{' - the controller: all but the plant' if controller else ''}",
                    parts, tuple(stages), step_order, len(sim.slots), tuple(variables), experiment.step,
                    experiment.stop_time)


def _junction_node(sim, junction):
    return next(name for name, node in sim.nodes.items()
                if name not in sim.instances and tuple(node.outputs.values()) == junction.outputs)


def _junction_stage(sim, junction):
    """A junction's stage: every connected input u1 .. u4 a candidate term, its sign the parameter
    ``<junction>.sign<i>``; loop_front.c keeps the terms of non-zero sign, as the master does."""
    name = _junction_node(sim, junction)
    node = sim.nodes[name]
    candidates = [(i, node.inputs[f"u{i}"]) for i in range(1, 5) if f"u{i}" in node.inputs]
    kept = tuple((node.signs[i - 1], slot) for i, slot in candidates if node.signs[i - 1])
    if kept != junction.terms:
        raise LoopFMUError(f"junction {name}: its terms {kept} are not the master's {junction.terms}")
    return {"kind": "JUNCTION", "part": -1, "slot": [slot for _, slot in candidates],
            "signs": [f"{name}.sign{i}" for i, _ in candidates], "out": list(junction.outputs)}


def _signs(sim):
    """The junctions' signs as parameters ``<junction>.sign1`` .. ``sign4`` (Sum's, as ``rdob run --set`` takes
    them), part -1: the loop itself computes the junctions."""
    from components.model.cores import interface
    described = interface("Sum").parameters
    return [Variable(f"{name}.sign{i}", "Real", "parameter", None, described[f"sign{i}"].description,
                     start=float(node.signs[i - 1]))
            for name, node in sim.nodes.items() if name not in sim.instances for i in range(1, 5)]


def _port_type(sim, port):
    name, var = port.split(".", 1)
    inst = sim.instances.get(name)
    return inst.variables[var].type if inst is not None else "Real"


def _outputs(sim, controller):
    """The run's columns (or the controller's outputs) there are; a column the topology leaves None (hinf's
    d_hat, openloop's e) is the constant 0 it is in the run, slot -1."""
    columns = CONTROLLER_OUTPUTS if controller else COLUMNS + ("reset_count", "u_amp")
    signals = sim.topology.signals
    outputs = []
    for c in columns:
        if c in sim.columns:
            port = sim.columns[c]
            outputs.append(Variable(c, _port_type(sim, port), "output", sim.units.get(port), port,
                                    slot=sim.slots[port]))
        elif c in signals and (not controller or c != "d_hat"):
            outputs.append(Variable(c, "Real", "output", "V", f"constant 0: {sim.topology.name} has none", slot=-1))
    return outputs


def _inputs(sim, stages, outside):
    """The controller's inputs: r and y, and u_amp where the DOB takes the clipped amplifier output (plant.u_amp,
    ``--dob-input clipped``): what the plant and the reference give the stages that remain."""
    if not outside:
        return []
    read = {s for st in stages if st["kind"] in ("SET_REAL", "JUNCTION") for s in st["slot"]}
    inputs = [Variable(n, "Real", "input", sim.units.get(p), INPUT_DESCRIPTIONS[n], slot=sim.slots[p], start=0.0)
              for n, p in INPUTS.items()
              if p.split(".")[0] in outside and (n != "u_amp" or (p in sim.slots and sim.slots[p] in read))]
    given = {v.slot for v in inputs} | {s for st in stages if st["kind"] in ("GET_REAL", "GET_INTEGER", "JUNCTION")
                                        for s in (st["out"] if st["kind"] == "JUNCTION" else st["slot"])}
    missing = [port for port, slot in sim.slots.items() if slot in read - given]
    if missing:
        raise LoopFMUError(f"the controller reads {', '.join(missing)}, which only the plant gives "
                           "(a controller FMU of this topology is not offered)")
    return inputs


def _typed(variable, value):
    if variable.type == "Boolean":
        return value in (True, 1, "true", "1") if isinstance(value, str) else bool(value)
    return int(value) if variable.type == "Integer" else float(value)


def _parameters(experiment, sim, names):
    """Every parameter of every part, ``instance.parameter``, the experiment's value as start value."""
    setup = experiment.setup
    params = []
    for i, name in enumerate(names):
        inst = sim.instances[name]
        given = {**setup.topology.blocks[name].parameters, **setup.parameters.get(name, {})}
        for v in inst.description.modelVariables:
            if v.causality == "parameter":
                start = _typed(v, given.get(v.name, v.start))
                params.append(Variable(f"{name}.{v.name}", v.type, "parameter", getattr(v, "unit", None),
                                       v.description, part=i, vr=v.valueReference, start=start))
    return params


# --- loop_plan.h ----------------------------------------------------------------------------

def _c(value):
    """A double as an exact C99 literal (hexadecimal: no decimal rounding on either side)."""
    return float(value).hex()


def _array(ctype, name, values, literal=str):
    body = ", ".join(literal(v) for v in values) or "0"
    return f"static const {ctype} {name}[] = {{{body}}};"


def plan_header(lp: LoopPlan, guid: str) -> str:
    """loop_plan.h: the LoopPlan as the tables loop_front.c runs."""
    models = sorted({p.model for p in lp.parts})
    outputs = [v for v in lp.variables if v.causality == "output"]
    inputs = [v for v in lp.variables if v.causality == "input"]
    params = [v for v in lp.variables if v.causality == "parameter"]
    param_index = {v.name: i for i, v in enumerate(params)}
    lines = [f"/* {lp.identifier}: generated by orchestrator/export/loop_fmu.py from the StepPlan of `rdob run`;",
             " * do not edit. */", f'#define LOOP_MODEL_IDENTIFIER "{lp.identifier}"', f'#define LOOP_GUID "{guid}"',
             f"#define LOOP_TS {_c(lp.step)} /* {lp.step!r} s */", f"#define N_PARTS {len(lp.parts)}",
             f"#define N_SIG {lp.n_sig}", f"#define N_STAGES {len(lp.stages)}", f"#define N_STEPS {len(lp.step_order)}",
             f"#define N_OUTPUTS {len(outputs)}", f"#define N_INPUTS {len(inputs)}", f"#define N_PARAMS {len(params)}",
             f"#define N_VARIABLES {len(lp.variables)}",
             "#define LOOP_TIME_VR N_VARIABLES /* FMI 3.0: the independent variable time */", "",
             "#ifdef LOOP_PLAN_TABLES /* loop_front.c's; loop_front3.c reads the numbers above only */"]
    lines += [f"DECLARE_API({m})" for m in models]
    lines.append("static const PartSpec PARTS[N_PARTS] = {")
    lines += [f'    {{"{p.name}", &API_{p.model}, "{p.guid}"}},' for p in lp.parts]
    lines += ["};", ""]
    specs = []
    for j, s in enumerate(lp.stages):
        lines.append(_array("int", f"SLOT_{j}", s["slot"]))
        if s["kind"] == "JUNCTION":                       # INDEX: the parameter of each term's sign
            lines.append(_array("int", f"INDEX_{j}", [param_index[n] for n in s["signs"]]))
            lines.append(_array("int", f"OUT_{j}", s["out"]))
            specs.append(f"    {{JUNCTION, -1, {len(s['slot'])}, NULL, 0, INDEX_{j}, SLOT_{j}, NULL, "
                         f"{len(s['out'])}, OUT_{j}}},")
        else:
            lines.append(_array("unsigned", f"VR_{j}", s["vrs"]))
            lines.append(_array("int", f"INDEX_{j}", s["index"]))
            specs.append(f"    {{{s['kind']}, {s['part']}, {len(s['slot'])}, VR_{j}, {len(s['vrs'])}, INDEX_{j}, "
                         f"SLOT_{j}, NULL, 0, NULL}},")
    lines += ["static const StageSpec STAGES[N_STAGES] = {", *specs, "};", ""]
    lines.append(_array("int", "STEP_ORDER", lp.step_order))
    lines.append(_array("int", "OUTPUT_SLOTS", [v.slot for v in outputs]))
    lines.append(_array("int", "INPUT_SLOTS", [v.slot for v in inputs]))
    lines.append("static const ParamSpec PARAMS[N_PARAMS > 0 ? N_PARAMS : 1] = {")
    lines += [f"    {{{v.part}, {v.vr}, {TYPES[v.type]}}}, /* {v.name} */" for v in params]
    lines += ["};", _array("double", "PARAM_START", [v.start for v in params], _c),
              _array("char *const", "PARAM_NAMES", [f'"{v.name}"' for v in params]),
              _array("int", "VARIABLE_TYPES", [TYPES[v.type] for v in lp.variables], str), "#endif", ""]
    return "\n".join(lines)


def calls_header(lp: LoopPlan) -> str:
    """loop_calls.h: the plan's stages and doSteps as straight-line calls of the parts' prefixed fmi2 functions,
    with the plan's value references and signal slots as constants (the same calls, in the same order, with the
    same values as step_executor.c makes from loop_plan.h's tables). loop_stages returns 0, or the index + 1 of
    the stage whose call failed; loop_steps 0, or the index + 1 of the doStep that failed."""
    functions = {"SET_REAL": "fmi2SetReal", "GET_REAL": "fmi2GetReal", "GET_INTEGER": "fmi2GetInteger"}
    lines = [f"/* {lp.identifier}: generated by orchestrator/export/loop_fmu.py from the StepPlan of `rdob run`;",
             " * do not edit. */", "static int loop_stages(Loop *loop) {", "    double *sig = loop->sig;"]
    if not any(s["kind"] == "JUNCTION" for s in lp.stages):
        lines.append("    (void)sum_terms; /* this loop has no junction */")
    for j, s in enumerate(lp.stages):
        if s["kind"] == "JUNCTION":
            lines.append(f"    sig[{s['out'][0]}] = sum_terms(loop, {j});")
            lines += [f"    sig[{o}] = sig[{s['out'][0]}];" for o in s["out"][1:]]
            continue
        part = lp.parts[s["part"]]
        ctype = "fmi2Integer" if s["kind"] == "GET_INTEGER" else "fmi2Real"
        lines += ["    {", f"        static const fmi2ValueReference vr[] = {{{', '.join(map(str, s['vrs']))}}};",
                  f"        {ctype} v[{len(s['vrs'])}] = {{0}};"]
        pairs = list(zip(s["index"], s["slot"]))
        if s["kind"] == "SET_REAL":
            lines += [f"        v[{i}] = sig[{slot}];" for i, slot in pairs]
        call = f"{part.model}_{functions[s['kind']]}(loop->parts[{s['part']}], vr, {len(s['vrs'])}, v)"
        lines.append(f"        if ({call} > fmi2Warning) return {j + 1}; /* {part.name} */")
        if s["kind"] != "SET_REAL":
            cast = "(double)" if s["kind"] == "GET_INTEGER" else ""
            lines += [f"        sig[{slot}] = {cast}v[{i}];" for i, slot in pairs]
        lines.append("    }")
    lines += ["    return 0;", "}", "", "static int loop_steps(Loop *loop, double t) {"]
    for j, i in enumerate(lp.step_order):
        part = lp.parts[i]
        lines.append(f"    if ({part.model}_fmi2DoStep(loop->parts[{i}], t, LOOP_TS, fmi2True) > fmi2Warning) "
                     f"return {j + 1}; /* {part.name} */")
    lines += ["    return 0;", "}", ""]
    return "\n".join(lines)


# --- modelDescription.xml --------------------------------------------------------------------

def _start_text(v):
    if v.type == "Boolean":
        return "true" if v.start else "false"
    return str(int(v.start)) if v.type == "Integer" else repr(float(v.start))


def _header(root, lp, units, extra_units=()):
    """<UnitDefinitions> of the units the variables use, <DefaultExperiment> (the same in FMI 2.0 and 3.0)."""
    used = sorted({v.unit for v in lp.variables if v.unit} | set(extra_units))
    if used:
        definitions = ET.SubElement(root, "UnitDefinitions")
        for unit in used:
            definitions.append(units.get(unit, ET.Element("Unit", name=unit)))
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime=repr(float(lp.stop_time)),
                  stepSize=repr(float(lp.step)))


def _attributes(vr, v):
    """A variable's name, value reference, description, causality, variability and initial (FMI 2.0 and 3.0)."""
    attrs = {"name": v.name, "valueReference": str(vr)}
    if v.description:
        attrs["description"] = v.description
    attrs["causality"] = v.causality
    if v.causality == "parameter":
        attrs |= {"variability": "fixed", "initial": "exact"}
    else:
        attrs["variability"] = "discrete"
        if v.causality == "output":
            attrs["initial"] = "calculated"
    return attrs


def dependencies(lp: LoopPlan, output: int) -> list[int] | None:
    """The inputs (their indices in ``lp.variables``) that the output ``lp.variables[output]`` may depend on at the
    same communication point: those the stages, in their causal order, read before they last write the output
    (or in the stage that writes it, a junction); None when that is every input, which the ModelStructure then
    says by naming none (OMSimulator 3.0.0 misreads an FMI 3.0 list of value references: with dependencies="4" for
    the one input y, its closed loop lags a step).
    The DOB's u_amp of --dob-input clipped goes into a strictly proper filter after u_p is computed: u_p does not
    depend on it, so an importer sees no algebraic loop through the plant's u_amp."""
    def stage_reads(stage):
        return stage["slot"] if stage["kind"] in ("SET_REAL", "JUNCTION") else ()

    def stage_writes(stage):
        return stage["out"] if stage["kind"] == "JUNCTION" else stage["slot"] if stage["kind"] != "SET_REAL" else ()
    slot = lp.variables[output].slot
    written = [j for j, stage in enumerate(lp.stages) if slot in stage_writes(stage)]
    if not written:
        return []
    found, inputs = [], [i for i, v in enumerate(lp.variables) if v.causality == "input"]
    for i in inputs:
        read = [j for j, stage in enumerate(lp.stages) if lp.variables[i].slot in stage_reads(stage)]
        if read and read[0] <= written[-1]:    # a junction reads and writes in one stage
            found.append(i)
    return None if inputs and found == inputs else found


def model_description(lp: LoopPlan, guid: str, units: dict[str, ET.Element], files: Sequence[str] = ()) -> bytes:
    """The loop FMU's modelDescription.xml (FMI 2.0 Co-Simulation); ``files``: the C files of sources/ that build
    its binary (<SourceFiles>)."""
    root = ET.Element("fmiModelDescription", fmiVersion="2.0", modelName=lp.identifier, guid=guid,
                      description=lp.description, generationTool="rdob-cosim orchestrator/export/loop_fmu.py",
                      variableNamingConvention="structured", numberOfEventIndicators="0")
    ET.SubElement(root, "CoSimulation", modelIdentifier=lp.identifier, needsExecutionTool="false",
                  canHandleVariableCommunicationStepSize="true", canInterpolateInputs="false",
                  canBeInstantiatedOnlyOncePerProcess="false", canNotUseMemoryManagementFunctions="false",
                  canGetAndSetFMUstate="true", canSerializeFMUstate="true", providesDirectionalDerivative="false")
    if files:
        listed = ET.SubElement(root.find("CoSimulation"), "SourceFiles")
        for name in files:
            ET.SubElement(listed, "File", name=name)
    _header(root, lp, units)
    variables = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(lp.variables):
        sv = ET.SubElement(variables, "ScalarVariable", _attributes(vr, v))
        typed = {}
        if v.causality != "output":
            typed["start"] = _start_text(v)
        if v.unit and v.type == "Real":
            typed["unit"] = v.unit
        ET.SubElement(sv, v.type, typed)
    structure = ET.SubElement(root, "ModelStructure")
    outputs = [i for i, v in enumerate(lp.variables) if v.causality == "output"]
    for element in ("Outputs", "InitialUnknowns"):
        block = ET.SubElement(structure, element)
        for i in outputs:
            attrs = {"index": str(i + 1)}
            listed = dependencies(lp, i)
            if element == "Outputs" and listed is not None:
                attrs["dependencies"] = " ".join(str(j + 1) for j in listed)
            ET.SubElement(block, "Unknown", attrs)
    return parseString(ET.tostring(root, "UTF-8")).toprettyxml(indent="  ", encoding="UTF-8")


FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def model_description3(lp: LoopPlan, guid: str, units: dict[str, ET.Element], files: Sequence[str] = ()) -> bytes:
    """The loop FMU's modelDescription.xml (FMI 3.0 Co-Simulation): the FMI 2.0 one's variables and value
    references, then the independent variable time (``files``: buildDescription.xml lists them)."""
    del files
    root = ET.Element("fmiModelDescription", fmiVersion="3.0", modelName=lp.identifier, instantiationToken=guid,
                      description=lp.description, generationTool="rdob-cosim orchestrator/export/loop_fmu.py",
                      variableNamingConvention="structured")
    ET.SubElement(root, "CoSimulation", modelIdentifier=lp.identifier, needsExecutionTool="false",
                  canBeInstantiatedOnlyOncePerProcess="false", canGetAndSetFMUState="true",
                  canSerializeFMUState="true", providesDirectionalDerivatives="false",
                  canHandleVariableCommunicationStepSize="true", hasEventMode="false",
                  mightReturnEarlyFromDoStep="false", canReturnEarlyAfterIntermediateUpdate="false",
                  providesIntermediateUpdate="false", maxOutputDerivativeOrder="0")
    _header(root, lp, units, extra_units=("s",))          # s: the independent variable time
    variables = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(lp.variables):
        attrs = _attributes(vr, v)
        if v.causality != "output":
            attrs["start"] = _start_text(v)
        if v.unit and v.type == "Real":
            attrs["unit"] = v.unit
        ET.SubElement(variables, FMI3_TYPES[v.type], attrs)
    ET.SubElement(variables, "Float64", name="time", valueReference=str(len(lp.variables)), causality="independent",
                  variability="continuous", description="Simulation time", unit="s")
    structure = ET.SubElement(root, "ModelStructure")
    outputs = [vr for vr, v in enumerate(lp.variables) if v.causality == "output"]
    for vr in outputs:
        listed = dependencies(lp, vr)
        ET.SubElement(structure, "Output", valueReference=str(vr),
                      **({} if listed is None else {"dependencies": " ".join(str(j) for j in listed)}))
    for vr in outputs:
        ET.SubElement(structure, "InitialUnknown", valueReference=str(vr))
    return parseString(ET.tostring(root, "UTF-8")).toprettyxml(indent="  ", encoding="UTF-8")


def _units(parts):
    """The components' <Unit> elements by name, as their modelDescriptions define them."""
    units = {}
    for part in parts:
        with zipfile.ZipFile(part.fmu) as z:
            for unit in ET.fromstring(z.read("modelDescription.xml")).iter("Unit"):
                units.setdefault(unit.get("name"), unit)
    return units


# --- the build -------------------------------------------------------------------------------

def _run(command, folder):
    try:
        result = subprocess.run(command, cwd=folder, capture_output=True, text=True)
    except OSError as exc:
        raise LoopFMUError(f"cannot run {command[0]}: {exc}") from None
    if result.returncode != 0:
        raise LoopFMUError(f"{' '.join(command)} failed: {(result.stdout + result.stderr).strip()}")
    return result.stdout


def _sources(fmu):
    """{name: bytes} of a component FMU's sources/ and the C files its modelDescription lists."""
    with zipfile.ZipFile(fmu) as z:
        files = {n[len("sources/"):]: z.read(n) for n in z.namelist() if n.startswith("sources/") and n[8:]}
        cs = ET.fromstring(z.read("modelDescription.xml")).find("CoSimulation")
    return files, [f.get("name") for f in cs.iter("File")]


def prefixed_symbols(folder: str | Path, model: str, compiled: Sequence[str]) -> str:
    """The names of external linkage that ``model``'s objects define, besides its prefixed fmi2 functions: each
    gets the model's prefix (loop_symbols.h), so that the six models link into one binary."""
    names = {line.split()[0] for line in _run(["nm", "-g", "--defined-only", "-P", *compiled], folder).splitlines()
             if len(line.split()) >= 2}                        # not the "file.o:" lines
    names = {n for n in names if not n.startswith(f"{model}_fmi2")}
    return "".join(f"#define {n} {model}_{n}\n" for n in sorted(names))


FMPY_FULL_NAME = b"#define fmi2FullName(name) name\n"
STANDARD_FULL_NAME = (b"#ifdef FMI2_FUNCTION_PREFIX\n#define fmi2Paste(a,b) a ## b\n"
                      b"#define fmi2PasteB(a,b) fmi2Paste(a,b)\n"
                      b"#define fmi2FullName(name) fmi2PasteB(FMI2_FUNCTION_PREFIX, name)\n#else\n"
                      + FMPY_FULL_NAME + b"#endif\n")
"""fmi2Functions.h as the standard has it: fmpy's copy, which FMUs of an older build carry, names no prefix."""


_PARTS = {}
"""(model, GUID) -> what _part_sources gave: a process reads (and for an older FMU, scans) each part once."""


def _part_sources(model, fmu):
    """({name: bytes} of sources/<model>/, the C files to compile there): the component FMU's sources and, for each
    of its C files, a wrapper ``<model>_<file>`` that names its fmi2 functions ``<model>_fmi2...``
    (FMI2_FUNCTION_PREFIX); its other external names get the prefix from the FMU's own symbols.h or, for an
    FMU without one, from loop_symbols.h."""
    files, c_files = _sources(fmu)
    if b"FMI2_FUNCTION_PREFIX," not in files.get("fmi2Functions.h", b""):
        files["fmi2Functions.h"] = files["fmi2Functions.h"].replace(FMPY_FULL_NAME, STANDARD_FULL_NAME)
    own = b"" if files.get("symbols.h", b"").count(b"#define") else b'#include "loop_symbols.h"\n'
    if own:
        with tempfile.TemporaryDirectory(prefix=f"rdob-loop-{model}-") as folder:
            for name, data in files.items():
                (Path(folder) / name).write_bytes(data)
            cc = shutil.which("cc") or shutil.which("gcc")
            if cc is None:
                raise LoopFMUError(f"{fmu}: an FMU without symbols.h needs a C compiler (cc) to list its names")
            _run([cc, "-std=c99", "-O0", f"-DFMI2_FUNCTION_PREFIX={model}_", "-I", ".", "-c", *c_files], folder)
            files["loop_symbols.h"] = prefixed_symbols(folder, model, [f"{Path(c).stem}.o" for c in c_files]).encode()
    wrappers = []
    for c in c_files:
        wrappers.append(f"{model}_{c}")
        files[wrappers[-1]] = (f"/* {c} of {model}, one part of the loop FMU: its fmi2 functions named {model}_fmi2..."
                               f"; generated\n * by orchestrator/export/loop_fmu.py. */\n#define FMI2_FUNCTION_PREFIX "
                               f'{model}_\n').encode() + own + f'#include "{c}"\n'.encode()
    return files, [f"{model}/{w}" for w in wrappers]


def _parts(model, fmu, guid):
    if (model, guid) not in _PARTS:
        _PARTS[model, guid] = _part_sources(model, fmu)
    return _PARTS[model, guid]


LOOP2 = b"""/* The FMI 2.0 loop under the FMI 3.0 front (loop_front3.c): its fmi2 functions named loop2_fmi2...;
 * generated by orchestrator/export/loop_fmu.py. */
#define FMI2_FUNCTION_PREFIX loop2_
#include "loop_front.c"
"""


def build_description(identifier: str, files: Sequence[str]) -> bytes:
    """sources/buildDescription.xml of the FMI 3.0 loop FMU (FMI 3.0's build description of source FMUs): one
    build configuration for every platform, the C files in one C99 set; each names its own prefix and folder."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    config = ET.SubElement(root, "BuildConfiguration", modelIdentifier=identifier,
                           description="one shared library; each part's files include their own folder's headers")
    fileset = ET.SubElement(config, "SourceFileSet", language="C99")
    for name in files:
        ET.SubElement(fileset, "SourceFile", name=name)
    return parseString(ET.tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")


def _compile(platform, folder, files, target):
    """The bytes of ``target``, the loop's shared library for ``platform``, compiled from ``files`` in ``folder`` as
    the component FMUs are (components/packaging/toolchains.py: their compilers and flags); GCC's link-time
    optimisation in one partition, so that it does not note its serial jobs for a program of this size."""
    from components.packaging.compile_cache import cached_compile
    from components.packaging.toolchains import ToolchainError, compiler, run_compiler
    command = compiler(platform)
    if "gcc" in Path(os.path.realpath(command[0])).name:
        command.append("-flto-partition=one")
    libraries = [f for f in command if f == "-lm"]          # after the sources
    try:
        return cached_compile([*(f for f in command if f != "-lm"), "-I", ".", *files, "-o", target, *libraries],
                              folder, target, run_compiler)
    except ToolchainError as exc:
        raise LoopFMUError(" ".join(str(exc).split())) from None


def this_platform() -> str:
    """The platform of this machine, as toolchains.PLATFORMS names it: 'x86_64-linux', ..."""
    machine = {"amd64": "x86_64", "arm64": "aarch64"}.get(_machine().lower(), _machine().lower())
    return f"{machine}-{ {'win32': 'windows', 'darwin': 'darwin'}.get(sys.platform, sys.platform)}"


def _binaries(identifier, fmi_version, folder, files, only=None):
    """{archive name: bytes} of the binaries of every platform an installed compiler builds (or of those named in
    ``only``), in the folders of the component FMUs of ``fmi_version``; FMI 2.0's darwin64 is both macOS slices in
    one file."""
    from components.packaging.toolchains import PLATFORMS, compiler, universal_macho
    built = {}
    for platform in PLATFORMS:
        name = platform.fmi2 if fmi_version == 2 else platform.name
        if name is not None and compiler(platform) is not None and (only is None or platform.name in only):
            built.setdefault(f"binaries/{name}/{identifier}{platform.suffix}", []).append(
                _compile(platform, folder, files, f"{identifier}-{platform.name}{platform.suffix}"))
    if not built:
        raise LoopFMUError("no C compiler: pip install ziglang, or install cc")
    return {name: slices[0] if len(slices) == 1 else universal_macho(slices) for name, slices in built.items()}


def build_loop_fmu(lp: LoopPlan, fmi_version: int = 2, platforms: Sequence[str] | None = None) -> dict[str, bytes]:
    """{archive name: bytes} of the loop FMU: modelDescription.xml, its binaries (every platform a compiler is
    installed for, or those of ``platforms``), sources/. FMI 3.0: loop_front3.c over the FMI 2.0 loop, whose fmi2
    functions then take the prefix loop2_ (loop2.c)."""
    from components.packaging.native_build import fmi_include_dir, native_file
    if fmi_version not in (2, 3):
        raise LoopFMUError(f"FMI version {fmi_version!r}: a loop FMU is FMI 2.0 or 3.0")
    digest = hashlib.sha256(FRONT.read_bytes() + FRONT3.read_bytes())
    for part in lp.parts:
        digest.update(part.guid.encode())
    digest.update(plan_header(lp, "").encode() + calls_header(lp).encode() + bytes([fmi_version]))
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "rdob-cosim/loop-fmu/" + digest.hexdigest())) + "}"
    sources = {"loop_front.c": FRONT.read_bytes(), "loop_plan.h": plan_header(lp, guid).encode(),
               "loop_calls.h": calls_header(lp).encode()}
    sources |= {h: (fmi_include_dir() / h).read_bytes() for h in FMI2_HEADERS}
    sources["fmi2Functions.h"] = sources["fmi2Functions.h"].replace(FMPY_FULL_NAME, STANDARD_FULL_NAME)
    sources |= {h: native_file(h).read_bytes() for h in PORTABLE}
    fronts = ["loop_front.c"]
    if fmi_version == 3:
        sources |= {"loop_front3.c": FRONT3.read_bytes(), "loop2.c": LOOP2}
        sources |= {h: (fmi_include_dir() / h).read_bytes() for h in FMI3_HEADERS}
        fronts = ["loop2.c", "loop_front3.c"]
    files = list(fronts)
    for model, part in {p.model: p for p in lp.parts}.items():
        part_files, compiled = _parts(model, part.fmu, part.guid)
        sources |= {f"{model}/{n}": d for n, d in part_files.items()}
        files += compiled
    with tempfile.TemporaryDirectory(prefix=f"rdob-loop-{lp.identifier}-") as tmp:
        for name, data in sources.items():
            (Path(tmp) / name).parent.mkdir(exist_ok=True)
            (Path(tmp) / name).write_bytes(data)
        entries = _binaries(lp.identifier, fmi_version, tmp, files, platforms)
    if fmi_version == 3:
        sources["buildDescription.xml"] = build_description(lp.identifier, files)
    entries |= {f"sources/{n}": d for n, d in sources.items()}
    describe = model_description3 if fmi_version == 3 else model_description
    entries["modelDescription.xml"] = describe(lp, guid, _units(lp.parts), files)
    return entries


def export_fmu(experiment: Experiment, out: str | Path, controller: bool = False, fmi_version: int = 2,
               with_reference: bool = False, platforms: Sequence[str] | None = None) -> Path:
    """Write the loop FMU of ``experiment`` (the controller FMU with ``controller``, its reference inside with
    ``with_reference``; FMI 3.0 with ``fmi_version`` 3; binaries for ``platforms`` only, default every platform a
    compiler is installed for) to ``out``."""
    out = Path(out)
    data = archive_bytes(build_loop_fmu(loop_plan(experiment, controller, with_reference), fmi_version, platforms))
    write_atomically(out, data)
    return out


def closed_loop_ssp(experiment: Experiment, controller_fmu: str | Path, out: str | Path) -> Path:
    """An SSP 1.0 archive of ``controller_fmu`` (``export_fmu(experiment, ..., controller=True)``) closed around the
    native PiezoPlant FMU, its parameters the experiment's: plant.y -> y, u_p -> plant.u, plant.u_amp -> u_amp for
    a controller FMU with that input (``--dob-input clipped``), and, for a controller FMU with an input r, the
    native Reference FMU's reference.y -> r (orchestrator.export.ssp writes it). A controller FMU exported
    ``with_reference`` makes it a two-FMU SSP."""
    from ..experiment import ensure_fmus
    from ..topologies import Block, Topology
    from .ssp import NS, system_structure, write_archive
    md = ET.fromstring(zipfile.ZipFile(controller_fmu).read("modelDescription.xml"))
    model = md.get("modelName")
    inputs = {v.get("name") for v in md.iter() if v.get("causality") == "input"}
    outside = ("reference", "plant") if "r" in inputs else ("plant",)
    blocks = {"reference": Block("Reference"), "controller": Block(model), "plant": Block("PiezoPlant")}
    topo = Topology(model, "the controller FMU around the plant",
                    {n: b for n, b in blocks.items() if n in outside or n == "controller"},
                    tuple((src, f"controller.{dst}") for dst, src in INPUTS.items() if dst in inputs)
                    + (("controller.u_p", "plant.u"),), {})
    paths = {**ensure_fmus(experiment.fmu_dir, native=True), model: Path(controller_fmu)}
    params = {n: experiment.setup.parameters.get(n, {}) for n in outside}
    ssd = system_structure(topo, params, paths, experiment.stop_time, name=model, step=experiment.step)
    for component in ssd.iter(f"{{{NS['ssd']}}}Component"):
        if component.get("name") == "controller":       # its defaults are the export's; OMSimulator reads the
            for element in list(component):               # dots of controller.cglp.gamma as a hierarchy
                if element.tag == f"{{{NS['ssd']}}}ParameterBindings":
                    component.remove(element)
                elif element.tag == f"{{{NS['ssd']}}}Connectors":
                    for connector in list(element):
                        if connector.get("kind") == "parameter":
                            element.remove(connector)
    return write_archive(ssd, {m: paths[m] for m in {b.model for b in topo.blocks.values()}}, out)
