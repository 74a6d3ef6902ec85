"""Long runs in bounded memory: rows
stream to the output file, what is kept is chosen, the metrics are those of
the in-memory run to the bit, and a record that cannot fit is refused."""
import csv
import io
import json
import subprocess
import sys

import numpy as np
import pytest

from orchestrator.observer.results import write_csv
from orchestrator.experiment import run


def rdob(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


@pytest.mark.parametrize("topology, master", [("dob", "gauss-seidel"), ("rdob1", "gauss-seidel"),
                                              ("rdob2", "gauss-seidel"), ("rdob1", "jacobi")])
def test_streamed_run_equals_the_in_memory_run(fmu_dir, tmp_path, topology, master):
    """Same CSV bytes as results.write_csv of the in-memory signals, read back by Python's csv
    and float() as the same doubles to the bit under csv.writer's header, same metrics and
    status (rdob1 with Jacobi and a 20 V bound diverges: the partial record)."""
    kw = dict(stop_time=0.2, fmu_dir=fmu_dir, master=master, bound=20.0 if master == "jacobi" else 1e9)
    memory = run(topology, **kw)
    streamed = run(topology, out=tmp_path, **kw)
    write_csv(tmp_path / "reference.csv", memory.signals)
    ours = (tmp_path / f"{topology}.csv").read_bytes()
    assert ours == (tmp_path / "reference.csv").read_bytes()
    header, *rows = csv.reader(io.StringIO(ours.decode()))
    assert header == list(memory.signals)
    assert_same_doubles(rows, np.column_stack([np.asarray(v, float) for v in memory.signals.values()]))
    assert json.dumps(streamed.metrics, sort_keys=True) == json.dumps(memory.metrics, sort_keys=True)
    assert streamed.status["status"] == memory.status["status"]
    assert (memory.status["status"] == "diverged") == (master == "jacobi")


def test_record_every_columns_and_parquet(fmu_dir, tmp_path):
    import pyarrow.parquet as pq
    full = run("rdob1", stop_time=0.2, fmu_dir=fmu_dir)
    picked = run("rdob1", stop_time=0.2, fmu_dir=fmu_dir, out=tmp_path, record_every=7,
                 record_columns="e,reset_count,y", data_format="parquet")
    table = pq.read_table(tmp_path / "rdob1.parquet")
    assert table.schema.names == ["time", "e", "reset_count", "y"]
    assert table.schema.metadata[b"rdob.run_id"].decode() == picked.status["run_id"]
    for column in table.schema.names:
        np.testing.assert_array_equal(table.column(column).to_numpy(), full.signals[column][::7])
    assert picked.metrics == full.metrics                       # every step, whatever is kept
    record = json.loads((tmp_path / "rdob1.json").read_text())
    assert record["data"]["file"] == "rdob1.parquet" and record["data"]["rows"] == len(full.signals["time"][::7])


@pytest.mark.parametrize("args, says", [
    (["--record", "y,bogus"], "--record: no column bogus in 'dob' (has: time, r, y, e, u, u_p, d_hat, displacement)"),
    (["--record-every", "0"], "--record-every = 0 must be an integer >= 1"),
    (["--stop-time", "1e6"], "--stop-time 1e+06: the run would need 596 GiB of memory (e and u_p at every step "
                             "for the metrics), and "),
])
def test_bad_record_options_give_one_line(fmu_dir, tmp_path, args, says):
    proc = rdob("run", "--topology", "dob", "--stop-time", "0.01", "--fmu-dir", str(fmu_dir), "--kind", "pythonfmu",
                "--out", str(tmp_path / "out"), *args)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    line, = proc.stderr.strip().splitlines()
    assert line.startswith("rdob run: " + says), line
    assert not (tmp_path / "out").exists()


PEAK = ("import resource, subprocess, sys\n"
        "subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL)\n"
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n")


def peak_mb(*command):
    """Peak RSS [MB] of one child process running ``command`` (its own wrapper, so the only child)."""
    return int(subprocess.run([sys.executable, "-c", PEAK, *command], capture_output=True, text=True,
                              check=True).stdout) / 1024


@pytest.mark.slow
def test_peak_rss_of_a_60_s_run(fmu_dir, tmp_path):
    """--stop-time 60 --record-every 10 against --stop-time 1: < 50 MB more. The exact
    periodogram of the settled 599001 samples is computed by orchestrator.observer.results.rdft
    (~28 MB; numpy's rfft of that length needs ~87 MB)."""
    def command(stop):
        return (sys.executable, "-m", "orchestrator.cli", "run", "--topology", "dob", "--stop-time", stop,
                "--record-every", "10", "--fmu-dir", str(fmu_dir), "--kind", "pythonfmu", "--out", str(tmp_path / stop))
    short, long = peak_mb(*command("1")), peak_mb(*command("60"))
    print(f"peak RSS: 1 s {short:.0f} MB, 60 s {long:.0f} MB, difference {long - short:.0f} MB")
    assert long - short < 50


def assert_same_doubles(text_rows, data):
    """Rows of number texts, read by Python's float(), are the doubles of ``data`` bit for bit."""
    read = np.array([[float(x) for x in row] for row in text_rows]).reshape(data.shape)
    np.testing.assert_array_equal(read.view(np.uint64), np.asarray(data, float).view(np.uint64))


def test_csv_lines_read_back_as_the_same_doubles():
    """results.csv_lines (both CSV writers' row formatting), read by csv and float(), on values
    whose text is easy to get wrong: -0.0, a subnormal, the largest double, 1e22, 0.1 + 0.2,
    1/3, 1e-5, inf, nan, a small integer; and 20000 random doubles over 600 decades."""
    from orchestrator.observer.results import csv_lines
    rows = np.array([[-0.0, 5e-324, np.finfo(float).max, 1e22, 0.1 + 0.2],
                     [1 / 3, 1e-5, -np.inf, np.nan, 3.0]])
    assert_same_doubles(csv.reader(io.StringIO(csv_lines(rows))), rows)
    rng = np.random.default_rng(7)
    wide = rng.standard_normal((4000, 5)) * 10.0 ** rng.uniform(-300, 300, (4000, 5))
    assert_same_doubles(csv.reader(io.StringIO(csv_lines(wide))), wide)
    assert csv_lines(np.zeros((0, 3))) == ""
