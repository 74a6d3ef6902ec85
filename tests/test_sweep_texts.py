"""What a sweep's client and workers no longer compute twice, held against the libraries that define the result:
the tables are written from the journal's float texts and its index (Journal.summary, Journal.rows' texts), and
must say what the json module reads from points.jsonl, the csv module writes for it and pyarrow stores of it;
the harmonic powers are summed on Python floats, each operation rounded once (no libm pow); a filter's coefficients
are checked once per process, and a filter must still run as scipy's lfilter and refuse what it refused."""
import csv
import json
import math
from fractions import Fraction

import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy import signal

from components.model.lti import DiscreteTF
from orchestrator import experiment
from orchestrator.observer import metrics
from orchestrator.observer.results import harmonic_power
from orchestrator.sweep import runner, spec

SPEC = {"topology": "rdob1", "stop_time": 0.5, "native": True, "grid": {"cglp.gamma": [0.0, 0.1, 0.2, 0.3, 0.4]}}
AWKWARD = [0.1, -0.0, 1e16, 1e-16, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 1 / 3, 123456789.0,
           float("nan"), float("inf"), 3.0]
"""Floats whose shortest text is not plain digits (exponents, subnormals, the extremes, -0) and non-finite ones."""


def _outcome(k):
    harmonics = {str(i): AWKWARD[(k + i) % len(AWKWARD)] for i in range(1, 8)}
    values = {"rms_error_nm": AWKWARD[k % len(AWKWARD)], "reset_count": k, "harmonics_nm2": harmonics,
              "largest_internal": {"signal": "u_p", "value_v": 0.5 + k, "time_s": None}}
    row = {"status": "ok", **metrics.as_columns(values), "wall_time": 1e-3 * k, "guid_CgLp": "{abc}",
           "metrics": list(values)}
    return {"row": row, "worker": "tcp://127.0.0.1:1"}


@pytest.fixture
def swept(tmp_path):
    """(spec, points, out folder, journal): a journal of every point but the last (not run) and the third (failed)."""
    sweep_spec = spec.parse(SPEC)
    todo = spec.points(sweep_spec, native=True)
    keep = ["topology", "status", "cglp.gamma", "rms_error_nm"]
    journal = runner.Journal(tmp_path / "points.jsonl", keep)
    with journal.appending() as append:
        for k, point in enumerate(todo[:-1]):
            outcome = {"error": "ValueError: refused", "worker": None} if k == 2 else _outcome(k)
            append(runner.journal_row(point, outcome, 1))
    return sweep_spec, todo, tmp_path, keep


def test_the_tables_say_what_json_reads_from_the_journal(swept):
    sweep_spec, todo, out, keep = swept
    journal = runner.Journal(out / "points.jsonl", keep)                 # as a rerun reads it back
    names, statuses, kept = runner.write_tables(out, sweep_spec, lambda: journal.rows(todo), keep,
                                                lambda: journal.rows(todo, texts=True), journal.summary(todo))
    lines = [json.loads(line) for line in (out / "points.jsonl").read_text().splitlines()]
    expected = lines + [runner.journal_row(todo[-1], {"error": "not run (sweep interrupted)"}, 0)]
    assert statuses == {"ok": 3, "failed": 2}
    assert kept == [{n: row.get(n) for n in keep} for row in expected]
    with open(out / "results.csv", newline="") as f:
        cells = list(csv.reader(f))
    assert cells[0] == names
    table = pq.read_table(out / "results.parquet").to_pydict()
    for i, row in enumerate(expected):
        for j, name in enumerate(names):
            value = row.get(name)
            text = "" if value is None else repr(value) if isinstance(value, float) else str(value)
            assert cells[i + 1][j] == text, (name, value)           # the csv module's cell of the json value
            stored = table[name][i]
            if isinstance(value, float):
                assert math.copysign(1.0, stored) == math.copysign(1.0, value) and stored == value, name
            elif isinstance(value, int) and not isinstance(value, bool) and isinstance(stored, float):
                assert stored == float(value), name
            else:
                assert stored == (None if value is None else value), name


