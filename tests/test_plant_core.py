"""Numeric core of the piezo plant, checked against independent references."""
import math

import numpy as np
import pytest
import scipy.integrate
import scipy.signal

from components.model import paper
from components.model.hysteresis import BoucWen, bouc_wen_jump
from components.model.plant import PiezoPlant

TS = paper.TS


def simulate(plant, u, dt=TS):
    """Log (y, displacement, h) at each communication point, then step."""
    out = np.empty((len(u), 3))
    for k, uk in enumerate(u):
        out[k] = plant.outputs(uk)
        plant.step(uk, dt)
    return out


def last_period_loop(f, periods=3, **kw):
    """(u(k), displacement(k)) over the last of `periods` periods of a 100 V sine."""
    n = round(1 / (f * TS))
    u = 100.0 * np.sin(2 * np.pi * f * TS * np.arange(periods * n + 1))
    d = simulate(PiezoPlant(noise_std=0.0, **kw), u)[:, 1]
    return u[-n - 1:], d[-n - 1:]


def branches(u, d, grid):
    """Ascending and descending displacement interpolated on the voltage grid."""
    up = np.diff(u) > 0
    result = []
    for mask in (up, ~up):
        uu, dd = u[:-1][mask], d[:-1][mask]
        order = np.argsort(uu)
        result.append(np.interp(grid, uu[order], dd[order]))
    return result


def loop_metrics(u, d):
    """(widest opening, asymmetry), both relative to peak-to-peak displacement.

    Asymmetry: largest distance between the ascending branch and the point
    reflection of the descending branch about the loop centre.
    """
    grid = np.linspace(-99.0, 99.0, 1981)        # inside both branches' range
    up, down = branches(u, d, grid)
    pp = d.max() - d.min()
    d_c = 0.5 * (d.max() + d.min())              # u centre is 0 (zero-offset sine)
    reflected = 2 * d_c - down[::-1]             # grid is symmetric about 0
    return np.max(np.abs(down - up)) / pp, np.max(np.abs(up - reflected)) / pp


def test_linear_part_is_zoh_of_nominal_plant():
    rng = np.random.default_rng(1)
    u = np.repeat(rng.uniform(-100, 100, 200), 50)      # 1 s, new level every 5 ms
    y = simulate(PiezoPlant(hysteresis=False, noise_std=0.0), u)[:, 0]
    num, den, _ = scipy.signal.cont2discrete(paper.plant_nominal(), TS, method="zoh")
    y_ref = scipy.signal.lfilter(num[0], den, u)
    assert np.max(np.abs(y - y_ref)) / np.max(np.abs(y_ref)) < 1e-9


def test_step_length_is_free_and_cached():
    plant = PiezoPlant(hysteresis=False, noise_std=0.0)
    for dt in (TS, 3e-5):
        plant.to_rest()
        plant.step(10.0, dt)
        x_ref = scipy.signal.cont2discrete(
            scipy.signal.tf2ss(*paper.plant_nominal()), dt, method="zoh")
        y_ref = (x_ref[2] @ x_ref[1] * 10.0).item()
        assert plant.outputs(10.0)[0] == pytest.approx(y_ref, rel=1e-9)
    assert set(plant._propagators) == {TS, 3e-5}
    for dt in (0.0, -TS, math.nan, math.inf):
        with pytest.raises(ValueError, match="dt"):
            plant.step(1.0, dt)


def test_time_is_counted():
    plant = PiezoPlant()
    for _ in range(1000):
        plant.step(0.0, TS)
    assert plant.k == 1000 and plant.time == 1000 * TS
    plant.step(0.0, 1e-3)
    assert plant.time == pytest.approx(0.101, abs=1e-15)
    plant.to_rest()
    assert (plant.k, plant.time, plant.x, plant.bouc_wen.h) == (0, 0.0, (0.0,) * 4, 0.0)


def test_hysteresis_enters_as_input_disturbance():
    u = 100.0 * np.sin(2 * np.pi * 20.0 * TS * np.arange(2000))
    y, d, h = simulate(PiezoPlant(noise_std=0.0), u).T
    num, den, _ = scipy.signal.cont2discrete(paper.plant_nominal(), TS, method="zoh")
    y_ref = scipy.signal.lfilter(num[0], den, u - h)
    assert np.max(np.abs(y - y_ref)) / np.max(np.abs(y_ref)) < 1e-9
    assert np.array_equal(d, y / paper.SENSOR_GAIN) and np.ptp(h) > 10.0
    plant = PiezoPlant()
    h1 = plant.outputs(50.0)[2]
    assert h1 == plant.outputs(50.0)[2] == bouc_wen_jump(0.0, 0.0, 50.0, 0.315, 0.006, 0.004)
    plant.step(50.0, TS)
    assert plant.bouc_wen.h == h1 and PiezoPlant(hysteresis=False).outputs(50.0)[2] == 0.0


def bouc_wen_reference(h0, u0, u1, alpha, beta, gamma, asymmetry):
    """solve_ivp of dh/dv, written from the rate form of the law."""
    s = math.copysign(1.0, u1 - u0)
    a = alpha * (1 + s * asymmetry)

    def rhs(v, h):      # dh/dt divided by |du/dt|
        return [a * s - beta * h[0] - gamma * s * abs(h[0])]

    sol = scipy.integrate.solve_ivp(rhs, (0.0, abs(u1 - u0)), [h0], method="DOP853",
                                    rtol=1e-10, atol=1e-12)
    return sol.y[0, -1]


