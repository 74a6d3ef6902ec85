"""Frequency-response helpers shared by the report's design sections."""
import functools
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import scipy.signal as sg
from numpy.typing import ArrayLike
from scipy.optimize import minimize_scalar

if TYPE_CHECKING:
    from matplotlib.axes import Axes

Response = Callable[[np.ndarray], np.ndarray]
"""A frequency response: frequencies -> complex values."""


def cached(fun: Callable[..., np.ndarray]) -> Callable[..., np.ndarray]:
    """``fun(x, *parameters)`` computed once per input: x (an array of frequencies) by its bytes,
    the parameters by value. A hit returns the first call's array, read-only: the same bits as a
    new call, since the computation depends on nothing else. The report asks for the same
    describing function and the same loop response on the same grid several times (the peak, the
    figure, the claims); the last 64 inputs are kept."""
    memo = {}

    @functools.wraps(fun)
    def once(x: ArrayLike, *parameters: object) -> np.ndarray:
        x = np.atleast_1d(np.asarray(x, float))
        key = (x.shape, x.tobytes(), parameters)
        if key not in memo:
            if len(memo) >= 64:
                memo.pop(next(iter(memo)))
            value = fun(x, *parameters)
            value.flags.writeable = False
            memo[key] = value
        return memo[key]
    return once


@cached
def cglp_df(omega: ArrayLike, omega_r: float, zeta_r: float, omega_f: float, alpha: float,
            gamma: float) -> np.ndarray:
    """First-harmonic describing function (eq. eq:tf) of a CgLp at omega [rad/s]."""
    from components.model.cglp import CgLp
    element = CgLp(omega_r=omega_r, zeta_r=zeta_r, omega_f=omega_f, alpha=alpha, gamma=gamma)
    return element.describing_function(omega)[0]


def db(x: ArrayLike) -> np.ndarray | float:
    return 20.0 * np.log10(np.abs(x))


def deg(x: ArrayLike) -> np.ndarray:
    return np.degrees(np.unwrap(np.angle(x)))


def refine_peak(fun: Response, grid: np.ndarray, i: int) -> tuple[float, float]:
    """(x, |fun|) at the local maximum of |fun| near grid[i], refined between its neighbours."""
    at_i = float(np.abs(fun(grid[i:i + 1]))[0])
    if i in (0, grid.size - 1):
        return float(grid[i]), at_i
    res = minimize_scalar(lambda lx: -abs(fun(np.array([np.exp(lx)]))[0]),
                          bounds=(np.log(grid[i - 1]), np.log(grid[i + 1])), method="bounded",
                          options={"xatol": 1e-10})
    return (float(np.exp(res.x)), float(-res.fun)) if -res.fun >= at_i else (float(grid[i]), at_i)


def peak(fun: Response, grid: np.ndarray) -> tuple[float, float]:
    """(x, max |fun|) over a log grid, refined between the argmax's neighbours."""
    return refine_peak(fun, grid, int(np.argmax(np.abs(fun(grid)))))


def local_peaks(fun: Response, grid: np.ndarray, x_max: float = np.inf) -> list[tuple[float, float]]:
    """All interior local maxima of |fun| below x_max, refined: [(x, |fun|), ...]."""
    idx = sg.argrelmax(np.abs(fun(grid)))[0]
    return [refine_peak(fun, grid, int(i)) for i in idx if grid[i] < x_max]


def magnitude_axes(ax: "Axes", title: str, unit: str) -> None:
    ax.set_xscale("log")
    ax.set_xlabel(f"frequency [{unit}]")
    ax.set_ylabel("magnitude [dB]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()


def overall_sensitivity_figure(out_dir: Path, name: str, x: ArrayLike, curves: Mapping[str, np.ndarray], title: str,
                               unit: str, ylim: tuple[float, float]) -> str:
    """|S S_c| [dB] of several loops over x; ``curves`` = {legend: complex values}. Returns the file name."""
    from .common import plt, save
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for label, values in curves.items():
        ax.plot(x, db(values), label=label)
    ax.axhline(0.0, c="grey", lw=0.8, ls=":")
    ax.set_ylim(*ylim)
    magnitude_axes(ax, title, unit)
    return save(fig, out_dir, name)
