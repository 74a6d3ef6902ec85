"""FMU responses, driven through FMI, against independent references:
scipy filtering of the paper's printed coefficients and the describing
function of eq. eq:tf."""
import numpy as np
import pytest
import scipy.signal as sg

from components.model import paper
from components.model.cglp import CgLp, lead_tf, sore_matrices
from helpers import drive

TS = 1e-4
RNG = np.random.default_rng(2024)


def printed(gain, *factors):
    """Polynomial from the paper's printed factors (independent of components.model.paper helpers)."""
    p = np.array([gain])
    for f in factors:
        p = np.polymul(p, f)
    return p


def as_ba(num, den):
    return np.concatenate([np.zeros(len(den) - len(num)), num]), den


def random_steps(n, hold=50, scale=1.0):
    return np.repeat(RNG.uniform(-scale, scale, n // hold + 1), hold)[:n]


def rel_err(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


def test_plant_linear_part_equals_zoh_of_p_n(instance):
    """Hysteresis off, noise 0: 1 s of random steps equals scipy's ZOH of P_n."""
    num = printed(5.8e4, [1, 439.8, 1.934e7])
    den = printed(1.0, [1, 754, 1.421e7], [1, 638.3, 3.948e7])
    bd, ad, _ = sg.cont2discrete((num, den), TS, method="zoh")
    u = random_steps(10000, scale=100.0)
    plant = instance("PiezoPlant", {"hysteresis": False, "noise_std": 0.0})
    y = drive(plant, u, ("y", "displacement"))
    ref = sg.lfilter(np.squeeze(bd), ad, u)
    assert rel_err(y[:, 0], ref) < 1e-9
    assert rel_err(y[:, 1], ref / 0.2) < 1e-9                 # 0.2 V/um sensor


def test_plant_noise_is_reproducible_and_seeded(instance):
    u = np.zeros(3000)
    runs = [drive(instance("PiezoPlant", {"seed": s}, name=f"p{i}"), u)[:, 0]
            for i, s in enumerate((7, 7, 8))]
    assert np.array_equal(runs[0], runs[1])
    assert not np.allclose(runs[0], runs[2])
    assert np.std(runs[0]) == pytest.approx(1e-4, rel=0.05)


def test_plant_hysteresis_loop_opening_through_fmi(instance):
    """Default Bouc-Wen: widest loop opening 10-15 % of peak-to-peak at 10 Hz, 100 V."""
    t = np.arange(3000) * TS
    u = 100 * np.sin(2 * np.pi * 10 * t)
    d = drive(instance("PiezoPlant", {"noise_std": 0.0}), u, ("displacement",))[2000:, 0]
    u = u[2000:]
    grid = np.linspace(-90, 90, 181)
    rising = np.gradient(u) > 0
    up = np.interp(grid, u[rising][np.argsort(u[rising])], d[rising][np.argsort(u[rising])])
    down = np.interp(grid, u[~rising][np.argsort(u[~rising])], d[~rising][np.argsort(u[~rising])])
    opening = np.max(np.abs(down - up)) / np.ptp(d)
    assert 0.10 <= opening <= 0.15


def test_hinf_controller_equals_lfilter_of_printed_zpk(instance):
    num = printed(777.9, [1, -0.9725], [1, 0.06267], [1, -1.844, 0.9391], [1, -1.523, 0.8819])
    den = printed(1.0, [1, 0.904], [1, -0.9979], [1, -0.9982], [1, 0.02331], [1, -1.555, 0.789])
    e = RNG.standard_normal(5000) * 1e-3
    y = drive(instance("HinfController"), e)[:, 0]
    assert rel_err(y, sg.lfilter(*as_ba(num, den), e)) < 1e-10


def test_q_filter_equals_lfilter_and_crosses_minus_90_near_228_hz(instance):
    num = printed(2.31e-3, [1, 3.104], [1, 0.221])
    den = printed(1.0, [1, -0.5762], [1, -1.789, 0.8165])
    u = RNG.standard_normal(5000)
    q = instance("LinearFilter")
    assert rel_err(drive(q, u)[:, 0], sg.lfilter(*as_ba(num, den), u)) < 1e-10
    impulse = drive(instance("LinearFilter", name="q_impulse"), np.r_[1.0, np.zeros(8191)])[:, 0]
    f, H = sg.freqz(impulse, worN=np.linspace(150, 300, 1501), fs=1 / TS)
    crossing = f[np.argmin(np.abs(np.degrees(np.unwrap(np.angle(H))) + 90))]
    assert crossing == pytest.approx(228, abs=2)              # paper section 5.3


def test_linear_filter_two_inputs_form_the_dob_estimate(instance):
    """d_hat = Q P_nd^-1 y - Q u_p in one instance: y = F(z) u + F_b(z) u_b."""
    bq, aq = as_ba(*paper.q_filter())
    bp, ap, _ = sg.cont2discrete(paper.plant_nominal(), TS, method="zoh")
    bp = np.trim_zeros(np.squeeze(bp), "f")
    b = np.polymul(paper.q_filter()[0], ap)                   # Q / P_nd in powers of z
    a = np.polymul(paper.q_filter()[1], bp)
    b, a = as_ba(b, a)
    params = {f"b[{i}]": v for i, v in enumerate(b)} | {f"a[{i}]": v for i, v in enumerate(a)}
    params |= {f"b_b[{i}]": -v for i, v in enumerate(bq)} | {f"a_b[{i}]": v for i, v in enumerate(aq)}
    f = instance("LinearFilter", params)
    y, up = RNG.standard_normal((2, 3000))
    out = []
    for k in range(3000):
        f.set({"u": y[k], "u_b": up[k]})
        out.append(f.get("y"))
        f.step(k * TS, TS)
    ref = sg.lfilter(b, a, y) - sg.lfilter(bq, aq, up)
    assert rel_err(np.array(out), ref) < 1e-9


def first_harmonic(y, f, start):
    """Complex H with y ~ |H| sin(wt + arg H), over whole periods from ``start``."""
    t = np.arange(len(y)) * TS
    return 2j * np.mean(y[start:] * np.exp(-2j * np.pi * f * t[start:]))


# whole periods of each test frequency in the analysis window (samples)
WINDOWS = {30.0: 10000, 100.0: 10000, 228.0: 10000, 500.0: 10000}


@pytest.mark.parametrize("f, deg, rel", [(30.0, 1, 0.02), (100.0, 1, 0.02), (228.0, 1, 0.02),
                                         (500.0, 6, 0.15)])
def test_cglp_fmu_first_harmonic_matches_describing_function(instance, f, deg, rel):
    start = 3000
    e = np.sin(2 * np.pi * f * np.arange(start + WINDOWS[f]) * TS)
    cglp = instance("CgLp")
    y = drive(cglp, e)[:, 0]
    H = first_harmonic(y, f, start)
    df = CgLp().describing_function([2 * np.pi * f])[0, 0]
    assert abs(np.degrees(np.angle(H / df))) < deg
    assert abs(abs(H) / abs(df) - 1) < rel


def test_zoh_of_the_four_state_cglp_misses_the_describing_function():
    """Why the element is not discretised by ZOH: at 10 kHz the ZOH of eq.
    Arhocglp, reset at sign changes, is off by more than 10x in gain."""
    from components.model.cglp import cglp_matrices
    A, B, C, D, _ = cglp_matrices(**paper.CGLP_CONFIG1, alpha=paper.CGLP_ALPHA)
    Ad, Bd, Cd, _, _ = sg.cont2discrete((A, B[:, None], C[None], np.zeros((1, 1))), TS, "zoh")
    f, start = 100.0, 3000
    e = np.sin(2 * np.pi * f * np.arange(start + 10000) * TS + 0.3)
    x, last, y = np.zeros(4), 0.0, []
    for v in e:
        if np.sign(v) != last and last != 0:
            x[:2] = 0.0
        last = np.sign(v) or last
        y.append((Cd @ x)[0])
        x = Ad @ x + Bd[:, 0] * v
    ratio = abs(first_harmonic(np.array(y), f, start)) / abs(CgLp().describing_function([2 * np.pi * f])[0, 0])
    assert ratio > 10


def test_reset_count_equals_input_sign_changes(instance):
    e = np.round(RNG.standard_normal(4000), 1)           # includes exact zeros
    e[100:110] = 0.0
    out = drive(instance("CgLp"), e, ("y", "reset_count"))
    signs = np.sign(e[e != 0])
    expected = np.cumsum(np.r_[0, signs[1:] != signs[:-1]])
    # reset_count(k) includes a reset fired by e(k); compare at non-zero samples
    assert np.array_equal(out[e != 0, 1], expected)


def test_exact_zero_rules():
    """A zero is no sign: -1, 0, +1 resets once (at the zero); +1, 0, +1 never."""
    c = CgLp()
    for v in (-1.0, 0.0, 1.0):
        c.update(v)
    assert c.reset_count == 1
    c = CgLp()
    for v in (1.0, 0.0, 0.0, 1.0):
        c.update(v)
    assert c.reset_count == 0


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
def test_gamma_one_is_exactly_the_base_linear_system(instance):
    """gamma = 1: the FMU equals the discrete base system, built with scipy:
    triangle-hold (FOH) SORE followed by the bilinear lead."""
    p = paper.CGLP_CONFIG1
    A, B, C, D = sore_matrices(p["omega_r"], p["zeta_r"])
    br, ar, _ = sg.cont2discrete(sg.ss2tf(A, B[:, None], C[None], [[D]]), TS, method="foh")
    bl, al, _ = sg.cont2discrete(lead_tf(p["omega_r"], p["zeta_r"], p["omega_f"], paper.CGLP_ALPHA),
                                 TS, method="bilinear")
    e = RNG.standard_normal(3000)
    y = drive(instance("CgLp", {"gamma": 1.0}), e)[:, 0]
    ref = sg.lfilter(np.squeeze(bl), al, sg.lfilter(np.squeeze(br), ar, e))
    assert rel_err(y, ref) < 1e-9
