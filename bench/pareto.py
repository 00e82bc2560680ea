"""Pareto front of configurations: those no other configuration beats on both criteria."""
from __future__ import annotations

import numpy as np


def pareto_front(cost_a: np.ndarray, cost_b: np.ndarray) -> np.ndarray:
    """Indices of the points not dominated when both costs are to be minimised, sorted by cost_a.

    A point is dominated if another is no worse on both costs and better on one. NaN points are
    never on the front.
    """
    a, b = np.asarray(cost_a, float), np.asarray(cost_b, float)
    idx = [i for i in np.argsort(a, kind="stable") if np.isfinite(a[i]) and np.isfinite(b[i])]
    front: list[int] = []
    best_b = np.inf
    for i in idx:
        if b[i] < best_b:
            if front and a[front[-1]] == a[i]:
                front.pop()
            front.append(i)
            best_b = b[i]
    return np.array(front, dtype=int)
