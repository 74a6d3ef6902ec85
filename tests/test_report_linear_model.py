"""The report's linear model of a loop with two reset elements: every CgLp's SORE
states enter A_rho with that CgLp's own gamma (eq. resetstab, eq. Arhocglp)."""
import numpy as np
import pytest
import scipy.signal as sg
from scipy.linalg import expm

from components.model import cglp, paper
from orchestrator.report import linear_model
from orchestrator.topologies import TOPOLOGIES, Block, Topology

GAMMAS = {"cglp_a": 0.3, "cglp_b": 0.7}
DESIGNS = {"cglp_a": paper.CGLP_CONFIG1, "cglp_b": paper.CGLP_CONFIG2}


def two_cglps() -> Topology:
    """e = r - y -> CgLp a (config-1) -> CgLp b (config-2) -> plant -> y (a throw-away topology)."""
    blocks = {"reference": Block("Reference"), "err": Block("Sum", {"sign1": 1.0, "sign2": -1.0}),
              **{name: Block("CgLp", {**DESIGNS[name], "alpha": paper.CGLP_ALPHA, "gamma": GAMMAS[name]})
                 for name in ("cglp_a", "cglp_b")},
              "plant": Block("PiezoPlant")}
    connections = (("reference.y", "err.u1"), ("plant.y", "err.u2"), ("err.y", "cglp_a.u"),
                   ("cglp_a.y", "cglp_b.u"), ("cglp_b.y", "plant.u"))
    return Topology("two-cglps", "two CgLps in series before the plant", blocks, connections,
                    {"r": "reference.y", "y": "plant.y", "e": "err.y", "u": "cglp_b.y"})


def _cglp(name):
    d = DESIGNS[name]
    return cglp.cglp_matrices(d["omega_r"], d["zeta_r"], d["omega_f"], paper.CGLP_ALPHA, GAMMAS[name])


def closed_form_continuous():
    """(A, A_rho) assembled by hand: x = [x_a, x_b, x_p], u_a = -C_p x_p, u_b = C_a x_a,
    u_p = C_b x_b (r = 0; CgLp's D_r = 0, P_n strictly proper); A_rho = diag(A_rho_a, A_rho_b, I)."""
    Aa, Ba, Ca, _, Ra = _cglp("cglp_a")
    Ab, Bb, Cb, _, Rb = _cglp("cglp_b")
    Ap, Bp, Cp, Dp = sg.tf2ss(*paper.plant_nominal())
    assert np.all(Dp == 0.0)
    Bp, Cp = Bp[:, 0], Cp[0]
    z = np.zeros((4, 4))
    A = np.block([[Aa, z, -np.outer(Ba, Cp)],
                  [np.outer(Bb, Ca), Ab, z],
                  [z, np.outer(Bp, Cb), Ap]])
    rho = np.diag(np.concatenate([np.diag(Ra), np.diag(Rb), np.ones(4)]))
    return A, rho


def test_continuous_a_rho_has_all_four_reset_states_against_the_closed_form():
    A, A_rho = linear_model.state_space(two_cglps(), "continuous")
    A_ref, rho_ref = closed_form_continuous()
    assert A.shape == A_ref.shape == (12, 12)
    assert np.allclose(A, A_ref, rtol=1e-12, atol=1e-12 * np.abs(A_ref).max())
    assert np.array_equal(A_rho, rho_ref)
    assert sorted(np.diag(A_rho)[np.diag(A_rho) != 1.0]) == [0.3, 0.3, 0.7, 0.7]
    # the reset condition sees both elements: A_rho e^{A t} as eq. resetstab uses it
    for t in (1e-4, 1e-3, 1e-2):
        got = np.sort(np.abs(np.linalg.eigvals(A_rho @ expm(A * t))))
        ref = np.sort(np.abs(np.linalg.eigvals(rho_ref @ expm(A_ref * t))))
        assert np.allclose(got, ref, rtol=1e-8, atol=1e-10)


def test_discrete_a_rho_marks_each_sore_with_its_own_gamma():
    """10 kHz model: the states with gamma_a are CgLp a's SORE (its FOH equivalent, computed here
    from eq. Arhocglp's SORE), those with gamma_b CgLp b's."""
    A, A_rho = linear_model.state_space(two_cglps(), "discrete")
    rho = np.diag(A_rho)
    assert sorted(rho[rho != 1.0]) == [0.3, 0.3, 0.7, 0.7]
    for name, gamma in GAMMAS.items():
        d = DESIGNS[name]
        S = cglp.sore_matrices(d["omega_r"], d["zeta_r"])
        Ad = sg.cont2discrete((S[0], S[1][:, None], S[2][None, :], [[S[3]]]), paper.TS, method="foh")[0]
        idx = np.flatnonzero(rho == gamma)
        # the loop closes through other blocks' states only, so the SORE's own block is its Ad
        assert np.allclose(A[np.ix_(idx, idx)], Ad, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("kind", ["continuous", "discrete"])
def test_one_cglp_loops_keep_their_two_reset_states(kind):
    """rdob1 and rdob2 (one CgLp each) are unchanged: two states at gamma."""
    for name in ("rdob1", "rdob2"):
        _, A_rho = linear_model.state_space(TOPOLOGIES[name](), kind, {"cglp": {"gamma": 0.5}})
        assert sorted(np.diag(A_rho)[np.diag(A_rho) != 1.0]) == [0.5, 0.5]
