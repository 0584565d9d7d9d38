"""`make demo-dig` shortened to one bucket pass: every band holds, every file is written, and the
recording decodes as terrain_node's messages."""
import json

from terrain_deform.apps import dig_demo


def test_a_short_dig_demo_keeps_its_bands_and_writes_a_decodable_recording(tmp_path):
    assert dig_demo.main(["--out", str(tmp_path), "--passes", "1"]) == 0
    for name in ("relief.png", "blade.png", "soil.png", "costmap.png", "dig.mcap"):
        with open(tmp_path / name, "rb") as f:
            assert f.read(4) in (b"\x89PNG", b"\x89MCA"), name
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["soil_kept_share"] <= dig_demo.SOIL_BAND and summary["bucket_load_at_end_m3"] == 0.0

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    topics = {}
    with open(tmp_path / "dig.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            topics.setdefault(channel.topic, []).append(decoded)
    for topic in ("/terrain/heightmap", "/terrain/traversability", "/bodies/bucket/wrench", "/bodies/blade/contact"):
        assert topic in topics, sorted(topics)
    assert topics["/terrain/heightmap"][0].info.width == dig_demo.SIZE_X
    loads = [m.load_volume_m3 for m in topics["/bodies/bucket/contact"]]
    assert max(loads) > 0.01 and loads[-1] == 0.0  # it filled and emptied
    assert max(m.draught_n for m in topics["/bodies/blade/contact"] if m.draught_n == m.draught_n) > 100.0
