"""CgLp FMU triggers (reset band, dwell time, fixed instants, external signal) and
method 1 (sampled), both FMU kinds, against implementations written here from
the rules' text in plain numpy/scipy: no import of our reset code."""
import math
import re

import numpy as np
import pytest
import scipy.signal as sg

from components.model import cores, paper
from orchestrator.cosim.fmu import FMUError, Instance

TS = paper.TS
N = 3000
RNG = np.random.default_rng(11)
# noisy sine, rounded so that exact zeros and values exactly on a band edge occur
U = np.round(0.5 * np.sin(2 * np.pi * 40 * np.arange(N) * TS) + 0.3 * RNG.standard_normal(N), 2)
U_RESET = np.round(np.sin(2 * np.pi * 90 * np.arange(N) * TS) + 0.4 * RNG.standard_normal(N), 2)
KINDS = ("fmus", "native_fmus")


@pytest.fixture(params=KINDS)
def cglp(request):
    """The CgLp FMU of one kind."""
    return request.getfixturevalue(request.param)["CgLp"]


def run(path, parameters, u=U, u_reset=None, step=1):
    """Set u(k) (and u_reset(k)), read y(k) and reset_count(k), step; every step samples."""
    inst = Instance(path, "cglp", parameters)
    try:
        inst.initialize()
        out = np.empty((len(u), 2))
        for k in range(0, len(u), step):
            inst.set({"u": float(u[k])} if u_reset is None else {"u": float(u[k]), "u_reset": float(u_reset[k])})
            out[k] = inst.get("y"), inst.get("reset_count")
            inst.step(k * TS, step * TS)
        return out[::step]
    finally:
        inst.close()


# --- the rules, from their text ---------------------------------------------------

def with_previous(r):
    """(r(k-1), r(k)); before sample 0 the input is 0."""
    r = np.asarray(r, float)
    return np.r_[0.0, r[:-1]], r


def zero_crossings(r):
    """(sample, instant [samples]): the sign differs from the last non-zero sample's; the
    instant is the interpolated zero crossing (the previous sample when it is the zero)."""
    prev, r = with_previous(r)
    nz = np.flatnonzero(r)
    ks = nz[1:][np.sign(r[nz[1:]]) != np.sign(r[nz[:-1]])]
    with np.errstate(divide="ignore", invalid="ignore"):
        theta = np.where(prev[ks] == 0.0, 0.0, prev[ks] / (prev[ks] - r[ks]))
    return list(zip(ks, ks - 1 + theta))


def band_entries(r, delta):
    """The interpolated input enters [-delta, delta] from |r| > delta (leaving does not count)."""
    prev, r = with_previous(r)
    ks = np.flatnonzero((np.abs(prev) > delta) & ((np.abs(r) <= delta) | (prev * r < 0)))
    edge = np.sign(prev[ks]) * delta
    return list(zip(ks, ks - 1 + (prev[ks] - edge) / (prev[ks] - r[ks])))


def fixed_instants(n, period, phase):
    """t = phase + j period <= t_k (to 1e-9 of a period): counted from the sample at or after it."""
    j = np.arange(int(n * TS / period) + 2)
    pos = (phase + j * period) / TS
    ks = np.ceil(pos - 1e-9).astype(int)
    keep = ks < n
    return list(zip(ks[keep], pos[keep]))


def dwell(candidates, dwell_time, sampled=False):
    """Drop an instant less than dwell_time after the last reset kept (sampled: at its sample)."""
    kept, last = [], -np.inf
    for k, pos in candidates:
        pos = float(k) if sampled else pos
        if (pos - last) * TS >= dwell_time:
            kept.append((k, pos))
            last = pos
    return kept


def counts(resets, n=N):
    """reset_count(k): resets at samples <= k."""
    per_sample = np.bincount(np.array([k for k, _ in resets], int), minlength=n)[:n]
    return np.cumsum(per_sample)


def cglp_design():
    return paper.CGLP_CONFIG1["omega_r"], paper.CGLP_CONFIG1["zeta_r"], paper.CGLP_CONFIG1["omega_f"], paper.CGLP_ALPHA


