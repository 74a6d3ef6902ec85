"""fmpy's container FMU (fmpy.container_fmu) of a topology's component FMUs, wired as `rdob export-ssp` wires them.

One inner FMU an instance (every junction a Sum FMU, as in the SSP), one container connection a topology
connection, every instance parameter a container parameter named ``instance.parameter`` with the experiment's
value (as the SSP binds it), and every instance output a container output ``instance.output``. Shared by
tests/test_container_peer.py and benchmarks/bench_container.py.
"""
from pathlib import Path

from attrs import evolve
from fmpy import read_model_description
from fmpy.container_fmu.config import Component, Configuration, Connection
from fmpy.container_fmu.cli import create_container_fmu
from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription, ModelVariable, Unknown

from orchestrator.experiment import Experiment, ensure_fmus

GUID = "{8c4e810f-3df3-4a00-8276-176fa3c1ec36}"
TIME = ModelVariable(type="Real", variability="continuous", causality="independent", name="time")
"""The container binary takes value reference 0 for the time (FMI 3.0's convention), the variables from 1 on."""


def container_fmu(experiment: Experiment, out: Path, build_dir: Path, connections=None) -> Path:
    """Write ``out``, fmpy's container FMU of ``experiment``'s topology over its native FMUs (FMI 2.0);
    ``connections``: the topology's (src, dst) pairs in the order the container passes them (default: the
    topology's, the SSP's order)."""
    topo, parameters = experiment.setup.topology, experiment.setup.parameters
    paths = ensure_fmus(experiment.fmu_dir, native=True)
    components, variables = {}, {}
    for name, block in topo.blocks.items():
        # one copy an instance: the container extracts each component to resources/<file stem>
        md = read_model_description(str(paths[block.model]))
        components[name] = Component(name=name, filename=_copy(paths[block.model], build_dir / name),
                                     modelDescription=md)
        variables[name] = {v.name: v for v in md.modelVariables}
    mappings, outputs = {}, []
    for name, block in topo.blocks.items():
        values = {**block.parameters, **parameters.get(name, {})}
        for var in variables[name].values():
            if var.causality == "parameter":
                start = values.get(var.name, var.start)
                container_var = ModelVariable(type=var.type, variability=var.variability, causality="parameter",
                                              initial="exact", name=f"{name}.{var.name}",
                                              start=_start(var.type, start))
            elif var.causality == "output":
                container_var = ModelVariable(type=var.type, variability=var.variability, causality="output",
                                              initial="calculated", name=f"{name}.{var.name}")
                outputs.append(container_var)
            else:
                continue
            mappings[container_var] = [(components[name], var)]
    wired = []
    for src, dst in topo.connections if connections is None else connections:
        (se, sc), (de, dc) = src.split(".", 1), dst.split(".", 1)
        wired.append(Connection(components[se], [_typed(variables[se][sc])], components[de],
                                      [_typed(variables[de][dc])]))
    md = ModelDescription(fmiVersion="2.0", modelName=f"{topo.name}_container", instantiationToken=GUID,
                          defaultExperiment=DefaultExperiment(startTime="0", stopTime=repr(experiment.stop_time),
                                                              stepSize=repr(experiment.step)),
                          coSimulation=CoSimulation(modelIdentifier="container_fmu",
                                                    fixedInternalStepSize=experiment.step),
                          modelVariables=[TIME, *mappings])
    md.outputs = [Unknown(variable=v) for v in outputs]
    md.initialUnknowns = [Unknown(variable=v) for v in outputs]
    config = Configuration(parallelDoStep=False, modelDescription=md, components=list(components.values()),
                           connections=wired, variableMappings=mappings)
    unzip = build_dir / "container"
    unzip.mkdir(parents=True, exist_ok=True)
    create_container_fmu(config, unzip, Path(out))
    return Path(out)


def causal_order(experiment: Experiment) -> list[tuple[str, str]]:
    """The topology's connections sorted by their source's depth in the direct-feedthrough graph (the
    outputs' dependencies in ModelStructure): a junction's output comes after every connection into it."""
    topo = experiment.setup.topology
    paths = ensure_fmus(experiment.fmu_dir, native=True)
    needs = {}                                        # "inst.output" -> the "inst.input"s it depends on now
    for name, block in topo.blocks.items():
        md = read_model_description(str(paths[block.model]))
        inputs = {v.name for v in md.modelVariables if v.causality == "input"}
        for unknown in md.outputs:
            deps = inputs if unknown.dependencies is None else {d.name for d in unknown.dependencies} & inputs
            needs[f"{name}.{unknown.variable.name}"] = [f"{name}.{i}" for i in deps]
    source = {dst: src for src, dst in topo.connections}
    depth = {}

    def depth_of(port):
        if port not in depth:
            depth[port] = 1 + max((depth_of(source[i]) for i in needs[port] if i in source), default=-1)
        return depth[port]
    return sorted(topo.connections, key=lambda c: depth_of(c[0]))


def _copy(fmu: Path, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    copy = folder / f"{folder.name}.fmu"
    copy.write_bytes(Path(fmu).read_bytes())
    return copy


def _typed(variable: ModelVariable) -> ModelVariable:
    """The variable with its FMI 3.0 type name: fmpy 0.3.32 converts a container variable's FMI 2.0 type
    (Real -> Float64) but writes a connection's as it finds it, which its container binary then refuses."""
    return evolve(variable, type={"Real": "Float64", "Integer": "Int32"}.get(variable.type, variable.type))


def _start(kind: str, value) -> str:
    if kind == "Boolean":
        return "true" if value in (True, "true", "1", 1) else "false"
    if kind == "Integer":
        return str(int(value))
    return repr(float(value))
