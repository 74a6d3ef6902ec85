"""CgLp, the Constant-gain Lead-phase reset element (paper section 3.4).

CgLp = R . L: the second-order reset low-pass R (SORE, eq. Reset-lag) in
series with the linear lead L (eq. Linear-lead), state matrices of eq.
Arhocglp. Only R's two states reset: x_R -> gamma * x_R (gamma = 0 is the
paper's full reset, A_rho = diag(0, 0, 1, 1)).

Discretisation at Ts (10 kHz by default) decides everything: omega_f sits
at the Nyquist frequency and L has (omega_f/omega_ra)^2 (64 dB for
config-1) of high-frequency gain, so R's reset jumps dominate the output.
Because L is linear, time-invariant and downstream of R, the first harmonic
of CgLp is exactly L(jw) times the first harmonic of R's output, and the
discrete element is built to keep both factors:

* R is propagated exactly between samples for the linearly interpolated
  input (the triangle-hold equivalent, which has no half-sample lag), and a
  reset is applied at the interpolated zero-crossing instant inside the
  sample interval, not at the next sample.
* L acts on the samples of R's output through its bilinear (Tustin)
  equivalent (closed form, ``lead_tustin``), whose frequency response is L's at a warped frequency (0.1
  deg off at 500 Hz). A zero-order-hold L is dominated by aliases of its
  64 dB high-frequency gain and misses the describing function by more than
  an order of magnitude (tests/test_fmu_numerics.py measures this).

The reset machinery (triggers: zero crossing, reset band, dwell time, fixed
instants, an external trigger signal; and method 1, the sampled trapezoidal
implementation a real-time target runs) is components/model/reset_element.py's,
written once for any (A, B, C, D, A_rho). Default rule: the element resets
when the input's sign differs from the sign of the last non-zero input
sample. An exact zero is no sign: 0 -> +1 after -1 is one reset, placed at
the zero sample; touching zero and returning to the same sign (+1, 0, +1)
does not reset.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from . import paper, describing
from .lti import DiscreteTF
from .reset_element import ResetElement, ramp_propagator, sore_ramp_propagator  # noqa: F401 (re-exported)
from .validation import greater, in_range, positive

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


def sore_matrices(omega_r: float, zeta_r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(A, B, C, D) of R(s) = 1/((s/w_r)^2 + 2 zeta_r s/w_r + 1), eq. Reset-lag."""
    w2 = omega_r * omega_r              # not ** 2: Python's float ** is libm's pow
    A = np.array([[0.0, 1.0], [-w2, -2.0 * zeta_r * omega_r]])
    return A, np.array([0.0, w2]), np.array([1.0, 0.0]), 0.0


