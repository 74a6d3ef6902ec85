"""rdob sweep: the spec, the points, the table, and the Dask engine, local and distributed.

Shown here: a 3 x 2 grid of cglp.gamma x cglp.omega_f on rdob1 gives 6 rows whose
metrics equal a plain orchestrator.run to 1e-12; a rerun skips all 6; an unknown parameter fails
in one line before anything runs; the same sweep on a `dask scheduler` with two `dask worker`
processes (in a temporary cwd, FMUs only as the bytes the client sends) gives identical results;
killing a worker in the middle of a larger sweep still records every point once.
"""
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from orchestrator import run
from orchestrator.cli import main
from orchestrator.sweep.runner import FMUCache, digest, metric_columns, read_table, run_point
from orchestrator.sweep.spec import METRICS, SpecError, parse, points

REPO = Path(__file__).resolve().parents[1]
GAMMAS = (0.0, 0.45, 0.9)
OMEGA_F = (2 * math.pi * 5000.0, 2 * math.pi * 1250.0)
SPEC_3X2 = f"""\
topology = "rdob1"
stop_time = 0.2
[grid]
"cglp.gamma" = [{", ".join(map(repr, GAMMAS))}]
"cglp.omega_f" = [{", ".join(map(repr, OMEGA_F))}]
"""
METRIC_KEYS = [m for m in METRICS if m != "largest_internal_signal"]


