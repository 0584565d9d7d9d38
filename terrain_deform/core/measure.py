"""Measuring a crater the way crater surveys do (ROS-free, shared by the demo, the tests and the
crater report)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .explosion import crater_width
from .grid import GridGeometry
from .materials import CRATER_RADIUS_COEFFICIENTS, material_preset
from .simulator import TerrainSimulator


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


def reference_crater_width(tnt_kg: float, material: str) -> float:
    """Eq. 10 for sand; the cratering tables' coefficient ratio for the other presets, m."""
    ratio = CRATER_RADIUS_COEFFICIENTS[material] / CRATER_RADIUS_COEFFICIENTS["sand"]
    return float(crater_width(tnt_kg / 1000.0)) * ratio


def crater_scene(tnt_kg: float, material: str, cells_across: float, span: float = 2.2):
    """A flat square grid with `cells_across` cells over the reference width and `span` widths
    wide, the charge queued at its centre: (simulator, charge position, reference width)."""
    width = reference_crater_width(tnt_kg, material)
    spacing = width / cells_across
    n = int(math.ceil(span * cells_across))
    sim = TerrainSimulator(GridGeometry(n, n, spacing), material_preset(material))
    centre = np.array([n * spacing / 2, n * spacing / 2, 0.0])
    sim.explode(centre, tnt_kg)
    return sim, centre, width