def sampled_cglp(u, resets, gamma):
    """Method 1 from its text: R by the trapezoidal rule, x_k <- gamma x_k at each reset of
    sample k, R's output x_k[0] through the Tustin lead (cont2discrete 'bilinear')."""
    w_r, z_r, w_f, alpha = cglp_design()
    A = np.array([[0.0, 1.0], [-w_r ** 2, -2 * z_r * w_r]])
    B = np.array([0.0, w_r ** 2])
    left, right = np.eye(2) - TS / 2 * A, np.eye(2) + TS / 2 * A
    per_sample = np.bincount(np.array([k for k, _ in resets], int), minlength=len(u))
    x, prev, r = np.zeros(2), 0.0, np.empty(len(u))
    for k, v in enumerate(u):
        x = np.linalg.solve(left, right @ x + TS / 2 * B * (prev + v))
        x *= gamma ** per_sample[k]
        r[k], prev = x[0], v
    w_ra = alpha * w_r
    lead = ((w_f / w_ra) ** 2 * np.array([1.0, 2 * z_r * w_ra, w_ra ** 2]), [1.0, 2 * w_f, w_f ** 2])
    b, a, _ = sg.cont2discrete(lead, TS, "bilinear")
    return sg.lfilter(np.ravel(b), a, r)


# --- 1. reset_count of each trigger -----------------------------------------------------

TRIGGERS = [
    ("band", {"reset_band": 0.2}, lambda: band_entries(U, 0.2)),
    ("wide band", {"reset_band": 0.6}, lambda: band_entries(U, 0.6)),
    ("dwell", {"dwell_time": 7.5 * TS}, lambda: dwell(zero_crossings(U), 7.5 * TS)),
    ("band and dwell", {"reset_band": 0.2, "dwell_time": 3.3 * TS},
     lambda: dwell(band_entries(U, 0.2), 3.3 * TS)),
    ("fixed, off the samples", {"reset_period": 7.3 * TS, "reset_phase": 2.5 * TS},
     lambda: fixed_instants(N, 7.3 * TS, 2.5 * TS)),
    ("fixed, on the samples", {"reset_period": 10 * TS}, lambda: fixed_instants(N, 10 * TS, 0.0)),
    ("fixed and dwell", {"reset_period": 2 * TS, "reset_phase": 0.5 * TS, "dwell_time": 5 * TS},
     lambda: dwell(fixed_instants(N, 2 * TS, 0.5 * TS), 5 * TS)),
    ("external", {"external_reset": True}, lambda: zero_crossings(U_RESET)),
    ("external band", {"external_reset": True, "reset_band": 0.5}, lambda: band_entries(U_RESET, 0.5)),
]


@pytest.mark.parametrize("label,parameters,expected", TRIGGERS, ids=[t[0] for t in TRIGGERS])
def test_reset_count_follows_the_rule(cglp, label, parameters, expected):
    out = run(cglp, parameters, u_reset=U_RESET)
    want = counts(expected())
    assert want[-1] > 30
    assert np.array_equal(out[:, 1], want)


def test_each_trigger_resets_differently_from_zero_crossings():
    """The rules matter: the expected counts differ from the default's."""
    base = counts(zero_crossings(U))
    for label, _, expected in TRIGGERS:
        assert not np.array_equal(counts(expected()), base), label


def test_external_trigger_leaves_u_driving_the_states(fmus):
    """u_reset = u with external_reset gives the default's outputs (to rounding: u at the
    instant is interpolated instead of the exact 0); u_reset changes only the resets."""
    own = run(fmus["CgLp"], {})
    external = run(fmus["CgLp"], {"external_reset": True}, u_reset=U)
    assert np.array_equal(own[:, 1], external[:, 1])
    assert np.max(np.abs(own[:, 0] - external[:, 0])) <= 1e-9 * np.max(np.abs(own[:, 0]))


# --- 2. method 1 equals its text -----------------------------------------------------------

