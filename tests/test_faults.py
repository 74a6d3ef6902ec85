"""`rdob run` under faults: SIGKILL and SIGINT at random moments, SIGTERM, a
second run on the same --out, a full disk.

Signals are sent once the command has begun (its temporary folder exists:
before that, Python is still importing the package, and a SIGINT there is
Python's own KeyboardInterrupt). A SIGINT after the command's last check
finds the run complete and is ignored (exit 0, cli.entry). After every fault
each output folder holds only complete pairs: a JSON whose ``data`` names a
file with its sha256 (the CSV of the same run_id), as does its
``spectra.cpsd_file`` (<run>.cpsd.csv), either a new set or the previous one.
No FMU extraction folder is left in TMPDIR.
"""
import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time

import pytest

from orchestrator.observer import output
from orchestrator.topologies import MAIN_JOB

STOP = "0.1"


@pytest.fixture
def env(fmu_dir, tmp_path):
    folder = fmu_dir
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    return folder, tmp, {**os.environ, "TMPDIR": str(tmp)}


def start(fmu_dir, out, environ, *extra):
    return subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", "--stop-time", STOP,
                             "--fmu-dir", str(fmu_dir), "--kind", "pythonfmu", "--out", str(out), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=environ)


def pairs(out):
    """{run: (run_id, status, steps)} of a folder that must hold only complete, matching pairs."""
    found, data_files = {}, set()
    for path in out.iterdir():
        if path.name.startswith("."):
            assert path.name.startswith(output.STAGING), path      # a killed run's staging folder
            continue
        if path.suffix == ".json":
            record = json.loads(path.read_text())
            data = out / record["data"]["file"]
            assert hashlib.sha256(data.read_bytes()).hexdigest() == record["data"]["sha256"], path
            rows = len(data.read_text().splitlines()) - 1
            assert rows == record["data"]["rows"] == record["steps"], path
            cpsd = record["spectra"]["cpsd_file"]              # the run's third file, committed with the pair
            assert hashlib.sha256((out / cpsd["file"]).read_bytes()).hexdigest() == cpsd["sha256"], path
            found[path.stem] = (record["run_id"], record["status"], record["steps"])
            data_files |= {data.name, cpsd["file"]}
    assert {p.name for p in out.iterdir() if p.suffix == ".csv"} == data_files
    return found


def no_extraction_left(tmp, within=10.0):
    deadline = time.monotonic() + within          # after a SIGKILL the watchdog removes it
    while list(tmp.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not list(tmp.iterdir())


def begun(proc, tmp):
    """When the command has begun (its temporary folder exists)."""
    deadline = time.monotonic() + 60
    while not list(tmp.iterdir()) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.005)
    return time.monotonic()


@pytest.mark.slow
def test_kill_and_interrupt_at_random_moments_leave_complete_pairs(env, tmp_path):
    fmu_dir, tmp, environ = env
    out = tmp_path / "out"
    first = start(fmu_dir, out, environ)
    began = begun(first, tmp)
    assert first.wait(300) == 0, first.stderr.read()
    duration = time.monotonic() - began              # from the command's start to its end
    previous = pairs(out)
    assert set(previous) == set(MAIN_JOB)
    no_extraction_left(tmp)
    seen_ids = {rid for rid, _, _ in previous.values()}
    rng = random.Random(12)
    interrupted = 0
    for trial in range(20):
        sig = signal.SIGKILL if trial % 2 == 0 else signal.SIGINT
        proc = start(fmu_dir, out, environ)
        begun(proc, tmp)
        time.sleep(rng.uniform(0.0, 0.7 * duration))
        finished = proc.poll() is not None       # a warm run can be faster than the first one
        if not finished:
            proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=120)
        now = pairs(out)
        assert set(now) == set(MAIN_JOB)                      # every pair complete: new or previous
        new = {run: v for run, v in now.items() if v[0] not in seen_ids}
        seen_ids |= {rid for rid, _, _ in now.values()}
        late = proc.returncode == 0          # the signal came once the work was done (a SIGINT: ignored at exit)
        if finished or late:
            assert proc.returncode == 0, stderr
            assert "results in" in stdout and not [v for v in new.values() if v[1] == "interrupted"]
        elif sig == signal.SIGINT:
            assert proc.returncode == 130, stderr                 # never killed by it (-2) on the way out
            statuses = [status for _, status, _ in new.values()]
            assert statuses.count("interrupted") <= 1
            interrupted += statuses.count("interrupted")
        else:
            assert proc.returncode == -signal.SIGKILL
        if sig == signal.SIGINT:
            assert "Traceback" not in stderr and "Fatal" not in stderr, stderr
        no_extraction_left(tmp)
    assert interrupted >= 5                                   # most SIGINTs land inside a run
    rerun = start(fmu_dir, out, environ)
    assert rerun.wait(300) == 0, rerun.stderr.read()
    final = pairs(out)
    assert all(v[0] not in seen_ids and v[1] != "interrupted" for v in final.values())
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # staging folders recovered
    no_extraction_left(tmp)


