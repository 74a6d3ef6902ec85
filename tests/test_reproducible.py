"""Same inputs, same bits, on any machine: the derived coefficients against scipy's designs
and fixed to the bit, and whole `rdob run`s byte-identical under every BLAS kernel this
machine's OpenBLAS offers (and with numpy's AVX-512 kernels off where it has them)."""
import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest
import scipy.signal as sg

from components.model import cores, designs, paper
from components.model.lti import z_inverse
from orchestrator import topologies

COEFFICIENTS_SHA256 = {
    "hinf": "e53b23e49245f1c395fea645e630d7c5a9a1072c6d02952c9e14e19770e4d686",
    "dob": "36774649a754919dc26bd7ce68f790c0e8048c84a5ee37e353c469f2767feca8",
    "rdob1": "41957fefb7aad9bdfea0e8a949947ce9c83bbc20eb691a6674dfd5549434c1b3",
    "rdob2": "297a0529dc1de32acd826892a3ff5a5ef942732639a738e7c0804c2657bc341a",
    "openloop": "f05dd1b512524876d1273a0a805a1514d0df54f73ff23f91ec4e4cbdd368f58f",
    "defaults": "208e7c39e58ca62a1165487cfc1e40058ca7a279642ad4779aeff1dcfeae0449",
}
"""{topology (or DEFAULTS): sha256 of its derived coefficients (``coefficient_lines``)}: a change of one bit
anywhere fails, and a new topology adds its line (the failing test prints it)."""


def _rel(ours, ref):
    ours, ref = np.atleast_1d(np.asarray(ours, float)), np.atleast_1d(np.asarray(ref, float))
    assert ours.shape == ref.shape, (ours, ref)
    return float(np.max(np.abs(ours - ref)) / np.max(np.abs(ref)))


def _scipy_p_nd():
    """scipy's ZOH of eq. plantnominal: cont2discrete on the state space, then ss2tf with the
    input scaled by 1e4. Unscaled, ss2tf's numerator poly(A - B C) - poly(A) cancels four of its
    digits (P_nd's numerator is ~3e-4 against a denominator ~1): scipy's own tf route is 2.4e-11
    off the exact ZOH, ours 2e-15 (checked against 50-digit mpmath when this was written)."""
    num, den = np.polymul(paper.P_N_ZEROS[0], paper.P_N_GAIN), np.polymul(*paper.P_N_POLES)
    Ad, Bd, Cd, Dd, _ = sg.cont2discrete(sg.tf2ss(num, den), paper.TS, method="zoh")
    scale = 1e4
    n, d = sg.ss2tf(Ad, Bd * scale, Cd, Dd * scale)
    return np.trim_zeros(np.squeeze(n) / scale, "f"), d


def test_the_paper_polynomials_equal_numpy_polymul():
    for ours, factors, gain in ((paper.plant_nominal()[0], paper.P_N_ZEROS, paper.P_N_GAIN),
                                (paper.plant_nominal()[1], paper.P_N_POLES, 1.0),
                                (paper.hinf_controller()[0], paper.C_ZEROS, paper.C_GAIN),
                                (paper.hinf_controller()[1], paper.C_POLES, 1.0),
                                (paper.q_filter()[0], paper.Q_ZEROS, paper.Q_GAIN),
                                (paper.q_filter()[1], paper.Q_POLES, 1.0)):
        ref = gain * np.array([1.0])
        for f in factors:
            ref = np.polymul(ref, f)
        assert _rel(ours, ref) <= 1e-15


def test_the_derived_coefficients_equal_scipy_designs():
    """Each design of components.model.designs against the same algebra in numpy/scipy (<= 1e-12 relative)."""
    (nq, dq), (n1, d1) = paper.q_filter(), paper.q1_filter()
    npd, dpd = _scipy_p_nd()
    ours_n, ours_d = designs.p_nd()
    assert _rel(ours_n, npd) <= 1e-12 and _rel(ours_d, dpd) <= 1e-12
    expected = {
        "dob F": z_inverse(np.polymul(nq, dpd), np.polymul(dq, npd)),
        "dob F_b": z_inverse(-nq, dq),
        "rdob1 F": z_inverse(np.polymul(n1, dpd), np.polymul(np.polymul(d1, [1.0, 0.0]), npd)),
        "rdob1 F_b": z_inverse(-n1, np.polymul(d1, [1.0, 0.0])),
        "Q2'": z_inverse(np.polymul(np.polymul(nq, d1), [1.0, 0.0]), np.polymul(dq, n1)),
    }
    (f, fb), (f1, fb1) = designs.dob_estimator(), designs.rdob1_front()
    ours = {"dob F": f, "dob F_b": fb, "rdob1 F": f1, "rdob1 F_b": fb1, "Q2'": designs.q2_advanced()}
    for name, (b, a) in expected.items():
        assert _rel(ours[name][0], b) <= 1e-12, name
        assert _rel(ours[name][1], a) <= 1e-12, name
    # C = C_rest Q_co, with scipy's own product of the two
    (bq, aq), (br, ar) = designs.controller_split()
    bc, ac = z_inverse(*paper.hinf_controller())
    product_b, product_a = np.polymul(bq, br), np.polymul(aq, ar)
    assert _rel(np.trim_zeros(product_b, "b"), bc) <= 1e-12
    assert _rel(np.trim_zeros(product_a, "b"), ac) <= 1e-12


