"""Shared fixtures: the six FMUs, built once per test session."""
import pytest

from components.packaging.pythonfmu_build import build_all
from orchestrator.cosim.fmu import Instance


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """{model name: path} of freshly built FMUs."""
    out = tmp_path_factory.mktemp("fmus")
    return {p.stem: p for p in build_all(out)}


def _instances(paths):
    """Body of a factory fixture over {model: path}: make(model, parameters) ->
    initialised Instance, each closed after the test."""
    made = []

    def make(model, parameters=None, name=None, logging=False):
        inst = Instance(paths[model], name or model.lower(), parameters, logging=logging)
        inst.initialize()
        made.append(inst)
        return inst
    yield make
    for inst in made:
        inst.close()


@pytest.fixture
def instance(fmus):
    """Factory: instance(model, parameters) -> initialised pythonfmu Instance, closed after the test."""
    yield from _instances(fmus)


@pytest.fixture
def native_instance(native_fmus):
    """Factory: native_instance(model, parameters) -> initialised native Instance, closed after the test."""
    yield from _instances(native_fmus)


def drive(inst, inputs, outputs=("y",), Ts=1e-4):
    """Run a single-input FMU sample by sample through FMI: set u(k), read y(k), step."""
    import numpy as np
    result = np.empty((len(inputs), len(outputs)))
    for k, u in enumerate(inputs):
        inst.set({"u": float(u)})
        result[k] = [inst.get(name) for name in outputs]
        inst.step(k * Ts, Ts)
    return result


@pytest.fixture(scope="session")
def native_fmus(tmp_path_factory):
    """{model name: path} of freshly built self-contained (C) FMUs."""
    from components.packaging.native_build import build_native
    out = tmp_path_factory.mktemp("native")
    return {p.stem: p for p in build_native(out)}


@pytest.fixture(scope="session")
def native_fmu_dir(native_fmus, tmp_path_factory):
    """A --fmu-dir holding the session's native FMUs in native/, where `rdob run --native` finds them."""
    import shutil
    folder = tmp_path_factory.mktemp("native_fmu_dir")
    (folder / "native").mkdir()
    for path in native_fmus.values():
        shutil.copy(path, folder / "native")
    return folder


@pytest.fixture(scope="session")
def native3_fmus(tmp_path_factory):
    """{model name: path} of freshly built FMI 3.0 native FMUs."""
    from components.packaging.native_build import build_native
    return {p.stem: p for p in build_native(tmp_path_factory.mktemp("native3"), fmi_version=3)}


@pytest.fixture
def fmu_dir(fmus, tmp_path):
    """A private copy of the pythonfmu FMUs in tmp_path/fmus (a test may change or rebuild them)."""
    import shutil
    folder = tmp_path / "fmus"
    folder.mkdir()
    for path in fmus.values():
        shutil.copy(path, folder)
    return folder
