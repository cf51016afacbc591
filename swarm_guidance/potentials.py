"""Artificial potentials (docs/design/law.md §3, §4).

g(r) = a r - b r exp(-(r - r0)^2 / c) is the derivative of the agent-to-agent potential J(r);
h(r) = r that of the target potential r^2 / 2. b is fixed by g(r_sep) = 0 (see params.apf_b).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import erf


def g_over_r(r: ArrayLike, a: float, b: float, c: float, r0: float) -> NDArray[np.float64]:
    """g(r) / r = a - b exp(-(r - r0)^2 / c): finite at r = 0, so g(r) * Rhat = g_over_r * R."""
    r = np.asarray(r, dtype=float)
    return a - b * np.exp(-((r - r0) ** 2) / c)


def g(r: ArrayLike, a: float, b: float, c: float, r0: float) -> NDArray[np.float64]:
    """APF derivative g(r), m -> (m/s^2 per unit gain). Positive attracts, negative repels."""
    r = np.asarray(r, dtype=float)
    return r * g_over_r(r, a, b, c, r0)


def J(r: ArrayLike, a: float, b: float, c: float, r0: float) -> NDArray[np.float64]:
    """Antiderivative of g (law.md §4):
    a r^2/2 - b [-(c/2) e^{-(r-r0)^2/c} + r0 sqrt(pi c)/2 erf((r - r0) / sqrt(c))]."""
    r = np.asarray(r, dtype=float)
    s = math.sqrt(c)
    inner = -(c / 2.0) * np.exp(-((r - r0) ** 2) / c) + r0 * (math.sqrt(math.pi * c) / 2.0) * erf(
        (r - r0) / s
    )
    return a * r**2 / 2.0 - b * inner


def C0(a: float, b: float, c: float, r0: float, r_sep: float) -> float:
    """The constant that makes C0 + J(r) zero at its minimum r_sep."""
    return -float(J(r_sep, a, b, c, r0))


def pair_energy(r: ArrayLike, a: float, b: float, c: float, r0: float, r_sep: float) -> NDArray:
    """C0 + J(r): zero at r_sep, positive elsewhere on r > 0."""
    return C0(a, b, c, r0, r_sep) + J(r, a, b, c, r0)
