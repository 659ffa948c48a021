"""Loading histories as piecewise-linear functions of time. Units: s and mm (or N for loads)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PiecewiseLinear:
    """f(t) through the points (times[k], values[k]); constant beyond the last point, values[0] before t_0.

    For a displacement history (mm) the imposed velocity over a step is (f(t+Δt) − f(t))/Δt, so the
    displacement at every step is exact.
    """
    times: tuple
    values: tuple

    def __post_init__(self):
        t = np.asarray(self.times, float)
        v = np.asarray(self.values, float)
        if t.ndim != 1 or t.shape != v.shape or len(t) < 1:
            raise ValueError(f"times {self.times!r} and values {self.values!r} must be 1-D of the same length ≥ 1")
        if np.any(np.diff(t) <= 0):
            raise ValueError(f"times = {self.times!r} must increase strictly")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ValueError("times and values must be finite")
        object.__setattr__(self, "times", tuple(t.tolist()))
        object.__setattr__(self, "values", tuple(v.tolist()))
        object.__setattr__(self, "_t", t)  # arrays kept for evaluation (called every step)
        object.__setattr__(self, "_v", v)

    def __call__(self, t):
        return np.interp(t, self._t, self._v)

    @property
    def t_end(self) -> float:
        return self.times[-1]

    @classmethod
    def ramp(cls, value, duration, start=0.0):
        """0 at ``start``, ``value`` at start + duration, constant after."""
        if not duration > 0:
            raise ValueError(f"duration = {duration!r} is invalid: it must be > 0 s")
        if start > 0:
            return cls((0.0, start, start + duration), (0.0, 0.0, value))
        return cls((0.0, duration), (0.0, value))

    @classmethod
    def soft_ramp(cls, rate, t_end, t_soft, start=0.0, n_soft=8):
        """Displacement at constant ``rate`` (mm/s) until ``t_end``, reached smoothly: the velocity grows linearly
        over ``t_soft`` (a velocity jump at the start is an impact that sends a stress wave through the specimen)."""
        if not (t_soft > 0 and t_end > t_soft):
            raise ValueError(f"t_soft = {t_soft!r} must be in (0, t_end = {t_end!r})")
        ts = np.linspace(0.0, t_soft, n_soft + 1)
        vs = rate * ts ** 2 / (2 * t_soft)
        t = np.concatenate([ts, [t_end]]) + start
        v = np.concatenate([vs, [rate * (t_end - t_soft / 2)]])
        if start > 0:
            t = np.concatenate([[0.0], t])
            v = np.concatenate([[0.0], v])
        return cls(tuple(t), tuple(v))

    @classmethod
    def constant(cls, value):
        return cls((0.0,), (value,))


def as_history(h) -> PiecewiseLinear:
    """A PiecewiseLinear from a PiecewiseLinear, a number (constant) or a sequence of (t, value) pairs."""
    if isinstance(h, PiecewiseLinear):
        return h
    if np.isscalar(h):
        return PiecewiseLinear.constant(float(h))
    arr = np.asarray(h, float)
    if arr.ndim == 2 and arr.shape[1] == 2:
        return PiecewiseLinear(tuple(arr[:, 0]), tuple(arr[:, 1]))
    raise ValueError(f"cannot make a loading history from {h!r}: give a number, (t, value) pairs or a PiecewiseLinear")
