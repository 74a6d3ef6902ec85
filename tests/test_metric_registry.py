"""The metric registry (orchestrator.observer.metrics): one entry per metric, and everything else from it.

Shown here:
1. A throw-away topology with two CgLps, each driven by its own sine and neither reset count recorded,
   counts each one's resets: the strict sign changes of its input's samples (the CgLp rule of
   tests/test_fmu_numerics.py), and the half periods of each sine in closed form; reset_count is their sum.
   The streamed run gives the same, and its data file holds only the recorded columns.
2. Adding a metric is one entry: a metric appended to REGISTRY (the mean of e after settling) comes out of
   orchestrator.run, equal to numpy's mean of the returned e, and is in the printed table and the labels.
3. The lists that name metrics are the registry's: the sweep spec's columns, the figures' labels, the
   printed table's headings and the JSON's keys, in the registry's order.
4. A point of a sweep whose spec names no metrics (rdob1, 0.5 s, native) equals a plain `rdob run`
   of it, bit for bit, in every metric column.
"""
import json
import math

import numpy as np
import pytest

from orchestrator import run
from orchestrator.cli import main
from orchestrator.observer import metrics as registry
from orchestrator.observer.outcome import SETTLE_S
from orchestrator.sweep import figures, spec
from orchestrator.topologies import TOPOLOGIES, Block, Topology
from components.model import paper

F_A, F_B = 23.0, 37.0          # no zero crossing of either sine falls on the 0.1 ms grid before STOP
STOP = 0.45


def two_cglps() -> Topology:
    """Two CgLps, each on its own sine; their reset counts are not among the recorded signals."""
    cglp = {**paper.CGLP_CONFIG1, "alpha": paper.CGLP_ALPHA, "gamma": 0.0}
    blocks = {"reference": Block("Reference"), "ref_b": Block("Reference", {"frequency": F_B, "amplitude": 0.5}),
              "cglp": Block("CgLp", cglp), "cglp_b": Block("CgLp", cglp), "plant": Block("PiezoPlant")}
    return Topology("two_cglps", "two CgLps, each on its own sine (and the plant every experiment sets)", blocks,
                    (("reference.y", "cglp.u"), ("ref_b.y", "cglp_b.u"), ("ref_b.y", "plant.u")),
                    {"r": "reference.y", "y": "plant.y", "e": None, "u": "ref_b.y", "u_p": "ref_b.y", "d_hat": None,
                     "displacement": "plant.displacement"})


def sign_changes(x):
    """Resets of a CgLp fed the samples x: the strict sign changes, a zero being no sign."""
    signs = np.sign(x[x != 0])
    return int(np.count_nonzero(signs[1:] != signs[:-1]))


@pytest.fixture
def two(monkeypatch):
    monkeypatch.setitem(TOPOLOGIES, "two_cglps", two_cglps)
    return "two_cglps"


def test_a_topology_with_two_cglps_counts_each_ones_resets(two, native_fmu_dir, tmp_path):
    result = run(two, stop_time=STOP, ref_freq=F_A, native=True, fmu_dir=str(native_fmu_dir))
    r, u = result.signals["r"], result.signals["u"]
    closed_form = {"cglp": math.floor(2 * F_A * STOP), "cglp_b": math.floor(2 * F_B * STOP)}
    print(f"resets {result.metrics['reset_counts']}, sign changes {sign_changes(r)}, {sign_changes(u)}, "
          f"half periods {closed_form}")
    assert result.metrics["reset_counts"] == {"cglp": sign_changes(r), "cglp_b": sign_changes(u)} == closed_form
    assert result.metrics["reset_count"] == closed_form["cglp"] + closed_form["cglp_b"]
    streamed = run(two, stop_time=STOP, ref_freq=F_A, native=True, fmu_dir=str(native_fmu_dir),
                   out=str(tmp_path), data_format="csv")
    assert streamed.metrics["reset_counts"] == closed_form
    header = (tmp_path / "two_cglps.csv").read_text().splitlines()[0]
    assert header == "time,r,y,e,u,u_p,d_hat,displacement"          # the metrics' ports are not recorded
    record = json.loads((tmp_path / "two_cglps.json").read_text())
    assert record["metrics"]["reset_counts"] == closed_form


