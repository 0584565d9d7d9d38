"""MuJoCo as the robot's engine on the terrain (terrain_deform.bridges.mujoco): a wheel settles and
pulls as the terrain's own wheel does, the hfield is the terrain, the rover drives on sand."""
import numpy as np
import pytest
from terramechanics_cases import driven_wheel, wheel_at_rest

from terrain_deform.core import GridGeometry, TerrainSimulator, material_preset
from terrain_deform.core.materials import rigid_wheel_sinkage_closed_form

mujoco = pytest.importorskip("mujoco")
from terrain_deform.bridges.mujoco import MujocoTerrainBridge  # noqa: E402
from terrain_deform.bridges.rover_model import (  # noqa: E402
    WHEEL_RADIUS,
    WHEEL_WIDTH,
    WHEELS,
    rover_mjcf,
    wheel_rig_mjcf,
)

GRAVITY = 9.81


def _bridge(terrain, xml, geoms):
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    return MujocoTerrainBridge(model, data, terrain, geoms, hfield="terrain"), model, data


@pytest.mark.parametrize("mass", [25.0, 100.0])
def test_a_wheel_in_mujoco_settles_where_the_terrain_settles_its_own(mass):
    terrain = TerrainSimulator(GridGeometry(80, 80, 0.02), material_preset("sand"))
    bridge, model, data = _bridge(terrain, wheel_rig_mjcf(terrain, mass), ["wheel"])
    ground = float(terrain.initial_heights[40, 40])
    depth = []
    while data.time < 4.0:
        bridge.step()
        depth.append(ground + 0.3 - data.geom_xpos[bridge.geoms[0], 2])
    depth = np.array(depth)
    settled = depth[-100:].mean()
    own = wheel_at_rest(load=mass * GRAVITY, seconds=4.0)[0]
    assert np.ptp(depth[-100:]) < 0.02 * own  # at rest
    assert depth.max() - settled <= 0.2 * settled  # no overshoot to speak of
    # Measured +2.0 % (25 kg) and +4.1 % (100 kg): MuJoCo's 2 ms steps follow the fall more
    # closely than a 60 Hz client, and the law has no rate term for the soil's rate effect, so the
    # wheel presses in faster than the terrain's own (docs/MODEL.md).
    assert settled == pytest.approx(own, rel=0.1)
    assert model.geom_contype[bridge.geoms[0]] == 0 and model.geom_conaffinity[bridge.geoms[0]] == 0


def test_a_driven_wheel_in_mujoco_pulls_as_the_rig_does():
    slip, speed, radius = 0.2, 0.5, 0.3
    terrain = TerrainSimulator(GridGeometry(int(round((3 * speed + 1.2) / 0.02)), 50, 0.02), material_preset("sand"))
    bridge, model, data = _bridge(terrain, wheel_rig_mjcf(terrain, 500.0 / GRAVITY, position=(0.6, 0.5), drive=True),
                                  ["wheel"])
    pulls = []
    while data.time < 3.0:
        data.ctrl[:] = (speed, speed / (radius * (1.0 - slip)))
        bridge.step()
        if data.time > 2.0 and bridge.timers.mujoco_steps % 8 == 1:
            pulls.append((bridge.reports[0].wheel.drawbar_pull, bridge.reports[0].wheel.slip_ratio))
    pull, measured_slip = np.mean(pulls, axis=0)
    assert measured_slip == pytest.approx(slip, abs=0.03)
    # Against the rig at the slip MuJoCo's drive holds (0.189: its velocity servo gives a little
    # under the soil's torque): measured 53.5 N against 55.0 N.
    assert pull == pytest.approx(driven_wheel(float(measured_slip)).drawbar_pull, rel=0.1)