DEFAULTS = "defaults"
"""The pin of the FMUs' default coefficients and the nominal plant, beside one per topology."""


def coefficient_lines(name):
    """Every coefficient derived for topology ``name`` (or, for DEFAULTS, every default), as exact
    hex floats, one per line."""
    if name != DEFAULTS:
        return [f"{name}.{instance}.{key} {float(value).hex()}"
                for instance, block in sorted(topologies.TOPOLOGIES[name]().blocks.items())
                for key, value in sorted(block.parameters.items())]
    lines = []
    for model, (b, a) in sorted(cores.DEFAULT_TF.items()):
        lines += [f"default {model} b {float(v).hex()}" for v in b] + [f"default {model} a {float(v).hex()}" for v in a]
    num, den = paper.plant_nominal()
    return lines + [f"P_n {float(v).hex()}" for v in list(num) + list(den)]


@pytest.mark.parametrize("name", [*topologies.TOPOLOGIES, DEFAULTS])
def test_the_derived_coefficients_have_fixed_bits(name):
    digest = hashlib.sha256("".join(f"{line}\n" for line in coefficient_lines(name)).encode()).hexdigest()
    assert name in COEFFICIENTS_SHA256, (f"{name} has no pin: add the line  {name!r}: {digest!r},  to "
                                         "COEFFICIENTS_SHA256 in tests/test_reproducible.py")
    assert digest == COEFFICIENTS_SHA256[name], f"a coefficient of {name} changed: its sha256 is now {digest}"


def test_every_pin_belongs_to_a_topology():
    assert set(COEFFICIENTS_SHA256) <= {*topologies.TOPOLOGIES, DEFAULTS}


# --- whole runs under several BLAS kernels ----------------------------------------------------
def _main_job(env, out, native):
    """`rdob run` (every set-up of the main job), 0.3 s, seed 11: {file name: bytes}, the JSONs
    reduced to what the run computed (metrics, status, instances' parameters)."""
    command = [sys.executable, "-m", "orchestrator.cli", "run", "--stop-time", "0.3", "--seed", "11",
               "--out", str(out), "--fmu-dir", str(out.parent / "fmus")]      # the fmu_dir fixture's copy
    proc = subprocess.run(command + ["--kind", "native" if native else "pythonfmu"], env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    files = {}
    for path in sorted(out.iterdir()):
        if path.suffix == ".json":
            record = json.loads(path.read_text())
            files[path.name] = json.dumps({k: record[k] for k in ("metrics", "status", "instances")}, sort_keys=True)
        else:
            files[path.name] = path.read_bytes()
    return files


@pytest.mark.slow
@pytest.mark.parametrize("native", [False, True], ids=["pythonfmu", "native"])
def test_runs_are_byte_identical_under_every_blas_kernel(environments, fmu_dir, tmp_path, native):
    """The main job, rdob2 among it (saturated, chaotic: one ulp in a coefficient grows into another
    table row) and rdob1-gamma0.9: every CSV and CPSD file, metric and parameter, byte for byte."""
    runs = {label: _main_job(env, fmu_dir.parent / f"out{i}", native)
            for i, (label, env) in enumerate(environments.items())}
    (first_label, first), *others = runs.items()
    assert {"rdob2+seed=11.csv", "rdob1-gamma0.9+seed=11.csv", "rdob2+seed=11.json",
            "rdob1-gamma0.9+seed=11.cpsd.csv"} <= set(first)
    for label, files in others:
        assert files.keys() == first.keys()
        for name in first:
            assert files[name] == first[name], f"{name} under {label} differs from {first_label}"