@pytest.mark.parametrize("h0, u0, u1, alpha, beta, gamma, asymmetry", [
    (0.0, -100.0, 150.0, 0.315, 0.006, 0.004, 0.0),      # from rest, same sign
    (-8.0, -100.0, 200.0, 0.315, 0.006, 0.004, 0.0),     # crosses h = 0 going up
    (12.0, 80.0, -250.0, 0.4, 0.01, -0.005, 0.3),        # crosses going down, gamma < 0
    (-5.0, 0.0, 4.0, 0.315, 0.006, 0.004, -0.2),         # stays against the motion
    (-20.0, 0.0, 300.0, 0.3, 0.005, 0.005, 0.1),         # beta = gamma: k = 0 branch
])
def test_bouc_wen_jump_is_exact(h0, u0, u1, alpha, beta, gamma, asymmetry):
    h1 = bouc_wen_jump(h0, u0, u1, alpha, beta, gamma, asymmetry)
    ref = bouc_wen_reference(h0, u0, u1, alpha, beta, gamma, asymmetry)
    assert h1 == pytest.approx(ref, rel=1e-8, abs=1e-9)


def test_bouc_wen_is_rate_independent_and_peek_does_not_commit():
    bw = BoucWen(0.315, 0.006, 0.004, 0.3)
    bw.to_rest(h=-6.0, u=-50.0)
    whole = bw.peek(120.0)
    assert bw.peek(120.0) == whole and (bw.h, bw.u_last) == (-6.0, -50.0)
    for u in np.linspace(-50.0, 120.0, 1001)[1:]:
        bw.commit(float(u))
    assert bw.h == pytest.approx(whole, rel=1e-12)


@pytest.mark.parametrize("f", [10.0, 50.0])
def test_loop_opening(f):
    opening, asymmetry = loop_metrics(*last_period_loop(f))
    assert 0.10 <= opening <= 0.15
    assert asymmetry < 1e-3


@pytest.mark.parametrize("asymmetry", [0.3, -0.3])
def test_asymmetry_is_visible(asymmetry):
    assert loop_metrics(*last_period_loop(10.0, asymmetry=asymmetry))[1] > 0.02


def noise_sequence(seed, n=20000):
    plant = PiezoPlant(hysteresis=False, noise_std=1e-4, seed=seed)
    return simulate(plant, np.zeros(n))[:, 0]


def test_noise_is_reproducible_and_white_gaussian():
    a, b, c = noise_sequence(0), noise_sequence(0), noise_sequence(1)
    assert np.array_equal(a, b) and not np.allclose(a, c)
    assert np.std(a) == pytest.approx(1e-4, rel=0.03)
    assert abs(np.mean(a)) < 5e-4 / math.sqrt(len(a))
    assert abs(np.corrcoef(a[:-1], a[1:])[0, 1]) < 0.03
    plant = PiezoPlant(seed=0)
    assert plant.noise(5000) == plant.noise(5000) and plant.noise(10) != plant.noise(5000)
    assert plant.noise(5000) == a[5000] and plant.outputs(0.0)[0] == plant.outputs(0.0)[0]


@pytest.mark.parametrize("hysteresis", [False, True])
def test_saturation(hysteresis):
    def run(u):
        return simulate(PiezoPlant(hysteresis=hysteresis, noise_std=0.0), [u] * 50)

    for sign in (1, -1):
        assert np.array_equal(run(sign * 1e3), run(sign * 350.0))
        assert not np.array_equal(run(sign * 349.0), run(sign * 350.0))
    assert np.array_equal(simulate(PiezoPlant(u_max=10.0, noise_std=0.0), [50.0] * 20),
                          simulate(PiezoPlant(u_max=10.0, noise_std=0.0), [10.0] * 20))


@pytest.mark.parametrize("kwargs, name", [
    ({"alpha": 0.0}, "alpha"), ({"alpha": -1.0}, "alpha"), ({"alpha": math.nan}, "alpha"),
    ({"beta": 0.0}, "beta"), ({"beta": -0.01}, "beta"), ({"beta": math.inf}, "beta"),
    ({"gamma": 0.007}, "gamma"), ({"gamma": -0.006}, "gamma"), ({"gamma": math.nan}, "gamma"),
    ({"asymmetry": 1.0}, "asymmetry"), ({"asymmetry": -1.5}, "asymmetry"),
    ({"asymmetry": math.nan}, "asymmetry"),
    ({"noise_std": -1e-6}, "noise_std"), ({"noise_std": math.nan}, "noise_std"),
    ({"u_max": 0.0}, "u_max"), ({"u_max": -5.0}, "u_max"), ({"u_max": math.nan}, "u_max"),
    ({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"), ({"hysteresis": "yes"}, "hysteresis"),
])
def test_invalid_parameters(kwargs, name):
    with pytest.raises(ValueError, match=name):
        PiezoPlant(**kwargs)


def test_invalid_bouc_wen_jump_parameters():
    with pytest.raises(ValueError, match="gamma"):
        bouc_wen_jump(0.0, 0.0, 1.0, 0.3, 0.01, 0.02, 0.0)


@pytest.mark.parametrize("u", [math.nan, math.inf, -math.inf])
def test_non_finite_input(u):
    plant = PiezoPlant()
    plant.step(1.0, TS)
    for call in (lambda: plant.outputs(u), lambda: plant.step(u, TS)):
        with pytest.raises(ValueError, match=r"input u at t = 0\.0001 s"):
            call()
    assert plant.k == 1
