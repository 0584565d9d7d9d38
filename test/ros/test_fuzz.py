"""Every interface of terrain_node fuzzed through real rclpy, in-process.

Hypothesis generates batches of messages: NaN, +-inf, denormals, huge and negative values,
empty and 10^4-character frame ids, unknown body names, stamps out of order, in the far past and
in the future. TERRAIN_FUZZ_MESSAGES (default 10^4) messages go to each subscribed topic, each
service and the parameter service. After every batch: the node answers, every message it
published is finite, inputs that are certainly bad were all rejected, and a batch of only bad
inputs left the terrain and the bodies exactly as they were. RSS may grow by < 10 % per suite.
"""
import array
import math
import os
import signal
import sys
import time
from collections import Counter

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TransformStamped, WrenchStamped
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger
from terrain_deform_msgs.msg import BodyContact, Explosion, HeightMap, HeightMapUpdate, TerrainEdit
from terrain_deform_msgs.srv import Explode, GetHeights, LoadMap, ModifyTerrain, SaveMap

from terrain_deform.ros.convert import heightmap_array
from terrain_deform.ros.params import dynamic_parameters
from terrain_deform.testing import LATCHED, STREAM, TerrainHarness
from terrain_deform.testing.process import NodeProcess, spin_until

MESSAGES = int(os.environ.get("TERRAIN_FUZZ_MESSAGES", "500"))  # make soak: 10 000
BATCH = 9  # below the subscriptions' queue depth of 10: nothing a batch sends is dropped
EXAMPLES = -(-MESSAGES // BATCH)
# What the in-process suites generated, replayed into terrain_node as a process, whose RSS
# (unlike this process's, where hypothesis keeps growing its own records) is the node's alone.
RECORDED: dict = {kind: [] for kind in ("pose", "transform", "explosion", "explode", "heights")}
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True,
                suppress_health_check=list(HealthCheck))
GRID = [Parameter("grid.size_x", value=32), Parameter("grid.size_y", value=32),
        Parameter("grid.resolution", value=0.25), Parameter("heightmap_rate_hz", value=50.0),
        Parameter("step_rate_hz", value=500.0),  # a step follows every batch within milliseconds
        Parameter("bodies.names", value=["press"]), Parameter("bodies.press.mode", value="kinematic"),
        Parameter("bodies.press.radius", value=0.5), Parameter("bodies.press.initial_position", value=[4.0, 4.0, 5.0])]
DYNAMIC = dynamic_parameters()
CLEAR_OF_GROUND_M = 3.0  # accepted poses are lifted above this: a press would change the terrain

nasty_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
    st.sampled_from([0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1e308, -1e308, math.nan, math.inf,
                     -math.inf, 1e-300, 3.4e38, -1.0]),
    st.floats(-20.0, 20.0),
)
# A small alphabet keeps generation fast; it still has separators, dots, blanks and non-ASCII.
text = st.text(alphabet="am_p/.\\ \t~é漢🙂-", max_size=24)
frames = st.one_of(st.just("map"), st.just("map"), st.just(""), st.just("m" * 10_000), st.just("odom"), text)
# (sec, nanosec) or an offset from now in seconds; nanosec may exceed 10^9 (a malformed stamp).
stamps = st.one_of(st.just((0, 0)), st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1)),
                   st.floats(-1e3, 1e3))


def _stamp_of(spec):
    if isinstance(spec, tuple):
        return spec
    t = time.time() + spec
    return int(math.floor(t)), int((t % 1.0) * 1e9)


def _future(spec) -> bool:
    sec, nanosec = _stamp_of(spec)
    return sec + nanosec * 1e-9 > time.time() + 10.0


