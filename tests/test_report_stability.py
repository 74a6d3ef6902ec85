"""orchestrator.report.stability: interconnection, Tustin inverse, loops, eq. resetstab."""
import math

import numpy as np
import pytest
import scipy.signal as sg
from scipy.optimize import linear_sum_assignment

from components.model import cglp, designs, lti, paper
from components.model.lti import z_inverse
from orchestrator.report import linear_model
from orchestrator.report import stability as st


def _same_polynomial(eigs, char, tol, per_coefficient=False):
    """np.poly(eigs) against the monic char: the forward map (roots -> coefficients)
    is well conditioned, unlike np.roots at the loops' repeated poles."""
    char = np.trim_zeros(np.asarray(char, float), "f")
    assert len(char) - 1 == len(eigs)
    ref, got = char / char[0], np.real_if_close(np.poly(eigs), tol=1e6)
    scale = np.abs(ref) if per_coefficient else np.abs(ref).max()
    assert np.all(np.abs(got - ref) <= tol * scale), np.max(np.abs(got - ref) / scale)


def _match(eigs, roots, tol):
    """Max |eig - root| over the best one-to-one pairing, scaled by max(1, |root|)."""
    assert len(eigs) == len(roots)
    cost = np.abs(eigs[:, None] - roots[None, :]) / np.maximum(1.0, np.abs(roots))[None, :]
    i, j = linear_sum_assignment(cost)
    assert cost[i, j].max() < tol, cost[i, j].max()


# ------------------------------------------------------------- interconnect
def test_interconnect_two_first_order_feedback():
    k1, a1, k2, a2 = 3.0, 2.0, 5.0, 0.5
    loop = lti.interconnect({"g1": ([[-a1]], [k1], [1.0], 0.0), "g2": ([[-a2]], [k2], [1.0], 0.0)},
                           [("g1", "g2", 1.0), ("g2", "g1", -1.0)], [("r", "g1", 1.0)])
    char = np.polyadd(np.polymul([1, a1], [1, a2]), [k1 * k2])      # (s+a1)(s+a2) + k1 k2
    _match(np.linalg.eigvals(loop.A), np.roots(char), 1e-12)
    assert loop.slices == {"g1": slice(0, 1), "g2": slice(1, 2)}
    assert loop.B.shape == (2, 1) and loop.B[0, 0] == k1 and loop.B[1, 0] == 0.0


def test_interconnect_direct_feedthrough_and_algebraic_loop():
    # g1 = k1/(s+a1), g2 = (s+b)/(s+a2) = 1 + (b-a2)/(s+a2) (biproper), negative feedback
    k1, a1, a2, b = 2.0, 1.0, 3.0, 7.0
    g2 = sg.tf2ss([1.0, b], [1.0, a2])
    loop = lti.interconnect({"g1": ([[-a1]], [k1], [1.0], 0.0), "g2": g2},
                           [("g1", "g2", 1.0), ("g2", "g1", -1.0)])
    char = np.polyadd(np.polymul([1, a1], [1, a2]), np.polymul([k1], [1, b]))
    _match(np.linalg.eigvals(loop.A), np.roots(char), 1e-12)
    # an algebraic loop of gain 0.5 is resolved: y2 = 0.5 (y1 + y2) -> self-loop through D
    g3 = ([[-1.0]], [1.0], [1.0], 0.5)
    loop = lti.interconnect({"g1": ([[-a1]], [k1], [1.0], 0.0), "g3": g3},
                           [("g1", "g3", 1.0), ("g3", "g3", 1.0), ("g3", "g1", -1.0)])
    # g3 closed on itself: (1/(s+1) + 0.5)/(1 - 1/(s+1) - 0.5) = (0.5 s + 1.5)/(0.5 s - 0.5)
    char = np.polyadd(np.polymul([1, a1], [0.5, -0.5]), np.polymul([k1], [0.5, 1.5]))
    _match(np.linalg.eigvals(loop.A), np.roots(char), 1e-12)


