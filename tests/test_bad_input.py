"""Bad input, table-driven: each case gives one line naming what was wrong, a
non-zero exit code, no traceback, and no file changed."""
import shutil
import subprocess
import sys

import pytest

RUN = ("run", "--stop-time", "0.01")
CASES = [   # (arguments after `rdob`, what the line must say)
    (RUN + ("--topology", "nope"), "invalid choice: 'nope'"),
    (RUN + ("--set", "cglp.bogus=1", "--topology", "rdob1"), "no parameter bogus in CgLp"),
    (RUN + ("--set", "nothere.gamma=1", "--topology", "rdob1"), "no instance 'nothere'"),
    (("run", "--stop-time", "-1"), "stop time = -1 must be > 0"),
    (("run", "--stop-time", "abc"), "invalid float value: 'abc'"),
    (("run", "--stop-time", "0.00015"), "stop time = 0.00015 s is not a whole number of steps of 0.0001 s"),
    (RUN + ("--set", "cglp.gamma=abc"), "'abc' in 'cglp.gamma=abc' is not a number"),
    (RUN + ("--noise=-1e-4",), "noise = -0.0001 must be >= 0"),
    (RUN + ("--step", "1.5e-4"), "not a positive integer multiple of Ts"),
    (RUN + ("--set", "cglp.gamma=2", "--topology", "rdob1"), "gamma = 2 must be in [-1, 1]"),
    (RUN + ("--set", "cglp.gamma=true", "--topology", "rdob1"), "cglp.gamma = True must be a number"),
    (RUN + ("--seed", "4294967296"), "seed = 4294967296 must be an integer in [0, 2147483647]"),
    (RUN + ("--ref-freq", "1e6"), "reference frequency = 1e+06 Hz must be below the Nyquist frequency 5000 Hz"),
    (RUN + ("--set", "plant.y=3", "--topology", "hinf"), "plant: no parameter y in PiezoPlant"),
    (RUN + ("--set", "controller.Ts=0", "--topology", "hinf"), "controller: Ts = 0 must be > 0"),
    (RUN + ("--set", "plant.seed=1.5", "--topology", "hinf"), "plant.seed = 1.5 must be an integer"),
    (RUN + ("--fail-on", "exploded"), "unknown status exploded"),
    (("export-ssp", "--topology", "hinf", "--stop-time", "nan"), "stop time = nan is not finite"),
    (("export-ssp", "--topology", "hinf", "--stop-time", "-1"), "stop time = -1 must be > 0"),
    (("export-ssp", "--topology", "rdob1", "--set", "cglp.gamma=5"), "cglp: gamma = 5 must be in [-1, 1]"),
]


@pytest.fixture(scope="module")
def workdir(fmus, tmp_path_factory):
    """A folder with the FMUs in fmus/ and earlier results in out/: nothing may change."""
    folder = tmp_path_factory.mktemp("work")
    (folder / "fmus").mkdir()
    for path in fmus.values():
        shutil.copy(path, folder / "fmus")
    (folder / "out").mkdir()
    (folder / "out" / "hinf.csv").write_text("earlier result\n")
    return folder


def snapshot(folder):
    return {p.relative_to(folder): (p.stat().st_mtime_ns, p.read_bytes()) for p in folder.rglob("*") if p.is_file()}


@pytest.mark.parametrize("args, says", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_gives_one_line_and_changes_nothing(workdir, args, says):
    before = snapshot(workdir)
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], capture_output=True, text=True,
                          cwd=workdir, timeout=300)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rdob") and says in lines[0], proc.stderr
    assert snapshot(workdir) == before


@pytest.mark.slow
def test_build_into_an_unwritable_folder_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "build", "--kind", "pythonfmu",
                           "--out", str(blocker / "fmus")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and str(blocker) in proc.stderr