LATE_SIGNALS = """
import atexit, os, signal
from orchestrator import cli
from orchestrator.cosim import interrupt

def finished_run(argv=None):             # a run past its last check, as cli._run leaves it
    interrupt.install()()
    os.kill(os.getpid(), signal.SIGINT)
    return 0

def exit_handler():                      # like scratch's removal of the extraction folders
    os.kill(os.getpid(), signal.SIGINT)
    print("exit handler ran to its end", flush=True)

atexit.register(exit_handler)
cli.main = finished_run
cli.entry()
"""


def test_a_signal_once_the_work_is_done_neither_kills_the_exit_nor_changes_its_code():
    done = subprocess.run([sys.executable, "-c", LATE_SIGNALS], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr                   # not 130, not killed by SIGINT (-2)
    assert done.stdout == "exit handler ran to its end\n" and done.stderr == ""


def test_sigterm_ends_the_run_with_its_partial_pair(env, tmp_path):
    fmu_dir, tmp, environ = env
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", "--topology", "dob",
                             "--stop-time", "30", "--fmu-dir", str(fmu_dir), "--kind", "pythonfmu", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=environ)
    deadline = time.monotonic() + 60
    while not list(out.glob(output.STAGING + "*/dob.csv")) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert stderr.strip().splitlines()[-1].startswith("rdob run: interrupted by SIGTERM")
    (run_id, status, steps), = pairs(out).values()
    assert status == "interrupted" and 0 < steps < 300001
    no_extraction_left(tmp)


def test_a_second_run_on_the_same_out_fails_in_one_line(env, tmp_path):
    fmu_dir, _, environ = env
    out = tmp_path / "out"
    with output.folder(out):                       # another run holds the lock
        proc = start(fmu_dir, out, environ, "--topology", "hinf")
        _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 2
    assert stderr.strip().splitlines() == [f"rdob run: --out {out}: in use by another rdob run (it holds the "
                                           "folder's lock); wait for it to end or choose another --out"]
    assert not out.exists()                        # nothing written (the holder made the folder, and removed it)


def test_disk_full_names_the_file_and_keeps_the_previous_pair(env, tmp_path):
    fmu_dir, _, environ = env
    out = tmp_path / "small"
    out.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(out)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip() or 'not permitted'}")
    try:
        proc = start(fmu_dir, out, environ, "--topology", "hinf", "--stop-time", "0.05")
        assert proc.wait(120) == 0, proc.stderr.read()
        before = {p.name: p.read_bytes() for p in out.iterdir()}
        (out / "filler").write_bytes(b"\0" * (len(before["hinf.csv"]) // 2))
        proc = start(fmu_dir, out, environ, "--topology", "hinf", "--stop-time", "1")
        _, stderr = proc.communicate(timeout=120)
        assert proc.returncode == 2
        assert stderr.strip().splitlines() == [f"rdob run: {out / 'hinf.csv'}: No space left on device; "
                                               "nothing replaced"]
        (out / "filler").unlink()
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before    # no staging folder either
    finally:
        subprocess.run(["umount", str(out)], check=True)


def _catches_sigterm(pid):
    """True once the process has a handler for SIGTERM: the rdob command's first act (Python's own
    start-up catches only SIGINT), read from /proc/<pid>/status."""
    try:
        with open(f"/proc/{pid}/status") as f:
            caught = next(int(line.split()[1], 16) for line in f if line.startswith("SigCgt:"))
    except (OSError, StopIteration):
        return False
    return bool(caught & (1 << (signal.SIGTERM - 1)))


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="reads SigCgt from /proc")
def test_sigint_in_the_first_seconds_gives_one_line_and_130(env, tmp_path):
    """SIGINT at 10 random moments of the first 1.5 s of `rdob run`, from its first line of code on
    (while the modules import, then while the FMUs load and the first run starts). Before
    that the interpreter is still starting, which is Python's own (about 30 ms)."""
    fmu_dir, tmp, environ = env
    rng = random.Random(7)
    for trial in range(10):
        # 5 s of simulated time: the run outlasts the 1.5 s window (0.1 s can finish inside it)
        proc = start(fmu_dir, tmp_path / f"out{trial}", environ, "--stop-time", "5")
        t0 = time.monotonic()
        while not _catches_sigterm(proc.pid) and proc.poll() is None and time.monotonic() - t0 < 60:
            time.sleep(0.0005)
        time.sleep(max(0.0, rng.uniform(0.0, 1.5) - (time.monotonic() - t0)))
        assert proc.poll() is None, "the run ended before the signal: it tests nothing"
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
        assert proc.returncode == 130, stderr
        assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1, stderr
        no_extraction_left(tmp)
