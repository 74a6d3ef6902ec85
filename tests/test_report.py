"""`rdob report`: items 1-2 against the paper, and the whole report as a user gets it."""
import json
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from orchestrator.report import describing


def test_describing_function_section_reproduces_the_paper(tmp_path):
    s = describing.section(tmp_path)
    d = s.summary["describing_function"]
    assert d["clegg_phase_deg"] == pytest.approx(-38.1, abs=0.1)
    assert d["sore_phase_advantage_deg"] == pytest.approx(128.2, abs=0.1)
    assert d["cglp_config1_phase_228hz_deg"] == pytest.approx(79.0, abs=1.0)
    assert 127.0 < d["cglp_max_lead_deg"] < 128.2
    # the finding the paper does not quantify: config-1's reset harmonics exceed its first harmonic
    assert d["cglp_config1_h3_over_h1_228hz"] > 1 and d["cglp_config1_h5_over_h1_228hz"] > 1
    for name, _ in s.figures:
        assert (tmp_path / name).stat().st_size > 10_000


@pytest.fixture(scope="module")
def report(fmus, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    fmu_dir = next(iter(fmus.values())).parent
    started = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "report", "--out", str(out),
                           "--fmu-dir", str(fmu_dir)], capture_output=True, text=True, timeout=300)
    return out, proc, time.perf_counter() - started


def test_report_runs_and_writes_everything(report):
    out, proc, _ = report
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    d = summary["describing_function"]
    assert set(d) >= {"clegg_phase_deg", "sore_phase_advantage_deg", "cglp_config1_phase_228hz_deg",
                      "cglp_max_lead_deg"}
    i = summary["intro_example"]
    assert set(i) >= {"K", "crossover_rad_s", "peak_db"} and set(i["peak_db"]) == {"dob", "rdob1", "rdob2"}
    for cfg in ("rdob1", "rdob2"):
        assert set(summary["stability"][cfg]) >= {"max_abs_eig", "stable"}
        assert isinstance(summary["stability"][cfg]["stable"], bool)
    for topo in ("hinf", "dob", "rdob1", "rdob2"):
        p = summary["piezo"][topo]
        for key in ("rms_error", "error_energy_below_200hz", "error_energy_above_200hz", "hysteresis_loop_width_um"):
            assert np.isfinite(p[key]) and p[key] >= 0


def test_report_readme_has_the_table_and_embeds_every_figure(report):
    out, _, _ = report
    text = (out / "README.md").read_text()
    assert "| item | paper's claim | paper | this project | verdict | how / why |" in text
    rows = [line for line in text.splitlines() if line.startswith("| ") and "**" in line]
    assert len(rows) >= 20
    assert all(re.search(r"\*\*(holds|does not hold|not comparable)\*\*", r) for r in rows)
    images = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", text)
    assert len(images) >= 10
    for name in images:
        assert (out / name).exists()
    assert sorted(p.name for p in out.glob("*.png")) == sorted(set(images))


def test_report_numbers_follow_their_inputs(report, tmp_path, monkeypatch, fmus):
    """No number is typed in: change an input and the summary's number moves
    (another CgLp corner for item 2, another noise seed for item 6)."""
    import functools

    from components.cglp import CgLp
    from orchestrator.report import experiment
    out, _, _ = report
    before = json.loads((out / "summary.json").read_text())
    monkeypatch.setattr(describing, "CgLp", functools.partial(CgLp, omega_r=2 * np.pi * 120.0))
    moved = describing.section(tmp_path).summary["describing_function"]["cglp_config1_phase_228hz_deg"]
    assert abs(moved - before["describing_function"]["cglp_config1_phase_228hz_deg"]) > 1.0
    monkeypatch.setattr(experiment, "run", functools.partial(experiment.run, seed=7))
    monkeypatch.setattr(experiment, "cosimulate", functools.partial(experiment.cosimulate, seed=7))
    piezo = experiment.section(tmp_path, fmu_dir=next(iter(fmus.values())).parent).summary["piezo"]
    assert piezo["dob"]["rms_error"] != before["piezo"]["dob"]["rms_error"]
    assert piezo["dob"]["rms_error"] == pytest.approx(before["piezo"]["dob"]["rms_error"], rel=0.05)


def test_project_readme_shows_the_outcome_table_the_report_computes(report):
    """The README's stability table is the report's, row for row (README, 'Paper reproduction report')."""
    from pathlib import Path
    out, _, _ = report
    table = [line for line in (out / "README.md").read_text().splitlines() if line.startswith("| rdob")]
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    shown = readme.split("<!-- report-outcome-table -->")[1].strip().split("\n\n")[0].splitlines()
    assert len(table) == 6 and shown[2:] == table