def test_a_topology_with_one_cglp_has_no_per_instance_counts(native_fmu_dir):
    result = run("rdob1", stop_time=0.2, native=True, fmu_dir=str(native_fmu_dir))
    assert "reset_counts" not in result.metrics and result.metrics["reset_count"] > 0
    assert "reset_count" not in run("dob", stop_time=0.2, native=True, fmu_dir=str(native_fmu_dir)).metrics


def test_adding_a_metric_is_one_entry(monkeypatch, native_fmu_dir, capsys, tmp_path):
    mean = registry.Metric("mean_error_nm", "nm", "mean tracking error [nm]", frozenset({"e"}),
                           lambda o: float(np.mean(o.error.e_nm)), heading="mean e [nm]", fmt=".3f")
    monkeypatch.setattr(registry, "REGISTRY", registry.REGISTRY + (mean,))
    monkeypatch.setitem(registry.BY_NAME, mean.name, mean)
    result = run("rdob1", stop_time=0.2, native=True, fmu_dir=str(native_fmu_dir))
    t, e = result.signals["time"], result.signals["e"]
    expected = np.mean(e[t >= SETTLE_S]) * 1e3 / paper.SENSOR_GAIN
    assert result.metrics["mean_error_nm"] == pytest.approx(expected, rel=1e-12)
    assert list(result.metrics)[-1] == "mean_error_nm"
    assert run("rdob1", stop_time=0.2, native=True, fmu_dir=str(native_fmu_dir),
               metrics=["mean_error_nm"]).metrics["mean_error_nm"] == result.metrics["mean_error_nm"]
    assert ("mean e [nm]", "mean_error_nm", ".3f") in registry.table()
    assert figures.metric_label("mean_error_nm") == "mean tracking error [nm]"
    capsys.readouterr()
    assert main(["run", "--native", "--topology", "rdob1", "--stop-time", "0.2", "--fmu-dir",
                 str(native_fmu_dir), "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("topology"))
    head, row = lines[head], lines[head + 1]
    assert "mean e [nm]" in head and f"{result.metrics['mean_error_nm']:.3f}" in row


def test_an_unknown_metric_is_one_line(native_fmu_dir):
    with pytest.raises(ValueError, match="^unknown metric 'rms' "):
        run("rdob1", stop_time=0.2, native=True, fmu_dir=str(native_fmu_dir), metrics=["rms"])


def test_the_lists_of_metrics_are_the_registrys():
    names = [m.name for m in registry.REGISTRY]
    assert len(set(names)) == len(names)
    for m in registry.REGISTRY:
        assert m.needs and m.needs <= set(registry.SIGNALS) | set(registry.ANALYSES), m.name
        assert m.label and (m.unit is None or isinstance(m.unit, str)), m.name
    fixed = [c for m in registry.REGISTRY for c in m.columns()]
    assert list(spec.METRICS) == fixed
    assert spec.ALL_METRICS == spec.METRICS + ("harmonics_nm2", "reset_counts")
    assert [h for h, _, _ in registry.table()] == ["RMS e [nm]", "max|e| [nm]", "E<200Hz [nm2]", "E>200Hz [nm2]",
                                                  "resets", "clip [%]", "max|u_p| [V]", "largest signal [V]"]
    assert figures.metric_label("reset_count") == "number of resets"
    assert figures.metric_label("harmonics_nm2.3") == "tracking error power at harmonic 3 of the reference [nm²]"
    assert figures.metric_label("reset_counts.cglp_b") == "number of resets of cglp_b"
    assert figures.metric_label("largest_internal_value_v") == "largest internal signal [V]"
    assert figures.metric_label("wall_time") == "wall time per point [s]"
    parsed = spec.parse({"topology": "rdob1", "metrics": ["largest_internal", "reset_counts.cglp", "harmonics_nm2.2"]})
    assert parsed.metrics == ("largest_internal_signal", "largest_internal_value_v", "largest_internal_time_s",
                              "reset_counts.cglp", "harmonics_nm2.2")
    with pytest.raises(spec.SpecError, match="^metrics: unknown metric 'harmonics_nm2.0'"):
        spec.parse({"metrics": ["harmonics_nm2.0"]})


def test_the_json_holds_the_registrys_metrics_in_its_order(native_fmu_dir, tmp_path):
    result = run("rdob1", stop_time=0.2, native=True, fmu_dir=str(native_fmu_dir), out=str(tmp_path))
    record = json.loads((tmp_path / "rdob1.json").read_text())
    expected = [m.name for m in registry.REGISTRY if m.applies(TOPOLOGIES["rdob1"]())]
    assert list(result.metrics) == expected and set(record["metrics"]) == set(expected)   # the file sorts its keys


@pytest.mark.slow
def test_a_point_of_an_every_metric_sweep_equals_a_plain_run_of_it(tmp_path, native_fmu_dir):
    """rdob1, 0.5 s, native, a spec naming no metrics, two points on one worker; each row's every metric
    column holds the bits of `rdob run` of its point (its <run>.json)."""
    from orchestrator.sweep.runner import read_table
    gammas = (0.3, 0.9)
    (tmp_path / "spec.toml").write_text(f'topology = "rdob1"\nstop_time = 0.5\nnative = true\n'
                                        f'[grid]\n"cglp.gamma" = [{gammas[0]!r}, {gammas[1]!r}]\n')
    out = tmp_path / "sweep"
    assert main(["sweep", str(tmp_path / "spec.toml"), "--out", str(out), "--fmu-dir", str(native_fmu_dir),
                 "--workers", "1"]) == 0
    table = read_table(out / "results.parquet")
    rows = [dict(zip(table, values)) for values in zip(*table.values())]
    for row in rows:
        plain = tmp_path / f"plain-{row['cglp.gamma']}"
        assert main(["run", "--topology", "rdob1", "--stop-time", "0.5", "--native", "--fmu-dir",
                     str(native_fmu_dir), "--set", f"cglp.gamma={row['cglp.gamma']!r}", "--out", str(plain)]) == 0
        expected = registry.as_columns(json.loads((plain / "rdob1.json").read_text())["metrics"])
        assert len(expected) > 150                                     # the harmonics are there
        for column, value in expected.items():
            assert row[column] == value, column
        assert {c for c in row if registry.owner(c) is not None} == set(expected)


@pytest.mark.parametrize("n, f0", [(4001, 30.0), (2000, 47.3), (12001, 12.0), (1020, 30.0), (6000, 8.0)])
def test_the_compiled_harmonic_fit_gives_the_numpy_fits_bits(n, f0):
    """fit_kernel.c against the numpy code it replaces (results.harmonic_fit, compiled=False): the same
    powers and removed power to the bit, on errors spanning 12 decades; and the fit itself against the
    closed form: a sum of harmonics, a constant and nothing else is recovered to 1e-9."""
    from orchestrator.observer import kernel, results
    if kernel.library() is None:
        pytest.skip("no C compiler")
    rng = np.random.default_rng(n)
    e = rng.standard_normal(n) * 10.0 ** rng.uniform(-6, 6, n)
    for signal in (e, np.cumsum(e)):
        assert results.harmonic_fit(signal, 1e-4, f0, compiled=True) == results.harmonic_fit(signal, 1e-4, f0,
                                                                                             compiled=False)
    t = np.arange(n) * 1e-4
    amplitudes = {1: 3.0, 2: 0.5, 7: 1e-3}
    sines = 0.25 + sum(a * np.sin(2 * np.pi * k * f0 * t + k) for k, a in amplitudes.items())
    powers, _ = results.harmonic_fit(sines, 1e-4, f0, compiled=True)
    for k, p in powers.items():
        assert p == pytest.approx(amplitudes.get(k, 0.0) ** 2 / 2, rel=1e-9, abs=1e-18), k