def lead_tf(omega_r: float, zeta_r: float, omega_f: float, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) in s of L(s), eq. Linear-lead, with omega_ra = alpha*omega_r."""
    w_ra = alpha * omega_r
    ratio = omega_f / w_ra              # products, not libm's pow
    num = ratio * ratio * np.array([1.0, 2.0 * zeta_r * w_ra, w_ra * w_ra])
    return num, np.array([1.0, 2.0 * omega_f, omega_f * omega_f])


def lead_tustin(omega_r: float, zeta_r: float, omega_f: float, alpha: float,
                Ts: float) -> tuple[list[float], list[float]]:
    """(b, a) in z^-1 of L's bilinear (Tustin) equivalent at Ts, in closed form.

    L(s) = (n0 s^2 + n1 s + n2) / (s^2 + d1 s + d2) from lead_tf; with
    s = K (1 - z^-1)/(1 + z^-1), K = 2/Ts, and multiplied by (1 + z^-1)^2:
    b = (n0 K^2 + n1 K + n2, 2 (n2 - n0 K^2), n0 K^2 - n1 K + n2), a alike.
    Equals scipy.signal.cont2discrete(lead_tf(...), Ts, "bilinear") to
    rounding (tests/test_native_fmus.py); unnormalised (DiscreteTF divides
    by a[0]). components/native/models/cglp.c computes the same expressions.
    """
    (n0, n1, n2), (d0, d1, d2) = lead_tf(omega_r, zeta_r, omega_f, alpha)
    K = 2.0 / Ts
    K2 = K * K

    def bilinear(c0, c1, c2):
        return [float(c0 * K2 + c1 * K + c2), float(2.0 * (c2 - c0 * K2)), float(c0 * K2 - c1 * K + c2)]
    return bilinear(n0, n1, n2), bilinear(d0, d1, d2)


def cglp_matrices(omega_r: float, zeta_r: float, omega_f: float, alpha: float,
                  gamma: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]:
    """(A_r, B_r, C_r, D_r, A_rho) of CgLp exactly as printed in eq. Arhocglp."""
    w_ra = alpha * omega_r
    A = np.array([[0.0, 1.0, 0.0, 0.0],
                  [-omega_r ** 2, -2.0 * zeta_r * omega_r, 0.0, 0.0],
                  [0.0, 0.0, 0.0, 1.0],
                  [1.0, 0.0, -omega_f ** 2, -2.0 * omega_f]])
    B = np.array([0.0, omega_r ** 2, 0.0, 0.0])
    C = np.array([omega_f ** 2 / w_ra ** 2, 0.0,
                  omega_f ** 2 - omega_f ** 4 / w_ra ** 2,
                  2.0 * omega_f ** 2 * zeta_r / w_ra - 2.0 * omega_f ** 3 / w_ra ** 2])
    return A, B, C, 0.0, np.diag([gamma, gamma, 1.0, 1.0])


class CgLp:
    """Discrete CgLp: R = ResetElement(SORE, A_rho = gamma*I) then L by Tustin.

    Parameters: omega_r, omega_f [rad/s], zeta_r [-], alpha [-] (lead offset,
    paper 1.25), gamma [-] (reset factor, 0 = full reset, 1 = linear), Ts [s];
    the trigger (reset_band [V], dwell_time, reset_period, reset_phase [s],
    external_reset: the trigger watches the second input r) and ``method``
    (0 exact, 1 sampled) as components.model.reset_element describes them.
    Defaults: the paper's config-1 design (section 5.4), zero-crossing resets.
    Per sample: ``output(e, r)`` gives y(k) for input e(k) without committing;
    ``update(e, r)`` commits sample k and returns y(k).
    """

    def __init__(self, omega_r: float = paper.CGLP_CONFIG1["omega_r"], omega_f: float = paper.CGLP_CONFIG1["omega_f"],
                 zeta_r: float = paper.CGLP_CONFIG1["zeta_r"], alpha: float = paper.CGLP_ALPHA, gamma: float = 0.0,
                 Ts: float = paper.TS, reset_band: float = 0.0, dwell_time: float = 0.0, reset_period: float = 0.0,
                 reset_phase: float = 0.0, external_reset: bool = False, method: int = 0) -> None:
        self.omega_r = positive("omega_r", omega_r)
        self.zeta_r = positive("zeta_r", zeta_r)
        self.alpha = positive("alpha", alpha)
        self.omega_f = greater("omega_f", omega_f, "omega_r", self.omega_r)
        self.gamma = in_range("gamma", gamma, -1.0, 1.0)
        self.Ts = positive("Ts", Ts)
        self.external_reset = bool(external_reset)
        self.R = ResetElement(*sore_matrices(self.omega_r, self.zeta_r), self.gamma, self.Ts, method=method,
                              reset_band=reset_band, dwell_time=dwell_time, reset_period=reset_period,
                              reset_phase=reset_phase)
        self._lead_ba = lead_tustin(self.omega_r, self.zeta_r, self.omega_f, self.alpha, self.Ts)
        self.to_rest()

    def to_rest(self) -> None:
        """Back to rest: zero states, no input history, no resets counted."""
        self.lead = DiscreteTF(*self._lead_ba, name="CgLp lead")
        self.R.to_rest()

    @property
    def reset_count(self) -> int:
        return self.R.reset_count

    @property
    def x(self) -> list[float]:
        """R's state x_R."""
        return self.R.x

    def _trigger_input(self, r):
        return r if self.external_reset else None

    def pending_resets(self, e: float, r: float = 0.0, frac: float = 0.0) -> int:
        """reset_count as it stands once sample e is taken, read frac samples after it
        (ResetElement.pending_resets)."""
        return self.R.pending_resets(e, self._trigger_input(r), frac)

    def output(self, e: float, r: float = 0.0) -> float:
        return self.lead.output(self.R.state(e, self._trigger_input(r))[0])

    def update(self, e: float, r: float = 0.0) -> float:
        return self.lead.update(self.R.commit(e, self._trigger_input(r))[0])   # R's output C_r x_R = x_R[0]

    def snapshot(self) -> tuple[tuple, list[float]]:
        return self.R.snapshot(), list(self.lead.state)

    def restore(self, saved: tuple[tuple, list[float]]) -> None:
        self.R.restore(saved[0])
        self.lead.state[:] = saved[1]

    def describing_function(self, omega: ArrayLike, harmonics: Sequence[int] = (1,)) -> np.ndarray:
        """Continuous-time DF (eq. eq:tf) and odd HOSIDF of this design (zero-crossing resets)."""
        A, B, C, D, A_rho = cglp_matrices(self.omega_r, self.zeta_r, self.omega_f,
                                          self.alpha, self.gamma)
        return describing.describing_function(omega, A, B, C, D, A_rho, harmonics)


