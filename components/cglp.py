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

Reset rule for samples: the element resets when the input's sign differs
from the sign of the last non-zero input sample. An exact zero is no sign:
0 -> +1 after -1 is one reset, placed at the zero sample; touching zero and
returning to the same sign (+1, 0, +1) does not reset.
"""
import math

import numpy as np
from scipy.linalg import expm

from . import paper, reset
from .lti import DiscreteTF
from .validation import greater, in_range, positive


def sore_matrices(omega_r, zeta_r):
    """(A, B, C, D) of R(s) = 1/((s/w_r)^2 + 2 zeta_r s/w_r + 1), eq. Reset-lag."""
    A = np.array([[0.0, 1.0], [-omega_r ** 2, -2.0 * zeta_r * omega_r]])
    return A, np.array([0.0, omega_r ** 2]), np.array([1.0, 0.0]), 0.0


def lead_tf(omega_r, zeta_r, omega_f, alpha):
    """(num, den) in s of L(s), eq. Linear-lead, with omega_ra = alpha*omega_r."""
    w_ra = alpha * omega_r
    num = (omega_f / w_ra) ** 2 * np.array([1.0, 2.0 * zeta_r * w_ra, w_ra ** 2])
    return num, np.array([1.0, 2.0 * omega_f, omega_f ** 2])


def lead_tustin(omega_r, zeta_r, omega_f, alpha, Ts):
    """(b, a) in z^-1 of L's bilinear (Tustin) equivalent at Ts, in closed form.

    L(s) = (n0 s^2 + n1 s + n2) / (s^2 + d1 s + d2) from lead_tf; with
    s = K (1 - z^-1)/(1 + z^-1), K = 2/Ts, and multiplied by (1 + z^-1)^2:
    b = (n0 K^2 + n1 K + n2, 2 (n2 - n0 K^2), n0 K^2 - n1 K + n2), a alike.
    Equals scipy.signal.cont2discrete(lead_tf(...), Ts, "bilinear") to
    rounding (tests/test_native_fmus.py); unnormalised (DiscreteTF divides
    by a[0]). components/native/cglp.c computes the same expressions.
    """
    (n0, n1, n2), (d0, d1, d2) = lead_tf(omega_r, zeta_r, omega_f, alpha)
    K = 2.0 / Ts
    K2 = K * K

    def bilinear(c0, c1, c2):
        return [float(c0 * K2 + c1 * K + c2), float(2.0 * (c2 - c0 * K2)), float(c0 * K2 - c1 * K + c2)]
    return bilinear(n0, n1, n2), bilinear(d0, d1, d2)


def cglp_matrices(omega_r, zeta_r, omega_f, alpha, gamma=0.0):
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


def ramp_propagator(A, B, h):
    """(Phi, G0, G1): x(h) = Phi x(0) + G0 e(0) + G1 e(h) for e linear on [0, h]."""
    n = A.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A * h
    M[:n, n] = B * h
    M[n, n + 1] = 1.0
    E = expm(M)
    return E[:n, :n], E[:n, n] - E[:n, n + 1], E[:n, n + 1]


def sore_ramp_propagator(A, B, h):
    """``ramp_propagator`` for a 2x2 A in plain floats (no expm).

    A reset inside a sample needs the propagator over a fraction of Ts; a
    scipy expm costs tens of microseconds, this a few. With
    M_j = int_0^h e^{As} s^j ds B: G0 = M1/h, G1 = M0 - M1/h. For
    h*|A| < 1 (short fractions of a sample) the Taylor series of Phi, M0, M1
    is summed to rounding; beyond (the full 10 kHz sample of config-1 has
    h*|A| ~ 40), Cayley-Hamilton's closed form
    e^{Ah} = e^{sh} (ch I + sh (A - sI)), s = tr(A)/2, q^2 = s^2 - det(A),
    with ch = cosh(qh), sh = sinh(qh)/q for q^2 > 0, ch = cos(wh),
    sh = sin(wh)/w with w^2 = -q^2 for q^2 < 0 (SORE's underdamped poles) and
    ch = 1, sh = h at q = 0; M0 = A^-1 (Phi - I) B and M1 = A^-1 (h Phi B - M0),
    whose cancellation is harmless there. Real arithmetic only, in an order
    components/native/sore.c repeats bit for bit.
    """
    (a, b), (c, d) = A
    b0, b1 = B
    if h * (abs(a) + abs(b) + abs(c) + abs(d)) < 1.0:
        # term_k = (A h)^k / k!: Phi = sum term_k, M0 = h sum term_k B/(k+1),
        # M1 = h^2 sum term_k B/(k+2)
        t00, t01, t10, t11 = 1.0, 0.0, 0.0, 1.0
        p00, p01, p10, p11 = 1.0, 0.0, 0.0, 1.0
        m0 = [b0, b1]
        m1 = [0.5 * b0, 0.5 * b1]
        for k in range(1, 40):
            t00, t01, t10, t11 = ((a * t00 + b * t10) * h / k, (a * t01 + b * t11) * h / k,
                                  (c * t00 + d * t10) * h / k, (c * t01 + d * t11) * h / k)
            tb0, tb1 = t00 * b0 + t01 * b1, t10 * b0 + t11 * b1
            p00, p01, p10, p11 = p00 + t00, p01 + t01, p10 + t10, p11 + t11
            m0[0] += tb0 / (k + 1)
            m0[1] += tb1 / (k + 1)
            m1[0] += tb0 / (k + 2)
            m1[1] += tb1 / (k + 2)
            if abs(t00) + abs(t01) + abs(t10) + abs(t11) < 1e-18:
                break
        m0 = (h * m0[0], h * m0[1])
        m1 = (h * h * m1[0], h * h * m1[1])
    else:
        s = 0.5 * (a + d)
        det = a * d - b * c
        q2 = s * s - det
        if q2 > 0.0:
            q = math.sqrt(q2)
            ch, sh = math.cosh(q * h), math.sinh(q * h) / q
        elif q2 < 0.0:
            w = math.sqrt(-q2)
            ch, sh = math.cos(w * h), math.sin(w * h) / w
        else:
            ch, sh = 1.0, h
        es = math.exp(s * h)
        p00, p01 = es * (ch + sh * (a - s)), es * sh * b
        p10, p11 = es * sh * c, es * (ch + sh * (d - s))

        def solve(r0, r1):          # A^-1 r
            return (d * r0 - b * r1) / det, (a * r1 - c * r0) / det
        m0 = solve(p00 * b0 + p01 * b1 - b0, p10 * b0 + p11 * b1 - b1)
        m1 = solve(h * (p00 * b0 + p01 * b1) - m0[0], h * (p10 * b0 + p11 * b1) - m0[1])
    g0 = (m1[0] / h, m1[1] / h)
    return ((p00, p01), (p10, p11)), g0, (m0[0] - g0[0], m0[1] - g0[1])


class CgLp:
    """Discrete CgLp reset element; see the module docstring for the method.

    Parameters: omega_r, omega_f [rad/s], zeta_r [-], alpha [-] (lead offset,
    paper 1.25), gamma [-] (reset factor, 0 = full reset, 1 = linear), Ts [s].
    Defaults: the paper's config-1 design (section 5.4).
    Per sample: ``output(e)`` gives y(k) for input e(k) without committing;
    ``update(e)`` commits sample k and returns y(k).
    """

    def __init__(self, omega_r=paper.CGLP_CONFIG1["omega_r"], omega_f=paper.CGLP_CONFIG1["omega_f"],
                 zeta_r=paper.CGLP_CONFIG1["zeta_r"], alpha=paper.CGLP_ALPHA, gamma=0.0, Ts=paper.TS):
        self.omega_r = positive("omega_r", omega_r)
        self.zeta_r = positive("zeta_r", zeta_r)
        self.alpha = positive("alpha", alpha)
        self.omega_f = greater("omega_f", omega_f, "omega_r", self.omega_r)
        self.gamma = in_range("gamma", gamma, -1.0, 1.0)
        self.Ts = positive("Ts", Ts)
        self._A, self._B, _, _ = sore_matrices(self.omega_r, self.zeta_r)
        self._AB = (tuple(map(tuple, self._A.tolist())), tuple(self._B.tolist()))
        self._full = sore_ramp_propagator(*self._AB, self.Ts)
        self._lead_ba = lead_tustin(self.omega_r, self.zeta_r, self.omega_f, self.alpha, self.Ts)
        self.reset()

    def reset(self):
        """Back to rest: zero states, no input history, no resets counted."""
        self.lead = DiscreteTF(*self._lead_ba, name="CgLp lead")
        self.x = [0.0, 0.0]
        self.e_prev = 0.0
        self.last_sign = 0.0
        self.reset_count = 0
        self._pending = None

    def _advance(self, e):
        """R's state at the current sample for input e, and whether it reset."""
        if self._pending is not None and self._pending[0] == e:
            return self._pending[1], self._pending[2]
        sign = (e > 0.0) - (e < 0.0)
        crossed = sign != 0 and self.last_sign != 0 and sign != self.last_sign
        x0, e0 = self.x, self.e_prev
        if crossed:
            theta = e0 / (e0 - e) if e0 != 0.0 else 0.0
            x = self._propagate(x0, e0, 0.0, theta * self.Ts)
            x = [self.gamma * x[0], self.gamma * x[1]]
            x = self._propagate(x, 0.0, e, (1.0 - theta) * self.Ts)
        else:
            (p00, p01), (p10, p11) = self._full[0]
            g0, g1 = self._full[1], self._full[2]
            x = [p00 * x0[0] + p01 * x0[1] + g0[0] * e0 + g1[0] * e,
                 p10 * x0[0] + p11 * x0[1] + g0[1] * e0 + g1[1] * e]
        self._pending = (e, x, crossed)
        return x, crossed

    def _propagate(self, x, e0, e1, h):
        if h <= 0.0:
            return list(x)
        ((p00, p01), (p10, p11)), g0, g1 = sore_ramp_propagator(*self._AB, h)
        return [p00 * x[0] + p01 * x[1] + g0[0] * e0 + g1[0] * e1,
                p10 * x[0] + p11 * x[1] + g0[1] * e0 + g1[1] * e1]

    def pending_resets(self, e):
        """reset_count as it stands once sample e is taken (0 or 1 added)."""
        return self.reset_count + int(self._advance(e)[1])

    def output(self, e):
        return self.lead.output(self._advance(e)[0][0])

    def update(self, e):
        x, crossed = self._advance(e)
        y = self.lead.update(x[0])
        self.x, self.e_prev = x, e
        if e != 0.0:
            self.last_sign = math.copysign(1.0, e)
        self.reset_count += int(crossed)
        self._pending = None
        return y

    def describing_function(self, omega, harmonics=(1,)):
        """Continuous-time DF (eq. eq:tf) and odd HOSIDF of this design."""
        A, B, C, D, A_rho = cglp_matrices(self.omega_r, self.zeta_r, self.omega_f,
                                          self.alpha, self.gamma)
        return reset.describing_function(omega, A, B, C, D, A_rho, harmonics)
