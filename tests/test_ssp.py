"""`rdob export-ssp`: the archive validates against the SSP 1.0 schema and is
the orchestrator's topology as pure FMU wiring."""
import subprocess
import sys
import zipfile

import pytest
from fmpy.ssp.ssd import read_ssd

from orchestrator.cosim.info import read_description
from orchestrator.experiment import resolve


def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


@pytest.mark.parametrize("topology", ["hinf", "dob", "rdob1", "rdob2", "rdob1-gamma0.9"])
def test_export_validates_and_wires_the_topology(fmus, tmp_path, topology):
    out = tmp_path / f"{topology}.ssp"
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "export-ssp", "--topology", topology,
                           "--out", str(out), "--stop-time", "0.5", "--fmu-dir", str(fmu_dir(fmus)),
                           "--kind", "pythonfmu"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    ssd = read_ssd(str(out), validate=True)          # SSP 1.0 XML schema, shipped with fmpy
    topo, variant = resolve(topology)
    components = {c.name: c for c in ssd.system.elements}
    assert set(components) == set(topo.blocks) >= {"reference", "controller", "plant"}
    for name, block in topo.blocks.items():           # junctions are Sum FMUs: no arithmetic outside
        assert components[name].source == f"resources/{block.model}.fmu"
    wired = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    assert wired == {(*s.split("."), *d.split(".")) for s, d in topo.connections}
    with zipfile.ZipFile(out) as archive:
        names = set(archive.namelist())
        assert {f"resources/{b.model}.fmu" for b in topo.blocks.values()} <= names
        text = archive.read("SystemStructure.ssd").decode()
    assert 'stopTime="0.5"' in text and 'startTime="0"' in text
    # every parameter of every instance is bound, with the topology's values where it sets them
    for name, block in topo.blocks.items():
        bound = {p.name: p for p in components[name].parameterBindings[0].parameterValues[0].parameters}
        md = read_description(fmus[block.model])
        assert set(bound) == {v.name for v in md.modelVariables if v.causality == "parameter"}
        for pname, value in {**block.parameters, **(variant or {}).get(name, {})}.items():
            assert float(bound[pname].value) == pytest.approx(float(value), rel=1e-15)
