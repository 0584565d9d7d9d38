"""Two terrain_node processes serving neighbouring regions of one world over DDS (docs/MODEL.md,
*Beyond one machine*): a wheel driven across their border leaves one rut, as deep on both sides
and at the seam, and the two regions' loads on it add up to one region's."""
from __future__ import annotations

import time

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import PoseStamped
from process_clients import client_node
from terrain_deform_msgs.msg import BodyContact
from terrain_deform_msgs.srv import GetHeights

from terrain_deform.testing.process import NodeProcess, console_script, spin_until

DOMAIN = 62
RADIUS, PRESS, SPEED, Y = 0.2, 0.02, 1.0, 1.6
BORDER = 6.4  # x: the west region is [0, 6.4), the east one [6.4, 12.8)
START, END = 4.4, 8.4


def _params_file(tmp_path, name, origin_x):
    params = {"grid.size_x": 128, "grid.size_y": 64, "grid.resolution": 0.05, "grid.origin_x": origin_x,
              "bodies.names": ["wheel"], "bodies.wheel.mode": "kinematic", "bodies.wheel.shape": "cylinder",
              "bodies.wheel.radius": RADIUS, "bodies.wheel.width": 0.1, "bodies.wheel.mass": 10.0,
              "bodies.wheel.initial_position": [START, Y, 0.5], "persistence.directory": str(tmp_path / name)}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    return path


def test_a_wheel_crossing_the_border_of_two_regions_leaves_one_rut(tmp_path):
    if not console_script().exists():
        pytest.skip("terrain_node is not installed (run make setup)")
    regions = {"west": 0.0, "east": BORDER}
    nodes = {name: NodeProcess(["--params-file", _params_file(tmp_path, name, x), "-r", f"__ns:=/{name}"],
                               domain_id=DOMAIN, output="pipe") for name, x in regions.items()}
    try:
        with client_node("regions_client", DOMAIN) as (client, executor):
            loads: dict[str, list] = {name: [] for name in regions}
            pubs = {}
            for name in regions:
                client.create_subscription(BodyContact, f"/{name}/bodies/wheel/contact",
                                           lambda m, n=name: loads[n].append(
                                               (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec,
                                                m.normal_load_n)), 50)
                pubs[name] = client.create_publisher(PoseStamped, f"/{name}/bodies/wheel/pose", 10)
            assert spin_until(executor, lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 60.0)
            # The stack drives the wheel through both regions, the same pose to each, 2 cm into the soil.
            start = time.monotonic()
            start_stamp = time.time()  # the nodes stamp with the system clock
            while (elapsed := time.monotonic() - start) < (END - START) / SPEED:
                pose = PoseStamped()
                pose.header.frame_id = "map"
                pose.pose.orientation.w = 1.0
                pose.pose.position.x, pose.pose.position.y = START + SPEED * elapsed, Y
                pose.pose.position.z = RADIUS - PRESS
                for pub in pubs.values():
                    pub.publish(pose)
                executor.spin_once(timeout_sec=0.01)
            # The rut, each region asked for its own side of the border.
            xs = {"west": np.arange(START + 0.6, BORDER, 0.05), "east": np.arange(BORDER + 0.025, END - 0.6, 0.05)}
            depth = {}
            for name in regions:
                heights = client.create_client(GetHeights, f"/{name}/terrain_deform/get_heights")
                assert spin_until(executor, heights.service_is_ready, 10.0)
                future = heights.call_async(GetHeights.Request(x=xs[name].tolist(), y=[Y] * len(xs[name])))
                assert spin_until(executor, future.done, 10.0)
                answer = future.result()
                assert all(answer.valid)
                depth[name] = -np.asarray(answer.z)
    finally:
        outputs = {name: node.stop()[1] for name, node in nodes.items()}
    for out in outputs.values():
        assert "Traceback" not in out, out
    west, east = depth["west"], depth["east"]
    typical = float(np.median(np.concatenate([west, east])))
    assert 0.5 * PRESS < typical <= PRESS + 0.005
    # As deep on both sides, and at the seam: the last nodes west of it and the first east of it.
    assert abs(float(np.median(west)) - float(np.median(east))) < 0.003
    assert abs(float(west[-1]) - typical) < 0.004 and abs(float(east[0]) - typical) < 0.004
    # While the wheel stands across the border each region bears its part; together, what one
    # region bears alone (the two meet at the seam without the bonds across it).
    # The wheel's x when each region stepped, from the message's stamp, in 5 cm bins.
    binned: dict[str, dict] = {name: {} for name in regions}
    for name in regions:
        for stamp, load in loads[name]:
            binned[name].setdefault(round((START + SPEED * (stamp - start_stamp)) / 0.05), []).append(load)
    alone = [np.median(v) for b, v in binned["west"].items() if START + 0.5 < 0.05 * b < BORDER - 0.4]
    both = [np.median(binned["west"][b]) + np.median(binned["east"][b]) for b in binned["west"]
            if abs(0.05 * b - BORDER) <= 0.1 and b in binned["east"]]
    print(f"rut depth west {np.median(west) * 100:.2f} cm, east {np.median(east) * 100:.2f} cm, at the seam "
          f"{west[-1] * 100:.2f} / {east[0] * 100:.2f} cm; load alone {np.median(alone):.1f} N, across the border "
          f"{np.median(both):.1f} N")
    assert len(alone) > 5 and len(both) >= 3
    assert np.median(both) == pytest.approx(np.median(alone), rel=0.3)
