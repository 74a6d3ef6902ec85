"""A new user's first hour with the `rdob` command, as the README leads it: the defaults follow
what was just built, a run with other settings keeps its own files, the help and `info` read
plainly, the folders it writes are ignored by git, and hostile inputs get one line."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def rdob(*args, cwd=None, env=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=timeout)


def one_line(proc):
    """The single stderr line of a refused command (exit 2, no traceback)."""
    assert proc.returncode == 2 and "Traceback" not in proc.stdout + proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


# --- 1. the defaults follow what the user just built -------------------------------------------
@pytest.mark.slow
def test_a_run_after_the_native_build_runs_native_and_builds_nothing_else(tmp_path):
    """The README's block in a fresh folder: `rdob build --native`, then `rdob run` of one set-up."""
    built = rdob("build", "--native", cwd=tmp_path)
    assert built.returncode == 0, built.stderr
    before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*.fmu"))
    assert before == [f"fmus/native/{m}.fmu" for m in
                      ("CgLp", "HinfController", "LinearFilter", "PiezoPlant", "Reference", "Sum")]
    proc = rdob("run", "--topology", "dob", "--stop-time", "0.2", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "out" / "dob.json").read_text())["fmu_kind"] == "native"
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*.fmu")) == before   # no pythonfmu FMU
    assert "rebuil" not in proc.stderr and "built" not in proc.stdout


def test_kind_pythonfmu_runs_those_and_native_stays_a_spelling_of_the_default(fmu_dir, native_fmu_dir, tmp_path):
    runs = {"pythonfmu": ("--kind", "pythonfmu", "--fmu-dir", str(fmu_dir)),
            "native": ("--native", "--fmu-dir", str(native_fmu_dir))}
    for kind, options in runs.items():
        proc = rdob("run", "--topology", "hinf", "--stop-time", "0.01", *options, "--out", str(tmp_path / kind))
        assert proc.returncode == 0, proc.stderr
        assert json.loads((tmp_path / kind / "hinf.json").read_text())["fmu_kind"] == kind
    assert not (fmu_dir / "native").exists()                          # nothing of the other kind built
    assert (tmp_path / "pythonfmu" / "hinf.csv").read_bytes() == (tmp_path / "native" / "hinf.csv").read_bytes()


# --- 2. a run with other settings keeps its own files ------------------------------------------
def test_a_run_with_other_settings_leaves_the_main_jobs_files_alone(native_fmu_dir, tmp_path):
    out = tmp_path / "out"
    main = rdob("run", "--fmu-dir", str(native_fmu_dir), "--out", str(out))
    assert main.returncode == 0, main.stderr
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert {"rdob1.json", "rdob1.csv", "rdob1.cpsd.csv"} <= set(before)
    other = rdob("run", "--topology", "rdob1", "--set", "cglp.gamma=0.5", "--master", "jacobi",
                 "--fmu-dir", str(native_fmu_dir), "--out", str(out))
    assert other.returncode == 0, other.stderr
    name = "rdob1+master=jacobi+cglp.gamma=0.5"
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert {k: after[k] for k in before} == before                      # rdob1.json byte-identical, and the rest
    assert set(after) - set(before) == {f"{name}.json", f"{name}.csv", f"{name}.cpsd.csv"}
    record = json.loads(after[f"{name}.json"])
    assert record["run"] == name and record["master"] == "jacobi"
    assert record["instances"]["cglp"]["parameters"]["gamma"] == 0.5
    assert other.stdout.splitlines()[1].split()[0] == name