def write(tmp_path, text, name="spec.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def fmu_dir(fmus):
    return str(Path(next(iter(fmus.values()))).parent)


def sweep_cli(spec, out, fmus, *extra):
    return main(["sweep", str(spec), "--out", str(out), "--fmu-dir", fmu_dir(fmus), "--kind", "pythonfmu", *extra])


def rows_of(out):
    table = read_table(Path(out) / "results.parquet")
    return [dict(zip(table, values)) for values in zip(*table.values())]


# --- the spec ----------------------------------------------------------------------------
@pytest.mark.parametrize("text, message", [
    ('topology = "rdob1"\n[grid]\n"cglp.gama" = [0.1, 0.2]\n', "grid.cglp.gama: CgLp"),
    ('topology = "rdob1"\n[set]\n"cglpx.gamma" = 0.1\n', "set.cglpx.gamma: no instance 'cglpx'"),
    ('topologies = ["dob", "rdob1"]\n[grid]\n"cglp.gamma" = [0.1, 0.2]\n',
     "grid.cglp.gamma: no instance 'cglp' in topology 'dob'"),
    ('topology = "rdob1"\n[grid]\n"cglp.gamma" = []\n', "grid.cglp.gamma: empty grid"),
    ('topology = "rdob1"\n[random]\nn = 4\n"cglp.gamma" = { low = 0.9, high = 0.1 }\n', "random.cglp.gamma: bad range"),
    ('topology = "rdob1"\n[random]\nn = 4\n"cglp.omega_r" = { low = 0.0, high = 10.0, log = true }\n',
     "random.cglp.omega_r: bad range"),
    ('topology = "rdob1"\n[random]\nn = 4\n"cglp.gamma" = { low = 0.0, hi = 1.0 }\n',
     "random.cglp.gamma.hi: unknown range key"),
    ('topology = "rdob7"\n', "topology: unknown topology 'rdob7'"),
    ('topology = "rdob1"\nstoptime = 0.2\n', "stoptime: unknown key"),
    ('topology = "rdob1"\n[grid]\nfrequency = [1.0, 2.0]\n', "grid.frequency: unknown experiment setting"),
    ('topology = "rdob1"\nseed = -1\n', "seed: -1 must be an integer >= 0"),
    ('topology = "rdob1"\nmetrics = ["rms"]\n', "metrics: unknown metric 'rms'"),
    ('topology = "rdob1"\n[set]\n"plant.hysteresis" = 1.0\n', "set.plant.hysteresis: 1.0 is not a Boolean value"),
    ('topology = "rdob1"\n[set]\n"cglp.gamma" = 0.1\n[grid]\n"cglp.gamma" = [0.1, 0.2]\n',
     "grid.cglp.gamma: already given in set"),
    ('topology = "rdob1"\n[grid\n', "not TOML"),
])
def test_bad_spec_is_one_line_naming_the_key_before_anything_runs(tmp_path, fmus, capsys, text, message):
    out = tmp_path / "out"
    assert sweep_cli(write(tmp_path, text), out, fmus) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rdob sweep: ") and message in lines[0], captured.err
    assert "Traceback" not in captured.err
    assert not out.exists()                               # nothing ran, nothing written


def test_points_are_every_combination_with_stable_ids():
    spec = parse({"topologies": ["rdob1", "rdob2"], "stop_time": 0.5,
                  "set": {"plant.noise_std": 0.0}, "grid": {"cglp.gamma": [0, 0.5], "seed": [0, 1, 2]}})
    pts = points(spec)
    assert len(pts) == 2 * 2 * 3
    assert [p.values["seed"] for p in pts[:3]] == [0, 1, 2]            # the last name varies fastest
    assert pts[0].settings["stop_time"] == 0.5 and pts[0].settings["seed"] == 0
    assert pts[0].overrides == {"plant": {"noise_std": 0.0}, "cglp": {"gamma": 0}}
    assert len({p.point_id for p in pts}) == len(pts)
    again = points(parse({"topologies": ["rdob1", "rdob2"], "stop_time": 0.5, "set": {"plant.noise_std": 0},
                          "grid": {"cglp.gamma": [0.0, 0.5], "seed": [0, 1, 2]}}))
    assert [p.point_id for p in again] == [p.point_id for p in pts]    # 0 and 0.0 are one point


def test_random_draws_are_reproducible_from_draw_seed_and_in_range():
    raw = {"topology": "rdob1", "grid": {"cglp.gamma": [0.0, 0.9]},
           "random": {"n": 20, "draw_seed": 7, "cglp.zeta_r": {"low": 0.5, "high": 1.0},
                      "cglp.omega_r": {"low": 300.0, "high": 3000.0, "log": True},
                      "seed": {"low": 0, "high": 9}}}
    a, b = points(parse(raw), integer={"seed"}), points(parse(raw), integer={"seed"})
    assert len(a) == 40 and [p.values for p in a] == [p.values for p in b]
    assert all(0.5 <= p.values["cglp.zeta_r"] < 1.0 and 300.0 <= p.values["cglp.omega_r"] < 3000.0 for p in a)
    assert all(isinstance(p.values["seed"], int) and 0 <= p.values["seed"] <= 9 for p in a)
    assert [p.values["cglp.omega_r"] for p in a[:20]] == [p.values["cglp.omega_r"] for p in a[20:]]
    other = points(parse({**raw, "random": {**raw["random"], "draw_seed": 8}}), integer={"seed"})
    assert [p.values for p in other] != [p.values for p in a]


@pytest.mark.parametrize("asked, expected", [
    (None, list(METRICS) + ["harmonics_nm2.1", "harmonics_nm2.2", "harmonics_nm2.3"]),
    (["harmonics_nm2"], ["harmonics_nm2.1", "harmonics_nm2.2", "harmonics_nm2.3"]),
    (["harmonics_nm2.2", "rms_error_nm"], ["harmonics_nm2.2", "rms_error_nm"]),
    (["largest_internal", "reset_count"], ["largest_internal_signal", "largest_internal_value_v",
                                           "largest_internal_time_s", "reset_count"]),
])
def test_the_metric_columns_are_the_ones_asked_for_in_their_order(asked, expected):
    raw = {"topology": "rdob1", **({"metrics": asked} if asked else {})}
    rows = [{"harmonics_nm2.1": 1.0, "harmonics_nm2.2": 2.0}, {"harmonics_nm2.3": 3.0, "rms_error_nm": 1.0}]
    assert metric_columns(parse(raw), rows) == expected


def test_spec_error_is_a_value_error():
    with pytest.raises(SpecError, match="^grid.cglp.gamma: empty grid$"):
        parse({"grid": {"cglp.gamma": []}})


def test_run_point_from_the_cache_equals_a_plain_run(tmp_path, fmus, monkeypatch):
    """The worker side without Dask: the plugin writes the bytes to a digest-named folder, the
    point runs from there."""
    monkeypatch.setenv("RDOB_FMU_CACHE", str(tmp_path / "cache"))
    files = {f"{m}.fmu": Path(p).read_bytes() for m, p in fmus.items()}
    plugin = FMUCache(files)
    plugin.setup(worker=None)
    assert sorted(p.name for p in (tmp_path / "cache" / digest(files)).glob("*.fmu")) == sorted(files)
    point = points(parse({"topology": "rdob1", "stop_time": 0.15, "set": {"cglp.gamma": 0.3}}))[0]
    result = run_point(point, plugin.key)
    plain = run("rdob1", stop_time=0.15, fmu_dir=fmu_dir(fmus), overrides={"cglp": {"gamma": 0.3}})
    assert result["row"]["rms_error_nm"] == plain.metrics["rms_error_nm"]
    assert result["row"]["guid_CgLp"] == plain.status["instances"]["cglp"]["guid"]
    assert "missing" in run_point(point, "0" * 64)["error"]


# --- local (LocalCluster) ----------------------------------------------------------------
@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory, fmus):
    tmp = tmp_path_factory.mktemp("sweep_local")
    spec, out = write(tmp, SPEC_3X2), tmp / "out"
    assert sweep_cli(spec, out, fmus, "--workers", "2") == 0
    return spec, out


