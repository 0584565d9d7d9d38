"""A shortened `make demo-rover` (one simulated second of driving): every file appears, the summary
has its figures, the recording decodes and carries the rover's tf tree and wheel contacts."""
import json
import os
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
WHEELS = ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")


@pytest.mark.timeout(240)
def test_short_rover_demo_writes_every_file_and_a_decodable_recording(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID="63", PYTHONPATH=REPO)
    env.setdefault("AMENT_PREFIX_PATH", os.path.dirname(os.path.dirname(sys.executable)))
    command = [sys.executable, "-m", "terrain_deform.apps.rover_demo", "--seconds", "1", "--out", str(tmp_path)]
    result = subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True, timeout=230)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    for name in ("wheels.png", "chassis.png", "terrain.png", "traversability.png", "rover.mcap", "summary.json"):
        path = tmp_path / name
        assert path.is_file() and path.stat().st_size > 0, name
    for name in ("wheels.png", "terrain.png", "traversability.png"):
        with open(tmp_path / name, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n", name

    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("drive_seconds", "distance_m", "crater_width_m", "crater_width_eq10_m", "crater_depth_m",
                "max_roll_deg", "steps", "step_time_median_ms", "real_time_factor", "rejected_total",
                "wall_s"):
        assert key in summary, key
    assert summary["distance_m"] > 0.2  # it drove (a second, from a standstill)
    assert summary["crater_width_m"] > 0.5 * summary["crater_width_eq10_m"]
    assert sorted(summary["wheels"]) == sorted(WHEELS)
    for figures in summary["wheels"].values():
        for key in ("mean_load_flat_n", "mean_sinkage_flat_m", "mean_depth_below_undisturbed_flat_m",
                    "bekker_sinkage_at_rest_m", "bekker_sinkage_rolling_m", "mean_slip_flat", "slip_p95_driving"):
            assert key in figures, key
    for key in ("wall_lethal_share", "rut_mean_cost", "rut_max_cost", "unknown_cells"):
        assert key in summary["traversability"], key
    assert summary["traversability"]["wall_lethal_share"] > 0.3  # the crater's walls are lethal

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    topics: dict = {}
    tf_links = set()
    with open(tmp_path / "rover.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            topics.setdefault(channel.topic, decoded)
            if channel.topic in ("/tf", "/tf_static"):
                tf_links.update((t.header.frame_id, t.child_frame_id) for t in decoded.transforms)
    for topic in ("/tf", "/tf_static", "/terrain/heightmap", "/terrain/traversability", "/diagnostics",
                  *(f"/bodies/{w}/contact" for w in WHEELS)):
        assert topic in topics, sorted(topics)
    assert ("map", "odom") in tf_links and ("odom", "rover/base_link") in tf_links
    for w in WHEELS:
        assert ("rover/base_link", f"rover/{w}") in tf_links, sorted(tf_links)
        assert topics[f"/bodies/{w}/contact"].body == w
    heightmap = topics["/terrain/heightmap"]
    assert heightmap.info.width == 400 and heightmap.info.height == 200
    assert topics["/terrain/traversability"].info.width == 400