def test_every_changed_setting_is_in_the_name_and_a_given_name_wins(native_fmu_dir, tmp_path):
    common = ("--stop-time", "0.01", "--fmu-dir", str(native_fmu_dir), "--out", str(tmp_path))
    proc = rdob("run", "--topology", "rdob1-gamma0.9", "--set", "cglp.gamma=0.9", "--set", "cglp.omega_r=700",
                "--step", "2e-4", "--ref-freq", "50", "--ref-amp", "0.3", "--noise", "0", "--seed", "3",
                "--no-hysteresis", *common)
    assert proc.returncode == 0, proc.stderr
    # the variant's own gamma is no difference; the rest is, in a fixed order
    assert (tmp_path / "rdob1-gamma0.9+step=0.0002+ref-freq=50+ref-amp=0.3+noise=0+seed=3+hysteresis=false"
                       "+cglp.omega_r=700.json").exists()
    assert rdob("run", "--topology", "hinf", "--name", "mine", *common).returncode == 0
    assert json.loads((tmp_path / "mine.json").read_text())["run"] == "mine"
    assert "--name '../x': a run's name is" in one_line(rdob("run", "--topology", "hinf", "--name", "../x", *common))
    assert "choose it with --topology" in one_line(rdob("run", "--name", "x", *common))


# --- 3. plain help, a useful info ----------------------------------------------------------------
def test_no_help_text_carries_markup():
    from orchestrator.cli import _parser
    parser = _parser()
    commands = parser._subparsers._group_actions[0].choices     # argparse keeps the subcommands only there
    texts = {"rdob": parser.format_help(), **{f"rdob {c}": p.format_help() for c, p in commands.items()}}
    assert {"build", "info", "run", "export-ssp", "sweep", "report", "host-env"} <= set(commands)
    assert [name for name, text in texts.items() if "``" in text] == []
    assert "``" not in rdob("--help").stdout


def test_info_without_a_path_lists_the_fmus_and_says_how_to_look_at_one(native_fmus, fmus, tmp_path):
    import shutil
    (tmp_path / "fmus" / "native").mkdir(parents=True)
    shutil.copy(native_fmus["CgLp"], tmp_path / "fmus" / "native")
    shutil.copy(fmus["Sum"], tmp_path / "fmus")
    proc = rdob("info", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("FMUs under fmus/")
    assert lines[1].split() == ["fmus/Sum.fmu", "pythonfmu", "FMI", "2.0", "co-simulation", "linux64,", "win64"]
    assert lines[2].split()[:6] == ["fmus/native/CgLp.fmu", "native", "FMI", "2.0", "co-simulation,", "model"]
    assert lines[-1].startswith("rdob info FILE.fmu shows") and lines[-1].endswith("rdob info fmus/Sum.fmu")
    described = rdob("info", "fmus/Sum.fmu", cwd=tmp_path)
    assert described.returncode == 0 and described.stdout.startswith("Sum  (FMI 2.0 co-simulation")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no folder fmus/: rdob build writes the FMUs there" in one_line(rdob("info", cwd=empty))


# --- 4. files and folders ------------------------------------------------------------------------
@pytest.mark.slow
def test_git_ignores_what_the_readmes_commands_write(native_fmus, tmp_path):
    """A repository with this .gitignore: after `rdob build --fmi-version 3`, a run and an SSP export
    in its folder, git status is empty."""
    import shutil
    clone = tmp_path / "clone"
    (clone / "fmus").mkdir(parents=True)
    shutil.copy(REPO / ".gitignore", clone / ".gitignore")
    (clone / "fmus" / ".gitkeep").write_bytes((REPO / "fmus" / ".gitkeep").read_bytes())
    git = ("git", "-c", "user.name=t", "-c", "user.email=t@t", "-C", str(clone))
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-qm", "start"], check=True)
    assert rdob("build", "--native", "--fmi-version", "3", cwd=clone).returncode == 0
    assert len(list((clone / "fmus" / "native3").glob("*.fmu"))) == 6
    (clone / "fmus" / "native").mkdir()
    for path in native_fmus.values():
        shutil.copy(path, clone / "fmus" / "native")
    for command in (("run", "--topology", "hinf", "--stop-time", "0.01", "--ref-amp", "0.1"),
                    ("export-ssp", "--topology", "hinf", "--out", "hinf.ssp")):
        assert rdob(*command, cwd=clone).returncode == 0
    assert (clone / "out" / "hinf+ref-amp=0.1.json").exists() and (clone / "hinf.ssp").exists()
    status = subprocess.run([*git, "status", "--porcelain", "--untracked-files=all"], capture_output=True, text=True)
    assert status.stdout == "", status.stdout


@pytest.mark.slow
def test_a_missing_fmu_dir_is_named_and_a_file_is_refused(tmp_path):
    fmu_dir = tmp_path / "typo"
    proc = rdob("export-ssp", "--topology", "hinf", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "h.ssp"))
    assert proc.returncode == 0, proc.stderr
    assert f"rdob: --fmu-dir {fmu_dir} does not exist: creating it and building the FMUs there" in proc.stderr
    assert len(list((fmu_dir / "native").glob("*.fmu"))) == 6
    again = rdob("export-ssp", "--topology", "hinf", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "h.ssp"))
    assert again.returncode == 0 and "does not exist" not in again.stderr
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    for command in ("run", "export-ssp"):
        line = one_line(rdob(command, "--topology", "hinf", "--fmu-dir", str(blocker)))
        assert line == f"rdob {command}: --fmu-dir {blocker}: is a file, not a folder for the FMUs"
    line = one_line(rdob("run", "--topology", "hinf", "--fmu-dir", str(blocker / "fmus")))
    assert line == f"rdob run: --fmu-dir {blocker / 'fmus'}: is under {blocker}, a file, not a folder for the FMUs"


