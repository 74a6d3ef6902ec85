"""The linear model of a loop, derived from its topology (orchestrator.topologies).

Every block of a topology becomes one or more SISO pieces, wired by the
topology's own signed connections; nothing is written out per loop:

* Reference: the external input ``r`` (its output feeds the pieces it drives).
* Sum: a static piece y = sum_i sign_i u_i.
* HinfController, LinearFilter: their transfer functions from the block's
  coefficients (LinearFilter: pieces F on u and F_b on u_b, summed).
* PiezoPlant: P_n (eq. plantnominal) in continuous time, P_nd = ZOH{P_n} at
  Ts in discrete time; saturation, slew limit, hysteresis and noise are
  outside it. With a plant mismatch or an amplifier pole (components.model.plant)
  the plant's own realisation of (1 + gain_error) P_n M(s) w_a/(s + w_a),
  ZOH-exact in discrete time as simulated; its output u_amp (when connected)
  a second piece on plant.u, w_a/(s + w_a) or 1 (ZOH of the pole alone: both
  pieces hold plant.u, so in discrete time the pole appears twice, once
  unobservable).
* CgLp: eq. Arhocglp in continuous time, its reset states the SORE's two; in
  discrete time the SORE by FOH and the lead by Tustin, as components.model.cglp
  implements them; in the frequency domain its describing function (eq. eq:tf).

``state_space`` closes the loop (components.model.lti.interconnect) for the
stability analysis (eq. resetstab); ``frequency_response`` solves the same
wiring frequency by frequency for the sensitivity analysis.
"""
from typing import NamedTuple

import numpy as np
import scipy.signal as sg
from numpy.typing import ArrayLike

from components.model import cglp, designs, paper
from components.model.cores import CGLP_PARAMETERS, DEFAULT_TF, defaults, make_plant
from components.model.lti import check_coefficients, d2c_tustin_ss, interconnect, z_inverse, ztf_ss

from ..topologies import Overrides, Topology
from .frequency import cglp_df

CGLP_DEFAULTS = {name: default for name, (default, *_) in CGLP_PARAMETERS.items()}
STATIC = (np.zeros((0, 0)), np.zeros(0), np.zeros(0), 1.0)


class Pieces(NamedTuple):
    """A topology as SISO pieces: what components.model.lti.interconnect closes."""
    blocks: dict            # piece -> (A, B, C, D), or for kind 'frequency' f [Hz] -> complex array
    connections: list       # (source piece, destination piece, sign)
    inputs: list            # (external input, destination piece, sign)
    resets: tuple           # ((piece, state indices, gamma), ...): every CgLp's resetting states
    outputs: dict           # "instance.output" -> piece
    ports: dict             # "instance.input" -> [(piece, sign)]


def _coefficients(params, name, default):
    keys = sorted((k for k in params if k.startswith(f"{name}[")), key=lambda k: int(k[len(name) + 1:-1]))
    return np.array([params[k] for k in keys], float) if keys else np.asarray(default, float)


def _tf(b, a, kind):
    b, a = check_coefficients(b, a)          # trims the FMU parameters' zero padding: no spurious delays
    if kind == "frequency":
        return lambda f: sg.freqz(b, a, worN=np.atleast_1d(np.asarray(f, float)), fs=1.0 / paper.TS)[1]
    ss = ztf_ss(b, a)
    return d2c_tustin_ss(*ss) if kind == "continuous" else ss


def _ss(ss, kind):
    """A continuous (A, B, C, D) as a piece of ``kind``: itself, ZOH at Ts, or the ZOH's response."""
    if kind == "continuous":
        return ss
    A, B, C, D = (np.atleast_2d(m) for m in ss)
    Ad, Bd, Cd, Dd, _ = sg.cont2discrete((A, B.reshape(-1, 1), C.reshape(1, -1), D), paper.TS, method="zoh")
    if kind == "discrete":
        return Ad, Bd, Cd, Dd

    def response(f: ArrayLike) -> np.ndarray:
        z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(f, float)) * paper.TS)
        x = solve_each(z[:, None, None] * np.eye(len(Ad)) - Ad, np.broadcast_to(Bd[:, 0], (z.size, len(Ad))))
        return np.sum(x * Cd[0], axis=1) + Dd[0, 0]
    return response