def test_interconnect_refuses_ill_posed_loop():
    gain = (np.zeros((0, 0)), np.zeros(0), np.zeros(0), 1.0)
    with pytest.raises(ValueError, match="ill-posed"):
        lti.interconnect({"a": gain, "b": gain}, [("a", "b", 1.0), ("b", "a", 1.0)])
    with pytest.raises(ValueError, match="unknown"):
        lti.interconnect({"a": gain}, [("a", "nope", 1.0)])


# --------------------------------------------------------------- Tustin inverse
def _discrete_blocks():
    f1, fb1 = designs.rdob1_front()
    f, fb = designs.dob_estimator()
    q_co, c_rest = designs.controller_split()
    return {"C": z_inverse(*paper.hinf_controller()), "F1": f1, "Fb1": fb1, "Q2'": designs.q2_advanced(),
            "F": f, "Fb": fb, "Qco": q_co, "Crest": c_rest}


def _normalised(b, a):
    n = max(len(b), len(a))
    b = np.pad(np.asarray(b, float), (0, n - len(b)))
    a = np.pad(np.asarray(a, float), (0, n - len(a)))
    return b / a[0], a / a[0]


@pytest.mark.filterwarnings("ignore::scipy.linalg.LinAlgWarning")   # scipy's tf2ss of the s-polynomials
@pytest.mark.parametrize("name", list(_discrete_blocks()))
def test_d2c_tustin_round_trip(name):
    b, a = _normalised(*_discrete_blocks()[name])
    num, den = lti.d2c_tustin(b, a)
    bd, ad, _ = sg.cont2discrete((num, den), paper.TS, method="bilinear")
    bd, ad = _normalised(np.squeeze(bd), ad)
    scale = max(1.0, np.abs(b).max())
    assert np.abs(bd - b).max() / scale < 1e-9 and np.abs(ad - a).max() < 1e-9
    # the state-space inverse: same round trip, and the same continuous transfer function
    ss = lti.d2c_tustin_ss(*lti.ztf_ss(b, a))
    Ad, Bd, Cd, Dd, _ = sg.cont2discrete(ss, paper.TS, method="bilinear")
    nb, na = sg.ss2tf(Ad, Bd, Cd, Dd)
    nb, na = _normalised(np.squeeze(nb), na)
    assert np.abs(nb - b).max() / scale < 1e-9 and np.abs(na - a).max() < 1e-9
    s = 1j * 2 * np.pi * np.array([10.0, 300.0, 4000.0, 2e4])
    h_tf = np.polyval(num, s) / np.polyval(den, s)
    A, B, C, D = ss
    h_ss = np.array([(C @ np.linalg.solve(x * np.eye(len(A)) - A, B)).item() + D.item() for x in s])
    assert np.allclose(h_tf, h_ss, rtol=1e-8, atol=1e-12 * scale)


# ------------------------------------------------------- CgLp as implemented
def test_discrete_cglp_matches_implementation_when_linear():
    p = {**paper.CGLP_CONFIG2, "alpha": paper.CGLP_ALPHA}
    blocks, first, last, _ = linear_model._cglp("cglp", p, "discrete")
    loop = lti.interconnect(blocks, [(first, last, 1.0)], [("e", first, 1.0)])
    # output of the cascade: lead's y = C_l x_l + D_l C_s x_s + D_l D_s e
    (_, _, Cs, Ds), (_, _, Cl, Dl) = blocks[first], blocks[last]
    Cout = np.hstack([Dl @ Cs, Cl])
    Dout = (Dl @ Ds).item()
    rng = np.random.default_rng(1)
    e = rng.standard_normal(300)
    x = np.zeros(len(loop.A))
    y_ss = []
    for v in e:
        y_ss.append((Cout @ x).item() + Dout * v)
        x = loop.A @ x + loop.B[:, 0] * v
    ref = cglp.CgLp(gamma=1.0, **p)
    y_ref = [ref.update(float(v)) for v in e]
    assert np.allclose(y_ss, y_ref, rtol=1e-9, atol=1e-9 * np.abs(y_ref).max())