@pytest.mark.slow
def test_local_grid_rows_equal_plain_runs(local_sweep, fmus):
    spec, out = local_sweep
    rows = rows_of(out)
    assert len(rows) == 6
    assert [(r["cglp.gamma"], r["cglp.omega_f"]) for r in rows] == [(g, w) for g in GAMMAS for w in OMEGA_F]
    for r in rows:
        assert r["topology"] == "rdob1" and r["stop_time"] == 0.2 and r["error"] is None and r["attempts"] == 1
        plain = run("rdob1", stop_time=0.2, fmu_dir=fmu_dir(fmus),
                    overrides={"cglp": {"gamma": r["cglp.gamma"], "omega_f": r["cglp.omega_f"]}})
        assert r["status"] == plain.status["status"]
        big = plain.metrics["largest_internal"]
        expected = {**{k: v for k, v in plain.metrics.items() if k != "largest_internal"},
                    **{f"largest_internal_{k}": v for k, v in big.items()}}
        for key in METRIC_KEYS:
            assert r[key] == pytest.approx(expected[key], rel=1e-12, abs=1e-12), key
        assert r["largest_internal_signal"] == big["signal"]
        for entry in plain.status["instances"].values():
            if "guid" in entry:
                assert r[f"guid_{entry['model']}"] == entry["guid"]
        assert r["wall_time"] > 0
    csv_head = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert csv_head[:5] == ["point_id", "topology", "stop_time", "cglp.gamma", "cglp.omega_f"]
    assert {"status", "wall_time", "guid_CgLp", "attempts", "error", *METRICS} <= set(csv_head)
    record = json.loads((out / "sweep.json").read_text())
    assert record["spec"]["grid"]["cglp.gamma"] == list(GAMMAS)
    assert record["versions"]["dask"] and record["versions"]["pyarrow"]
    assert record["figures"] == ["sweep_rdob1_cglp.gamma_cglp.omega_f.png"]
    assert (out / record["figures"][0]).stat().st_size > 10000


@pytest.mark.slow
def test_rerun_skips_every_point_done(local_sweep, fmus, capsys):
    spec, out = local_sweep
    before = (out / "points.jsonl").read_text()
    capsys.readouterr()
    assert sweep_cli(spec, out, fmus) == 0
    assert "6 already done, 0 run" in capsys.readouterr().out
    assert (out / "points.jsonl").read_text() == before
    assert len(rows_of(out)) == 6


@pytest.mark.slow
def test_heat_map_of_a_harmonic(local_sweep, fmus, tmp_path, capsys):
    """--metric harmonics_nm2.K draws the table's column harmonics_nm2.K (no point runs again);
    a --metric that is no column fails in one line before anything runs."""
    import matplotlib.image
    spec, out = local_sweep
    from orchestrator.sweep.runner import read_table
    table = read_table(out / "results.parquet")
    assert all(v > 0 for v in table["harmonics_nm2.3"])        # the column the figure shows
    figure = out / "sweep_rdob1_cglp.gamma_cglp.omega_f.png"
    before = matplotlib.image.imread(figure)
    capsys.readouterr()
    assert sweep_cli(spec, out, fmus, "--metric", "harmonics_nm2.3") == 0
    assert "6 already done, 0 run" in capsys.readouterr().out
    after = matplotlib.image.imread(figure)
    assert before.shape != after.shape or (before != after).any()   # redrawn with the other metric
    assert sweep_cli(spec, out, fmus) == 0                            # the default again, for the others
    for bad in ("harmonics_nm2.0", "harmonics_nm2.x", "harmonics", "rms"):
        assert sweep_cli(spec, tmp_path / "none", fmus, "--metric", bad) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and f"--metric: unknown metric '{bad}'" in err[0], err
        assert not (tmp_path / "none").exists()


