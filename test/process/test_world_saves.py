"""A world's tile saves (core.world_maps) survive kill -9: a process saving again and again is killed
in the middle of writing a layer, and the directory still loads, as the last save committed (or
the one whose commit the kill just missed)."""
import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

pytest.importorskip("zarr")

REPO = pathlib.Path(__file__).resolve().parents[2]

# Each save k sets the whole window (sixteen 128-node tiles) to pattern(k), incompressible, so a
# layer takes long enough to write to be caught half-written.
CHILD = textwrap.dedent("""
    import sys
    import numpy as np
    from terrain_deform.core import material_preset
    from terrain_deform.core.world import TiledWorld, WorldExtent
    from terrain_deform.core.world_maps import save_world

    def pattern(k, key):
        return np.random.default_rng([k, *key]).random((128, 128), dtype=np.float32) * 0.01 + 0.001 * k

    world = TiledWorld(WorldExtent(8192, 8192, 0.02), material_preset("sand"), window_nodes=512,
                       tile_nodes=128, centre=(40.0, 40.0))
    state = None
    for k in range(100000):
        world.replace_ground({key: (pattern(k, key), np.zeros((128, 128), np.float32))
                              for key in world.window_keys})
        _, state = save_world(sys.argv[1], world, "map", "sand", float(k), state)
        print(k, flush=True)
""")


def _pattern(k, key):
    return np.random.default_rng([k, *key]).random((128, 128), dtype=np.float32) * 0.01 + 0.001 * k


def test_a_world_killed_while_saving_its_tiles_loads_as_its_last_save(tmp_path):
    from terrain_deform.core import material_preset
    from terrain_deform.core.world import TiledWorld, WorldExtent
    from terrain_deform.core.world_maps import WORLD_FILE, load_world
    target = tmp_path / "w"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    caught = False
    for _attempt in range(3):
        proc = subprocess.Popen([sys.executable, "-c", CHILD, str(target)], stdout=subprocess.PIPE, text=True,
                                env=env)
        committed = -1
        try:
            deadline = time.monotonic() + 120.0
            while time.monotonic() < deadline and proc.poll() is None:
                meta = target / WORLD_FILE
                layers = target / "tiles.zarr"
                if meta.exists() and layers.is_dir():
                    text = meta.read_text()
                    if any(p.name not in text for p in layers.glob("layer-*")):  # a layer not committed yet
                        proc.send_signal(signal.SIGKILL)
                        proc.wait(10)
                        caught = any(p.name not in meta.read_text() for p in layers.glob("layer-*"))
                        break
                time.sleep(0.0005)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
            lines = proc.stdout.read().split() if proc.stdout else []
            committed = int(lines[-1]) if lines else -1
        if caught:
            break
    assert caught, "never killed the process in the middle of a save"
    world = TiledWorld(WorldExtent(8192, 8192, 0.02), material_preset("sand"), window_nodes=512, tile_nodes=128,
                       centre=(40.0, 40.0))
    saved = load_world(target, world)
    k = int(saved.sim_time_s)
    assert k in (committed, committed + 1)
    assert set(saved.tiles) == set(world.window_keys)
    for key, (heights, disturbance) in saved.tiles.items():
        np.testing.assert_array_equal(heights, _pattern(k, key))
        assert not disturbance.any()