def _finite(*values) -> bool:
    return all(math.isfinite(v) for v in values)


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    directory = tmp_path_factory.mktemp("fuzz") / "maps"
    directory.mkdir()
    with TerrainHarness(parameter_overrides=GRID + [Parameter("persistence.directory", value=str(directory))]) as h:
        h.map_directory = directory
        h.outputs = _collect_outputs(h)
        # Every endpoint made once and matched before the first batch: a client's very first
        # request can be lost while its response reader is still being matched.
        h.poses = h.publisher(PoseStamped, "bodies/press/pose")
        h.transforms = h.publisher(TransformStamped, "bodies/transforms")
        h.explosions = h.publisher(Explosion, "explosions")
        h.clients = {srv: h.probe.create_client(srv, f"terrain_deform/{name}") for srv, name in [
            (Explode, "explode"), (GetHeights, "get_heights"), (SaveMap, "save"), (LoadMap, "load"),
            (ModifyTerrain, "modify"), (Trigger, "reset"), (SetParameters, "set_parameters")]}
        assert h.spin_until(lambda: all(c.service_is_ready() for c in h.clients.values()), 10.0)
        h.spin_for(0.5)
        yield h


def _collect_outputs(h):
    return {"wrench": h.collect(WrenchStamped, "bodies/press/wrench", STREAM),
            "contact": h.collect(BodyContact, "bodies/press/contact", STREAM),
            "heightmap": h.collect(HeightMap, "terrain/heightmap", LATCHED),
            "update": h.collect(HeightMapUpdate, "terrain/heightmap_updates", STREAM)}


def _check_outputs(h):
    """Every message the node published since the last check is finite; then forget them."""
    for m in h.outputs["wrench"]:
        f, t = m.wrench.force, m.wrench.torque
        assert _finite(f.x, f.y, f.z, t.x, t.y, t.z)
    for m in h.outputs["contact"]:
        assert _finite(m.sinkage_m, m.contact_point.x, m.contact_point.y, m.contact_point.z, m.normal_load_n,
                       m.contact_area_m2)
        assert math.isnan(m.slip_ratio)  # a sphere has no wheel terms
    for m in h.outputs["heightmap"]:
        assert np.all(np.isfinite(heightmap_array(m)))
    for m in h.outputs["update"]:
        assert np.all(np.isfinite(np.asarray(m.elevation)))
    for received in h.outputs.values():
        received.clear()


def _quiet(node) -> bool:
    """Nothing in motion: a rejected input must then leave the terrain bit for bit as it is."""
    return node.sim.settled


class Watch:
    """Before/after one batch: rejections, terrain, bodies."""

    def __init__(self, h):
        self.h = h
        node = h.node
        self.rejected = sum(node.guard.rejected.values())
        self.quiet = _quiet(node)
        self.surface = node.sim.surface.copy()
        self.bodies = node.sim.body_positions.copy()
        self.explosions = node.requests.explosions_accepted

    def after(self, certainly_bad: int, sent: int) -> None:
        node = self.h.node
        rejected = sum(node.guard.rejected.values()) - self.rejected
        assert rejected >= certainly_bad, (rejected, certainly_bad)
        if certainly_bad == sent and self.quiet:
            assert np.array_equal(node.sim.surface, self.surface), "a rejected input changed the terrain"
            assert np.array_equal(node.sim.body_positions, self.bodies), "a rejected input moved a body"
            assert node.requests.explosions_accepted == self.explosions
        assert np.all(np.isfinite(node.sim.surface)) and np.all(np.isfinite(node.sim.body_positions))
        assert node.step_errors == 0, "a step failed (see the log for the first one)"
        _check_outputs(self.h)


def _send(h, publisher, messages, kind):
    node = h.node
    expected = node.received[kind] + len(messages)
    for msg in messages:
        publisher.publish(msg)
    assert h.spin_until(lambda: node.received[kind] >= expected, 10.0), f"{kind} messages were lost"


def _next_step(h):
    sim = h.node.sim
    t = sim.time
    assert h.spin_until(lambda: sim.time > t, 5.0), "the node stopped stepping"


def _call_all(h, client, requests):
    futures = [client.call_async(r) for r in requests]
    assert h.spin_until(lambda: all(f.done() for f in futures), 20.0), "a service did not answer"
    return [f.result() for f in futures]


