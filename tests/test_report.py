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
                           "--fmu-dir", str(fmu_dir), "--kind", "pythonfmu"], capture_output=True, text=True,
                          timeout=1800)
    return out, proc, time.perf_counter() - started


@pytest.mark.slow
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


@pytest.mark.slow
def test_report_readme_has_the_table_and_embeds_every_figure(report):
    out, _, _ = report
    text = (out / "README.md").read_text()
    assert "| paper § | paper's claim | paper | this project | verdict | how / why |" in text
    rows = [line for line in text.splitlines() if line.startswith("| ") and "**" in line]
    assert len(rows) >= 20
    assert all(re.search(r"\*\*(holds|does not hold|not comparable)\*\*", r) for r in rows)
    images = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", text)
    assert len(images) >= 10
    for name in images:
        assert (out / name).exists()
    assert sorted(p.name for p in out.glob("*.png")) == sorted(set(images))


@pytest.mark.slow
def test_report_numbers_follow_their_inputs(report, tmp_path, monkeypatch, native_fmu_dir):
    """No number is typed in: change an input and the summary's number moves
    (another CgLp corner for item 2, another noise seed for item 6; the section co-simulates on the native FMUs,
    its default kind: the session's, not a build of its own into the pythonfmu folder)."""
    import functools

    from components.model.cglp import CgLp
    from orchestrator.report import experiment
    out, _, _ = report
    before = json.loads((out / "summary.json").read_text())
    monkeypatch.setattr(describing, "CgLp", functools.partial(CgLp, omega_r=2 * np.pi * 120.0))
    moved = describing.section(tmp_path).summary["describing_function"]["cglp_config1_phase_228hz_deg"]
    assert abs(moved - before["describing_function"]["cglp_config1_phase_228hz_deg"]) > 1.0
    monkeypatch.setattr(experiment, "run", functools.partial(experiment.run, seed=7))
    monkeypatch.setattr(experiment, "cosimulate", functools.partial(experiment.cosimulate, seed=7))
    piezo = experiment.section(tmp_path, fmu_dir=native_fmu_dir).summary["piezo"]
    assert piezo["dob"]["rms_error"] != before["piezo"]["dob"]["rms_error"]
    assert piezo["dob"]["rms_error"] == pytest.approx(before["piezo"]["dob"]["rms_error"], rel=0.05)


@pytest.mark.slow
def test_docs_report_shows_the_outcome_table_the_report_computes(report):
    """The stability table of docs/report.md is the report's, row for row."""
    from pathlib import Path
    out, _, _ = report
    table = [line for line in (out / "README.md").read_text().splitlines() if line.startswith("| rdob")]
    page = (Path(__file__).resolve().parent.parent / "docs" / "report.md").read_text()
    shown = page.split("<!-- report-outcome-table -->")[1].strip().split("\n\n")[0].splitlines()
    assert len(table) == 6 and shown[2:] == table


@pytest.mark.slow
def test_docs_report_shows_the_beats_dob_table_and_answer_the_report_computes(report):
    """The section 'What makes RDOB-1 and RDOB-2 beat the DOB, if
    anything' is regenerated by rdob report, and the table and answer of docs/report.md are its, row for row."""
    from pathlib import Path

    from orchestrator.report.what_beats_dob import ANSWER_MARK, LOOPS, MODELS, table_lines
    out, _, _ = report
    text = (out / "README.md").read_text()
    assert "## What makes RDOB-1 and RDOB-2 beat the DOB, if anything" in text
    summary = json.loads((out / "summary.json").read_text())["beats_dob"]
    rows = summary["rows"]
    assert len(rows) == 10 * len(LOOPS) and set(summary["dob"]) == set(MODELS)
    for r in rows:      # the verdict is computed from the row's own numbers
        assert r["beats_dob"] == (r["status"] == "ok" and r["above_200hz_nm2"] < r["dob_above_200hz_nm2"])
        assert r["dob_above_200hz_nm2"] == summary["dob"][r["model"]]["above_200hz_nm2"]
        assert r["command"].startswith(f"rdob run --topology {r['loop']}")
    assert summary["any_beats_dob"] == any(r["beats_dob"] for r in rows)
    table = table_lines(text)
    assert len(table) == 2 + len(MODELS) + len(rows)
    page = (Path(__file__).resolve().parent.parent / "docs" / "report.md").read_text()
    assert table_lines(page) == table
    assert "**Answer.** " + summary["answer"] in text
    assert page.split(ANSWER_MARK)[1].strip().split("\n\n")[0] == summary["answer"]
    assert (out / "fig_what_beats_dob.png").stat().st_size > 10_000


