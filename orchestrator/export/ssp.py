"""``rdob export-ssp``: a topology as an SSP 1.0 archive for other FMI tools.

SystemStructure.ssd wires the same instances as the orchestrator (names
``reference``, ``controller``, ``plant``, ...), with the Sum FMU for every
junction so that no arithmetic lives outside an FMU; each FMU used lies
under resources/ once; every parameter of every instance is bound with its
value (the FMU's default where the topology and the experiment leave it);
the default experiment is [0, stop_time].
"""
from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any
from xml.etree.ElementTree import Element, SubElement, register_namespace, tostring

from components.packaging.files import write_atomically
from components.model.paper import TS

from ..cosim.info import read_description
from ..experiment import Experiment, ensure_fmus

if TYPE_CHECKING:
    from collections.abc import Mapping

    from fmpy.model_description import ModelVariable

    from ..topologies import Topology

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"}
for _prefix, _uri in NS.items():
    register_namespace(_prefix, _uri)
_TYPES = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "Float64": "Real", "Int32": "Integer"}
PARAMETER_SET = "parameters"
"""Name of every component's ParameterSet: engines that apply one named set
to all components (ecos: init(parameter_set=...)) then get every value."""


def _q(tag: str) -> str:
    prefix, name = tag.split(":")
    return f"{{{NS[prefix]}}}{name}"


def _value(variable: ModelVariable, value: Any) -> str:
    if variable.type == "Boolean":
        return "true" if value in (True, "true", "1", 1) else "false"
    if variable.type == "Integer":
        return str(int(value))
    return repr(float(value))


def system_structure(topology: Topology, parameters: Mapping[str, Mapping[str, Any]],
                     paths: Mapping[str, str | Path], stop_time: float, name: str | None = None,
                     step: float = TS) -> Element:
    """The SystemStructure.ssd element tree of ``topology``; ``step`` [s] for OMSimulator."""
    root = Element(_q("ssd:SystemStructureDescription"), version="1.0", name=name or topology.name)
    system = SubElement(root, _q("ssd:System"), name=name or topology.name)
    elements = SubElement(system, _q("ssd:Elements"))
    used = {}
    for src, dst in topology.connections:
        for port, kind in ((src, "output"), (dst, "input")):
            name, var = port.split(".", 1)
            used.setdefault(name, {})[var] = kind
    for name, block in topology.blocks.items():
        md = read_description(paths[block.model])
        variables = {v.name: v for v in md.modelVariables}
        values = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
        values.update(block.parameters)
        values.update(parameters.get(name, {}))
        unknown = sorted(set(values) - set(variables))
        if unknown:
            raise ValueError(f"{name}: no parameter {', '.join(unknown)} in {md.modelName}")
        component = SubElement(elements, _q("ssd:Component"), name=name,
                               source=f"resources/{block.model}.fmu",
                               type="application/x-fmu-sharedlibrary")
        connectors = SubElement(component, _q("ssd:Connectors"))
        ports = dict(used.get(name, {}))
        ports.update({v.name: "output" for v in md.modelVariables if v.causality == "output"})
        ports.update({p: "parameter" for p in values})
        for var, kind in ports.items():
            connector = SubElement(connectors, _q("ssd:Connector"), name=var, kind=kind)
            SubElement(connector, _q(f"ssc:{_TYPES[variables[var].type]}"))
        binding = SubElement(SubElement(component, _q("ssd:ParameterBindings")), _q("ssd:ParameterBinding"))
        pset = SubElement(SubElement(binding, _q("ssd:ParameterValues")), _q("ssv:ParameterSet"),
                          version="1.0", name=PARAMETER_SET)
        params = SubElement(pset, _q("ssv:Parameters"))
        for pname, value in values.items():
            var = variables[pname]
            SubElement(SubElement(params, _q("ssv:Parameter"), name=pname),
                       _q(f"ssv:{_TYPES[var.type]}"), value=_value(var, value))
    connections = SubElement(system, _q("ssd:Connections"))
    for src, dst in topology.connections:
        (se, sc), (ee, ec) = src.split(".", 1), dst.split(".", 1)
        SubElement(connections, _q("ssd:Connection"), startElement=se, startConnector=sc,
                   endElement=ee, endConnector=ec)
    _openmodelica_master(system, step)
    experiment = SubElement(root, _q("ssd:DefaultExperiment"), startTime="0", stopTime=repr(float(stop_time)))
    _openmodelica_annotation(experiment)
    return root


def _openmodelica_annotation(element: Element) -> Element:
    """``element``'s <ssc:Annotation type="org.openmodelica"><oms:Annotations>: OMSimulator warns of
    "wrong/deprecated content" in a DefaultExperiment without it; other engines ignore it."""
    annotation = SubElement(SubElement(element, _q("ssd:Annotations")), _q("ssc:Annotation"),
                            type="org.openmodelica")
    return SubElement(annotation, _q("oms:Annotations"))


def _openmodelica_master(system: Element, step: float) -> None:
    """OMSimulator's command line refuses a top-level system without its fixed-step
    master annotation ("[NewSystem] internal error"); SSP allows tool annotations,
    and other engines ignore this one."""
    info = SubElement(_openmodelica_annotation(system), _q("oms:SimulationInformation"))
    SubElement(info, _q("oms:FixedStepMaster"), description="oms-ma", stepSize=repr(float(step)),
               relativeTolerance="0.0001")


def export_ssp(experiment: Experiment | str, out: str | Path, **settings: Any) -> Path:
    """Write ``out`` (.ssp) for an Experiment, or a topology name (or a variant, topologies.VARIANTS) with
    orchestrator.run's keyword settings (Experiment.of); returns the path. Its ``kind.native``: pack the
    self-contained C FMUs (built into <fmu_dir>/native when stale); ``dob_input``: what the DOB takes on
    u_b (topologies.with_dob_input); ``stop_time``: the default experiment's end."""
    experiment = Experiment.of(experiment, **settings)
    topo, parameters = experiment.setup.topology, experiment.setup.parameters
    paths = ensure_fmus(experiment.fmu_dir, experiment.kind.native)
    ssd = system_structure(topo, parameters, paths, experiment.stop_time, name=experiment.topology,
                           step=experiment.step)
    return write_archive(ssd, {model: paths[model] for model in {b.model for b in topo.blocks.values()}}, out)


def write_archive(ssd: Element, fmus: Mapping[str, str | Path], out: str | Path) -> Path:
    """The .ssp at ``out``: SystemStructure.ssd and each of ``fmus`` ({model: path}) as resources/<model>.fmu."""
    data = b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(ssd, encoding="unicode").encode()
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("SystemStructure.ssd", data)
        for model in sorted(fmus):
            archive.write(fmus[model], f"resources/{model}.fmu")
    write_atomically(out, buffer.getvalue())
    return Path(out)
