"""A sweep point that kills its worker, in a task with others: it alone is recorded failed, after two
attempts of its own, and the task's other points run to their results."""
import json
import textwrap

import pytest

from orchestrator.cli import main
from orchestrator.sweep.runner import read_table

POISON = 0.45
"""The cglp.gamma whose run ends its worker process (os._exit, as a crashing FMU would). The points run 0.05 s,
shorter than the metrics' window: their status is too-short, which is a result, not a failure."""


@pytest.mark.slow
def test_a_point_killing_its_worker_fails_alone_and_the_others_of_its_task_run(tmp_path, native_fmu_dir,
                                                                                monkeypatch):
    import dask

    from orchestrator.sweep import runner
    monkeypatch.setattr(runner, "TASKS_PER_WORKER", 1)          # 6 points on 2 workers: tasks of 3
    preload = tmp_path / "poison.py"
    preload.write_text(textwrap.dedent(f"""\
        import os
        from orchestrator import experiment
        if not hasattr(experiment, "unpoisoned_run"):         # a preload may run more than once a process
            experiment.unpoisoned_run = experiment.run
            def run(exp, **kwargs):
                if (exp.overrides or {{}}).get("cglp", {{}}).get("gamma") == {POISON!r}:
                    os._exit(3)
                return experiment.unpoisoned_run(exp, **kwargs)
            experiment.run = run
        """))
    spec = tmp_path / "spec.toml"
    spec.write_text('topology = "rdob1"\nstop_time = 0.05\nnative = true\nmetrics = ["rms_error_nm"]\n'
                    '[grid]\n"cglp.gamma" = [0.0, 0.15, 0.3, 0.45, 0.6, 0.75]\n')
    out = tmp_path / "out"
    with dask.config.set({"distributed.worker.preload": [str(preload)]}):
        code = main(["sweep", str(spec), "--out", str(out), "--fmu-dir", str(native_fmu_dir), "--workers", "2"])
    assert code == 1                                            # a point failed
    assert json.loads((out / "sweep.json").read_text())["timing"]["points_per_task"] == 3
    table = read_table(out / "results.parquet")
    rows = {g: dict(zip(table, values)) for g, values in zip(table["cglp.gamma"], zip(*table.values()))}
    assert sorted(rows) == [0.0, 0.15, 0.3, 0.45, 0.6, 0.75]
    bad = rows.pop(POISON)
    assert bad["status"] == "failed" and bad["attempts"] == 2 and bad["error"].startswith("worker lost")
    for gamma, row in rows.items():
        assert row["status"] == "too-short" and row["attempts"] == 1 and row["error"] is None, (gamma, row)
    lines = [json.loads(line) for line in (out / "points.jsonl").read_text().splitlines()]
    assert len(lines) == 6 and len({line["point_id"] for line in lines}) == 6     # each recorded once
