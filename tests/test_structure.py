"""The house rules a reader of the code relies on, checked on the code itself.

1. No module of components/ or orchestrator/ imports a private module or name of another package
   (``x._y`` or ``from x import _y``): those change without notice between releases.
2. A test module imports shared helpers from the helper modules (helpers.py, c_host.py, me_host.py,
   monolithic.py) or gets them as conftest fixtures, never from another test module or from conftest;
   the worker groups conftest names are there.
3. The topology tests loop over the registry (orchestrator/topologies.py): a topology added there is
   collected and run by them with no other edit (shown with a throw-away topology).
4. The README's count of the suite's tests is the suite's, and the quick tier (``-m "not slow"``)
   holds at least 70 % of it.
"""
import ast
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import SHARED, shared_folder

ROOT = Path(__file__).resolve().parent.parent
TESTS = ROOT / "tests"
OWN = ("components", "orchestrator")

PENDING = {}
"""{(module, private import): why it is still there}; each entry must still be needed."""


def _imports(path):
    """(line, imported dotted name) of every absolute import in ``path``, ``from x import y`` as x.y."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from ((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            yield from ((node.lineno, f"{node.module}.{alias.name}") for alias in node.names)


def _private_imports():
    """{(module, dotted name): line} of the imports of another package's private module or name."""
    found = {}
    for package in OWN:
        for path in sorted((ROOT / package).rglob("*.py")):
            for line, name in _imports(path):
                parts = name.split(".")
                if parts[0] not in OWN and any(p.startswith("_") and not p.startswith("__") for p in parts):
                    private = ".".join(parts[:next(i for i, p in enumerate(parts) if p.startswith("_")) + 1])
                    found[(str(path.relative_to(ROOT)), private)] = line
    return found


def test_no_module_imports_another_packages_private_module():
    found = _private_imports()
    unexplained = {f"{module}:{line}: {name}" for (module, name), line in found.items()
                   if (module, name) not in PENDING}
    assert not unexplained, "private imports (use the package's public API):\n" + "\n".join(sorted(unexplained))
    assert set(PENDING) <= set(found), f"exemptions no longer needed: {set(PENDING) - set(found)}"


def test_the_walker_sees_a_private_import(tmp_path, monkeypatch):
    """The check above is not blind: a private import in a module of ours is found, a relative one is not."""
    package = tmp_path / "components"
    package.mkdir()
    (package / "bad.py").write_text("from .cores import _own\nimport scipy.integrate._ivp as ivp\n"
                                    "from libcosimpy import _internal\nfrom __future__ import annotations\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert set(_private_imports()) == {("components/bad.py", "scipy.integrate._ivp"),
                                       ("components/bad.py", "libcosimpy._internal")}


def test_libcosims_own_error_message_reaches_the_user_without_its_private_module(tmp_path):
    """orchestrator.export.engines calls libcosimc's public C API for the message libcosimpy keeps private."""
    from orchestrator.export.engines import require, run_libcosim
    try:
        require("libcosim")
    except ImportError as exc:
        pytest.skip(str(exc))
    broken = tmp_path / "broken.ssp"
    broken.write_text("not a zip archive")
    with pytest.raises(RuntimeError, match=r"libcosim cannot load .*broken\.ssp: .*(zip|ZIP)"):
        run_libcosim(broken, 0.01)


HELPER_MODULES = {"helpers", "c_host", "me_host", "monolithic", "fmpy_container"}


def test_test_modules_import_helpers_from_helper_modules_only():
    """No test module imports from a test module or from conftest (whose fixtures pytest passes in)."""
    test_modules = {p.stem for p in TESTS.glob("test_*.py")}
    wrong = []
    for path in sorted(TESTS.glob("*.py")):
        for line, name in _imports(path):
            top = name.split(".")[0]
            if top in test_modules or (top == "conftest" and path.name.startswith("test_")):
                wrong.append(f"{path.name}:{line}: {name}")
    assert not wrong, "move these helpers into a helper module (" + ", ".join(sorted(HELPER_MODULES)) + \
        ") or conftest.py fixtures:\n" + "\n".join(wrong)


def test_the_worker_groups_name_tests_that_exist(request):
    """conftest's ONE_WORKER and WALL_CLOCK name test modules (and tests) that are there: a renamed one
    would silently lose its group."""
    conftest = next(p for p in request.config.pluginmanager.get_plugins()
                    if Path(getattr(p, "__file__", "") or "-") == TESTS / "conftest.py")
    for key in [*conftest.ONE_WORKER, *conftest.WALL_CLOCK]:
        module, _, test = key.partition("::")
        assert (TESTS / module).is_file(), f"conftest names {key}: no tests/{module}"
        if test:
            assert re.search(rf"^def {test}\(", (TESTS / module).read_text(), re.M), f"conftest names {key}: no {test}"