@pytest.mark.slow
def test_failing_point_is_retried_once_recorded_and_retried_on_rerun(tmp_path, fmus, capsys):
    spec = write(tmp_path, 'topology = "rdob1"\nstop_time = 0.05\n[grid]\n"cglp.omega_r" = [628.0, -1.0]\n')
    out = tmp_path / "out"
    assert sweep_cli(spec, out, fmus, "--workers", "2") == 1           # some point failed
    rows = rows_of(out)
    good, bad = rows
    assert good["status"] != "failed" and good["attempts"] == 1 and good["error"] is None
    assert bad["status"] == "failed" and bad["attempts"] == 2 and bad["error"]
    assert bad["rms_error_nm"] is None
    assert "1 failed" in capsys.readouterr().out
    assert sweep_cli(spec, out, fmus, "--workers", "1") == 1           # the failed point runs again
    assert "1 already done, 1 run" in capsys.readouterr().out


@pytest.mark.slow
def test_the_table_holds_the_metrics_the_spec_asks_for_and_a_rerun_asking_more_runs_nothing(
        tmp_path, fmus, capsys):
    """Two metrics asked: results.parquet's schema is the point's names, status, those two and the
    bookkeeping; no harmonics_nm2.* column. A rerun that asks for a third finds it in the journal."""
    import pyarrow.parquet as pq
    two = 'metrics = ["rms_error_nm", "reset_count"]\n'
    grid = '[grid]\n"cglp.gamma" = [0.0, 0.9]\n'
    spec = write(tmp_path, 'topology = "rdob1"\nstop_time = 0.15\n' + two + grid)
    out = tmp_path / "out"
    assert sweep_cli(spec, out, fmus, "--workers", "1") == 0
    names = pq.read_schema(out / "results.parquet").names
    guids = [n for n in names if n.startswith("guid_")]
    assert guids and names == (["point_id", "topology", "stop_time", "cglp.gamma", "status",
                                "rms_error_nm", "reset_count", "wall_time"] + guids
                               + ["worker", "attempts", "error"])
    assert (out / "results.csv").read_text().splitlines()[0].split(",") == names
    rows = rows_of(out)
    for r in rows:
        plain = run("rdob1", stop_time=0.15, fmu_dir=fmu_dir(fmus), overrides={"cglp": {"gamma": r["cglp.gamma"]}})
        assert r["rms_error_nm"] == pytest.approx(plain.metrics["rms_error_nm"], rel=1e-12)
        assert r["reset_count"] == plain.metrics["reset_count"]
    three = 'metrics = ["rms_error_nm", "reset_count", "max_abs_error_nm"]\n'
    write(tmp_path, 'topology = "rdob1"\nstop_time = 0.15\n' + three + grid)
    capsys.readouterr()
    assert sweep_cli(spec, out, fmus, "--metric", "max_abs_error_nm") == 0
    assert "2 already done, 0 run" in capsys.readouterr().out
    table = read_table(out / "results.parquet")
    assert [n for n in table if n in METRICS or n.startswith("harmonics")] == \
        ["rms_error_nm", "reset_count", "max_abs_error_nm"]
    assert all(v > 0 for v in table["max_abs_error_nm"])
    assert sweep_cli(spec, tmp_path / "none", fmus, "--metric", "clip_fraction") == 2
    err = capsys.readouterr().err.splitlines()
    assert err == ["rdob sweep: --metric: 'clip_fraction' is not among the spec's metrics "
                   "(rms_error_nm, reset_count, max_abs_error_nm)"]
    assert not (tmp_path / "none").exists()


# --- distributed: `dask scheduler` and `dask worker` processes -----------------------------
DASK = str(Path(sys.executable).with_name("dask"))


def _start(args, cwd, env, log):
    return subprocess.Popen(args, cwd=cwd, env=env, stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)


def _stop(proc):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


