"""A short soak of terrain_node as a process: alive, finite, bounded memory (no timing)."""
import os
import sys

import pytest

from terrain_deform.apps import soak

pytestmark = pytest.mark.skipif(not os.path.exists(os.path.join(os.path.dirname(sys.executable), "terrain_node")),
                                reason="terrain_node is not installed (run make setup)")


def test_forty_seconds_of_mixed_load_leave_the_node_alive_finite_and_bounded(tmp_path):
    # 40 s: eight single charges and the salvo at 30 s; `make soak` runs 30 minutes.
    report = soak.run(40.0, tmp_path, warm_up_s=15.0, progress=lambda _: None)
    assert report["node_alive_at_end"], (tmp_path / "node.log").read_text()[-4000:]
    assert report["node_exit_code"] == 0, (tmp_path / "node.log").read_text()[-4000:]  # a clean stop on SIGINT
    assert report["duration_s"] >= 39.0
    assert not report["non_finite_messages"], report
    assert report["messages_checked"].get("wrench", 0) > 1000
    assert report["messages_checked"].get("heightmap", 0) > 0
    assert report["explosions_accepted"] >= 8  # a charge every 5 s and a salvo
    rejected = report["rejections"]
    for reason in ("not_finite", "wrong_frame", "unknown_body", "mass_above_limit", "future_stamp"):
        assert rejected.get(reason, 0) > 0, (reason, rejected)
    assert report["autosaves"] >= 3 and report["autosave_failures"] == 0
    # Bounded: what a minute adds after warm-up stays well below the node's footprint.
    assert report["rss_end_mb"] < 1.25 * report["rss_after_warm_up_mb"], report
