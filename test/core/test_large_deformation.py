"""Large deformation stays bounded: a property-based sweep over spacing, material, depth, speed,
path and body mode (docs/MODEL.md, "Large deformation").

After the body has left and two seconds have passed, nothing changed farther from its path than
two radii or the berms' reach, nothing lies more than a cell below the lowest point the body reached, nothing
rises above the berm bound, no particle is still free, and the kinetic energy decayed.

The berm bound is mass and the angle of repose: a body of radius R in a rut of depth d pushes
aside at most the uncompacted share (1 - c) of a cross-section d 2R, half of it to each side,
where it stands at most as a ridge with repose slopes, of cross-section h^2 / tan(phi):
h <= sqrt((1 - c) d R tan(phi)), plus a cell (docs/MODEL.md, "Bulldozing and berms"); such a
ridge reaches 2 h / tan(phi) beyond the rut's edge. A body
dragged through sand piles its berms higher than half the rut's depth, the bound the column
model was first held to before soil was pushed aside. Hypothesis runs derandomised (a fixed example set in CI); set
TERRAIN_SWEEP_EXAMPLES for a longer search.
"""
import math
import os

import numpy as np
import pytest
from deformation_cases import drag
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from terrain_deform.core import material_preset

pytestmark = pytest.mark.slow  # physics at the scales users run: make test, not make check

SPACINGS = (0.01, 0.02, 0.05, 0.10)
MATERIALS = ("mud", "sand", "wheat_field", "asphalt")
EXAMPLES = int(os.environ.get("TERRAIN_SWEEP_EXAMPLES", "30"))


def berm_bound(material, depth, radius, spacing):
    """(height, reach from the path) the berms of a rut of this depth can have."""
    m = material_preset(material)
    tan_repose = math.tan(math.radians(m.angle_of_repose_deg))
    height = math.sqrt((1.0 - m.compaction_fraction) * depth * radius * tan_repose)
    return height + spacing, max(2.0 * radius, radius + 2.0 * height / tan_repose + 2.0 * spacing)


def check_invariants(result, spacing, depth, radius, material="sand"):
    change = result.change
    # The rut is as deep as the body went (a dynamic body sinks under its weight too).
    berm_height, berm_reach = berm_bound(material, max(depth, -result.lowest_point), radius, spacing)
    far = result.distance_to_path > berm_reach
    assert np.all(np.isfinite(change))
    if far.any():
        assert np.abs(change[far]).max() <= 0.01 * spacing, "terrain changed far from the path"
    assert change.min() >= result.lowest_point - spacing, "dug below the body"
    assert change.max() <= berm_height, "rose above the berm bound"
    assert result.free_after == 0, "particles still free two seconds after"
    energy = result.kinetic_energy
    # Decays, never grows: every later half second holds less than the one before it.
    windows = energy[: len(energy) // 30 * 30].reshape(-1, 30).max(axis=1)
    assert np.all(windows[1:] <= windows[:-1] * 1.0001 + 1e-12), f"kinetic energy grew: {windows}"


@settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(material=st.sampled_from(MATERIALS), spacing=st.sampled_from(SPACINGS),
       depth_cells=st.floats(0.5, 15.0), speed=st.sampled_from((0.0, 1.0, 3.0)),
       turning=st.booleans(), radius=st.sampled_from((0.15, 0.3, 0.6)), dynamic=st.booleans())
# The cases that blew up before the column model (docs/MODEL.md), kinematic, straight, 1 m/s.
@example("sand", 0.02, 3.0, 1.0, False, 0.3, False)
@example("sand", 0.02, 5.0, 1.0, False, 0.3, False)
@example("sand", 0.05, 2.0, 1.0, False, 0.3, False)
@example("sand", 0.01, 2.0, 1.0, False, 0.3, False)
@example("sand", 0.10, 15.0, 3.0, True, 0.3, False)
def test_deformation_stays_bounded(material, spacing, depth_cells, speed, turning, radius, dynamic):
    radius = max(radius, 3.0 * spacing)  # a body spans a few columns at least
    result = drag(material, spacing, depth_cells, speed, turning, radius, dynamic)
    check_invariants(result, spacing, depth_cells * spacing, radius, material)
