"""Reshaping functions of Tron's pairwise costs: f_R (eq. 15), f_T / f_D (quadratic, Huber, Cauchy) and f_C (eq. 18, 21)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RESHAPINGS = ("quadratic", "tron", "huber", "cauchy")
COSINE_RESHAPINGS = ("linear", "power")


@dataclass(frozen=True)
class Reshaping:
    """Monotone reshaping f: R -> R, quadratic near 0. kind 'quadratic' x^2; 'tron' eq. 15 1 - (1 + bx) e^{-bx} (parameter b);
    'huber' x^2 inside |x| <= delta, 2 delta |x| - delta^2 outside (parameter delta); 'cauchy' c^2 log(1 + x^2 / c^2) (parameter c)."""

    kind: str = "quadratic"
    parameter: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in RESHAPINGS:
            raise ValueError(f"reshaping kind must be one of {', '.join(RESHAPINGS)}: got {self.kind!r}")
        if not np.isfinite(self.parameter) or self.parameter <= 0.0:
            raise ValueError(f"reshaping parameter must be > 0: got {self.parameter!r}")

    def value(self, x: np.ndarray) -> np.ndarray:
        """R -> R: f(x)."""
        x = np.asarray(x, dtype=float)
        p = self.parameter
        if self.kind == "quadratic":
            return x * x
        if self.kind == "tron":
            # -expm1 keeps precision for small x, where 1 - (1 + bx) e^{-bx} ~ (bx)^2 / 2.
            return -np.expm1(-p * x) - p * x * np.exp(-p * x)
        if self.kind == "huber":
            return np.where(np.abs(x) <= p, x * x, 2.0 * p * np.abs(x) - p * p)
        return p * p * np.log1p((x / p) ** 2)

    def derivative(self, x: np.ndarray) -> np.ndarray:
        """R -> R: f'(x)."""
        return self.derivative_over_x(x) * np.asarray(x, dtype=float)

    def derivative_over_x(self, x: np.ndarray) -> np.ndarray:
        """R -> R: f'(x) / x, finite at x = 0 (the weight that multiplies a residual in a gradient)."""
        x = np.asarray(x, dtype=float)
        p = self.parameter
        if self.kind == "quadratic":
            return np.full_like(x, 2.0)
        if self.kind == "tron":
            return p * p * np.exp(-p * x)
        if self.kind == "huber":
            return np.where(np.abs(x) <= p, 2.0, 2.0 * p / np.maximum(np.abs(x), p))
        return 2.0 / (1.0 + (x / p) ** 2)


@dataclass(frozen=True)
class CosineReshaping:
    """Decreasing f_C: [-1, 1] -> R of Tron eq. 18: 'linear' 1 - c, 'power' (1 - c)^p with p >= 1; both satisfy eq. 21."""

    kind: str = "linear"
    power: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in COSINE_RESHAPINGS:
            raise ValueError(f"cosine reshaping kind must be one of {', '.join(COSINE_RESHAPINGS)}: got {self.kind!r}")
        if not np.isfinite(self.power) or self.power < 1.0:
            raise ValueError(f"power must be >= 1 (eq. 21): got {self.power!r}")

    def value(self, c: np.ndarray) -> np.ndarray:
        """[-1, 1] -> R: f_C(c)."""
        gap = np.maximum(1.0 - np.asarray(c, dtype=float), 0.0)
        return gap if self.kind == "linear" else gap**self.power

    def derivative(self, c: np.ndarray) -> np.ndarray:
        """[-1, 1] -> R: f_C'(c)."""
        gap = np.maximum(1.0 - np.asarray(c, dtype=float), 0.0)
        if self.kind == "linear":
            return -np.ones_like(gap)
        return -self.power * gap ** (self.power - 1.0)

    def condition_21(self, c: np.ndarray) -> np.ndarray:
        """[-1, 1] -> R: f_C(c) + (1 - c) f_C'(c), which must be <= 0 for global convergence (Tron eq. 21)."""
        c = np.asarray(c, dtype=float)
        return self.value(c) + (1.0 - c) * self.derivative(c)