def _plant(params, kind):
    plant = make_plant({**defaults("PiezoPlant"), **params})
    if plant.state_space()[0].shape != (4, 4) or plant.gain_error:    # mismatch or amplifier pole
        return _ss(plant.state_space(), kind)
    nominal = paper.plant_nominal(params.get("Pn_K", paper.P_N_GAIN),
                                  ([1.0, params.get("Pn_z1", paper.P_N_ZEROS[0][1]),
                                    params.get("Pn_z0", paper.P_N_ZEROS[0][2])],),
                                  ([1.0, params.get("Pn_a1", paper.P_N_POLES[0][1]),
                                    params.get("Pn_a0", paper.P_N_POLES[0][2])],
                                   [1.0, params.get("Pn_b1", paper.P_N_POLES[1][1]),
                                    params.get("Pn_b0", paper.P_N_POLES[1][2])]))
    if kind == "continuous":
        return sg.tf2ss(*nominal)
    num, den = designs.p_nd(nominal=nominal)
    if kind == "frequency":
        return _tf(*z_inverse(num, den), kind)
    return sg.tf2ss(num, den)


def _cglp(name, params, kind):
    """{piece: model}, input piece, output piece, reset (piece, states) of one CgLp."""
    p = {k: float(params.get(k, v)) for k, v in CGLP_DEFAULTS.items()}
    design = (p["omega_r"], p["zeta_r"], p["omega_f"], p["alpha"])
    if kind == "frequency":
        def df(f: ArrayLike) -> np.ndarray:
            return cglp_df(2 * np.pi * np.atleast_1d(f), p["omega_r"], p["zeta_r"], p["omega_f"], p["alpha"],
                           p["gamma"])
        return {name: df}, name, name, None
    if kind == "continuous":
        A, B, C, D, _ = cglp.cglp_matrices(*design)
        return {name: (A, B, C, D)}, name, name, (name, (0, 1))
    A, B, C, D = cglp.sore_matrices(p["omega_r"], p["zeta_r"])
    sore = sg.cont2discrete((A, B[:, None], C[None, :], [[D]]), paper.TS, method="foh")[:4]
    b, a, _ = sg.cont2discrete(cglp.lead_tf(*design), paper.TS, method="bilinear")
    return {f"{name}/sore": sore, name: ztf_ss(np.squeeze(b), a)}, f"{name}/sore", name, (f"{name}/sore", (0, 1))