@pytest.fixture
def dask_cluster(tmp_path):
    """A scheduler and two single-thread workers on 127.0.0.1, each worker in its own temporary cwd
    with its own FMU cache and no way to the repository's fmus/ folder."""
    procs, logs = [], []
    try:
        scheduler_file = tmp_path / "scheduler.json"
        log = open(tmp_path / "scheduler.log", "w")
        logs.append(log)
        procs.append(_start([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                             "--scheduler-file", str(scheduler_file)], tmp_path, dict(os.environ), log))
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            assert procs[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        workers = []
        for i in (1, 2):
            home = tmp_path / f"worker{i}"
            home.mkdir()
            env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "RDOB_FMU_CACHE")}
            env["RDOB_FMU_CACHE"] = str(home / "cache")
            log = open(tmp_path / f"worker{i}.log", "w")
            logs.append(log)
            proc = _start([DASK, "worker", address, "--nworkers", "1", "--nthreads", "1", "--no-nanny",
                           "--host", "127.0.0.1", "--no-dashboard", "--local-directory", str(home / "dask")],
                          home, env, log)
            procs.append(proc)
            workers.append((proc, home))
        from distributed import Client
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address, workers
    finally:
        for proc in reversed(procs):
            _stop(proc)
        for log in logs:
            log.close()


@pytest.mark.slow
def test_distributed_sweep_equals_the_local_one(local_sweep, dask_cluster, tmp_path, fmus):
    address, workers = dask_cluster
    spec, local_out = local_sweep
    out = tmp_path / "out"
    assert sweep_cli(spec, out, fmus, "--scheduler", address) == 0
    local, remote = rows_of(local_out), rows_of(out)
    keep = ["point_id", "topology", "cglp.gamma", "cglp.omega_f", "status", *METRICS, "attempts", "error"]
    keep += [k for k in local[0] if k.startswith("guid_")]
    assert [{k: r[k] for k in keep} for r in remote] == [{k: r[k] for k in keep} for r in local]
    used = {r["worker"] for r in remote}
    assert len(used) == 2 and all(w.startswith("tcp://127.0.0.1:") for w in used)
    for _, home in workers:                      # the FMUs came as bytes, into each worker's cache
        cached = list((home / "cache").glob("*/CgLp.fmu"))
        assert len(cached) == 1 and cached[0].read_bytes() == Path(fmus["CgLp"]).read_bytes()
        assert not (home / "fmus").exists()


@pytest.mark.slow
def test_killing_a_worker_mid_sweep_still_records_every_point_once(dask_cluster, tmp_path, fmus):
    address, workers = dask_cluster
    gammas = [0.0, 0.15, 0.3, 0.45, 0.6, 0.75]
    spec = write(tmp_path, f'topology = "rdob1"\nstop_time = 0.3\n[grid]\n"cglp.gamma" = {gammas}\n'
                           f'"cglp.omega_f" = [{OMEGA_F[0]!r}, {OMEGA_F[1]!r}]\n', "big.toml")
    out = tmp_path / "big"
    journal = out / "points.jsonl"
    client_log = open(tmp_path / "client.log", "w")
    proc = _start([sys.executable, "-m", "orchestrator.cli", "sweep", str(spec), "--out", str(out),
                   "--scheduler", address, "--fmu-dir", fmu_dir(fmus), "--kind", "pythonfmu"], REPO, dict(os.environ),
                  client_log)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if journal.exists() and len(journal.read_text().splitlines()) >= 2:
                break
            time.sleep(0.02)
        done_at_kill = len(journal.read_text().splitlines())
        victim = workers[0][0]
        os.killpg(victim.pid, signal.SIGKILL)
        victim.wait(timeout=10)
        assert 2 <= done_at_kill < 12                  # killed in the middle
        assert proc.wait(timeout=180) == 0, (tmp_path / "client.log").read_text()
    finally:
        _stop(proc)
        client_log.close()
    rows = rows_of(out)
    assert len(rows) == 12 and len({r["point_id"] for r in rows}) == 12
    assert all(r["status"] != "failed" and r["error"] is None for r in rows)
    assert all(r["attempts"] in (1, 2) for r in rows)      # 2: started on the killed worker, rerun
    lines = [json.loads(line) for line in journal.read_text().splitlines()]
    assert len(lines) == 12 and len({line["point_id"] for line in lines}) == 12        # recorded once


def _refuse_constant(name):
    raise ValueError(f"{name} is not JSON")


