"""orchestrator.progress: on a terminal, a long run shows its simulated seconds, real-time factor and time left,
a sweep its points, points/s, failures and time left; elsewhere nothing is written and tqdm is not imported.
The rates are checked against the wall time the test itself spends between updates."""
import fcntl
import io
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios
import time


from orchestrator.progress import RUN_MIN_STEPS, Points, RunProgress


class Terminal(io.StringIO):
    """A stream that says it is a terminal."""

    def isatty(self):
        return True


def frames(text):
    """The bar's successive drawings (tqdm redraws after a carriage return), blank ones left out."""
    return [f for f in text.split("\r") if f.strip()]


def test_a_long_run_shows_simulated_seconds_rtf_and_time_left():
    stream, pause = Terminal(), 0.005               # [s] between calls, at least
    progress = RunProgress("rdob1", 1e-4, stream)
    start = time.perf_counter()
    for k in range(0, 50001, 1000):
        progress(k, 50001)
        time.sleep(pause)
    wall = time.perf_counter() - start
    text = stream.getvalue()
    progress.close()
    shown = [re.search(r"rdob1: +\d+%\|.*\| ([\d.]+)/5\.0 s simulated \[[\d:]+<([\d:]+), RTF ([\d.]+)\]", f)
             for f in frames(text)[1:]]
    assert shown and all(shown), frames(text)
    for m in shown:
        simulated, rtf = float(m[1]), float(m[3])
        # at least the test's pauses passed per 1000 steps of 0.1 s; at most its whole wall time
        assert simulated / wall <= rtf <= 0.1 / pause
    assert stream.getvalue().endswith("\r")         # cleared at close


def test_short_runs_and_non_terminals_get_no_bar():
    stream = Terminal()
    short = RunProgress("hinf", 1e-4, stream)
    for k in range(0, RUN_MIN_STEPS - 1, 1000):
        short(k, RUN_MIN_STEPS - 1)
    short.close()
    assert stream.getvalue() == ""
    probe = ("import sys\nfrom orchestrator.progress import Points, RunProgress\n"
             "run = RunProgress('hinf', 1e-4)\nfor k in range(0, 50001, 1000): run(k, 50001)\nrun.close()\n"
             "sweep = Points(10, 0)\nsweep.update(True)\nsweep.close()\nprint('tqdm' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert (proc.returncode, proc.stdout, proc.stderr) == (0, "False\n", "")


def test_a_sweep_shows_points_rate_failures_and_time_left():
    stream, pause = Terminal(), 0.11                # [s]: more than tqdm's 0.1 s between redraws
    start = time.perf_counter()
    progress = Points(10, 2, stream=stream)
    for i in range(4):
        time.sleep(pause)
        progress.update(failed=i == 1)
    wall = time.perf_counter() - start
    text = stream.getvalue()
    progress.close()
    drawn = frames(text)
    assert re.search(r"sweep: +20%\|.*\| 2/10 \[", drawn[0]), drawn     # the resumed points, at once
    last = re.search(r"sweep: +60%\|.*\| 6/10 \[[\d:]+<([\d:]+), +([\d.]+) points/s, 1 failed\]", drawn[-1])
    assert last, drawn
    # at least the pause per point; at most the test's whole wall time for the 4 points (the rate
    # is printed to 3 digits)
    assert 4 / wall * 0.99 <= float(last[2]) <= 1 / pause


def test_rdob_run_draws_its_bar_on_a_terminal_only(native_fmu_dir, tmp_path):
    """A 5 s run through the Python loop (slow enough for tqdm to redraw) with stderr on a pseudo-terminal
    of 100 columns: the bar; the same run with stderr on a pipe: no bar."""
    args = [sys.executable, "-m", "orchestrator.cli", "run", "--native", "--executor", "python", "--topology",
            "hinf", "--stop-time", "5", "--fmu-dir", str(native_fmu_dir), "--out", str(tmp_path / "out")]
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=follower)
    os.close(follower)
    drawn = b""
    while select.select([leader], [], [], 120)[0]:
        try:
            chunk = os.read(leader, 4096)
        except OSError:                 # the terminal's other side closed: the run ended
            break
        if not chunk:
            break
        drawn += chunk
    os.close(leader)
    assert proc.wait(60) == 0
    assert re.search(r"hinf: +\d+%\|.*\| [\d.]+/5\.0 s simulated \[[\d:]+<[\d:]+, RTF [\d.]+\]",
                     drawn.decode()), drawn
    piped = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert piped.returncode == 0 and piped.stderr == ""