# ------------------------------------------------------------------------------- topics
pose_fields = st.tuples(frames, stamps, st.tuples(*[nasty_floats] * 3), st.tuples(*[nasty_floats] * 4))


def _pose_message(spec, msg_type):
    frame, stamp, (x, y, z), (qw, qx, qy, qz) = spec
    msg = msg_type()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = _stamp_of(stamp)
    certainly_bad = not _finite(x, y, z, qw, qx, qy, qz) or frame != "map" or _future(stamp)
    if not certainly_bad and z < CLEAR_OF_GROUND_M:
        z = CLEAR_OF_GROUND_M + abs(z) % 5.0  # may be accepted: keep it off the ground
    if msg_type is PoseStamped:
        p, q = msg.pose.position, msg.pose.orientation
    else:
        p, q = msg.transform.translation, msg.transform.rotation
    p.x, p.y, p.z = x, y, z
    q.w, q.x, q.y, q.z = qw, qx, qy, qz
    return msg, certainly_bad


@FUZZ
@given(batch=st.lists(pose_fields, min_size=BATCH, max_size=BATCH))
# Once failed: |q| overflowed to inf, q / |q| was the zero quaternion, every later step raised.
@example(batch=[("map", (0, 0), (4.0, 4.0, 4.0), (1e200, 1e200, 0.0, 0.0))] * BATCH)
@example(batch=[("map", (0, 0), (4.0, 4.0, 4.0), (5e-324, 0.0, 0.0, 0.0))] * BATCH)  # denormal quaternion
@example(batch=[("map", (2**31 - 1, 2**32 - 1), (4.0, 4.0, 4.0), (1.0, 0.0, 0.0, 0.0))] * BATCH)  # stamp year 2038
def _fuzz_poses(harness, batch):
    RECORDED["pose"].extend(batch)
    watch = Watch(harness)
    pairs = [_pose_message(spec, PoseStamped) for spec in batch]
    _send(harness, harness.poses, [m for m, _ in pairs], "pose")
    _next_step(harness)  # which applies the latest accepted pose
    watch.after(sum(bad for _, bad in pairs), len(pairs))


def test_fuzzed_poses_are_rejected_or_applied_and_nothing_breaks(harness):
    _fuzz_poses(harness)
    assert harness.node.received["pose"] >= MESSAGES


transform_fields = st.tuples(st.one_of(st.just("press"), text, st.just("x" * 5000)), pose_fields)


@FUZZ
@given(batch=st.lists(transform_fields, min_size=BATCH, max_size=BATCH))
def _fuzz_transforms(harness, batch):
    RECORDED["transform"].extend(batch)
    watch = Watch(harness)
    messages, bad = [], 0
    for child, spec in batch:
        msg, certainly_bad = _pose_message(spec, TransformStamped)
        msg.child_frame_id = child
        messages.append(msg)
        bad += certainly_bad or child != "press"
    _send(harness, harness.transforms, messages, "transform")
    _next_step(harness)
    watch.after(bad, len(messages))


def test_fuzzed_transforms_with_unknown_bodies_are_rejected(harness):
    _fuzz_transforms(harness)
    assert harness.node.guard.rejected["unknown_body"] > 0


explosion_fields = st.tuples(frames, stamps, st.tuples(*[nasty_floats] * 3), nasty_floats)


def _explosion_fields_bad(spec) -> bool:
    frame, stamp, (x, y, z), kg = spec
    return not _finite(x, y, z, kg) or frame != "map" or kg < 1e-6 or kg > 1e7 or _future(stamp)


def _fill_explosion(target, spec):
    frame, stamp, (x, y, z), kg = spec
    target.header.frame_id = frame
    target.header.stamp.sec, target.header.stamp.nanosec = _stamp_of(stamp)
    target.position.x, target.position.y, target.position.z = x, y, z
    target.tnt_mass_kg = kg
    return target


