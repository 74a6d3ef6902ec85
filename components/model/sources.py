"""Stateless blocks: the signed summing junction and the reference source."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from . import detmath, paper
from .validation import finite, non_negative

if TYPE_CHECKING:
    from collections.abc import Sequence


class Sum:
    """y = sum_i sign_i * u_i with each sign in {-1, 0, +1} (up to 4 inputs)."""

    DEFAULT_SIGNS = (1.0, -1.0, 0.0, 0.0)      # e = u1 - u2: the feedback junction

    def __init__(self, signs: Sequence[float]) -> None:
        if not 1 <= len(signs) <= 4:
            raise ValueError(f"Sum takes 1 to 4 inputs, got {len(signs)}")
        for i, s in enumerate(signs, start=1):
            if s not in (-1.0, 0.0, 1.0):
                raise ValueError(f"sign{i} = {s!r} must be -1, 0 or +1")
        self.signs = tuple(float(s) for s in signs)

    def output(self, *u: float) -> float:
        return sum(s * v for s, v in zip(self.signs, u))


class Reference:
    """r(t) = offset + amplitude sin(2 pi f t + phase) + step_height [t >= step_time].

    Defaults: the paper's 30 Hz tracking reference (section 5.7, Results); the
    amplitude 0.2 V of sensor output is 1 um of displacement, which needs
    about 100 V of drive, the amplitude of the paper's open-loop tests.
    """

    def __init__(self, amplitude: float = paper.REFERENCE_AMPLITUDE, frequency: float = paper.REFERENCE_FREQUENCY,
                 offset: float = 0.0, phase: float = 0.0, step_height: float = 0.0, step_time: float = 0.0) -> None:
        self.amplitude = finite("amplitude", amplitude)
        self.frequency = non_negative("frequency", frequency)
        self.offset = finite("offset", offset)
        self.phase = finite("phase", phase)
        self.step_height = finite("step_height", step_height)
        self.step_time = non_negative("step_time", step_time)
        self._w = 2.0 * math.pi * self.frequency

    def output(self, t: float) -> float:
        r = self.offset + self.amplitude * detmath.sin(self._w * t + self.phase)
        return r + self.step_height if t >= self.step_time and self.step_height else r
