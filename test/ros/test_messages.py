"""The interface package: every message and service imports and round-trips through CDR."""
import array

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from terrain_deform_msgs.msg import BodyContact, Explosion, HeightMap, HeightMapUpdate
from terrain_deform_msgs.srv import Explode, GetHeights


def round_trip(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def test_explosion_round_trip():
    msg = Explosion()
    msg.header.frame_id = "map"
    msg.position.x, msg.position.y, msg.position.z = 1.5, -2.0, 0.25
    msg.tnt_mass_kg = 1000.0
    back = round_trip(msg)
    assert back.header.frame_id == "map" and back.tnt_mass_kg == 1000.0 and back.position.y == -2.0


def test_heightmap_and_update_round_trip():
    msg = HeightMap()
    msg.info.width, msg.info.height, msg.info.resolution = 3, 2, 0.5
    msg.elevation = array.array("f", [0.0, 1.0, 2.0, 3.0, 4.0, -5.5])
    back = round_trip(msg)
    assert list(back.elevation) == [0.0, 1.0, 2.0, 3.0, 4.0, -5.5]
    assert back.info.width == 3 and back.info.resolution == 0.5
    upd = HeightMapUpdate(x=4, y=5, width=1, height=2, elevation=array.array("f", [1.0, 2.0]))
    assert list(round_trip(upd).elevation) == [1.0, 2.0]


def test_body_contact_round_trip():
    msg = BodyContact(body="wheel", in_contact=True, sinkage_m=0.01)
    msg.wrench.force.z = 441.5
    back = round_trip(msg)
    assert back.body == "wheel" and back.in_contact and back.wrench.force.z == 441.5


def test_contact_law_reaches_a_client_as_the_core_reported_it():
    """A wheel's law through BodyContact and CDR back to a ContactLaw: every field, and the same
    force at a displaced state."""
    from builtin_interfaces.msg import Time

    from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
    from terrain_deform.ros.convert import contact_law_from_msg, contact_msg

    sim = TerrainSimulator(GridGeometry(60, 60, 0.02), material_preset("sand"))
    sim.add_body(RigidBody("wheel", 0.3, 25.0, mode="kinematic", shape="cylinder", width=0.2,
                           position=(0.6, 0.6, 0.3)))
    for k in range(30):
        sim.set_body_pose("wheel", (0.6, 0.6, 0.3 - 0.0004 * k))
        report = sim.step().bodies[0]
    law = report.law
    assert law.normal_stiffness > law.loading_stiffness > 0.0 and law.penetration > 0.0
    back = contact_law_from_msg(round_trip(contact_msg(report, "map", Time())))
    for name in law._fields:
        assert np.allclose(getattr(back, name), getattr(law, name)), name
    x, v = law.position + [0.0, 0.0, -0.002], np.array([0.0, 0.0, -0.1])
    assert np.allclose(back.force_at(x, v), law.force_at(x, v))


def test_services_round_trip():
    req = Explode.Request(tnt_mass_kg=2.0)
    assert round_trip(req).tnt_mass_kg == 2.0
    res = Explode.Response(accepted=False, reason="too_deep", predicted_crater_width_m=0.0)
    assert round_trip(res).reason == "too_deep"
    q = GetHeights.Request(x=[0.0, 1.0], y=[2.0, 3.0])
    assert list(round_trip(q).y) == [2.0, 3.0]
    a = GetHeights.Response(z=[0.5, float("nan")], valid=[True, False])
    back = round_trip(a)
    assert back.valid == [True, False] and back.z[0] == 0.5


def test_field_types_are_as_documented():
    assert Explosion.get_fields_and_field_types()["tnt_mass_kg"] == "double"
    assert HeightMap.get_fields_and_field_types()["info"] == "nav_msgs/MapMetaData"
    assert HeightMap.get_fields_and_field_types()["elevation"] == "sequence<float>"


def test_heightmap_update_applied_to_the_full_map_reproduces_the_surface():
    import numpy as np
    from builtin_interfaces.msg import Time

    from terrain_deform.core import GridGeometry
    from terrain_deform.ros.convert import apply_update, heightmap_array, heightmap_msg, heightmap_update_msg

    g = GridGeometry(7, 5, 0.5)
    before = np.zeros((5, 7))
    after = before.copy()
    after[1:4, 2:6] = np.arange(12.0).reshape(3, 4) - 6.0
    full = heightmap_array(heightmap_msg(g, before, "map", Time())).copy()
    update = heightmap_update_msg(after, (1, 2, 3, 5), "map", Time())
    assert (update.x, update.y, update.width, update.height) == (2, 1, 4, 3)
    apply_update(full, update)
    np.testing.assert_array_equal(full, after.astype(np.float32))


@pytest.mark.parametrize("size_x, size_y, tile_cells, max_cells", [(37, 40, 32, 256), (130, 65, 8, 32), (2, 2, 4, 8)])
def test_serialized_mesh_is_the_message_rclpy_would_serialize(size_x, size_y, tile_cells, max_cells):
    from builtin_interfaces.msg import Time
    from visualization_msgs.msg import MarkerArray

    from terrain_deform.core.grid import GridGeometry, hills_surface
    from terrain_deform.ros.convert import MeshTiler

    geometry = GridGeometry(size_x, size_y, 0.1, origin_x=-3.0, origin_y=1.5)
    surface = hills_surface(geometry, 0.5)
    tiler = MeshTiler(geometry, tile_cells, max_cells)
    stamp = Time(sec=1_700_000_000, nanosec=123_456_789)
    for tiles in (list(range(tiler.tile_count)), [tiler.tile_count - 1], []):
        reference = tiler.markers(tiles, surface, "terrain", stamp, (-0.5, 0.5))
        fast = tiler.serialized_markers(tiles, surface, "terrain", stamp, (-0.5, 0.5))
        # Same length (same alignment) and the same message field by field; padding bytes are
        # not compared (rclpy leaves them uninitialised).
        assert len(fast) == len(serialize_message(reference))
        assert deserialize_message(fast, MarkerArray) == reference