@FUZZ
@given(batch=st.lists(explosion_fields, min_size=BATCH, max_size=BATCH))
# Once failed: a charge 2e280 m up, over a point just off the grid, passed the height check (no
# ground there) and every later step divided by zero.
@example(batch=[("map", (0, 0), (0.76, -3.94, 2.02e280), 16.4)] * BATCH)
def _fuzz_explosions(harness, batch):
    RECORDED["explosion"].extend(batch)
    watch = Watch(harness)
    _send(harness, harness.explosions, [_fill_explosion(Explosion(), s) for s in batch], "explosion")
    watch.after(sum(map(_explosion_fields_bad, batch)), len(batch))


def test_fuzzed_explosions_are_rejected_or_detonated_and_nothing_breaks(harness):
    harness.node.set_parameters([Parameter("limits.max_explosions_per_s", value=0.05)])
    _fuzz_explosions(harness)
    harness.node.set_parameters([Parameter("limits.max_explosions_per_s", value=2.0)])


# ----------------------------------------------------------------------------- services
@FUZZ
@given(batch=st.lists(explosion_fields, min_size=BATCH, max_size=BATCH))
def _fuzz_explode_service(harness, batch):
    RECORDED["explode"].extend(batch)
    watch = Watch(harness)
    responses = _call_all(harness, harness.clients[Explode], [_fill_explosion(Explode.Request(), s) for s in batch])
    for spec, response in zip(batch, responses):
        assert math.isfinite(response.predicted_crater_width_m)
        if _explosion_fields_bad(spec):
            assert not response.accepted and response.reason
    watch.after(sum(map(_explosion_fields_bad, batch)), len(batch))


def test_fuzzed_explode_requests_get_finite_answers(harness):
    harness.node.set_parameters([Parameter("limits.max_explosions_per_s", value=0.05)])
    _fuzz_explode_service(harness)
    harness.node.set_parameters([Parameter("limits.max_explosions_per_s", value=2.0)])


float32s = st.floats(width=32, allow_nan=True, allow_infinity=True, allow_subnormal=True)
nasty_edits = st.tuples(frames, stamps, st.integers(0, 5), st.integers(0, 5), st.tuples(*[nasty_floats] * 7),
                        st.lists(nasty_floats, max_size=6), st.lists(nasty_floats, max_size=6),
                        st.integers(0, 4), st.integers(0, 4), st.lists(float32s, max_size=16))
# Edits a stack would send (on the grid or beside it), so that the fuzz also applies some.
plausible = st.floats(-2.0, 10.0)
plausible_edits = st.integers(1, 4).flatmap(lambda cells: st.tuples(
    st.just("map"), st.just((0, 0)), st.integers(0, 3), st.integers(0, 3),
    st.tuples(plausible, plausible, st.floats(0.01, 5.0), st.floats(0.01, 5.0), plausible, st.floats(0.001, 1.0),
              st.floats(0.05, 1.0)),
    st.lists(plausible, min_size=3, max_size=3), st.lists(plausible, min_size=3, max_size=3),
    st.just(1), st.just(cells), st.lists(st.floats(0.0, 1.0, width=32), min_size=cells, max_size=cells)))
edit_fields = st.one_of(nasty_edits, plausible_edits)


def _edit_request(spec):
    """A ModifyTerrain request and whether it is certainly refused."""
    frame, stamp, operation, shape, numbers, px, py, rows, cols, raster = spec
    msg = TerrainEdit(operation=operation, shape=shape, polygon_x=px, polygon_y=py, raster_rows=rows,
                      raster_cols=cols, raster=raster)
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = _stamp_of(stamp)
    (msg.centre.x, msg.centre.y, msg.radius_x, msg.radius_y, msg.yaw, msg.amount, msg.raster_resolution) = numbers
    bad = frame != "map" or _future(stamp) or not _finite(*numbers) or operation > 3 or shape > 3
    if shape == TerrainEdit.POLYGON:
        bad = bad or len(px) != len(py) or len(px) < 3 or not _finite(*px, *py)
    if shape == TerrainEdit.RASTER:
        bad = bad or rows * cols != len(raster) or not raster or not _finite(*raster)
    return ModifyTerrain.Request(edit=msg), bad


