"""The report's frequency-domain numbers do not depend on the BLAS kernel.

The describing functions, the loops' frequency responses and eq. resetstab's eigenvalues pass
through LAPACK, whose last bits follow OPENBLAS_CORETYPE. The loops' responses are solved by
orchestrator.report.linear_model.solve_each (no BLAS); what still goes through LAPACK is stored
to the digits no kernel changes (orchestrator.report.common.kernel_independent). Here the same
sections run under two OpenBLAS kernels in fresh interpreters, and every stored and printed
number must be the same string."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers import KERNELS, blas_kernel

from orchestrator.report import linear_model

SECTIONS = """
import json, sys, tempfile
from pathlib import Path
from components.packaging.files import strict_json
from orchestrator.report import describing, intro_example, piezo_design, stability
from orchestrator.topologies import PARTIAL_RESET_SETTINGS
out, summary, printed = Path(tempfile.mkdtemp()), {}, []
for module in (describing, intro_example, piezo_design):
    section = module.section(out)
    summary.update(section.summary)
    printed += [c.ours for c in section.claims] + list(section.notes)
results = {}
for config in ("rdob1", "rdob2"):
    results[config] = {"published": stability.analyse(config),
                       "partial reset": stability.analyse(config, PARTIAL_RESET_SETTINGS[config]["cglp"])}
    for setting, r in results[config].items():
        entry = stability._entry(r)
        summary[f"stability/{config}/{setting}"] = entry
        printed += [stability._residual(entry[k]) for k in ("reset_excess", "discrete_reset_excess")]
        printed += [f"{r[k]['max']:.4g} at {r[k]['f_max_hz']:.4g} Hz, base {r[k]['base']:.4g}"
                    for k in ("continuous", "discrete")]
printed.append(stability._where_the_maximum_sits(results))
print(strict_json({"summary": summary, "printed": printed}))
"""


def _run(env):
    proc = subprocess.run([sys.executable, "-c", SECTIONS], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.slow
def test_frequency_domain_sections_are_the_same_under_two_blas_kernels():
    here = blas_kernel(dict(os.environ))
    other = next((k for k in KERNELS if blas_kernel({**os.environ, "OPENBLAS_CORETYPE": k}) not in (None, here)), None)
    if other is None:
        pytest.skip(f"this OpenBLAS runs no kernel other than {here}")
    ours, theirs = _run(dict(os.environ)), _run({**os.environ, "OPENBLAS_CORETYPE": other})
    for key in ours["summary"]:
        assert ours["summary"][key] == theirs["summary"][key], f"{key}: {here} vs {other}"
    for a, b in zip(ours["printed"], theirs["printed"]):
        assert a == b, f"{here} vs {other}"
    assert len(ours["printed"]) == len(theirs["printed"])


def test_solve_each_agrees_with_lapack():
    """The fixed-order elimination against numpy.linalg.solve (LAPACK) on well-conditioned complex
    systems, including ones whose first pivot is zero (pivoting needed)."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(40, 9, 9)) + 1j * rng.normal(size=(40, 9, 9)) + 6.0 * np.eye(9)
    A[:, 0, 0] = 0.0
    b = rng.normal(size=(40, 9)) + 1j * rng.normal(size=(40, 9))
    x = linear_model.solve_each(A, b)
    np.testing.assert_allclose(x, np.linalg.solve(A, b[..., None])[..., 0], rtol=1e-13, atol=1e-14)


def test_residual_at_rounding_level_is_printed_as_a_bound():
    from orchestrator.report import common, stability
    assert stability._residual(common.kernel_independent({"r": 8.99e-13}, residuals=("r",))["r"]) == "below 1e-9"
    assert stability._residual(0.0029157611) == "0.00292"
    assert common.kernel_independent({"p": 19340.04513059108, "x": 2.2508826657162992}, peaks=("p",)) == \
        {"p": 19340.0, "x": 2.250882666}
