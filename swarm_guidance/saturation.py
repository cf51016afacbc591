"""Control saturation schemes (docs/design/law.md §5).

Each scheme maps the four terms of one control, ``terms`` (n_agents, 4) in the order of
:data:`swarm_guidance.params.TERMS`, and a limit U > 0 to the saturated control (n_agents,).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarm_guidance.params import Saturation

Array = NDArray[np.float64]


def saturate_none(terms: Array, limit: float) -> Array:
    return terms.sum(axis=1)


def saturate_post(terms: Array, limit: float) -> Array:
    """Clip the sum of the terms to [-U, U]."""
    return np.clip(terms.sum(axis=1), -limit, limit)


def saturate_pre(
    terms: Array, limit: float, shares: tuple[float, ...], priority: tuple[int, ...]
) -> Array:
    """Clip each term to its share of U before the sum, with priority reallocation.

    Terms are clipped in ``priority`` order; what a term leaves unused of its budget is
    handed on to the next term in priority, so sum |clipped| <= U and the sum never exceeds U.
    """
    carry = np.zeros(terms.shape[0])
    total = np.zeros(terms.shape[0])
    for k in priority:
        budget = shares[k] * limit + carry
        clipped = np.clip(terms[:, k], -budget, budget)
        carry = budget - np.abs(clipped)
        total += clipped
    return total


def saturate_progressive(terms: Array, limit: float, order: tuple[int, ...]) -> Array:
    """Add the terms one at a time in ``order``, clipping the partial sum after each addition."""
    partial = np.zeros(terms.shape[0])
    for k in order:
        partial = np.clip(partial + terms[:, k], -limit, limit)
    return partial


def saturate(terms: Array, limit: float, config: Saturation) -> Array:
    """Apply the configured scheme to one control's terms."""
    if config.scheme == "none":
        return saturate_none(terms, limit)
    if config.scheme == "post":
        return saturate_post(terms, limit)
    if config.scheme == "pre":
        return saturate_pre(terms, limit, config.shares, config.priority_index)
    if config.scheme == "progressive":
        return saturate_progressive(terms, limit, config.order_index)
    raise ValueError(f"unknown saturation scheme {config.scheme!r}")