@FUZZ
@given(batch=st.lists(edit_fields, min_size=BATCH, max_size=BATCH))
def _fuzz_edits(harness, batch):
    watch = Watch(harness)
    pairs = [_edit_request(spec) for spec in batch]
    responses = _call_all(harness, harness.clients[ModifyTerrain], [request for request, _ in pairs])
    for (_, bad), response in zip(pairs, responses):
        assert _finite(response.removed_m3, response.added_m3)
        if bad:
            assert not response.accepted and response.reason
    watch.after(sum(bad for _, bad in pairs), len(pairs))


def test_fuzzed_terrain_edits_are_refused_or_applied_and_nothing_breaks(harness):
    reset = harness.clients[Trigger]
    assert _call_all(harness, reset, [Trigger.Request()])[0].success  # no blast left settling: edits apply
    _fuzz_edits(harness)
    assert harness.node.guard.rejected["edit_bad_value"] > 0 and harness.node.requests.edits_accepted > 0
    assert _call_all(harness, reset, [Trigger.Request()])[0].success  # and flat again for what follows


queries = st.tuples(st.lists(nasty_floats, max_size=12), st.lists(nasty_floats, max_size=12))


@FUZZ
@given(batch=st.lists(queries, min_size=BATCH, max_size=BATCH))
def _fuzz_heights(harness, batch):
    RECORDED["heights"].extend(batch)
    watch = Watch(harness)
    responses = _call_all(harness, harness.clients[GetHeights], [GetHeights.Request(x=x, y=y) for x, y in batch])
    mismatched = 0
    for (x, y), response in zip(batch, responses):
        if len(x) != len(y):
            mismatched += 1
            assert response.reason and not response.z
            continue
        assert len(response.z) == len(x) == len(response.valid)
        for xi, yi, z, valid in zip(x, y, response.z, response.valid):
            assert valid == math.isfinite(z)
            if valid:
                assert -1e-9 <= xi <= 8.0 + 1e-9 and -1e-9 <= yi <= 8.0 + 1e-9
            elif not _finite(xi, yi):
                assert not valid
    watch.after(mismatched, len(batch))


def test_fuzzed_height_queries_answer_nan_outside_and_finite_inside(harness):
    _fuzz_heights(harness)


def test_a_million_point_query_is_answered_and_one_more_refused(harness):
    client = harness.clients[GetHeights]
    rng = np.random.default_rng(0)
    x = rng.uniform(-1.0, 9.0, 1_000_000)
    y = rng.uniform(-1.0, 9.0, 1_000_000)
    x[::7] = np.nan
    (ok,) = _call_all(harness, client, [GetHeights.Request(x=array.array("d", x), y=array.array("d", y))])
    valid = np.asarray(ok.valid)
    inside = np.isfinite(x) & (x >= 0.0) & (x <= 8.0) & (y >= 0.0) & (y <= 8.0)
    assert np.array_equal(valid, inside) and np.all(np.isfinite(np.asarray(ok.z)[valid]))
    too_many = array.array("d", bytes(8 * 1_000_001))
    (refused,) = _call_all(harness, client, [GetHeights.Request(x=too_many, y=too_many)])
    assert refused.reason == "too_many_points" and not refused.z


names = st.one_of(text, st.just(".."), st.just("../x"), st.just("/etc"), st.just("a/../../b"), st.just("n" * 300),
                  st.just("ok/nested"), st.just("."), st.just("link_out"), st.just("link_out/x"))


@FUZZ
@given(batch=st.lists(names, min_size=BATCH, max_size=BATCH))
# Once failed: a 300-character name reached the file system ("File name too long") and was
# logged as a write error on every call instead of being refused as a path.
@example(batch=["n" * 300] * BATCH)
def _fuzz_maps(harness, batch):
    """Each name is saved, then loaded: 10^4 requests to each of the two services."""
    watch_surface = harness.node.sim.surface.copy()
    root = str(harness.map_directory.resolve()) + os.sep
    saved = _call_all(harness, harness.clients[SaveMap], [SaveMap.Request(name=n) for n in batch])
    for response in saved:
        assert response.path.startswith(root) if response.success else response.message
    loaded = _call_all(harness, harness.clients[LoadMap], [LoadMap.Request(name=n) for n in batch])
    for name, save, load in zip(batch, saved, loaded):
        assert load.success == save.success, (name, save.message, load.message)
    # Every map here holds the same (flat) terrain, so a successful load changes nothing.
    assert np.array_equal(harness.node.sim.surface, watch_surface)
    _check_outputs(harness)


