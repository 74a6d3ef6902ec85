"""The general reset element: FORE and the Clegg integrator in a few lines, their
time-domain first harmonic against the describing function (eq. eq:tf), and the
reset band's describing function (resets shifted by arcsin(delta/A)) against the
exact periodic steady state and the discrete element's measured harmonic."""
import numpy as np
import pytest

from components.model import describing
from components.model.cglp import CgLp, sore_matrices
from components.model.reset_element import ResetElement, clegg, fore

TS = 1e-5
SAMPLES = 1000             # per period: the sampled projection errs by O(jump / SAMPLES) at the resets
W_R = 2 * np.pi * 100.0
FREQUENCIES = (20.0, 100.0, 500.0)


def measured(make, f, amplitude=1.0):
    """First harmonic of the element make(Ts), Ts = 1/(SAMPLES f), over 5 periods after settling."""
    Ts = 1.0 / (SAMPLES * f)
    element = make(Ts)
    return describing.measured_harmonics(element, 2 * np.pi * f, Ts, amplitude, settle=max(0.02, 2 / f), periods=5)[0]


ELEMENTS = {"FORE": lambda Ts: fore(W_R, Ts), "FORE gamma 0.5": lambda Ts: fore(W_R, Ts, gamma=0.5),
            "Clegg": clegg}


@pytest.mark.parametrize("f", FREQUENCIES)
@pytest.mark.parametrize("name", ELEMENTS)
def test_first_harmonic_matches_the_describing_function(name, f):
    df = ELEMENTS[name](TS).describing_function([2 * np.pi * f])[0, 0]
    assert abs(measured(ELEMENTS[name], f) / df - 1) < 0.01


def test_clegg_and_fore_describing_functions_are_the_known_ones():
    """Clegg: 1/w with 38.1 deg lag at every w; FORE at high w tends to Clegg's lag, at low w to 1."""
    w = 2 * np.pi * np.array(FREQUENCIES)
    H = clegg(TS).describing_function(w)[0]
    assert np.allclose(np.degrees(np.angle(H)), -38.146, atol=1e-3)
    assert np.allclose(H * 1j * w, 1 + 4j / np.pi, rtol=1e-9)          # Clegg's (1 + 4j/pi)/(jw)
    F = fore(W_R, TS).describing_function([1e-2 * W_R, 1e3 * W_R])[0]
    assert abs(F[0] - 1) < 1e-2 and np.degrees(np.angle(F[1])) == pytest.approx(-38.1, abs=0.1)


def test_shifted_resets_at_zero_phase_are_eq_tf():
    A, B, C, D = sore_matrices(1.0, 0.7)
    for A_rho in (np.zeros((2, 2)), 0.3 * np.eye(2)):
        w = [0.3, 1.0, 4.0]
        assert np.allclose(describing.shifted_describing_function(w, A, B, C, D, A_rho, 0.0, (1, 3)),
                           describing.describing_function(w, A, B, C, D, A_rho, (1, 3)), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("phi", [0.2, 0.7, 1.2])
@pytest.mark.parametrize("omega", [0.3, 1.0, 4.0])
def test_shifted_describing_function_matches_exact_steady_state(omega, phi):
    A, B, C, D = sore_matrices(1.0, 0.7)
    H = describing.shifted_describing_function([omega], A, B, C, D, 0.3 * np.eye(2), phi, (1, 3, 5))[:, 0]
    sim = describing.steady_state_harmonics(omega, A, B, C, D, 0.3 * np.eye(2), (1, 3, 5), samples=20000,
                                       reset_phase=phi)
    assert np.allclose(H, sim, rtol=1e-7, atol=1e-8 * abs(H[0]))


@pytest.mark.parametrize("amplitude", [0.4, 1.0, 3.0])
@pytest.mark.parametrize("f", FREQUENCIES)
def test_band_describing_function_matches_the_discrete_element(f, amplitude):
    """Reset band 0.3: resets arcsin(0.3/A) before the zero crossing, amplitude dependent."""
    for make in (lambda Ts: fore(W_R, Ts, reset_band=0.3),
                 lambda Ts: ResetElement(*sore_matrices(W_R, 0.7), 0.0, Ts, reset_band=0.3)):
        df = make(TS).describing_function([2 * np.pi * f], amplitude=amplitude)[0, 0]
        assert abs(measured(make, f, amplitude) / df - 1) < 0.01


def test_band_wider_than_the_amplitude_is_linear_and_narrow_band_is_zero_crossing():
    element = fore(W_R, TS, reset_band=0.3)
    w = 2 * np.pi * 100.0
    assert element.describing_function([w], amplitude=0.3)[0, 0] == pytest.approx(1 / (1j * w / W_R + 1))
    assert element.describing_function([w], amplitude=1e9)[0, 0] == pytest.approx(
        fore(W_R, TS).describing_function([w])[0, 0], rel=1e-8)


def test_dwell_and_fixed_triggers_have_no_describing_function_but_a_measured_one():
    with pytest.raises(ValueError, match="measured_harmonics"):
        fore(W_R, TS, reset_period=1e-3).describing_function([1.0])
    at_zeros = measured(lambda Ts: fore(W_R, Ts, reset_period=1e-3), 500.0)   # every zero of the sine
    assert abs(at_zeros / fore(W_R, TS).describing_function([2 * np.pi * 500.0])[0, 0] - 1) < 0.01


def test_cglp_is_the_reset_element_then_the_lead():
    """CgLp's R is a ResetElement on SORE (A_rho = gamma I): its states are R's, sample by sample."""
    e = np.sin(2 * np.pi * 150 * np.arange(2000) * 1e-4) + 0.05
    c, R = CgLp(gamma=0.4), ResetElement(*sore_matrices(CgLp().omega_r, CgLp().zeta_r), 0.4, 1e-4)
    M = ResetElement(*sore_matrices(CgLp().omega_r, CgLp().zeta_r), 0.4 * np.eye(2), 1e-4)  # matrix A_rho
    for v in e:
        c.update(float(v))
        R.update(float(v))
        M.update(float(v))
        assert c.x == R.x
        assert np.allclose(M.x, R.x, rtol=1e-12, atol=1e-300)
    assert c.reset_count == R.reset_count == M.reset_count > 20
