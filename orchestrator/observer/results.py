"""What a run leaves behind: error metrics, the error's cumulative PSD, the CSV
of every signal and a JSON record of how it was made. Files are written atomically.

Every power is a mean square [nm^2] of e over the window after settling
(outcome.SETTLE_S), e converted from sensor volts at components.model.paper.SENSOR_GAIN.

Harmonics (``harmonic_powers``): e is fitted, in one linear least-squares
problem, by a constant plus cos/sin at every harmonic k f0 below Nyquist
(at most MAX_HARMONICS); the power of harmonic k is (a_k^2 + b_k^2)/2, the
A^2/2 of that sinusoid. The fit is joint, so it is exact for any sum of a
constant and harmonics whether or not the window holds a whole number of
periods (a per-harmonic projection or an FFT bin would leak between them);
on a whole number of periods the columns are orthogonal and it equals the
FFT bins at k f0. Its normal equations are built in closed form (the sums
of cos/sin products are Dirichlet kernels) and e is projected block by
block, so memory stays O(K^2 + N) and time O(N K).
"""
from __future__ import annotations

import csv
import functools
import io
import math
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING

import numpy as np

from components.packaging.files import write_atomically
from components.model.paper import SENSOR_GAIN

from . import kernel
from .outcome import SETTLE_S

if TYPE_CHECKING:
    from pathlib import Path

    from numpy.typing import ArrayLike

SPLIT_HZ = 200.0
"""Band split of the error energy: the paper's CPSDs are read around Q's 228 Hz corner."""
MAX_HARMONICS = 500
"""Harmonics fitted at most (f0 < 10 Hz at 10 kHz reaches it): the normal equations are (2K+1)^2."""
CPSD_MAX_ROWS = 5000
"""The CPSD file keeps every FFT bin up to this many rows (runs up to ~1.1 s at 10 kHz: the
paper's 1 s experiment at full resolution; formatting the rows was 40 % of a longer run's cost
beyond the simulation); beyond, every
s-th bin (s the smallest stride that fits), plus the last bin below SPLIT_HZ and the last bin. A
cumulative curve needs no averaging: each kept row is the exact cumulative power at its frequency."""
_BLOCK = 1024
"""Samples per block of the harmonic projection (its phasor table is _BLOCK x (K+1) complex)."""


def settled_nm(time: ArrayLike, e: ArrayLike) -> np.ndarray:
    """e [nm] over the window after settling."""
    return np.asarray(e, float)[np.asarray(time) >= SETTLE_S] * (1e3 / SENSOR_GAIN)