# --- 3. a throw-away topology goes under the topology tests ----------------------------------------

REGISTRY_TESTS = ("test_topologies.py", "test_executor.py", "test_native_loops.py", "test_reproducible.py")

THROWAWAY = '''
"""A pytest plugin adding a throw-away topology to the registry before the tests are collected."""
import dataclasses

from orchestrator import topologies


def throwaway():
    return dataclasses.replace(topologies.dob(), name="throwaway", description="the DOB under another name")


topologies.TOPOLOGIES["throwaway"] = throwaway
'''


def _own_environment():
    """This environment without what pytest and pytest-xdist set for the running test and worker."""
    return {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST_XDIST_", "PYTEST_CURRENT_TEST"))}


def _pytest(tmp_path, shared, *args):
    (tmp_path / "throwaway_topology.py").write_text(THROWAWAY)
    env = {**_own_environment(), "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]),
           SHARED: str(shared)}
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "throwaway_topology", "-p", "no:cacheprovider",
                           "-q", "-n", "0", *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_a_topology_added_to_the_registry_is_collected_and_run(fmus, native_fmus, tmp_path_factory, tmp_path):
    """A throw-away topology (the DOB under another name, added by a plugin before collection) is
    collected by every registry-looped topology test; it runs through the co-simulation and the C
    executor, and fails only the coefficient pin, which prints the line to add."""
    files = [str(TESTS / name) for name in REGISTRY_TESTS]
    listed = _pytest(tmp_path, shared_folder(tmp_path_factory), "--collect-only", *files)
    assert listed.returncode == 0, listed.stdout[-3000:] + listed.stderr[-3000:]
    collected = {line.split("[")[0] for line in listed.stdout.splitlines() if "throwaway" in line}
    assert collected == {
        "tests/test_topologies.py::test_cosimulation_equals_the_loop_derived_from_the_topology",
        "tests/test_executor.py::test_c_executor_equals_the_python_loop",
        "tests/test_executor.py::test_c_executor_equals_the_python_loop_with_sum_fmus",
        "tests/test_native_loops.py::test_native_loop_equals_the_pythonfmu_loop",
        "tests/test_reproducible.py::test_the_derived_coefficients_have_fixed_bits",
    }, listed.stdout[-3000:]
    # run: the co-simulation against its derived loop, the C executor on the native kind, the pin
    ran = _pytest(tmp_path, shared_folder(tmp_path_factory), "-k", "throwaway and not pythonfmu", "-rA",
                  *(f for f in files if "native_loops" not in f))
    outcomes = {test: outcome for outcome, test in re.findall(r"^(PASSED|FAILED) (\S+)", ran.stdout, re.M)}
    failed = sorted(test for test, outcome in outcomes.items() if outcome == "FAILED")
    assert failed == ["tests/test_reproducible.py::test_the_derived_coefficients_have_fixed_bits[throwaway]"], \
        ran.stdout[-5000:]
    assert len(outcomes) == 1 + 2 * 2 + 1, json.dumps(outcomes, indent=1)
    assert re.search(r"throwaway has no pin: add the line  'throwaway': '[0-9a-f]{64}',", ran.stdout), \
        ran.stdout[-3000:]


# --- 4. the README's count -------------------------------------------------------------------------

def test_the_readme_counts_the_suites_tests():
    """README.md, "Tests", says how many tests the whole suite has. When this fails, write there the
    number it names (the last line of ``python -m pytest --collect-only -q -n 0``)."""
    proc = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-n", "0", "-p", "no:cacheprovider",
                           "-m", "not slow"], cwd=ROOT, env=_own_environment(), capture_output=True, text=True,
                          timeout=600)
    counted = re.search(r"^(\d+)/(\d+) tests collected", proc.stdout, re.M)
    assert counted, proc.stdout[-2000:] + proc.stderr[-2000:]
    quick, whole = map(int, counted.groups())
    stated = re.search(r"the whole suite \((\d+) tests\)", (ROOT / "README.md").read_text())
    assert stated, 'README.md, "Tests": no "the whole suite (N tests)"'
    assert int(stated[1]) == whole, (f'README.md, "Tests", says the whole suite has {stated[1]} tests; it has '
                                     f"{whole}: write {whole} there")
    assert quick >= 0.7 * whole, f'-m "not slow" runs {quick} of {whole} tests, under 70 %: mark fewer slow'