class ContinuousCgLp:
    """CgLp in continuous time: eq. GReset with the matrices of eq. Arhocglp, the reset as a
    state event. What the native FMU computes in FMI Model Exchange (components/native/models/cglp.c),
    written here once more so a test can hold the C model against it.

    State x = (x_R, x_L); dx/dt = A_r x + B_r u, y = C_r x. The trigger input e is u (or r
    when external_reset). Event indicator: sigma e with sigma the sign of the last non-zero e
    seen at an event (1.0 before there is one: nothing to cross yet). At an event the
    element resets, x -> A_rho x (x_R -> gamma x_R), when e is non-zero with a sign other
    than sigma; a zero is no sign (the zero-crossing rule of components.model.reset_element).
    ``step_event`` is true when an event is due without a root: the first non-zero e, or a
    crossing that went through an exact zero.
    """

    def __init__(self, omega_r: float = paper.CGLP_CONFIG1["omega_r"], omega_f: float = paper.CGLP_CONFIG1["omega_f"],
                 zeta_r: float = paper.CGLP_CONFIG1["zeta_r"], alpha: float = paper.CGLP_ALPHA, gamma: float = 0.0,
                 external_reset: bool = False) -> None:
        self.A, self.B, self.C, _, self.A_rho = cglp_matrices(
            positive("omega_r", omega_r), positive("zeta_r", zeta_r),
            greater("omega_f", omega_f, "omega_r", omega_r), positive("alpha", alpha),
            in_range("gamma", gamma, -1.0, 1.0))
        self.external_reset = bool(external_reset)
        self.x = np.zeros(4)
        self.sigma = 0.0
        self.reset_count = 0

    def _trigger(self, u, r):
        return r if self.external_reset else u

    def derivatives(self, u: float) -> np.ndarray:
        return self.A @ self.x + self.B * u

    def output(self) -> float:
        return float(self.C @ self.x)

    def indicator(self, u: float, r: float = 0.0) -> float:
        return self.sigma * self._trigger(u, r) if self.sigma != 0.0 else 1.0

    def step_event(self, u: float, r: float = 0.0) -> bool:
        e = self._trigger(u, r)
        return e != 0.0 and math.copysign(1.0, e) != self.sigma

    def event_update(self, u: float, r: float = 0.0) -> bool:
        """The jump of eq. GReset at an event; True when the element reset."""
        e = self._trigger(u, r)
        reset = e != 0.0 and self.sigma != 0.0 and math.copysign(1.0, e) != self.sigma
        if reset:
            self.x = self.A_rho @ self.x
            self.reset_count += 1
        if e != 0.0:
            self.sigma = math.copysign(1.0, e)
        return reset