def _refuse_constant(name):
    raise ValueError(f"{name} is not JSON")


@pytest.mark.slow
def test_report_summary_is_strict_json_and_its_legends_name_the_runs_shown(report):
    """The CPSD and closed-loop hysteresis figures show the RDOBs in their partial-reset settings:
    their legends name those variants (rdob1-gamma0.9, not rdob1), with each run's own numbers."""
    from orchestrator.topologies import PARTIAL_RESET_SETTINGS, variant_name
    out, _, _ = report
    summary = json.loads((out / "summary.json").read_text(), parse_constant=_refuse_constant)
    legends, piezo = summary["figure_legends"], summary["piezo"]
    shown = {"fig_set_1_CPSD.png": ("dob", "rdob1", "rdob2"), "fig_hyst4a_closedloop.png": ("dob", "rdob1", "rdob2"),
             "fig_CPSD2_hinf_dob.png": ("hinf", "dob")}
    for figure, loops in shown.items():
        names = [text.split(" ")[0].rstrip(":") for text in legends[figure]]
        for loop in loops:
            settings = PARTIAL_RESET_SETTINGS.get(loop)
            name = variant_name(loop, settings) if settings else loop
            assert name in names, (figure, legends[figure])
        assert not {"rdob1", "rdob2"} & set(names), (figure, legends[figure])
    for loop in ("dob", "rdob1", "rdob2"):
        settings = PARTIAL_RESET_SETTINGS.get(loop)
        name = variant_name(loop, settings) if settings else loop
        opening = f"{name} (opening {1e3 * piezo[loop]['hysteresis_loop_width_um']:.1f} nm)"
        assert opening in legends["fig_hyst4a_closedloop.png"]


ANALYSIS = """
import importlib, json, sys
from pathlib import Path
from components.packaging.files import strict_json
out, fmu_dir, summary, claims = Path(sys.argv[1]), sys.argv[2], {}, []
for name in ("describing", "intro_example", "piezo_design", "stability"):
    module = importlib.import_module("orchestrator.report." + name)
    section = module.section(out, fmu_dir=fmu_dir) if name == "stability" else module.section(out)
    summary.update(section.summary)
    claims += [c.ours for c in section.claims]
print(strict_json({"summary": summary, "claims": claims}))
"""


def _close(ours, theirs, rel, where=""):
    """ours == theirs for every string, bool and int, and to ``rel`` for every float."""
    if isinstance(theirs, dict):
        assert ours.keys() == theirs.keys(), where
        for k in theirs:
            _close(ours[k], theirs[k], rel, f"{where}.{k}")
    elif isinstance(theirs, list):
        assert len(ours) == len(theirs), where
        for i, (a, b) in enumerate(zip(ours, theirs)):
            _close(a, b, rel, f"{where}[{i}]")
    elif isinstance(theirs, float):
        # abs: quantities that are rounding noise (~1e-12)
        assert ours == pytest.approx(theirs, rel=rel, abs=1e-9), where
    else:
        assert ours == theirs, where


@pytest.mark.slow
def test_report_analysis_is_the_same_under_another_blas_kernel(report, fmus, tmp_path):
    """The analysis sections (describing functions, the introductory example, the piezo designs'
    frequency responses, stability) go through LAPACK, whose last bits follow the BLAS kernel:
    under another OpenBLAS kernel every number the report prints is the same, and summary.json's
    agree to 1e-6 relative, or 1e-9 absolute for quantities at rounding level (an optimiser's
    location of a flat peak moves by ~1e-7 with the last bits)."""
    import os
    from helpers import KERNELS, blas_kernel
    out, _, _ = report
    here = blas_kernel(dict(os.environ))
    other = next((k for k in KERNELS if blas_kernel({**os.environ, "OPENBLAS_CORETYPE": k}) not in (None, here)), None)
    assert other, f"no OpenBLAS kernel other than {here}"
    proc = subprocess.run([sys.executable, "-c", ANALYSIS, str(tmp_path), str(next(iter(fmus.values())).parent)],
                          capture_output=True, text=True, timeout=600, env={**os.environ, "OPENBLAS_CORETYPE": other})
    assert proc.returncode == 0, proc.stderr
    theirs = json.loads(proc.stdout)
    ours = json.loads((out / "summary.json").read_text())
    for key, value in theirs["summary"].items():
        _close(ours[key], value, 1e-6, key)
    text = (out / "README.md").read_text()
    for claim in theirs["claims"]:
        assert f"| {claim.replace('|', chr(92) + '|')} |" in text, claim