def test_the_rover_stands_on_the_sand():
    """Its 5 kg wheels: a contact period (2 pi sqrt(m / k_e), about 30 ms) within two terrain
    steps, which a law that overstated the elastic stiffness let chatter and dig in."""
    terrain = TerrainSimulator(GridGeometry(128, 96, 0.02), material_preset("sand"))
    bridge, model, data = _bridge(terrain, rover_mjcf(terrain, start=(1.2, None)), list(WHEELS))
    loads, sinkage = [], []
    while data.time < 2.5:
        bridge.step()
        if data.time > 1.5 and bridge.timers.mujoco_steps % 8 == 1:
            loads.append([b.normal_load for b in bridge.reports])
            sinkage.append([b.sinkage for b in bridge.reports])
    loads, sinkage = np.array(loads), np.array(sinkage)
    weight = model.body_subtreemass[model.body("chassis").id] * GRAVITY
    assert loads.sum(axis=1) == pytest.approx(np.full(len(loads), weight), rel=0.03)
    assert np.ptp(sinkage, axis=0).max() < 1e-3  # standing, not chattering
    for depth, load in zip(sinkage.mean(axis=0), loads.mean(axis=0)):
        at_rest = rigid_wheel_sinkage_closed_form("sand", load, 2 * WHEEL_RADIUS, WHEEL_WIDTH, at_rest=True)
        assert 0.75 * at_rest < depth < 1.5 * at_rest


@pytest.fixture(scope="module")
def rover_run():
    terrain = TerrainSimulator(GridGeometry(256, 128, 0.02), material_preset("sand"))
    bridge, model, data = _bridge(terrain, rover_mjcf(terrain, start=(0.8, None)), list(WHEELS))
    start = data.body("chassis").xpos.copy()
    sinkage = []
    while data.time < 4.0:
        data.ctrl[:] = min(data.time / 0.5, 1.0) * 1.0 / WHEEL_RADIUS
        bridge.step()
        if data.time > 2.0 and bridge.timers.mujoco_steps % 8 == 1:
            sinkage.append([(b.sinkage, b.normal_load) for b in bridge.reports])
    return terrain, bridge, data, start, np.array(sinkage)


def test_the_rover_drives_on_sand_and_its_front_wheels_sink_as_bekker_says(rover_run):
    terrain, bridge, data, start, sinkage = rover_run
    travelled = data.body("chassis").xpos[0] - start[0]
    assert 2.0 < travelled < 4.5  # 1 m/s at the rim for 3.5 s, less the slip
    assert np.all(np.isfinite(data.qpos)) and abs(data.body("chassis").xpos[1] - start[1]) < 0.2
    for wheel in (0, 1):  # the front wheels break fresh ground; the rear ones roll in their ruts
        depth, load = sinkage[:, wheel].mean(axis=0)
        at_rest = rigid_wheel_sinkage_closed_form("sand", load, 2 * WHEEL_RADIUS, WHEEL_WIDTH, at_rest=True)
        rolling = rigid_wheel_sinkage_closed_form("sand", load, 2 * WHEEL_RADIUS, WHEEL_WIDTH)
        assert 0.75 * at_rest < depth < 1.25 * rolling
    assert np.all(sinkage[:, 2:, 0].mean(axis=0) < sinkage[:, :2, 0].mean(axis=0))


def test_the_hfield_is_the_terrain_under_the_wheels(rover_run):
    terrain, bridge, data, _, _ = rover_run
    for g in bridge.geoms:
        x, y = data.geom_xpos[g, :2]
        xs = x + np.linspace(-0.3, 0.3, 13)
        ys = np.full_like(xs, y)
        # The rut under the wheel, as MuJoCo's collision and viewer see it (float32 heights).
        assert np.allclose(bridge.heights_under(xs, ys), terrain.heights_at(xs, ys)[0], atol=1e-5)
        assert terrain.heights_at([x], [y])[0][0] < float(terrain.initial_heights.max()) - 0.003


def test_two_runs_are_the_same_bit_for_bit():
    def run():
        terrain = TerrainSimulator(GridGeometry(128, 64, 0.02), material_preset("sand"))
        bridge, model, data = _bridge(terrain, rover_mjcf(terrain, start=(0.6, None)), list(WHEELS))
        while data.time < 1.0:
            data.ctrl[:] = 4.0
            bridge.step()
        return data.qpos.copy(), np.array(terrain.surface)

    (q1, s1), (q2, s2) = run(), run()
    assert np.array_equal(q1, q2) and np.array_equal(s1, s2)