def test_fuzzed_save_and_load_names_stay_inside_the_persistence_directory(harness, tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    link = harness.map_directory / "link_out"
    if not link.exists():
        link.symlink_to(outside)
    harness.node.sim.reset()
    _fuzz_maps(harness)
    assert not any(outside.iterdir()), "a map was written through a symlink out of the directory"
    assert harness.node.guard.rejected["path"] > 0
    parent = harness.map_directory.parent
    assert sorted(p.name for p in parent.iterdir()) == [harness.map_directory.name]


parameter_names = st.one_of(st.sampled_from(sorted(DYNAMIC)), st.sampled_from(["grid.size_x", "material"]),
                            text, st.just("limits.max_tnt_mass_kg"))
parameter_values = st.one_of(
    st.builds(lambda v: ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v), nasty_floats),
    st.builds(lambda v: ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v),
              st.integers(-2**63, 2**63 - 1)),
    st.builds(lambda v: ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v), text),
    st.builds(lambda v: ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=v), st.booleans()),
    st.builds(lambda v: ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=v),
              st.lists(nasty_floats, max_size=4)),
    st.just(ParameterValue(type=ParameterType.PARAMETER_NOT_SET)),
)


@FUZZ
@given(batch=st.lists(st.tuples(parameter_names, parameter_values), min_size=BATCH, max_size=BATCH))
def _fuzz_parameters(harness, batch):
    requests = [SetParameters.Request(parameters=[ParameterMsg(name=n, value=v)]) for n, v in batch]
    for response in _call_all(harness, harness.clients[SetParameters], requests):
        assert len(response.results) == 1
    node = harness.node
    for name, (default, descriptor) in DYNAMIC.items():
        value = node.get_parameter(name).value
        assert type(value) is type(default), (name, value)
        if descriptor.floating_point_range:
            r = descriptor.floating_point_range[0]
            assert math.isfinite(value) and r.from_value <= value <= r.to_value, (name, value)
        if descriptor.integer_range:
            r = descriptor.integer_range[0]
            assert r.from_value <= value <= r.to_value, (name, value)
    assert node.get_parameter("grid.size_x").value == 32
    limits = node.guard.limits
    assert all(math.isfinite(getattr(limits, f)) for f in vars(limits))
    harness.spin_for(0.01)  # the node keeps stepping and publishing with whatever was accepted
    _check_outputs(harness)


def test_fuzzed_parameter_sets_keep_every_parameter_in_range(harness):
    _fuzz_parameters(harness)
    harness.node.set_parameters([Parameter(n, value=d) for n, (d, _) in DYNAMIC.items()])
    assert harness.node.sim is not None and harness.node.stats()["real_time_factor"] >= 0.0


# ------------------------------------------------------------------- the node as a process
EXE = os.path.join(os.path.dirname(sys.executable), "terrain_node")
PROCESS_DOMAIN_ID = 59


def _node_rss_mb(pid: int) -> float:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return math.nan