# --- 6. hostile leftovers --------------------------------------------------------------------------
def test_a_bad_pythonhome_is_one_fmi2error_line_and_the_host_lives_on(fmus, tmp_path):
    """A C host with libpython preloaded (rdob host-env) but PYTHONHOME naming no Python: the
    pythonfmu FMU's C front refuses fmi2Instantiate in one fmi2Error line before Python would
    abort the process, and the host goes on (here: returns, exit 0)."""
    import c_host
    from orchestrator.export.hostenv import host_env
    host = c_host.build_host(tmp_path)
    fmu = c_host.Unzipped(fmus["HinfController"], tmp_path / "unzipped")
    job = c_host.write_job(tmp_path / "job", fmu.binary(), fmu.resources, fmu.guid, [fmu.vrs["u"]],
                           [fmu.vrs["y"]], [[1.0]], steps=3, strict=False, null="stop", logging=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON") and k != "LD_PRELOAD"}
    good = {**env, **host_env()}
    assert c_host.run(host, job, good).returncode == 0             # the same host runs it with a sound one
    bad = {**good, "PYTHONHOME": str(tmp_path / "no-python")}
    proc = c_host.run(host, job, bad)
    assert proc.returncode == 0, (proc.returncode, proc.stderr)
    assert "Fatal Python error" not in proc.stdout + proc.stderr
    assert "fmi2Instantiate returned NULL" in proc.stdout
    logs = [line for line in proc.stdout.splitlines() if line.startswith("LOG")]
    assert len(logs) == 1 and logs[0].startswith("LOG [3]"), logs             # fmi2Error
    assert f"PYTHONHOME={tmp_path / 'no-python'} has no Python 3." in logs[0]
    assert "unset PYTHONHOME or set it to that Python's prefix (rdob host-env prints it)" in logs[0]


def kill_when(proc, folder, pattern):
    """SIGKILL ``proc`` once ``folder`` holds a file matching ``pattern`` (it is writing it)."""
    import signal
    import time
    deadline = time.monotonic() + 60
    while not list(folder.glob(pattern)) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)


def _rewritten(fmu, tmp_path, name, edit):
    """A copy of ``fmu`` whose modelDescription.xml is edit(text), written as a sound ZIP archive."""
    import zipfile
    with zipfile.ZipFile(fmu) as archive:
        entries = {n: archive.read(n) for n in archive.namelist()}
    entries["modelDescription.xml"] = edit(entries["modelDescription.xml"].decode()).encode()
    path = tmp_path / name
    with zipfile.ZipFile(path, "w") as archive:
        for member, data in entries.items():
            archive.writestr(member, data)
    return path