@pytest.mark.slow
def test_every_json_of_a_sweep_is_strict_also_with_too_short_points(tmp_path, fmus):
    """A point shorter than its metric window has null metrics: points.jsonl and sweep.json still
    parse with a strict parser (no NaN or Infinity)."""
    spec = write(tmp_path, 'topology = "rdob1"\nstop_time = 0.05\n[grid]\n"cglp.gamma" = [0.0, 0.5]\n')
    out = tmp_path / "out"
    assert sweep_cli(spec, out, fmus, "--workers", "1") == 0
    lines = (out / "points.jsonl").read_text().splitlines()
    rows = [json.loads(line, parse_constant=_refuse_constant) for line in lines]
    assert len(rows) == 2 and {r["status"] for r in rows} == {"too-short"}
    assert all(r["rms_error_nm"] is None for r in rows)
    json.loads((out / "sweep.json").read_text(), parse_constant=_refuse_constant)


# --- batched: several points per task, a subset of the metrics ---------------------------
SUBSET = ["rms_error_nm", "overtone_power_nm2", "harmonics_nm2.2", "reset_count", "max_abs_u_p_v"]


def plain_run_metrics(tmp_path, native_fmu_dir, gamma, omega_f):
    """The metrics of `rdob run --native` of one point, as its <run>.json has them."""
    out = tmp_path / f"plain-{gamma}-{omega_f}"
    assert main(["run", "--topology", "rdob1", "--stop-time", "0.2", "--native", "--fmu-dir", str(native_fmu_dir),
                 "--set", f"cglp.gamma={gamma!r}", "--set", f"cglp.omega_f={omega_f!r}", "--name", "rdob1",
                 "--out", str(out)]) == 0
    return json.loads((out / "rdob1.json").read_text())["metrics"]


@pytest.mark.slow
def test_batched_sweep_of_some_metrics_equals_plain_runs_bit_for_bit(tmp_path, native_fmu_dir, monkeypatch, capsys):
    """6 native points on 1 worker in tasks of 3 (TASKS_PER_WORKER = 2), 5 of the metrics: each row holds
    exactly the bits of `rdob run` of its point (which computes every metric), the table only those
    metric columns, the journal says the harmonic fit ran and the periodogram did not. A rerun asking
    for a metric the points lack runs them again, and then has its bits too."""
    from orchestrator.sweep import runner
    monkeypatch.setattr(runner, "TASKS_PER_WORKER", 2)
    text = SPEC_3X2.replace('stop_time = 0.2\n', 'stop_time = 0.2\nnative = true\nmetrics = %s\n' % json.dumps(SUBSET))
    spec, out = write(tmp_path, text), tmp_path / "out"
    command = ["sweep", str(spec), "--out", str(out), "--fmu-dir", str(native_fmu_dir), "--workers", "1"]
    assert main(command) == 0
    assert json.loads((out / "sweep.json").read_text())["timing"]["points_per_task"] == 3
    rows = rows_of(out)
    assert [n for n in rows[0] if n in METRICS or n.startswith("harmonics")] == SUBSET
    plain = {(g, w): plain_run_metrics(tmp_path, native_fmu_dir, g, w) for g in GAMMAS for w in OMEGA_F}
    for r in rows:
        expected = plain[r["cglp.gamma"], r["cglp.omega_f"]]
        assert r["status"] == "ok" and r["attempts"] == 1
        for key in SUBSET:
            value = expected["harmonics_nm2"]["2"] if key == "harmonics_nm2.2" else expected[key]
            assert r[key] == value and type(r[key]) is type(value), key         # the same bits
    journal = [json.loads(line) for line in (out / "points.jsonl").read_text().splitlines()]
    assert all("harmonics_nm2" in j["metrics"] and "error_energy_above_200hz_nm2" not in j["metrics"]
               and j["error_energy_above_200hz_nm2"] is None for j in journal)
    write(tmp_path, text.replace('"max_abs_u_p_v"', '"max_abs_u_p_v", "error_energy_above_200hz_nm2"'))
    capsys.readouterr()
    assert main(command) == 0
    assert "0 already done, 6 run" in capsys.readouterr().out
    for r in rows_of(out):
        expected = plain[r["cglp.gamma"], r["cglp.omega_f"]]
        assert r["error_energy_above_200hz_nm2"] == expected["error_energy_above_200hz_nm2"]
        assert r["rms_error_nm"] == expected["rms_error_nm"]


def test_chunks_give_every_worker_some_tasks():
    from orchestrator.sweep.runner import CHUNK_MAX, TASKS_PER_WORKER, chunk_size
    assert chunk_size(6, 2) == 1 and chunk_size(40, 2) == 5 and chunk_size(1, 8) == 1
    assert chunk_size(100_000, 2) == CHUNK_MAX and chunk_size(2 * TASKS_PER_WORKER * 7, 2) == 7
