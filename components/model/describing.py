"""Reset elements in the frequency domain: describing function and HOSIDF.

A reset element (paper eq. GReset) is the linear system (A, B, C, D) whose
state jumps to ``A_rho @ x`` whenever its input crosses zero. For the input
sin(wt) the resets fall at t_k = k*pi/w and the periodic steady state is
half-wave antisymmetric. Writing x(t) = x_lin(t) + e^{A(t-t_k)} delta_k
(x_lin the linear steady state) and imposing x(t + pi/w) = -x(t) across one
reset gives

    delta = -(I + A_rho E)^-1 (I - A_rho) x_lin(0),   E = e^{A pi/w},
    x_lin(0) = -((A/w)^2 + I)^-1 B / w,

and the n-th (odd) harmonic of the output, as |H_n| sin(n w t + arg H_n),

    H_n = C (j n w I - A)^-1 j Theta B + D*[n == 1],
    Theta = (2/pi) (I + E) (I + A_rho E)^-1 (I - A_rho) ((A/w)^2 + I)^-1.

For n = 1 this is the paper's eq. eq:tf, with its matrix "fraction" read as
the LEFT division (I + A_rho E)^-1 (I - A_rho). The two readings agree when
A_rho = 0 but not for CgLp, where only two of four states reset;
``steady_state_harmonics`` (an exact piecewise simulation) is the arbiter.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Iterable, Sequence

    from numpy.typing import ArrayLike


class SteppedElement(Protocol):
    """What ``measured_harmonics`` steps: a discrete element brought to rest by reset(), fed e by update(e)."""

    def reset(self) -> None: ...

    def update(self, e: float) -> float: ...


def expm(M: ArrayLike) -> np.ndarray:
    """scipy.linalg.expm, imported when a describing function is first asked for (not by the FMUs)."""
    from scipy.linalg import expm as scipy_expm
    return scipy_expm(M)


def _batch_solve(M, rhs):
    return np.linalg.solve(M, rhs[..., None] if rhs.ndim == M.ndim - 1 else rhs)


def theta(omega: ArrayLike, A: ArrayLike, A_rho: ArrayLike) -> np.ndarray:
    """Theta_rho(w) of eq. eq:tf (left-division reading), shape (len(w), n, n)."""
    omega = np.atleast_1d(np.asarray(omega, float))
    A = np.asarray(A, float)
    n = A.shape[0]
    eye = np.eye(n)
    E = expm(A[None] * (np.pi / omega)[:, None, None])
    left = eye + E
    middle = np.linalg.solve(eye + A_rho @ E, np.broadcast_to(eye - A_rho, E.shape))
    Aw = A[None] / omega[:, None, None]
    right = np.linalg.inv(Aw @ Aw + eye)
    return (2.0 / np.pi) * left @ middle @ right


def describing_function(omega: ArrayLike, A: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike, A_rho: ArrayLike,
                        harmonics: Sequence[int] = (1,)) -> np.ndarray:
    """Sinusoidal-input describing function (n = 1) and HOSIDF (odd n > 1).

    Returns a complex array of shape (len(harmonics), len(omega)); even
    harmonics of a zero-crossing reset element vanish and give 0.
    Implements eq. eq:tf for n = 1 (see module docstring for the reading).
    """
    omega = np.atleast_1d(np.asarray(omega, float))
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(-1)
    C = np.asarray(C, float).reshape(-1)
    A_rho = np.asarray(A_rho, float)
    n = A.shape[0]
    jtheta_b = 1j * (theta(omega, A, A_rho) @ B)          # (m, n)
    out = np.zeros((len(harmonics), omega.size), complex)
    for row, h in enumerate(harmonics):
        if h % 2 == 0:
            continue
        resolvent = 1j * h * omega[:, None, None] * np.eye(n) - A
        x = np.linalg.solve(resolvent, jtheta_b[..., None])[..., 0]
        out[row] = x @ C
        if h == 1:
            out[row] += np.linalg.solve(resolvent, np.broadcast_to(B, (omega.size, n))[..., None])[..., 0] @ C
            out[row] += float(np.squeeze(D))
    return out


def steady_state_harmonics(omega: float, A: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike, A_rho: ArrayLike,
                           harmonics: Iterable[int] = (1,), samples: int = 4096,
                           reset_phase: float = 0.0) -> np.ndarray:
    """First and higher harmonics of the exact periodic steady state.

    Independent of eq. eq:tf: iterates the reset map over half periods until
    the state after a reset repeats (so it also converges when the reset
    contraction is slow), then evaluates the exact trajectory
    x(t) = x_lin(t) + e^{A t} (x(0+) - x_lin(0)) on a fine grid over one half
    period and projects y onto sin/cos by the trapezoid rule. Scalar omega.
    Resets at w t = k pi - reset_phase (0: the zero crossings); t is counted
    from a reset, the input there is sin(w t - reset_phase).
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(-1)
    C = np.asarray(C, float).reshape(-1)
    A_rho = np.asarray(A_rho, float)
    n = A.shape[0]
    G = np.linalg.solve(1j * omega * np.eye(n) - A, B) * np.exp(-1j * reset_phase)  # x_lin = Im(G e^{jwt})
    half = np.pi / omega
    E = expm(A * half)
    x0_lin = G.imag
    x = A_rho @ x0_lin                                        # start just after a reset
    for _ in range(100000):
        # state just before the next reset (t = pi/w), where x_lin = -x0_lin
        before = -x0_lin + E @ (x - x0_lin)
        nxt = -(A_rho @ before)                               # mirrored back to t = 0+
        if np.max(np.abs(nxt - x)) <= 1e-15 * (1.0 + np.max(np.abs(x))):
            x = nxt
            break
        x = nxt
    t = np.linspace(0.0, half, samples + 1)
    step = expm(A * (half / samples))
    dev = np.empty((t.size, n))
    dev[0] = x - x0_lin
    for i in range(1, t.size):
        dev[i] = step @ dev[i - 1]
    xlin = np.imag(G[None, :] * np.exp(1j * omega * t)[:, None])
    wt = omega * t - reset_phase                              # the input's phase
    y = (xlin + dev) @ C + float(np.squeeze(D)) * np.sin(wt)
    out = []
    for h in harmonics:
        # half-wave antisymmetry: odd harmonics = 2x the half-period integral
        s = np.trapezoid(y * np.sin(h * wt), t) * 2 * omega / np.pi
        c = np.trapezoid(y * np.cos(h * wt), t) * 2 * omega / np.pi
        out.append((s + 1j * c) if h % 2 else 0j)
    return np.array(out)