SAMPLED = [
    ("zero crossing", {}, lambda: zero_crossings(U)),
    ("gamma 0.5", {"gamma": 0.5}, lambda: zero_crossings(U)),
    ("band", {"reset_band": 0.2}, lambda: band_entries(U, 0.2)),
    ("dwell", {"dwell_time": 6 * TS}, lambda: dwell(zero_crossings(U), 6 * TS, sampled=True)),
    ("fixed", {"reset_period": 7.3 * TS, "reset_phase": 2.5 * TS}, lambda: fixed_instants(N, 7.3 * TS, 2.5 * TS)),
    ("external", {"external_reset": True, "gamma": 0.2}, lambda: zero_crossings(U_RESET)),
]


@pytest.mark.parametrize("label,parameters,expected", SAMPLED, ids=[t[0] for t in SAMPLED])
def test_sampled_method_equals_trapezoid_and_tustin(cglp, label, parameters, expected):
    out = run(cglp, {**parameters, "method": 1}, u_reset=U_RESET)
    resets = expected()
    assert np.array_equal(out[:, 1], counts(resets))
    ref = sampled_cglp(U, resets, parameters.get("gamma", 0.0))
    assert np.max(np.abs(out[:, 0] - ref)) <= 1e-9 * np.max(np.abs(ref))


def test_sampled_method_differs_from_the_exact_one(fmus):
    exact, sampled = run(fmus["CgLp"], {}), run(fmus["CgLp"], {"method": 1})
    assert np.array_equal(exact[:, 1], sampled[:, 1])
    assert np.max(np.abs(exact[:, 0] - sampled[:, 0])) > 1e-3 * np.max(np.abs(exact[:, 0]))


# --- both kinds, bit for bit; refusals ------------------------------------------------------

BITS = [{"reset_band": 0.2, "dwell_time": 3.3 * TS, "gamma": 0.3},
        {"reset_period": 7.3 * TS, "reset_phase": 2.5 * TS},
        {"external_reset": True, "reset_band": 0.5, "gamma": 0.5},
        {"method": 1, "reset_band": 0.1, "dwell_time": 2 * TS, "gamma": -0.4},
        {"method": 1, "reset_period": 10 * TS, "external_reset": True}]


@pytest.mark.parametrize("parameters", BITS)
@pytest.mark.parametrize("step", [1, 3])
def test_both_kinds_bit_identical_with_triggers(parameters, step, fmus, native_fmus):
    py = run(fmus["CgLp"], parameters, u_reset=U_RESET, step=step)
    nat = run(native_fmus["CgLp"], parameters, u_reset=U_RESET, step=step)
    assert nat[-1, 1] > 20
    assert np.array_equal(py, nat)


REFUSED = [("reset_band", -0.1, "reset_band = -0.1 must be >= 0"),
           ("dwell_time", math.inf, "dwell_time = inf is not finite"),
           ("reset_period", 5e-5, "reset_period = 5e-05 must be 0 (off) or >= Ts = 0.0001"),
           ("reset_period", -1.0, "reset_period = -1 must be >= 0"),
           ("reset_phase", -2e-3, "reset_phase = -0.002 must be >= 0"),
           ("method", 2, "method = 2 must be 0 (exact) or 1 (sampled)"),
           ("method", -1, "method = -1 must be 0 (exact) or 1 (sampled)")]


def refusal(path, parameters):
    """The FMUError text of setting ``parameters`` and initialising, or None."""
    inst = Instance(path, "cglp")
    try:
        inst.set(parameters)
        inst.initialize()
    except FMUError as exc:
        return str(exc)
    finally:
        inst.close()
    return None


@pytest.mark.parametrize("name,value,text", REFUSED)
def test_bad_trigger_parameters_are_refused_in_one_line(cglp, name, value, text):
    message = refusal(cglp, {name: value})
    # a non-finite value is refused when set ("parameter 'dwell_time' = inf ..."), the rest at initialisation
    assert re.search(f"{name}'? = " + re.escape(text.split(" = ", 1)[1]), message) and "\n" not in message
    with pytest.raises(ValueError, match="^CgLp: " + re.escape(text)):
        cores.make("CgLp", {name: value})
