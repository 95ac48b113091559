"""The walk between the targets: a short tour through the camera positions."""

from __future__ import annotations

import numpy as np


def walking_order(positions: np.ndarray, start: np.ndarray | None = None) -> list[int]:
    """A short tour through the positions: nearest neighbour, then 2-opt improvements."""
    count = len(positions)
    if count <= 2:
        return list(range(count))
    distance = np.linalg.norm(positions[:, None] - positions[None], axis=2)
    current = int(np.argmin(np.linalg.norm(positions - start, axis=1))) if start is not None else 0
    order, left = [current], np.ones(count, bool)
    left[current] = False
    while left.any():
        candidates = np.where(left, distance[order[-1]], np.inf)
        current = int(np.argmin(candidates))
        order.append(current)
        left[current] = False
    improved = True
    while improved:
        improved = False
        for i in range(1, count - 1):
            for j in range(i + 1, count):
                a, b, c = order[i - 1], order[i], order[j]
                d = order[j + 1] if j + 1 < count else None
                before = distance[a, b] + (distance[c, d] if d is not None else 0.0)
                after = distance[a, c] + (distance[b, d] if d is not None else 0.0)
                if after < before - 1e-9:
                    order[i:j + 1] = order[i:j + 1][::-1]
                    improved = True
    return order


def walk_length(positions: np.ndarray) -> float:
    """Length of the path through positions in order."""
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum()) if len(positions) > 1 else 0.0
