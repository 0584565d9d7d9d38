"""Measuring a crater the way crater surveys do (ROS-free, shared by the demo and the tests)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CraterSize:
    width: float  # apparent diameter at the original ground level, m
    depth: float  # deepest point below the original ground, m
    row: int  # grid node of the deepest point
    col: int


def apparent_crater(change: np.ndarray, resolution: float, tolerance: float) -> CraterSize:
    """Apparent crater of a height change (new minus original heights, (rows, cols)).

    The width is the mean of the x and y sections through the deepest point, each counted over
    the nodes that lie more than `tolerance` below the original ground.
    """
    r, c = np.unravel_index(np.argmin(change), change.shape)
    widths = []
    for line in (change[r, :], change[:, c]):
        below = np.nonzero(line < -tolerance)[0]
        widths.append((below.max() - below.min() + 1) * resolution if len(below) else 0.0)
    return CraterSize(float(np.mean(widths)), float(-change.min()), int(r), int(c))