# ------------------------------------------------------------ base linear loops
def _polys_discrete(config):
    """(num, den) in z of every block of the discrete loop, independently of the module."""
    p = st._cglp_params(config, {})
    A, B, C, D = cglp.sore_matrices(p["omega_r"], p["zeta_r"])
    sore = sg.cont2discrete((A, B[:, None], C[None, :], [[D]]), paper.TS, method="foh")
    ns, ds = sg.ss2tf(*sore[:4])
    bl, al, _ = sg.cont2discrete(cglp.lead_tf(p["omega_r"], p["zeta_r"], p["omega_f"], p["alpha"]),
                                 paper.TS, method="bilinear")
    cg = (np.polymul(np.squeeze(ns), np.squeeze(bl)), np.polymul(ds, al))
    return cg, designs.p_nd()


def test_base_linear_rdob1_discrete_matches_polynomial_algebra():
    cg, (npl, dpl) = _polys_discrete("rdob1")
    (nf, df), (nb, db) = designs.rdob1_front()
    nq2, dq2 = designs.q2_advanced()
    nc, dc = z_inverse(*paper.hinf_controller())
    ng, dg = np.polymul(cg[0], nq2), np.polymul(cg[1], dq2)           # G = CgLp Q2'
    # y [(1 + G Fb) + P C + P G F] = P C r, cleared of denominators
    char = np.polyadd(np.polyadd(
        np.polymul(np.polyadd(np.polymul(dg, db), np.polymul(ng, nb)), np.polymul(np.polymul(dpl, dc), df)),
        np.polymul(np.polymul(npl, nc), np.polymul(np.polymul(dg, db), df))),
        np.polymul(np.polymul(npl, ng), np.polymul(np.polymul(nf, dc), db)))
    A, _ = st.augmented_system("rdob1", "discrete", **st._cglp_params("rdob1", {"gamma": 1.0}))
    _same_polynomial(np.linalg.eigvals(A), char, 1e-9)


def test_base_linear_rdob2_discrete_matches_polynomial_algebra():
    cg, (npl, dpl) = _polys_discrete("rdob2")
    (nf, df), (nb, db) = designs.dob_estimator()
    (nqc, dqc), (ncr, dcr) = designs.controller_split()
    nl = np.polymul(np.polymul(nqc, cg[0]), ncr)                      # L = C_rest CgLp Q_co
    dl = np.polymul(np.polymul(dqc, cg[1]), dcr)
    # (1 + Fb) + P F + P L = 0, times db df dp dl
    char = np.polyadd(np.polyadd(
        np.polymul(np.polyadd(db, nb), np.polymul(np.polymul(df, dpl), dl)),
        np.polymul(np.polymul(npl, nf), np.polymul(db, dl))),
        np.polymul(np.polymul(npl, nl), np.polymul(db, df)))
    A, _ = st.augmented_system("rdob2", "discrete", **st._cglp_params("rdob2", {}))
    _same_polynomial(np.linalg.eigvals(A), char, 1e-9)