class _Wiring:
    """What pieces() gathers block by block: the pieces, the chains inside blocks, the
    input ports, the output ports, the external inputs and the reset states."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.blocks, self.inputs_of, self.outputs, self.chain, self.external, self.resets = {}, {}, {}, [], set(), []
        self.static = (lambda f: np.ones(np.size(f), complex)) if kind == "frequency" else STATIC

    def reference(self, name, params, topology):
        self.external.add(f"{name}.y")

    def sum(self, name, params, topology):
        self.blocks[name] = self.static
        self.inputs_of.update({f"{name}.u{i}": [(name, float(params.get(f"sign{i}", s)))]
                               for i, s in enumerate((1.0, -1.0, 0.0, 0.0), start=1)})
        self.outputs[f"{name}.y"] = name

    def filter(self, name, params, topology):
        """F on u and, where its coefficients are not zero, F_b on u_b, summed."""
        model = topology.blocks[name].model
        b, a = (_coefficients(params, c, d) for c, d in zip(("b", "a"), DEFAULT_TF[model]))
        bb, ab = _coefficients(params, "b_b", [0.0]), _coefficients(params, "a_b", [1.0])
        self.blocks[f"{name}/u"], self.blocks[name] = _tf(b, a, self.kind), self.static
        self.chain.append((f"{name}/u", name, 1.0))
        self.inputs_of[f"{name}.u"] = [(f"{name}/u", 1.0)]
        if np.any(bb):
            self.blocks[f"{name}/u_b"] = _tf(bb, ab, self.kind)
            self.chain.append((f"{name}/u_b", name, 1.0))
            self.inputs_of[f"{name}.u_b"] = [(f"{name}/u_b", 1.0)]
        self.outputs[f"{name}.y"] = name

    def plant(self, name, params, topology):
        self.blocks[name] = _plant(params, self.kind)
        self.inputs_of[f"{name}.u"] = [(name, 1.0)]
        self.outputs[f"{name}.y"] = name
        if any(src == f"{name}.u_amp" for src, _ in topology.connections):
            amplifier = make_plant({**defaults("PiezoPlant"), **params}).amplifier_state_space()
            self.blocks[f"{name}/u_amp"] = _ss(amplifier, self.kind) if len(amplifier[0]) else self.static
            self.inputs_of[f"{name}.u"].append((f"{name}/u_amp", 1.0))
            self.outputs[f"{name}.u_amp"] = f"{name}/u_amp"

    def cglp(self, name, params, topology):
        parts, first, last, reset = _cglp(name, params, self.kind)
        self.blocks.update(parts)
        if first != last:
            self.chain.append((first, last, 1.0))
        self.inputs_of[f"{name}.u"] = [(first, 1.0)]
        self.outputs[f"{name}.y"] = last
        if reset is not None:
            self.resets.append((*reset, float(params.get("gamma", CGLP_DEFAULTS["gamma"]))))


_BUILDERS = {"Reference": _Wiring.reference, "Sum": _Wiring.sum, "PiezoPlant": _Wiring.plant,
             "CgLp": _Wiring.cglp, **{model: _Wiring.filter for model in DEFAULT_TF}}
"""Block model -> the _Wiring method that turns one block of it into pieces."""


def pieces(topology: Topology, kind: str, overrides: Overrides | None = None) -> Pieces:
    """The Pieces of ``topology`` for kind 'continuous', 'discrete' or 'frequency'."""
    if kind not in ("continuous", "discrete", "frequency"):
        raise ValueError(f"kind = {kind!r} is not 'continuous', 'discrete' or 'frequency'")
    overrides = overrides or {}
    w = _Wiring(kind)
    for name, block in topology.blocks.items():
        if block.model not in _BUILDERS:
            raise ValueError(f"block '{name}': no linear model of {block.model}")
        _BUILDERS[block.model](w, name, {**block.parameters, **overrides.get(name, {})}, topology)
    connections, inputs = list(w.chain), []
    for src, dst in topology.connections:
        for piece, sign in w.inputs_of.get(dst, []):
            if src in w.external:
                inputs.append((src, piece, sign))
            elif src in w.outputs:
                connections.append((w.outputs[src], piece, sign))
            else:
                raise ValueError(f"connection {src} -> {dst}: {src} has no linear model")
    return Pieces(w.blocks, connections, inputs, tuple(w.resets), w.outputs, w.inputs_of)


def state_space(topology: Topology, kind: str, overrides: Overrides | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(A, A_rho) of the closed loop (external inputs set to zero); A_rho is 1 except
    each CgLp's reset factor gamma on its own resetting states (eq. resetstab)."""
    p = pieces(topology, kind, overrides)
    loop = interconnect(p.blocks, p.connections, p.inputs)
    rho = np.ones(len(loop.A))
    for piece, states, gamma in p.resets:
        rho[loop.slices[piece].start + np.asarray(states)] = gamma
    return loop.A, np.diag(rho)