def test_info_names_what_is_invalid_in_a_model_description(native_fmus, tmp_path):
    import re
    import zipfile
    no_name = _rewritten(native_fmus["Sum"], tmp_path, "no_name.fmu",
                         lambda md: re.sub(r'<ScalarVariable name="[^"]*"', "<ScalarVariable", md, count=1))
    with zipfile.ZipFile(no_name) as archive:
        lines = archive.read("modelDescription.xml").decode().splitlines()
    line = next(i for i, t in enumerate(lines, 1) if t.strip().startswith("<ScalarVariable") and "name=" not in t)
    said = one_line(rdob("info", str(no_name)))
    assert said == (f"rdob info: {no_name}: invalid modelDescription.xml: ERROR (line {line}, column 0): "
                    "Element 'ScalarVariable': The attribute 'name' is required but missing.")
    unclosed = _rewritten(native_fmus["Sum"], tmp_path, "unclosed.fmu",
                          lambda md: md.replace("</ModelVariables>", "</ModelVariable>", 1))
    with zipfile.ZipFile(unclosed) as archive:
        lines = archive.read("modelDescription.xml").decode().splitlines()
    line = next(i for i, t in enumerate(lines, 1) if "</ModelVariable>" in t)
    said = one_line(rdob("info", str(unclosed)))
    assert said.startswith(f"rdob info: {unclosed}: invalid FMU (malformed modelDescription.xml: mismatched tag: "
                           f"line {line}, column ")


def test_staging_files_a_killed_fmu_build_left_are_removed_by_the_next_run(fmus, tmp_path):
    """A build SIGKILLed between writing an FMU and renaming it into place leaves its staging file;
    the next run on that --fmu-dir removes it (its writer is gone) and builds the FMU."""
    import shutil
    fmu_dir = tmp_path / "fmus"
    fmu_dir.mkdir()
    for model, path in fmus.items():
        if model != "HinfController":
            shutil.copy(path, fmu_dir)
    writer = subprocess.Popen([sys.executable, "-c", (
        "import os, time, sys\n"
        "os.replace = lambda *a: time.sleep(600)      # killed before the rename\n"
        "from components.packaging.files import write_atomically\n"
        f"write_atomically({str(fmu_dir / 'HinfController.fmu')!r}, b'half an FMU')\n")], cwd=REPO)
    kill_when(writer, fmu_dir, ".rdob-staging-*")
    left = list(fmu_dir.glob(".rdob-staging-*"))
    assert len(left) == 1 and left[0].name.startswith(f".rdob-staging-HinfController.fmu.{writer.pid}.")
    proc = rdob("run", "--topology", "hinf", "--stop-time", "0.01", "--kind", "pythonfmu", "--fmu-dir", str(fmu_dir),
                "--out", str(tmp_path / "out"))
    assert proc.returncode == 0, proc.stderr
    assert not [p for p in fmu_dir.iterdir() if p.name.startswith(".")]
    assert (fmu_dir / "HinfController.fmu").read_bytes() == fmus["HinfController"].read_bytes()