class _ProcessClient:
    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=PROCESS_DOMAIN_ID)
        self.node = rclpy.create_node("fuzz_replay", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.diagnostics = {}
        self.sent: Counter = Counter()
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, STREAM)
        self.publishers = {"pose": self.node.create_publisher(PoseStamped, "/bodies/press/pose", STREAM),
                           "transform": self.node.create_publisher(TransformStamped, "/bodies/transforms", STREAM),
                           "explosion": self.node.create_publisher(Explosion, "/explosions", STREAM)}
        self.clients = {"explode": self.node.create_client(Explode, "/terrain_deform/explode"),
                        "heights": self.node.create_client(GetHeights, "/terrain_deform/get_heights")}

    def _on_diagnostics(self, msg):
        for status in msg.status:
            self.diagnostics = {kv.key: kv.value for kv in status.values}

    def spin_until(self, condition, timeout_s):
        return spin_until(self.executor, condition, timeout_s)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def replay(self, kind: str, specs) -> None:
        if kind in self.publishers:
            pub = self.publishers[kind]
            for start in range(0, len(specs), BATCH):
                for spec in specs[start:start + BATCH]:
                    pub.publish(_replayed_message(kind, spec))
                self.sent[kind] += len(specs[start:start + BATCH])
                # Paced by the node's own count (its queues hold 10): a loaded machine slows the
                # replay down instead of dropping messages.
                self.spin_until(lambda: int(self.diagnostics.get(f"received.{kind}", 0)) >= self.sent[kind], 10.0)
            return
        client = self.clients[kind]
        for start in range(0, len(specs), BATCH):
            futures = [client.call_async(_replayed_message(kind, s)) for s in specs[start:start + BATCH]]
            assert self.spin_until(lambda futures=futures: all(f.done() for f in futures), 20.0), \
                f"{kind} did not answer"


def _replayed_message(kind, spec):
    if kind == "pose":
        return _pose_message(spec, PoseStamped)[0]
    if kind == "transform":
        msg = _pose_message(spec[1], TransformStamped)[0]
        msg.child_frame_id = spec[0]
        return msg
    if kind == "explosion":
        return _fill_explosion(Explosion(), spec)
    if kind == "explode":
        return _fill_explosion(Explode.Request(), spec)
    return GetHeights.Request(x=spec[0], y=spec[1])


def test_the_node_process_memory_stays_flat_through_the_replayed_fuzz(tmp_path):
    if not os.path.exists(EXE):
        pytest.skip("terrain_node is not installed (run make setup)")
    if not all(RECORDED.values()):
        pytest.skip("runs after the in-process suites of this module, whose messages it replays")
    params = tmp_path / "params.yaml"
    params.write_text("""/**:
  ros__parameters:
    grid: {size_x: 32, size_y: 32, resolution: 0.25}
    diagnostics_rate_hz: 50.0
    limits: {max_explosions_per_s: 0.05}
    bodies: {names: [press], press: {mode: kinematic, radius: 0.5, initial_position: [4.0, 4.0, 5.0]}}
""")
    proc = NodeProcess(["--params-file", params], domain_id=PROCESS_DOMAIN_ID).proc
    client = _ProcessClient()
    try:
        up = lambda: client.diagnostics and all(c.service_is_ready() for c in client.clients.values()) \
            and all(p.get_subscription_count() for p in client.publishers.values())  # noqa: E731
        assert client.spin_until(up, 240.0), "the node did not come up"
        client.spin_until(lambda: False, 0.5)
        warm_up = {kind: specs[: len(specs) // 5] for kind, specs in RECORDED.items()}
        for kind, specs in warm_up.items():
            client.replay(kind, specs)
        rss_warm = _node_rss_mb(proc.pid)
        for kind, specs in RECORDED.items():
            client.replay(kind, specs)
        client.spin_until(lambda: False, 0.5)
        rss_end = _node_rss_mb(proc.pid)
        assert proc.poll() is None, "the node died"
        received = {k: int(v) for k, v in client.diagnostics.items() if k.startswith("received.")}
    finally:
        client.close()
        proc.send_signal(signal.SIGINT)
        proc.wait(20)
    assert proc.returncode == 0
    assert received.get("received.pose", 0) >= len(RECORDED["pose"])  # a paced replay loses nothing
    print(f"node RSS after the warm-up {rss_warm:.1f} MB, after {sum(map(len, RECORDED.values()))} more "
          f"messages {rss_end:.1f} MB; received {received}")
    assert rss_end < 1.10 * rss_warm, (rss_warm, rss_end)
