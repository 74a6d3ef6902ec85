"""One description per loop: a topology written here, in this file alone, is
accepted by the CLI, the derived reference loop, the stability model and the
SSP export; the layering of the packages holds."""
import ast
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cosim import core_loop
from orchestrator.report import linear_model
from orchestrator import topologies
from orchestrator.cli import main
from orchestrator.experiment import run
from orchestrator.export.ssp import export_ssp
from orchestrator.topologies import Block, Topology

ROOT = Path(__file__).resolve().parent.parent


def hinf_twice():
    """hinf with a second summing junction: e passes a unit Sum before C (a throw-away topology)."""
    base = topologies.hinf()
    blocks = {**base.blocks, "again": Block("Sum", {"sign1": 1.0, "sign2": 0.0})}
    connections = tuple(c for c in base.connections if c != ("err.y", "controller.u")) + (
        ("err.y", "again.u1"), ("again.y", "controller.u"))
    return Topology("hinf-twice", "hinf with a second Sum", blocks, connections, base.signals)


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setitem(topologies.TOPOLOGIES, "hinf-twice", hinf_twice)


@pytest.fixture
def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


def test_the_cli_runs_it(registered, fmu_dir, tmp_path, capsys):
    assert main(["run", "--topology", "hinf-twice", "--stop-time", "0.05", "--fmu-dir", str(fmu_dir),
                 "--kind", "pythonfmu", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "hinf-twice.json").read_text())
    assert record["status"] == "too-short" and "again" in record["instances"]   # 0.05 s: no metric window
    assert "hinf-twice" in capsys.readouterr().out


def test_the_derived_loop_and_the_cosimulation_agree_and_equal_hinf(registered, fmu_dir):
    res = run("hinf-twice", stop_time=0.05, fmu_dir=fmu_dir, seed=3)
    ref = core_loop.simulate(hinf_twice(), len(res.signals["time"]),
                             {"plant": {"seed": 3}})
    assert np.max(np.abs(res.signals["y"] - ref["plant.y"])) <= 1e-9 * np.max(np.abs(ref["plant.y"]))
    assert np.array_equal(res.signals["y"], run("hinf", stop_time=0.05, fmu_dir=fmu_dir, seed=3).signals["y"])


@pytest.mark.parametrize("kind", ["continuous", "discrete"])
def test_the_stability_model_takes_it(kind):
    A, A_rho = linear_model.state_space(hinf_twice(), kind)
    A_hinf, _ = linear_model.state_space(topologies.hinf(), kind)
    assert np.allclose(np.sort_complex(np.linalg.eigvals(A)), np.sort_complex(np.linalg.eigvals(A_hinf)))
    assert np.all(np.diag(A_rho) == 1.0)          # no reset element


def test_the_ssp_export_takes_it(registered, fmu_dir, tmp_path):
    path = export_ssp("hinf-twice", tmp_path / "x.ssp", fmu_dir=fmu_dir)
    with zipfile.ZipFile(path) as archive:
        ssd = archive.read("SystemStructure.ssd").decode()
    assert 'name="again"' in ssd and 'endElement="again"' in ssd


# ---------------------------------------------------------------------- layering
def test_the_analysis_imports_no_pythonfmu():
    code = "import sys, orchestrator.report.stability; print(sorted(m for m in sys.modules if 'pythonfmu' in m))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]"


def _imports(package):
    """{module: {imported project modules}} from the source, by AST."""
    graph = {}
    for path in (ROOT / package).rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = module.split(".")[: len(module.split(".")) - node.level + (parts[-1] == "__init__")] \
                    if node.level else []
                target = ".".join(base + ([node.module] if node.module else []))
                found.add(target)
                found |= {f"{target}.{a.name}" for a in node.names}
        graph[module] = {m for m in found if m.split(".")[0] in ("components", "orchestrator")}
    return graph


def test_components_never_import_orchestrator():
    for module, imported in _imports("components").items():
        assert not any(m.startswith("orchestrator") for m in imported), module


def test_no_import_cycles():
    graph = {**_imports("components"), **_imports("orchestrator")}
    edges = {m: {t for t in targets if t in graph and t != m} for m, targets in graph.items()}
    state = {}

    def visit(m, path):
        if state.get(m) == "done":
            return
        assert state.get(m) != "active", " -> ".join(path + [m])
        state[m] = "active"
        for t in sorted(edges[m]):
            # a package's __init__ importing its own submodules is not a cycle of concern
            if not t.startswith(m + "."):
                visit(t, path + [m])
        state[m] = "done"
    for m in sorted(edges):
        visit(m, [])


def test_the_cores_know_every_fmu_parameter_with_its_default(fmus):
    """components.model.cores is the one place of names and defaults: it matches both kinds' FMUs."""
    from fmpy import read_model_description

    from components.model import cores
    for model, path in fmus.items():
        md = read_model_description(str(path))
        declared = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
        defaults = cores.defaults(model)
        assert set(declared) == set(defaults), model
        for name, v in declared.items():
            kind = {"Real": float, "Integer": int, "Boolean": bool}[v.type]
            assert type(defaults[name]) is kind, (model, name)
            start = v.start in (True, "true", "1", 1) if kind is bool else kind(v.start)
            assert start == defaults[name], (model, name)
