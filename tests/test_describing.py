"""Describing functions (eq. eq:tf) against the paper's numbers and against
an exact simulation of the reset system's periodic steady state."""
import numpy as np
import pytest

from components.model import paper, describing
from components.model.cglp import CgLp, cglp_matrices, lead_tf, sore_matrices

CLEGG = ([[0.0]], [1.0], [1.0], 0.0, [[0.0]])


def phase(H):
    return np.degrees(np.angle(H))


def test_clegg_integrator_lags_38_1_degrees():
    H = describing.describing_function(np.logspace(-2, 3, 7), *CLEGG)[0]
    assert np.allclose(phase(H), -38.1, atol=0.06)            # paper section 3
    sim = describing.steady_state_harmonics(3.0, *CLEGG)[0]
    assert phase(sim) == pytest.approx(-38.146, abs=1e-3)


def test_sore_phase_advantage_tends_to_128_2_degrees():
    """Fig. fig:GFORE: SORE (zeta_r = 1) vs the linear second-order low-pass."""
    A, B, C, D = sore_matrices(1.0, 1.0)
    w = np.array([1e2, 1e3, 1e4])
    advantage = phase(describing.describing_function(w, A, B, C, D, np.zeros((2, 2)))[0]
                      * ((1j * w) ** 2 + 2j * w + 1))
    assert advantage[-1] == pytest.approx(128.2, abs=0.07)
    assert np.all(np.diff(advantage) > 0)                   # approaches the limit from below


@pytest.mark.parametrize("omega", [0.3, 1.0, 4.0, 30.0])
def test_sore_describing_function_and_hosidf_match_exact_steady_state(omega):
    A, B, C, D = sore_matrices(1.0, 0.7)
    H = describing.describing_function([omega], A, B, C, D, np.zeros((2, 2)), harmonics=(1, 3, 5))[:, 0]
    sim = describing.steady_state_harmonics(omega, A, B, C, D, np.zeros((2, 2)), harmonics=(1, 3, 5))
    assert np.allclose(H, sim, rtol=2e-5, atol=1e-9 * abs(H[0]))


@pytest.mark.parametrize("f", [30.0, 100.0, 228.0, 500.0])
def test_cglp_matrix_fraction_is_a_left_division(f):
    """eq. eq:tf is ambiguous for A_rho != 0; the simulated steady state decides.

    The left division (I + A_rho E)^-1 (I - A_rho) matches the simulation and
    equals L(jw) * DF_SORE(w), as it must since L is linear and downstream of
    R; the right division does not (33.6 deg instead of 79 deg at 228 Hz).
    """
    w = 2 * np.pi * f
    p = dict(paper.CGLP_CONFIG1, alpha=paper.CGLP_ALPHA)
    A, B, C, D, A_rho = cglp_matrices(**p)
    left = describing.describing_function([w], A, B, C, D, A_rho)[0, 0]
    sim = describing.steady_state_harmonics(w, A, B, C, D, A_rho, samples=40000)[0]
    assert abs(left / sim - 1) < 2e-4
    Ar, Br, Cr, Dr = sore_matrices(p["omega_r"], p["zeta_r"])
    num, den = lead_tf(**p)
    series = np.polyval(num, 1j * w) / np.polyval(den, 1j * w) * \
        describing.describing_function([w], Ar, Br, Cr, Dr, np.zeros((2, 2)))[0, 0]
    assert abs(left / series - 1) < 1e-9
    n = 4
    E = __import__("scipy.linalg").linalg.expm(A * np.pi / w)
    Aw = A / w
    right_theta = (2 / np.pi) * (np.eye(n) + E) @ (np.eye(n) - A_rho) @ \
        np.linalg.inv(np.eye(n) + A_rho @ E) @ np.linalg.inv(Aw @ Aw + np.eye(n))
    right = C @ np.linalg.solve(1j * w * np.eye(n) - A, (np.eye(n) + 1j * right_theta) @ B)
    if f >= 100:
        assert abs(right / sim - 1) > 0.02


def test_config1_cglp_leads_79_degrees_at_228_hz():
    """Section 5.4: 'CgLp compensates by almost 79 deg at omega_q', leaving 11 deg with Q."""
    lead = phase(CgLp().describing_function([2 * np.pi * 228.0])[0, 0])
    assert lead == pytest.approx(79.0, abs=0.5)
    assert -90.0 + lead == pytest.approx(-11.0, abs=0.5)


def test_cglp_maximum_lead_tends_to_128_degrees():
    """Section 3.4: 'up to 128.1 deg' for omega_f >> omega_r (zeta_r = 1)."""
    leads = []
    for ratio in (1e2, 1e3, 1e5):
        c = CgLp(omega_r=1.0, omega_f=ratio, zeta_r=1.0, Ts=1e-9)
        w = np.logspace(-1, np.log10(ratio), 600)
        leads.append(phase(c.describing_function(w)[0]).max())
    assert np.all(np.diff(leads) > 0)
    assert leads[-1] == pytest.approx(128.0, abs=1.0)
    assert leads[-1] < 128.2


def test_gamma_one_is_linear_and_hosidf_vanish():
    c = CgLp(gamma=1.0)
    w = 2 * np.pi * np.array([50.0, 228.0])
    H = c.describing_function(w, harmonics=(1, 3))
    A, B, C, D, _ = cglp_matrices(c.omega_r, c.zeta_r, c.omega_f, c.alpha)
    linear = np.array([C @ np.linalg.solve(1j * x * np.eye(4) - A, B) for x in w])
    assert np.allclose(H[0], linear, rtol=1e-12)
    assert np.allclose(H[1], 0.0)


@pytest.mark.parametrize("zeta", [0.3, 0.7, 1.0, 2.0])
@pytest.mark.parametrize("h", [1e-6, 3.7e-5, 1e-4, 5e-3])
def test_closed_form_sore_propagator_equals_expm(zeta, h):
    from components.model.cglp import ramp_propagator, sore_ramp_propagator
    A, B, _, _ = sore_matrices(2 * np.pi * 100, zeta)
    exact = ramp_propagator(A, B, h)
    fast = sore_ramp_propagator(tuple(map(tuple, A)), tuple(B), h)
    for e, f in zip(exact, fast):
        assert np.allclose(np.array(f), e, rtol=1e-10, atol=1e-12 * np.max(np.abs(e)))
