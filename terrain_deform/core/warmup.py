"""Compile (or load from numba's cache) every kernel before the first real step.

`make setup` runs `python -m terrain_deform.core.warmup` once, so that numba's on-disk cache
holds every kernel and the first terrain_node after it loads them in seconds instead of
compiling them for a minute and a half on two cores. `uncompiled()` says which kernels the
cache could not serve in this process.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Callable

import numpy as np

from .bodies import RigidBody
from .grid import GridGeometry
from .materials import material_preset

# What a first start compiles, in order.
WARM_UP_STAGES = ("contact, forces and Euler", "blast patch, RK4 and ejecta", "traversability costs",
                  "contact pressures and terrain edits")


def warm_up(progress: Callable[[str], None] | None = None) -> None:
    """Tiny scenes that take every code path: contact (cell samples under the small body, node
    samples under the large one, and a scene of node samples only), a cutting blade, Euler, a blast patch through
    RK4, ejecta and slope relaxation, the traversability costs of what that left, a read of the
    contact pressures and a polygon edit. progress(text) hears of each stage as it starts and
    when it is done."""
    say = progress or (lambda text: None)
    t0 = time.perf_counter()

    def stage(k: int) -> None:
        if k:
            say(f"  done ({time.perf_counter() - t0:.1f} s so far)")
        if k < len(WARM_UP_STAGES):
            say(f"kernels {k + 1}/{len(WARM_UP_STAGES)}: {WARM_UP_STAGES[k]} ...")

    stage(0)
    from .simulator import TerrainSimulator
    sim = TerrainSimulator(GridGeometry(16, 16, 0.1), material_preset("sand"))
    sim.add_body(RigidBody("warmup", 0.2, 10.0, position=(0.8, 0.8, 0.2), velocity=(0.5, 0.0, 0.0)))
    sim.add_body(RigidBody("warmup_large", 0.35, 10.0, position=(0.4, 1.2, 0.35)))
    sim.step()
    # Where every body is sampled at its nodes (fine grids), the broad phase takes another path.
    fine = TerrainSimulator(GridGeometry(16, 16, 0.1), material_preset("sand"))
    fine.add_body(RigidBody("warmup_fine", 0.35, 10.0, position=(0.8, 0.8, 0.35)))
    fine.step()
    # A blade that cuts (the pile's slumping), in a scene of its own: a thin box takes cell
    # samples, which would take the scene above off its path.
    cutting = TerrainSimulator(GridGeometry(16, 16, 0.1), material_preset("sand"))
    cutting.add_body(RigidBody("warmup_blade", 0.2, 10.0, mode="kinematic", shape="box", size=(0.05, 0.3, 0.2),
                               position=(0.3, 0.8, 0.05), cutting=True))
    cutting.set_body_pose("warmup_blade", (0.31, 0.8, 0.05))
    cutting.step()
    stage(1)
    sim.explode((0.5, 0.5, 0.0), 0.01)
    for _ in range(200):
        sim.step()
        if not sim.blasts:
            break
    stage(2)
    from .traversability import TraversabilityMap
    TraversabilityMap(sim.geometry).update(sim.surface)
    stage(3)
    sim.contact_pressure((0, 0, 3, 3))  # the GridMap's sinkage_load layer
    from .edits import EditOperation, EditShape, TerrainEdit
    triangle = np.array([[0.1, 0.1], [0.5, 0.1], [0.3, 0.4]])
    TerrainSimulator(GridGeometry(8, 8, 0.1), material_preset("sand")).modify(
        TerrainEdit(EditOperation.DEPOSIT, EditShape.POLYGON, polygon=triangle, amount=0.01))
    stage(4)


def dispatchers():
    """Every compiled function of the core's modules (those loaded so far)."""
    from numba.core.registry import CPUDispatcher
    seen = {}
    for name, module in list(sys.modules.items()):
        if name.startswith("terrain_deform.") and module is not None:
            for value in vars(module).values():
                if isinstance(value, CPUDispatcher):
                    seen[id(value)] = value
    return list(seen.values())


def uncompiled() -> list[str]:
    """Kernels this process compiled because numba's cache had no usable copy (empty after a
    warm cache: everything was loaded)."""
    return sorted(f"{d.py_func.__module__}.{d.py_func.__qualname__}" for d in dispatchers()
                  if sum(d.stats.cache_misses.values()))


def main() -> int:
    t0 = time.perf_counter()
    print("terrain_deform: compiling the numba kernels into their cache (once after install; "
          "about a minute on two cores)", flush=True)
    warm_up(lambda text: print(text, flush=True))
    compiled = uncompiled()
    print(f"kernels ready in {time.perf_counter() - t0:.1f} s: {len(compiled)} of {len(dispatchers())} compiled now "
          f"(none once numba's cache holds them)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
