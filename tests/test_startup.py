"""What the command line imports: `rdob --help` and a native co-simulation run load none of scipy, matplotlib,
dask and distributed (nor pythonfmu's builders for --help); importing the package alone loads not even numpy.
A test of modules, read from sys.modules in a fresh interpreter, not of time (benchmarks/bench_command.py
times them)."""
import subprocess
import sys

import pytest

NEVER = ("scipy", "matplotlib", "dask", "distributed")
"""Packages no command but report, sweep and the Model Exchange run needs."""

PROBE = """
import sys
{body}
print(" ".join(sorted(sys.modules)))
"""


def loaded(body):
    """The modules in sys.modules after ``body`` ran in a new interpreter, and their top-level packages."""
    proc = subprocess.run([sys.executable, "-c", PROBE.format(body=body)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    modules = set(proc.stdout.split())
    return modules | {name.split(".")[0] for name in modules}


def test_importing_the_package_loads_no_numpy_and_its_names_come_on_use():
    assert not loaded("import orchestrator") & {"numpy", "fmpy", *NEVER}
    names = loaded("from orchestrator import run, Experiment, TOPOLOGIES\nassert callable(run)")
    assert "numpy" in names and not names & set(NEVER)


def test_help_loads_no_heavy_package():
    names = loaded("import contextlib, io\nfrom orchestrator import cli\n"
                   "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
                   "    cli.main(['--help'])\n"
                   "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
                   "    cli.main(['run', '--help'])")
    assert not names & {*NEVER, "pyarrow", "fmpy", "pythonfmu", "components.packaging.native_build",
                         "components.packaging.pythonfmu_build"}


@pytest.mark.parametrize("topology", ["hinf", "rdob1"])
def test_a_native_run_loads_no_scipy_matplotlib_or_dask(native_fmu_dir, tmp_path, topology):
    """pyarrow stays: it writes the data file, and its CSV writer is what formats the numbers."""
    names = loaded(f"import contextlib, io\nfrom orchestrator import cli\n"
                   f"with contextlib.redirect_stdout(io.StringIO()):\n"
                   f"    code = cli.main(['run', '--native', '--topology', {topology!r}, '--stop-time', '0.01', "
                   f"'--fmu-dir', {str(native_fmu_dir)!r}, '--out', {str(tmp_path / 'out')!r}])\n"
                   f"assert code == 0, code")
    assert "fmpy" in names                   # the run did load and step the FMUs
    assert not names & set(NEVER)
    assert (tmp_path / "out" / f"{topology}.json").exists()
