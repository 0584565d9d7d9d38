"""A shortened `make demo` (one simulated second per run) beside a process that keeps a core busy:
it passes, every file appears, the recording decodes."""
import json
import os
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.mark.timeout(240)
def test_short_demo_writes_every_file_and_a_decodable_recording(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID="56", PYTHONPATH=REPO)
    env.setdefault("AMENT_PREFIX_PATH", os.path.dirname(os.path.dirname(sys.executable)))
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])  # a laptop's other load
    try:
        result = subprocess.run([sys.executable, "-m", "terrain_deform.apps.demo", "--seconds", "1", "--out",
                                 str(tmp_path)], cwd=REPO, env=env, capture_output=True, text=True, timeout=230)
    finally:
        hog.kill()
        hog.wait()
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "real time held" in result.stdout or "real time not held" in result.stdout
    for name in ("frames.png", "trajectory.png", "timing.png", "demo.mcap", "summary.json"):
        path = tmp_path / name
        assert path.is_file() and path.stat().st_size > 0, name
    with open(tmp_path / "frames.png", "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("crater_width_eq10_m", "heading_change_deg", "step_time_median_ms", "step_time_p90_ms",
                "real_time_factor", "rejected_total"):
        assert key in summary, key

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    topics = {}
    with open(tmp_path / "demo.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            topics.setdefault(channel.topic, decoded)
    for topic in ("/terrain/heightmap", "/bodies/sphere/odom", "/bodies/sphere/wrench", "/diagnostics"):
        assert topic in topics, sorted(topics)
    heightmap = topics["/terrain/heightmap"]
    assert heightmap.info.width == 37 and heightmap.info.height == 40
    assert len(heightmap.elevation) == 37 * 40
    assert topics["/bodies/sphere/odom"].child_frame_id == "sphere"
