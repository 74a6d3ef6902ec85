"""Same inputs, same bits, on any machine: the derived coefficients against scipy's designs
and fixed to the bit, and whole `rdob run`s byte-identical under every BLAS kernel this
machine's OpenBLAS offers (and with numpy's AVX-512 kernels off where it has them)."""
import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import scipy.signal as sg

from components.model import cores, designs, paper
from components.model.lti import z_inverse
from orchestrator import topologies

KERNELS = ("Haswell", "Sandybridge", "Prescott", "SkylakeX", "Nehalem")
"""OPENBLAS_CORETYPE values to try; the test keeps those this machine's OpenBLAS really runs."""

COEFFICIENTS_SHA256 = "b6bc60fc6308118547b6fa81185369f587ffff2acd02723796f2e9b155234c5d"
"""sha256 of every derived coefficient (``coefficient_text``): a change of one bit anywhere fails."""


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


def coefficient_text():
    """Every coefficient derived for a topology or a default, as exact hex floats, one per line."""
    lines = []
    for name, make in topologies.TOPOLOGIES.items():
        for instance, block in sorted(make().blocks.items()):
            for key, value in sorted(block.parameters.items()):
                lines.append(f"{name}.{instance}.{key} {float(value).hex()}")
    for model, (b, a) in sorted(cores.DEFAULT_TF.items()):
        lines += [f"default {model} b {float(v).hex()}" for v in b] + [f"default {model} a {float(v).hex()}" for v in a]
    num, den = paper.plant_nominal()
    lines += [f"P_n {float(v).hex()}" for v in list(num) + list(den)]
    return "\n".join(lines) + "\n"


def test_the_derived_coefficients_have_fixed_bits():
    assert hashlib.sha256(coefficient_text().encode()).hexdigest() == COEFFICIENTS_SHA256


# --- whole runs under several BLAS kernels ----------------------------------------------------
def _probe(env):
    """The OpenBLAS kernel numpy runs under ``env`` (threadpoolctl), in a fresh interpreter."""
    code = ("import numpy, threadpoolctl; "
            "print(','.join(sorted({str(i.get('architecture')) for i in threadpoolctl.threadpool_info() "
            "if i.get('internal_api') == 'openblas'})))")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    return proc.stdout.strip() if proc.returncode == 0 else None


def _numpy_avx512_off(env):
    """``env`` with numpy's AVX-512 kernels disabled (its exp/log differ there), or None where
    this numpy or this CPU has none to disable."""
    code = ("import numpy._core._multiarray_umath as m; "
            "print(' '.join(f for f in m.__cpu_dispatch__ if f in ('X86_V4', 'AVX512_ICL', 'AVX512_SPR') "
            "and m.__cpu_features__.get(f)))")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    features = proc.stdout.strip() if proc.returncode == 0 else ""
    return {**env, "NPY_DISABLE_CPU_FEATURES": features} if features else None


@pytest.fixture(scope="module")
def environments():
    """{label: environment}: three distinct OpenBLAS kernels, the second with 2 BLAS threads and
    the third, where this numpy and CPU have them, with numpy's AVX-512 kernels off."""
    base = {k: v for k, v in os.environ.items() if not k.startswith(("OPENBLAS_", "NPY_"))}
    found = {}
    for kernel in KERNELS:
        arch = _probe({**base, "OPENBLAS_CORETYPE": kernel})
        if arch and arch not in found.values():
            found[kernel] = arch
        if len(found) == 3:
            break
    assert len(found) == 3, f"this machine's OpenBLAS ran only the kernels {found}"
    (k1, a1), (k2, a2), (k3, a3) = found.items()
    third = {**base, "OPENBLAS_CORETYPE": k3}
    off = _numpy_avx512_off(third)
    return {f"{k1} ({a1})": {**base, "OPENBLAS_CORETYPE": k1},
            f"{k2} ({a2}), 2 BLAS threads": {**base, "OPENBLAS_CORETYPE": k2, "OPENBLAS_NUM_THREADS": "2"},
            f"{k3} ({a3})" + (", numpy without AVX-512" if off else ""): off or third}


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