def test_base_linear_rdob2_continuous_matches_polynomial_algebra():
    """Same algebra in s, with d2c_tustin (polynomial substitution) for the filters."""
    p = st._cglp_params("rdob2", {})
    A4, B4, C4, D4, _ = cglp.cglp_matrices(p["omega_r"], p["zeta_r"], p["omega_f"], p["alpha"])
    ncg, dcg = sg.ss2tf(A4, B4[:, None], C4[None, :], [[D4]])
    npl, dpl = paper.plant_nominal()
    (nf, df), (nb, db) = (lti.d2c_tustin(*_normalised(*tf)) for tf in designs.dob_estimator())
    (nqc, dqc), (ncr, dcr) = (lti.d2c_tustin(*_normalised(*tf)) for tf in designs.controller_split())
    w = 1e4                                   # scale s -> w s' for well-conditioned roots

    def sc(poly):
        poly = np.trim_zeros(np.asarray(poly, float), "f")
        return poly * w ** np.arange(len(poly) - 1, -1, -1)
    nl = np.polymul(np.polymul(sc(nqc), sc(np.squeeze(ncg))), sc(ncr))
    dl = np.polymul(np.polymul(sc(dqc), sc(dcg)), sc(dcr))
    npl, dpl, nf, df, nb, db = map(sc, (npl, dpl, nf, df, nb, db))
    char = np.polyadd(np.polyadd(
        np.polymul(np.polyadd(db, nb), np.polymul(np.polymul(df, dpl), dl)),
        np.polymul(np.polymul(npl, nf), np.polymul(db, dl))),
        np.polymul(np.polymul(npl, nl), np.polymul(db, df)))
    A, _ = st.augmented_system("rdob2", "continuous", **p)
    # all poles in the left half-plane: positive coefficients, compared one by one
    _same_polynomial(np.linalg.eigvals(A) / w, char, 1e-7, per_coefficient=True)


def test_base_linear_loops_are_stable():
    for config in ("rdob1", "rdob2"):
        p = st._cglp_params(config, {})
        assert st.base_margin(st.augmented_system(config, "continuous", **p)[0], "continuous") < 0.0
        assert st.base_margin(st.augmented_system(config, "discrete", **p)[0], "discrete") < 1.0


# --------------------------------------------------------- the reset condition
def test_clegg_integrator_with_first_order_plant():
    """Clegg integrator 1/s (resets to 0) and P = 1/(s+1) in unity feedback.

    x = (x_r, x_p): A = [[0, -1], [1, -1]], A_rho = diag(0, 1), so
    A_rho e^{At} = [[0, 0], [*, phi22]] and max |lambda| = |phi22(t)| =
    e^{-t/2} |cos(wt) - sin(wt)/sqrt(3)|, w = sqrt(3)/2, t = pi/omega: < 1,
    stable for every omega, as known for this example.
    """
    loop = lti.interconnect({"ci": ([[0.0]], [1.0], [1.0], 0.0), "p": ([[-1.0]], [1.0], [1.0], 0.0)},
                           [("p", "ci", -1.0), ("ci", "p", 1.0)])
    A_rho = np.diag([0.0, 1.0])
    f = np.logspace(-3, 2, 50)
    t = 0.5 / f
    w = math.sqrt(3.0) / 2.0
    expected = np.exp(-t / 2) * np.abs(np.cos(w * t) - np.sin(w * t) / math.sqrt(3.0))
    got = st.reset_condition(loop.A, A_rho, f)
    assert np.allclose(got, expected, rtol=1e-9, atol=1e-14)
    assert got.max() < 1.0


def test_reset_condition_limits():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((6, 6)) - 4.0 * np.eye(6)
    assert np.linalg.eigvals(A).real.max() < 0
    f = np.array([0.05, 0.3, 2.0, 30.0])
    lam = np.linalg.eigvals(A)
    expected = np.abs(np.exp(lam[None] * (0.5 / f)[:, None])).max(axis=1)
    assert np.allclose(st.reset_condition(A, np.eye(6), f), expected, rtol=1e-10)
    As, Bs, _, _ = cglp.sore_matrices(2 * np.pi * 100, 0.7)
    assert np.all(st.reset_condition(As, np.zeros((2, 2)), f) == 0.0)
    Ad = sg.cont2discrete((As, Bs[:, None], np.eye(2), np.zeros((2, 1))), 1e-4, method="foh")[0]
    assert np.all(st.reset_condition_discrete(Ad, np.zeros((2, 2)), [1, 5, 50]) == 0.0)