def power_spectrum(e_nm: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """(f [Hz], power [nm^2] per bin): the one-sided periodogram of one DFT, summing to mean(e^2)."""
    dft = rdft(e_nm)
    spectrum = np.square(dft.real)
    spectrum += np.square(dft.imag)
    del dft
    spectrum /= e_nm.size ** 2
    spectrum[1:] *= 2.0                                   # one-sided; sums to mean(e^2)
    if e_nm.size % 2 == 0:
        spectrum[-1] /= 2.0
    return np.fft.rfftfreq(e_nm.size, Ts), spectrum


FFT_DIRECT = 2 ** 17
"""Lengths up to this go to numpy.fft.rfft as they are."""
SMOOTH_PRIME = 100
"""Lengths whose prime factors are all up to this go to numpy.fft.rfft too: no Bluestein there."""


def rdft(x: ArrayLike) -> np.ndarray:
    """numpy.fft.rfft(x) to rounding, in memory of about one complex copy of x.

    A long window's length rarely factors into small primes (60 s at 10 kHz
    settles to 599001 = 3 x 13 x 15359), and pocketfft then runs Bluestein's
    algorithm at the next fast length above 2N: ~87 MB for that window. With
    N = P M, M the largest prime factor, the four-step Cooley-Tukey
    decomposition X[q M + m] = sum_r w_P^(r q) [w_N^(r m) DFT_M(x[r::P])[m]]
    needs only DFTs of length M (its Bluestein scratch is small), row by row,
    and of length P in place. The same exact DFT, another order of rounding (~1e-15)."""
    x = np.asarray(x, float)
    n = x.size
    m = _largest_prime_factor(n)
    p = n // m
    if n <= FFT_DIRECT or p == 1 or m <= SMOOTH_PRIME:
        return np.fft.rfft(x)
    t = np.empty((p, m), complex)
    k = np.arange(m)
    for r in range(p):                 # row r: DFT_M of x[r::P], times the twiddles w_N^(r m) (phase mod N)
        t[r] = np.fft.fft(x[r::p])
        if r:
            t[r] *= np.exp(-2j * np.pi * ((r * k) % n) / n)
    np.fft.fft(t, axis=0, out=t)
    return t.reshape(-1)[:n // 2 + 1]                     # index q M + m


def _largest_prime_factor(n):
    largest, f = 1, 2
    while f * f <= n:
        while n % f == 0:
            largest, n = f, n // f
        f += 1
    return max(largest, n) if n > 1 else largest


def harmonic_count(f0: float, Ts: float) -> int:
    """K: the harmonics k f0 strictly below Nyquist (a sinusoid at Nyquist has no A^2/2), at most MAX_HARMONICS."""
    if not f0 > 0.0:
        return 0
    return min(int(math.ceil(0.5 / (Ts * f0) - 1e-9)) - 1, MAX_HARMONICS)


def harmonic_powers(e_nm: np.ndarray, Ts: float, f0: float) -> dict[int, float]:
    """{k: (a_k^2 + b_k^2)/2} [nm^2], k = 1..K, from the joint least-squares fit of
    c + sum_k a_k cos(2 pi k f0 t) + b_k sin(2 pi k f0 t) to e (module docstring).
    Empty when f0 is 0 or the window is shorter than one period of f0 (or than 2K+1 samples)."""
    return harmonic_fit(e_nm, Ts, f0)[0]


def harmonic_fit(e_nm: np.ndarray, Ts: float, f0: float,
                 compiled: bool | None = None) -> tuple[dict[int, float], float | None]:
    """(harmonic_powers, removed): ``removed`` = mean(e^2) - mean((e - h)^2) [nm^2], h the fitted
    harmonics (without the constant), which is sum_k A_k^2/2 on a whole number of periods; None
    when there is no fit. The projection, the substitutions and ``removed`` run in C (kernel.py,
    fit_kernel.c) where it can be built, else (and with ``compiled`` False) in numpy, to the same bits."""
    n, K = e_nm.size, harmonic_count(f0, Ts)
    if K == 0 or n * Ts * f0 < 1.0 or n < 2 * K + 1:
        return {}, None
    cycles = f0 * Ts                                      # of harmonic 1 per sample
    gram, L = _normal_matrix(n, cycles, K)
    lib = None if compiled is False else kernel.library()
    if compiled and lib is None:
        raise RuntimeError("the harmonic fit's C kernel needs a C compiler (set CC or install cc)")
    if lib is None:
        projection = _projections(e_nm, cycles, K)        # sum e_n exp(i k theta n), k = 0..K
        rhs = np.concatenate([projection.real, projection.imag[1:]])
        beta = cholesky_substitute(L, rhs)
        h = beta[1:]                                      # the harmonics' coefficients, the constant left out
        removed = (2.0 * np.sum(h * rhs[1:]) - np.sum(h * np.sum(gram[1:, 1:] * h, axis=1))) / n
    else:
        projection = _projections_compiled(lib, np.ascontiguousarray(e_nm, float), cycles, K)
        rhs = np.concatenate([projection.real, projection.imag[1:]])
        upper, diagonal = _substitution_tables(n, cycles, K)
        beta, y, scratch = np.empty(2 * K + 1), np.empty(2 * K + 1), np.empty(4 * K + 2)
        lib.rdob_substitute(L.ctypes.data, upper.ctypes.data, diagonal.ctypes.data, rhs.ctypes.data, 2 * K + 1,
                            y.ctypes.data, beta.ctypes.data, scratch.ctypes.data)
        h, tail = beta[1:], np.ascontiguousarray(rhs[1:])
        removed = lib.rdob_removed(gram.ctypes.data, h.ctypes.data, tail.ctypes.data, 2 * K, float(n),
                                   scratch.ctypes.data)
    # Python floats: numpy scalars cost 1 us each
    return {k: harmonic_power(a, b) for k, a, b in zip(range(1, K + 1), beta[1:K + 1].tolist(),
                                                         beta[K + 1:].tolist())}, float(removed)


def harmonic_power(a: float, b: float) -> float:
    """(a^2 + b^2)/2, the power of a cos + b sin, each operation rounded once: a * a, not a ** 2, which is libm's
    pow (numpy's scalar and Python's float alike) and, in glibc, not the nearest double of a^2 in ~1e-3 of cases."""
    return 0.5 * (a * a + b * b)


@functools.lru_cache(maxsize=4)     # the same for every run of a sweep with one window and f0
def _normal_matrix(n, cycles, K):
    """(G, L): the Gram matrix of the constant and cos/sin of harmonics 1..K over n samples (in
    closed form, Dirichlet kernels) and its Cholesky factor; G and L depend on the window, not on e."""
    m = np.arange(2 * K + 1)
    phase = 2 * np.pi * ((m * cycles + 0.5) % 1.0 - 0.5)  # m theta reduced to [-pi, pi)
    half = np.sin(phase / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        dirichlet = np.where(half == 0.0, n, np.sin(n * phase / 2) / half)
    S = np.exp(0.5j * phase * (n - 1)) * dirichlet        # S[m] = sum_n exp(i m theta n)
    S = np.where(half == 0.0, n, S)
    j = np.arange(K + 1)
    d, s = np.abs(j[:, None] - j[None, :]), j[:, None] + j[None, :]
    sign = np.sign(j[:, None] - j[None, :])              # S[-m] = conj(S[m])
    cc = 0.5 * (S[d].real + S[s].real)                    # sum cos(j) cos(k), j, k = 0..K
    ss = 0.5 * (S[d].real - S[s].real)[1:, 1:]            # sum sin(j) sin(k), j, k = 1..K
    cs = 0.5 * (S[s].imag - sign * S[d].imag)[:, 1:]      # sum cos(j) sin(k), j = 0..K, k = 1..K
    gram = np.block([[cc, cs], [cs.T, ss]])
    L = cholesky_factor(gram)
    gram.flags.writeable = L.flags.writeable = False       # shared by the runs that hit the cache
    return gram, L


@functools.lru_cache(maxsize=4)
def _phasors(cycles, K):
    """(cos, sin) of 2 pi k cycles n, n = 0.._BLOCK-1 (rows), k = 0..K (columns): one block's table."""
    k = np.arange(K + 1)
    within = 2 * np.pi * ((np.arange(_BLOCK)[:, None] * k[None, :] * cycles) % 1.0)
    cos, sin = np.cos(within), np.sin(within)
    cos.flags.writeable = sin.flags.writeable = False
    return cos, sin


@functools.lru_cache(maxsize=4)
def _substitution_tables(n, cycles, K):
    """(L^T as a contiguous array, L's diagonal) of _normal_matrix: what the C substitution reads."""
    L = _normal_matrix(n, cycles, K)[1]
    upper, diagonal = np.ascontiguousarray(L.T), np.ascontiguousarray(np.diagonal(L))
    upper.flags.writeable = diagonal.flags.writeable = False
    return upper, diagonal


@functools.lru_cache(maxsize=4)
def _block_phases(n, cycles, K):
    """exp(i 2 pi k cycles start) of every block's first sample (rows), k = 0..K: _projections' factors."""
    starts = np.arange(0, n, _BLOCK)[:, None]
    phases = np.exp(2j * np.pi * ((starts * np.arange(K + 1)[None, :] * cycles) % 1.0))
    phases.flags.writeable = False
    return phases


def _projections_compiled(lib, e_nm, cycles, K):
    """_projections with each block's row sums in C (fit_kernel.c) and its complex factors in numpy, as there."""
    n = e_nm.size
    cos, sin = _phasors(cycles, K)
    blocks = -(-n // _BLOCK)
    c, s = np.empty((blocks, K + 1)), np.empty((blocks, K + 1))
    lib.rdob_block_sums(e_nm.ctypes.data, n, cos.ctypes.data, sin.ctypes.data, K + 1, _BLOCK, c.ctypes.data,
                        s.ctypes.data)
    per_block = c + 1j * s
    return np.sum(_block_phases(n, cycles, K) * per_block, axis=0)   # block after block, as _projections adds


def _projections(e_nm, cycles, K):
    """sum_n e_n exp(i 2 pi k cycles n), k = 0..K, block by block of _BLOCK samples.

    Each block's products are summed over its rows in order (numpy's reduction
    over the first axis adds row after row), never by a BLAS matrix product, whose
    summation order depends on the machine's kernel."""
    n = e_nm.size
    k = np.arange(K + 1)
    cos, sin = _phasors(cycles, K)
    total = np.zeros(K + 1, complex)
    for start in range(0, n, _BLOCK):
        block = e_nm[start:start + _BLOCK, None]
        rows = block.shape[0]
        per_block = np.sum(block * cos[:rows], axis=0) + 1j * np.sum(block * sin[:rows], axis=0)
        total += np.exp(2j * np.pi * ((start * k * cycles) % 1.0)) * per_block
    return total


def cholesky_solve(G: np.ndarray, r: np.ndarray) -> np.ndarray:
    """x with G x = r for a symmetric positive definite G, by Cholesky in a fixed order.

    numpy.linalg.solve goes through LAPACK and BLAS, whose rounding depends on
    the machine's kernel; here every dot product is an elementwise product
    summed by numpy's pairwise sum, so a metric has the same bits on every machine.
    """
    return cholesky_substitute(cholesky_factor(G), r)


def cholesky_factor(G: np.ndarray) -> np.ndarray:
    """L, lower triangular, with L L^T = G (cholesky_solve's fixed order of rounding)."""
    n = len(G)
    L = np.zeros((n, n))
    for j in range(n):
        row = L[j, :j]
        L[j, j] = math.sqrt(G[j, j] - np.sum(row * row))
        if j + 1 < n:
            L[j + 1:, j] = (G[j + 1:, j] - np.sum(L[j + 1:, :j] * row, axis=1)) / L[j, j]
    return L


def cholesky_substitute(L: np.ndarray, r: np.ndarray) -> np.ndarray:
    """x with L L^T x = r: forward, then back substitution (cholesky_solve's fixed order of rounding).
    The back substitution reads L's columns as rows of a contiguous copy of L^T: the same products,
    summed alike, at a third of the cost of a strided column."""
    n = len(r)
    diagonal = np.diagonal(L).tolist()
    y = np.zeros(n)
    for i in range(n):
        y[i] = (r[i] - (L[i, :i] * y[:i]).sum()) / diagonal[i]
    upper = np.ascontiguousarray(L.T)
    x = np.zeros(n)
    for i in range(n - 1, -1, -1):
        x[i] = (y[i] - (upper[i, i + 1:] * x[i + 1:]).sum()) / diagonal[i]
    return x


@functools.lru_cache(maxsize=MAX_HARMONICS + 1)
def _key(k: int) -> str:
    """str(k), one object per k: the keys of every run's harmonics."""
    return str(k)


class ErrorWindow:
    """The error e = r - y [sensor V] after settling and what its metrics read off it, each analysis
    made once, on first use: rms, max_abs (of e [nm]); the periodogram's energy_below/above SPLIT_HZ
    and its ``cpsd`` (the periodogram summed from 0 Hz up, DC included, so its last value is
    mean(e^2), at the frequencies ``cpsd_rows`` keeps); the joint harmonic fit at the harmonics of
    ``f0`` (``harmonics`` {"k": power}, empty for f0 = 0), overtone (harmonics >= 2, the hysteresis and
    reset residual) and broadband: the mean square of e less the fitted harmonics (its constant kept).
    On a whole number of periods that is mean(e^2) - sum A_k^2/2; on others it differs from it,
    rightly: there the mean square of a sinusoid is not A^2/2 (by up to ~A^2/(4 pi periods), 12 nm^2 for
    the DOB's 4190 nm^2 fundamental over 28.5 periods, more than its broadband power). NaN where the
    window cannot give them (fewer than 2 samples, or no fit)."""

    def __init__(self, time: ArrayLike, e: ArrayLike, Ts: float, f0: float = 0.0) -> None:
        self.e_nm, self.Ts, self.f0 = settled_nm(time, e), Ts, f0
        self.empty = self.e_nm.size < 2

    @functools.cached_property
    def rms(self) -> float:
        return float("nan") if self.empty else float(np.sqrt(np.mean(self.e_nm ** 2)))

    @functools.cached_property
    def max_abs(self) -> float:
        return float("nan") if self.empty else float(np.max(np.abs(self.e_nm)))

    @functools.cached_property
    def _periodogram(self) -> tuple[float, float, tuple[np.ndarray, np.ndarray]]:
        """(energy below, energy above, cpsd); the spectrum itself is freed at once (a long run's is large)."""
        if self.empty:
            return float("nan"), float("nan"), (np.zeros(0), np.zeros(0))
        f, spectrum = power_spectrum(self.e_nm, self.Ts)
        below = f < SPLIT_HZ
        energies = float(spectrum[below].sum()), float(spectrum[~below].sum())
        cumulative = np.cumsum(spectrum)
        del spectrum
        keep = cpsd_rows(f.size, int(np.count_nonzero(below)))
        return (*energies, (f[keep], cumulative[keep]))

    energy_below = property(lambda self: self._periodogram[0])
    energy_above = property(lambda self: self._periodogram[1])
    cpsd = property(lambda self: self._periodogram[2])
    periodogram_made = property(lambda self: "_periodogram" in self.__dict__)

    @functools.cached_property
    def _fit(self) -> tuple[dict[int, float], float | None]:
        """(harmonic_fit's powers, the mean square it removes: 0 without a reference, None without a fit)."""
        if self.empty:
            return {}, None
        harmonics, removed = harmonic_fit(self.e_nm, self.Ts, self.f0)
        if removed is None and harmonic_count(self.f0, self.Ts) == 0:
            removed = 0.0                                 # no reference frequency: all of e is broadband
        return harmonics, removed

    @property
    def harmonics(self) -> dict[str, float]:
        return {_key(k): p for k, p in self._fit[0].items()}

    @property
    def overtone(self) -> float:
        harmonics, removed = self._fit
        return float(sum(p for k, p in harmonics.items() if k >= 2)) if removed is not None else float("nan")

    @property
    def broadband(self) -> float:
        removed = self._fit[1]
        return float(np.mean(self.e_nm ** 2)) - removed if removed is not None else float("nan")


def cpsd_rows(bins: int, below: int) -> np.ndarray:
    """Indices of the CPSD rows kept out of ``bins`` (``below`` of them under SPLIT_HZ): all of
    them up to CPSD_MAX_ROWS, else every s-th, the last one under SPLIT_HZ and the last one."""
    if bins <= CPSD_MAX_ROWS:
        return np.arange(bins)
    stride = -(-bins // (CPSD_MAX_ROWS - 2))
    extra = [i for i in (below - 1, bins - 1) if i >= 0]
    return np.unique(np.concatenate([np.arange(0, bins, stride), extra]))


CPSD_COLUMNS = ("frequency_hz", "cumulative_power_nm2")


def cpsd_bytes(f: ArrayLike, cumulative: ArrayLike) -> bytes:
    """The CPSD file's text: a header, then frequency [Hz] and cumulative power [nm^2] (csv_lines)."""
    return _csv_bytes(CPSD_COLUMNS, np.column_stack([f, cumulative]))


def read_cpsd(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(f, cumulative) from a <run>.cpsd.csv."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return data[:, 0], data[:, 1]


def csv_lines(data: ArrayLike) -> str:
    """CSV lines of rows of floats, each number in the shortest text that reads back as the
    same double (pyarrow's CSV writer: '0.1', '12', '-0', '1e-8', 'nan', 'inf'); the one
    formatter of write_csv and the streamed sink.CsvRows. Python's repr writes the same
    doubles ('12.0', '1e-08') at about a third of the speed, which capped a 10 kHz run's
    CSV output near RTF 15 (benchmarks/bench_executor.py)."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv
    data = np.asarray(data, float)
    if not data.size:
        return ""
    table = pa.Table.from_arrays(float_arrays([data[:, i] for i in range(data.shape[1])]),
                                 names=list(map(str, range(data.shape[1]))))
    text = pa.BufferOutputStream()
    pa_csv.write_csv(table, text, pa_csv.WriteOptions(include_header=False))
    return text.getvalue().to_pybytes().decode("ascii")


def float_arrays(columns: Iterable[np.ndarray]) -> list:
    """pyarrow float64 arrays of the columns' doubles, without nulls (NaN stays a value), made from
    their buffers: pa.array and pa.table(dict) ask numpy for numpy.ma, 22 ms to import in a new process."""
    import pyarrow as pa
    contiguous = [np.ascontiguousarray(column, float) for column in columns]
    return [pa.Array.from_buffers(pa.float64(), len(c), [None, pa.py_buffer(c)]) for c in contiguous]


def csv_header(names: Iterable[str]) -> str:
    """The header line of write_csv and sink.CsvRows: the names, quoted where one needs it."""
    text = io.StringIO()
    csv.writer(text, lineterminator="\n").writerow(names)
    return text.getvalue()


def _csv_bytes(names, data):
    """CSV text of a header and rows of floats."""
    return (csv_header(names) + csv_lines(data)).encode()


def write_csv(path: str | Path, columns: Mapping[str, ArrayLike]) -> None:
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], float) for n in names])
    write_atomically(path, _csv_bytes(names, data))
