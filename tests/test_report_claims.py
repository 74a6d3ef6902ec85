"""One truth for each claim: the README's sentence on the CgLp gain says what the report computes
and judges ("CgLp: constant gain of one (0 dB)"), with the same criterion and numbers."""
import re
from pathlib import Path

import numpy as np
import pytest

from components.model import cglp, describing as df, paper
from orchestrator.report import describing
from orchestrator.report.common import FAILS, HOLDS

README = Path(__file__).resolve().parent.parent / "README.md"


@pytest.fixture(scope="module")
def claim(tmp_path_factory):
    s = describing.section(tmp_path_factory.mktemp("describing"))
    return next(c for c in s.claims if c.claim.startswith("CgLp: constant gain"))


def sentence():
    text = " ".join(README.read_text().split())
    return re.search(r"The CgLp gain is .*? Hz\.", text).group(0)


def test_the_readme_and_the_report_give_the_same_verdict_and_criterion(claim):
    said = sentence()
    assert claim.verdict in (HOLDS, FAILS)
    assert ("is not" in said) == (claim.verdict == FAILS), (said, claim.verdict)
    tolerance = float(re.search(r"within ([0-9.]+) dB of\s+0 dB", said).group(1))
    assert tolerance == describing.GAIN_TOLERANCE_DB
    assert f"within {describing.GAIN_TOLERANCE_DB:g} dB of 0 dB" in claim.why
    assert "ω_r to ω_f" in said and "omega_r..omega_f" in claim.claim


def test_the_readme_numbers_are_the_reports(claim):
    said = sentence()
    shown = re.findall(r"([0-9.]+) to ([0-9.]+) from ([0-9.]+) ?(k?Hz)? to ([0-9.]+) (k?Hz)", said)
    assert len(shown) == len(describing.CONFIG1_BANDS_HZ), said
    hz = {"Hz": 1.0, "kHz": 1e3}
    for (lo, hi, f0, u0, f1, u1), (b0, b1, g_lo, g_hi) in zip(shown, describing.config1_gains()):
        assert float(f0) * hz[u0 or u1] == pytest.approx(b0) and float(f1) * hz[u1] == pytest.approx(b1)
        assert (lo, hi) == (f"{g_lo:.2f}", f"{g_hi:.2f}")
        assert f"config-1 {lo} to {hi}" in claim.ours
    # the verdict follows from the numbers and the criterion
    limit = 10 ** (-describing.GAIN_TOLERANCE_DB / 20)
    assert (claim.verdict == FAILS) == any(g_lo < limit for _, _, g_lo, _ in describing.config1_gains())


def test_the_gain_dip_is_in_the_exact_steady_state_too():
    """The describing function's lowest config-1 gain between 30 and 500 Hz against the exact
    periodic steady state (piecewise simulation, independent of eq. eq:tf): both below 3 dB under 0 dB."""
    f = np.logspace(np.log10(30.0), np.log10(500.0), 400)
    A, B, C, D, A_rho = cglp.cglp_matrices(paper.CGLP_CONFIG1["omega_r"], paper.CGLP_CONFIG1["zeta_r"],
                                           paper.CGLP_CONFIG1["omega_f"], paper.CGLP_ALPHA)
    gain = np.abs(df.describing_function(2 * np.pi * f, A, B, C, D, A_rho)[0])
    f_min = f[np.argmin(gain)]
    exact = abs(df.steady_state_harmonics(2 * np.pi * f_min, A, B, C, D, A_rho, samples=40000)[0])
    assert exact == pytest.approx(gain.min(), rel=2e-4)
    assert exact < 10 ** (-3.0 / 20)
