"""Large deformation stays bounded: a property-based sweep over spacing, material, depth, speed,
path and body mode (docs/MODEL.md, "Large deformation").

After the body has left and two seconds have passed, nothing changed farther than two radii
from its path, nothing lies more than a cell below the lowest point the body reached, nothing
rises above the berm bound (half the depth plus a cell), no particle is still free, and the
kinetic energy decayed. Hypothesis runs derandomised (a fixed example set in CI); set
TERRAIN_SWEEP_EXAMPLES for a longer search.
"""
import os

import numpy as np
from deformation_cases import drag
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

SPACINGS = (0.01, 0.02, 0.05, 0.10)
MATERIALS = ("mud", "sand", "wheat_field", "asphalt")
EXAMPLES = int(os.environ.get("TERRAIN_SWEEP_EXAMPLES", "30"))


def check_invariants(result, spacing, depth, radius):
    change = result.change
    far = result.distance_to_path > 2.0 * radius
    assert np.all(np.isfinite(change))
    if far.any():
        assert np.abs(change[far]).max() <= 0.01 * spacing, "terrain changed far from the path"
    assert change.min() >= result.lowest_point - spacing, "dug below the body"
    assert change.max() <= 0.5 * depth + spacing, "rose above the berm bound"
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
    check_invariants(result, spacing, depth_cells * spacing, radius)