def response(topology: Topology, kind: str, output: str = "plant.y",
             overrides: Overrides | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the closed loop from its external inputs (columns in order of first
    appearance) to ``output`` ("instance.output", a strictly proper piece's): in discrete
    time x(k+1) = A x(k) + B w(k), y(k) = C x(k)."""
    p = pieces(topology, kind, overrides)
    loop = interconnect(p.blocks, p.connections, p.inputs)
    piece = p.outputs[output]
    _, _, c, d = p.blocks[piece]
    if np.any(np.asarray(d) != 0.0):
        raise ValueError(f"{output} has direct feedthrough: no (A, B, C) of it alone")
    C = np.zeros(len(loop.A))
    C[loop.slices[piece]] = np.ravel(c)
    return loop.A, loop.B, C


def frequency_response(topology: Topology, f: ArrayLike, inject: str, output: str,
                       overrides: Overrides | None = None) -> np.ndarray:
    """Response [complex] at f [Hz] from a disturbance added to the input port ``inject``
    ("instance.input") to the output port ``output`` ("instance.output"), the CgLp by its
    describing function: y = (I - G M)^-1 G E w solved at every frequency."""
    p = pieces(topology, "frequency", overrides)
    names = list(p.blocks)
    index = {n: i for i, n in enumerate(names)}
    f = np.atleast_1d(np.asarray(f, float))
    M = np.zeros((len(names), len(names)))
    for src, dst, sign in p.connections:
        M[index[dst], index[src]] += sign
    E = np.zeros(len(names))
    for piece, sign in p.ports[inject]:
        E[index[piece]] += sign
    G = np.array([p.blocks[n](f) for n in names]).T          # (frequency, piece)
    # all frequencies at once: diag(G_k) M is G_k's row scaling of M, the same products
    y = solve_each(np.eye(len(names)) - G[:, :, None] * M, G * E)
    return y[:, index[p.outputs[output]]]


def solve_each(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A[k] x[k] = b[k] for every k (A complex (m, n, n), b (m, n)): Gaussian elimination
    with partial pivoting in a fixed order, in real elementwise arithmetic. LAPACK's solve goes
    through the BLAS kernel (its summation order and FMA use follow OPENBLAS_CORETYPE), so its
    last bits, and the report's numbers, would follow the machine; these products and sums do not."""
    ar, ai = np.array(A.real, float), np.array(np.imag(A), float)
    br, bi = np.array(np.real(b), float), np.array(np.imag(b), float)
    m, n = br.shape
    rows = np.arange(m)
    for k in range(n):
        p = k + np.argmax(ar[:, k:, k] ** 2 + ai[:, k:, k] ** 2, axis=1)   # |pivot|^2, no hypot
        if np.any(p != k):                                             # swap rows k and p
            for x in (ar, ai, br, bi):
                x[rows, k], x[rows, p] = x[rows, p].copy(), x[rows, k].copy()
        pr, pi = ar[:, k, k], ai[:, k, k]
        d = pr * pr + pi * pi
        lr = (ar[:, k + 1:, k] * pr[:, None] + ai[:, k + 1:, k] * pi[:, None]) / d[:, None]   # a_ik / a_kk
        li = (ai[:, k + 1:, k] * pr[:, None] - ar[:, k + 1:, k] * pi[:, None]) / d[:, None]
        ur, ui = ar[:, None, k, k + 1:], ai[:, None, k, k + 1:]
        ar[:, k + 1:, k + 1:] -= lr[..., None] * ur - li[..., None] * ui
        ai[:, k + 1:, k + 1:] -= lr[..., None] * ui + li[..., None] * ur
        vr, vi = br[:, k, None], bi[:, k, None]
        br[:, k + 1:] -= lr * vr - li * vi
        bi[:, k + 1:] -= lr * vi + li * vr
    xr, xi = np.empty_like(br), np.empty_like(bi)
    for k in range(n - 1, -1, -1):
        sr = br[:, k] - np.sum(ar[:, k, k + 1:] * xr[:, k + 1:] - ai[:, k, k + 1:] * xi[:, k + 1:], axis=1)
        si = bi[:, k] - np.sum(ar[:, k, k + 1:] * xi[:, k + 1:] + ai[:, k, k + 1:] * xr[:, k + 1:], axis=1)
        pr, pi = ar[:, k, k], ai[:, k, k]
        d = pr * pr + pi * pi
        xr[:, k], xi[:, k] = (sr * pr + si * pi) / d, (si * pr - sr * pi) / d
    return xr + 1j * xi
