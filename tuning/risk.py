"""Risk aggregates over Monte Carlo samples: x (n,) -> scalar, differentiable.

    mean         (1/n) Σ x_i
    cvar(α)      CVaR_α = mean of the worst (1 − α) fraction: (1/k) Σ_{i ≤ k} x_(i), x sorted
                 descending, k = ceil((1 − α) n)  (Rockafellar & Uryasev; α = 0.9 keeps the
                 worst 10 %; :func:`robjax.metrics.cvar`)
    smooth_max(T) T log((1/n) Σ exp(x_i / T)), between the mean (T → ∞) and max (T → 0)
    chance(c, T) smooth P(x > c) = (1/n) Σ sigmoid((x_i − c) / T)
    worst        max_i x_i

Each is a frozen dataclass with ``__call__`` and ``to_dict`` (stored in a Result).
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from robjax import metrics
from robjax._max import max_at_argmax


@dataclasses.dataclass(frozen=True)
class Mean:
    name = "mean"

    def __call__(self, x):
        return jnp.mean(x)

    def to_dict(self):
        return {"name": "mean"}


@dataclasses.dataclass(frozen=True)
class CVaR:
    alpha: float = 0.9
    name = "cvar"

    def __post_init__(self):
        if not 0.0 <= self.alpha < 1.0:
            raise ValueError(f"risk: cvar alpha must be in [0, 1), got {self.alpha}")

    def __call__(self, x):
        return metrics.cvar(x, self.alpha)

    def to_dict(self):
        return {"name": "cvar", "alpha": self.alpha}


@dataclasses.dataclass(frozen=True)
class SmoothMax:
    temperature: float = 1.0
    name = "smooth_max"

    def __call__(self, x):
        x = jnp.ravel(x)
        t = self.temperature
        return t * (jax.scipy.special.logsumexp(x / t) - jnp.log(x.shape[0]))

    def to_dict(self):
        return {"name": "smooth_max", "temperature": self.temperature}


@dataclasses.dataclass(frozen=True)
class Chance:
    threshold: float = 0.0
    temperature: float = 0.01
    name = "chance"

    def __call__(self, x):
        return jnp.mean(jax.nn.sigmoid((jnp.ravel(x) - self.threshold) / self.temperature))

    def to_dict(self):
        return {"name": "chance", "threshold": self.threshold, "temperature": self.temperature}


@dataclasses.dataclass(frozen=True)
class Worst:
    name = "worst"

    def __call__(self, x):
        return max_at_argmax(x)  # its derivative a gather (robjax._max)

    def to_dict(self):
        return {"name": "worst"}


mean = Mean()
worst = Worst()


def cvar(alpha: float = 0.9) -> CVaR:
    return CVaR(float(alpha))


def smooth_max(temperature: float = 1.0) -> SmoothMax:
    return SmoothMax(float(temperature))


def chance(threshold: float, temperature: float = 0.01) -> Chance:
    return Chance(float(threshold), float(temperature))


def from_dict(d):
    name = d["name"]
    kw = {k: v for k, v in d.items() if k != "name"}
    return {"mean": Mean, "cvar": CVaR, "smooth_max": SmoothMax, "chance": Chance, "worst": Worst}[name](**kw)


def is_risk(r) -> bool:
    return isinstance(r, (Mean, CVaR, SmoothMax, Chance, Worst))