def test_a_run_killed_mid_way_leaves_staging_the_next_run_removes(native_fmu_dir, tmp_path):
    out = tmp_path / "out"
    killed = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", "--topology", "dob", "--stop-time",
                               "60", "--fmu-dir", str(native_fmu_dir), "--out", str(out)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kill_when(killed, out, ".rdob-staging-*/dob.csv")
    assert list(out.glob(".rdob-staging-*"))
    proc = rdob("run", "--topology", "hinf", "--stop-time", "0.01", "--fmu-dir", str(native_fmu_dir),
                "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["hinf.cpsd.csv", "hinf.csv", "hinf.json"]


def test_a_reference_beyond_the_bound_is_refused_naming_the_option(tmp_path):
    fmu_dir = tmp_path / "none"
    for option in ("--ref-amp", "--noise"):
        line = one_line(rdob("run", "--topology", "rdob1", option, "1e308", "--fmu-dir", str(fmu_dir)))
        assert line == (f"rdob run: {option} 1e+308 V is beyond the runaway bound of 1e+09 V (--bound) on every "
                        "signal in volts, and the amplifier gives at most +-350 V")
    assert not fmu_dir.exists()                                   # refused before anything is built


def test_a_non_finite_value_names_the_settings_that_caused_it(native_fmu_dir):
    line = one_line(rdob("run", "--topology", "dob", "--set", "plant.Pn_K=1e308", "--stop-time", "0.01",
                         "--fmu-dir", str(native_fmu_dir)))
    assert "is not finite" in line and line.endswith("; this run's settings beyond dob's: plant.Pn_K=1e+308")
    line = one_line(rdob("run", "--topology", "rdob1", "--set", "cglp.omega_f=1e200", "--fmu-dir",
                         str(native_fmu_dir)))
    assert line == ("rdob run: cglp: its parameters overflow CgLp's coefficients beyond the range of a double: "
                    "omega_f = 1e+200")


# --- 5. the README's numbers are what the code prints ----------------------------------------------
def _agrees(shown, value):
    """``value`` rounds to the README's ``shown`` text (e.g. '183.4', '2.851e4', '3295') at its last digit."""
    import decimal
    exponent = decimal.Decimal(shown).as_tuple().exponent
    return abs(float(shown) - value) <= 0.5 * 10.0 ** exponent * (1 + 1e-9)


def test_the_readmes_example_with_other_settings_ends_as_it_says(native_fmu_dir, tmp_path):
    """The README's "one set-up with other settings": its status and RMS e are what the command prints.
    If this fails, run the command and copy its status and RMS e into the README's sentence."""
    import re
    import shlex
    readme = (REPO / "README.md").read_text()
    found = re.search(r"which ends ok \(RMS e ([\d.]+) nm\):\n\n +\.venv/bin/rdob (run [^\n]+)\n", readme)
    assert found, "README: no example 'which ends ok (RMS e N nm):' followed by its command"
    shown, command = found.group(1), shlex.split(found.group(2))
    proc = rdob(*command, "--fmu-dir", str(native_fmu_dir), "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    name = proc.stdout.splitlines()[1].split()[0]
    assert f"Its files are `out/{name}.*`" in readme.replace("\n", " ")
    record = json.loads((tmp_path / f"{name}.json").read_text())
    assert record["status"] == "ok", record["status"]
    assert _agrees(shown, record["metrics"]["rms_error_nm"]), (shown, record["metrics"]["rms_error_nm"])


@pytest.mark.slow
def test_the_readmes_model_exchange_table_is_what_the_runs_print(native_fmu_dir, tmp_path):
    """The README's CS / ME table (0.5 s of the default run): every status, RMS e, E>200Hz and reset count.
    If this fails, run `rdob run --topology T --stop-time 0.5` with and without `--interface me` for each
    row's T and copy the numbers (4 significant digits) into the table."""
    readme = (REPO / "README.md").read_text()
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in readme.splitlines()
            if line.strip().startswith("| rdob")]
    assert [r[0] for r in rows] == ["rdob1", "rdob2", "rdob1-gamma0.9", "rdob2-gamma0.9-wf1250"]
    for topology, statuses, rms, energy, resets in rows:
        for i, interface in enumerate(("cs", "me")):
            out = tmp_path / f"{topology}-{interface}"
            proc = rdob("run", "--topology", topology, "--stop-time", "0.5", "--interface", interface,
                        "--fmu-dir", str(native_fmu_dir), "--out", str(out))
            assert proc.returncode == 0, proc.stderr
            record = json.loads((out / f"{topology}{'+interface=me' * (interface == 'me')}.json").read_text())
            m = record["metrics"]
            where = f"{topology} {interface}"
            assert statuses.split(" / ")[i] == record["status"], where
            assert _agrees(rms.split(" / ")[i], m["rms_error_nm"]), (where, rms, m["rms_error_nm"])
            assert _agrees(energy.split(" / ")[i], m["error_energy_above_200hz_nm2"]), (where, energy)
            assert int(resets.split(" / ")[i]) == m["reset_count"], (where, resets, m["reset_count"])