def shifted_describing_function(omega: ArrayLike, A: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike,
                                A_rho: ArrayLike, phi: float, harmonics: Sequence[int] = (1,)) -> np.ndarray:
    """DF and odd HOSIDF for the input sin(wt) with resets at w t = k pi - phi.

    eq. eq:tf's derivation with the resets moved by phi: in tau = t + phi/w
    the input is sin(w tau - phi), x_lin = Im(G' e^{jw tau}) with
    G' = (jwI - A)^-1 B e^{-j phi}, resets at tau = k pi/w, and

        delta = -(I + A_rho E)^-1 (I - A_rho) Im(G'),   E = e^{A pi/w},
        H_n = e^{j n phi} j (2w/pi) C (j n w I - A)^-1 (I + E) delta
              + [n == 1] (C (jwI - A)^-1 B + D).

    phi = 0 is ``describing_function``. Shape (len(harmonics), len(omega)).
    """
    omega = np.atleast_1d(np.asarray(omega, float))
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(-1)
    C = np.asarray(C, float).reshape(-1)
    A_rho = np.asarray(A_rho, float)
    eye = np.eye(A.shape[0])
    out = np.zeros((len(harmonics), omega.size), complex)
    for col, w in enumerate(omega):
        G = np.linalg.solve(1j * w * eye - A, B)
        E = expm(A * np.pi / w)
        delta = -np.linalg.solve(eye + A_rho @ E, (eye - A_rho) @ (G * np.exp(-1j * phi)).imag)
        for row, h in enumerate(harmonics):
            if h % 2 == 0:
                continue
            jump = C @ np.linalg.solve(1j * h * w * eye - A, (eye + E) @ delta)
            out[row, col] = np.exp(1j * h * phi) * 2j * w / np.pi * jump
            if h == 1:
                out[row, col] += C @ G + float(np.squeeze(D))
    return out


def band_describing_function(omega: ArrayLike, amplitude: float, delta: float, A: ArrayLike, B: ArrayLike,
                             C: ArrayLike, D: ArrayLike, A_rho: ArrayLike,
                             harmonics: Sequence[int] = (1,)) -> np.ndarray:
    """DF with a reset band [-delta, delta] for the input amplitude*sin(wt).

    The sinusoid enters the band at w t = k pi - arcsin(delta/amplitude):
    ``shifted_describing_function`` with that phase, amplitude dependent. At
    delta >= amplitude the input never leaves the band: no reset, linear.
    """
    if delta >= amplitude:
        return shifted_describing_function(omega, A, B, C, D, np.eye(np.shape(A)[0]), 0.0, harmonics)
    return shifted_describing_function(omega, A, B, C, D, A_rho, np.arcsin(delta / amplitude), harmonics)


def measured_harmonics(element: SteppedElement, omega: float, Ts: float, amplitude: float = 1.0,
                       harmonics: Iterable[int] = (1,), settle: float = 0.2, periods: float = 20) -> np.ndarray:
    """H_n measured in the time domain: y ~ sum |H_n| amplitude sin(n w t + arg H_n).

    ``element`` (anything with to_rest() and update(e) -> y) is stepped from
    rest on amplitude*sin(w k Ts) for ``settle`` seconds, then y is projected
    onto e^{-j n w t} over ``periods`` periods (exact when a period is a whole
    number of samples). For the triggers without a describing function.
    """
    element.to_rest()
    start = int(round(settle / Ts))
    n = int(round(periods * 2 * np.pi / (omega * Ts)))
    t = np.arange(start + n) * Ts
    y = np.array([element.update(float(v)) for v in amplitude * np.sin(omega * t)])[start:]
    return np.array([2j * np.mean(y * np.exp(-1j * h * omega * t[start:])) / amplitude for h in harmonics])