def test_discrete_powers_match_matrix_power():
    A, A_rho = st.augmented_system("rdob2", "discrete", **st._cglp_params("rdob2", {}))
    powers = st.discrete_powers(A, 5000)
    peak = np.abs(powers).max()                 # the transient growth of the non-normal Ad
    ns = np.array([1, 2, 7, 100, 1234, 5000])
    got = st.reset_condition_discrete(A, A_rho, ns)
    for n, g in zip(ns, got):
        ref = np.linalg.matrix_power(A, n)
        assert np.abs(powers[n - 1] - ref).max() <= 1e-9 * peak
        assert abs(g - np.abs(np.linalg.eigvals(A_rho @ ref)).max()) < 1e-9


def test_discrete_rdob1_reset_cannot_act_with_nominal_plant():
    """F P_nd + F_b = 0: RDOB-1's CgLp sees a loop of zero gain, resets change nothing."""
    ref = st.analyse("rdob1", {"gamma": 1.0})["discrete"]["curve"]
    pub = st.analyse("rdob1")["discrete"]["curve"]
    assert np.abs(pub - ref).max() < 1e-9


# ------------------------------------------------------------------- section
@pytest.mark.slow
def test_section_runs(tmp_path, fmus):
    sec = st.section(tmp_path, fmu_dir=next(iter(fmus.values())).parent)
    assert sec.figures and all((tmp_path / name).stat().st_size > 1000 for name, _ in sec.figures)
    stab = sec.summary["stability"]
    for config in ("rdob1", "rdob2"):
        entry = stab[config]
        assert type(entry["max_abs_eig"]) is float and math.isfinite(entry["max_abs_eig"])
        assert type(entry["stable"]) is bool
        assert 0.0 < entry["max_abs_eig"] < 1.5
        ss = entry["partial_reset"]
        assert type(ss["max_abs_eig"]) is float and type(ss["stable"]) is bool
        assert type(entry["discrete_max_abs_eig"]) is float and entry["base_linear_stable"] is True
    assert len(sec.claims) == 3
    assert all(c.verdict in (st.verdict(True), st.verdict(False)) for c in sec.claims)


# --------------------------------------------- the model derived from the topology
@pytest.mark.parametrize("kind", ["continuous", "discrete"])
def test_only_the_sore_states_reset(kind):
    """eq. Arhocglp: A_rho = diag(gamma, gamma, 1, 1) on CgLp, 1 on every other state."""
    for config in ("rdob1", "rdob2"):
        A, A_rho = st.augmented_system(config, kind, **st._cglp_params(config, {"gamma": 0.3}))
        rho = np.diag(A_rho)
        assert np.sum(rho == 0.3) == 2 and np.sum(rho == 1.0) == len(A) - 2


def test_sensitivities_from_the_topologies_equal_the_hand_written_ones():
    """Fixed witness: S S_c, S_nl S_c and S S_c_nl written out by hand from the blocks
    against report.piezo_design's, which come from the topologies' frequency model
    (d at the plant input -> y, over P_nd; CgLp by its describing function)."""
    from orchestrator.report import piezo_design as pd
    f = np.logspace(0, np.log10(5000), 300)
    r = {name: pd.response(ba, f) for name, ba in pd.blocks().items()}
    S, S_c = 1 - r["Q"], 1 / (1 + r["P_nd"] * r["C"])
    S_nl = 1 - r["Q1"] * pd.cglp1_df(f) * r["Q2"]
    S_c_nl = 1 / (1 + r["P_nd"] * r["Q_co"] * pd.cglp2_df(f) * r["C_rest"])
    fn = pd.functions()
    for name, by_hand in (("dob", S * S_c), ("rdob1", S_nl * S_c), ("rdob2", S * S_c_nl)):
        assert np.max(np.abs(fn[name](f) / by_hand - 1)) < 1e-9, name