def test_the_summary_is_what_a_pass_over_the_rows_finds(swept):
    sweep_spec, todo, out, keep = swept
    appended = runner.Journal(out / "points.jsonl", keep)
    with appended.appending() as append:                 # a rerun's line replaces the failed one
        append(runner.journal_row(todo[2], _outcome(2), 2))
    reread = runner.Journal(out / "points.jsonl", keep)
    rows = list(reread.rows(todo))
    shapes = list(dict.fromkeys((tuple(r), tuple(map(type, r.values()))) for r in rows))
    statuses = {s: sum(r["status"] == s for r in rows) for s in ("ok", "failed")}
    assert reread.summary(todo) == (shapes, statuses, [{n: r.get(n) for n in keep} for r in rows])
    assert statuses == {"ok": 4, "failed": 1}
    assert [r["rms_error_nm"] for r in rows[:4]] == [None if not math.isfinite(v) else v for v in AWKWARD[:4]]


def test_texts_are_the_json_floats_as_written(swept):
    _, todo, out, keep = swept
    journal = runner.Journal(out / "points.jsonl", keep)
    for number, text in zip(journal.rows(todo[:2]), journal.rows(todo[:2], texts=True)):
        assert list(number) == list(text)
        for key, value in number.items():
            if isinstance(value, float):
                assert text[key] == repr(value) and float(text[key]) == value
            else:
                assert text[key] == value


def test_a_harmonic_power_rounds_each_operation_once_whatever_the_libm():
    """(a^2 + b^2)/2 against exact rational arithmetic rounded after each operation: the nearest double of a^2
    and of b^2, of their sum, then the exact half; libm's pow is not asked."""
    rng = np.random.default_rng(7)
    for scale in (1e-150, 1e-5, 1.0, 3e4, 1e150):
        a, b = rng.standard_normal(2000) * scale, rng.standard_normal(2000) * scale
        for x, y in zip(a.tolist(), b.tolist()):
            exact = float(Fraction(float(Fraction(x) ** 2)) + Fraction(float(Fraction(y) ** 2))) / 2
            assert harmonic_power(x, y) == exact


def test_a_filter_checked_once_runs_as_lfilter_with_its_own_state():
    b, a = [0.2, 0.3, -0.1], [1.0, -0.5, 0.06]
    first, second = DiscreteTF(b, a), DiscreteTF(np.array(b), np.array(a))
    u = np.random.default_rng(3).standard_normal(200)
    y = [first.update(v) for v in u]
    np.testing.assert_allclose(y, signal.lfilter(b, a, u), rtol=1e-12, atol=1e-14)
    assert second.state == [0.0, 0.0] and second.update(1.0) == 0.2      # untouched by the first one's run
    for _ in range(2):                                                       # refused every time, not cached
        with pytest.raises(ValueError, match="unstable"):
            DiscreteTF([1.0], [1.0, -1.5])
    assert DiscreteTF([2.0, 0.0], [2, 0]).b == [1.0] and DiscreteTF([2.0, 0.0], [2, 0]).a == [1.0]


def test_keyed_columns_are_one_string_per_name_and_key():
    one, two = metrics.as_columns({"harmonics_nm2": {"1": 1.0, "2": 2.0}}), \
        metrics.as_columns({"harmonics_nm2": {"1": 3.0, "2": 4.0}})
    assert list(one) == ["harmonics_nm2.1", "harmonics_nm2.2"]
    assert all(x is y for x, y in zip(one, two))            # shared: a task's rows pickle their names once


def test_the_free_memory_is_read_again_within_seconds_for_a_large_run(monkeypatch):
    reads, now = [], [1000.0]
    monkeypatch.setattr(experiment, "available_memory", lambda: reads.append(now[0]) or 64 * 2 ** 30)
    monkeypatch.setattr(experiment.clock, "monotonic", lambda: now[0])
    monkeypatch.setattr(experiment, "_FREE", [])
    small, large = 10_000, 2_000_000           # steps: 1/64 of 64 GiB is 1 GiB, at 3 kB a step ~350 000 steps
    for t in (0.0, 2.0, 9.0):                 # a sweep's small points: one reading stands for 10 s
        now[0] = 1000.0 + t
        experiment.check_memory(1.0, small, 40, streamed=False)
    assert reads == [1000.0]
    for t in (9.5, 11.0):                     # a large run: a reading stands for 1 s only
        now[0] = 1000.0 + t
        experiment.check_memory(1.0, large, 40, streamed=False)
    assert reads == [1000.0, 1009.5, 1011.0]
