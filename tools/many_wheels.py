"""Step N rig-mode cylinder wheels rolling on one grid and print the median step time and its
phases: the many-bodies scene of docs/BENCHMARK.md.

    PYTHONPATH=. python tools/many_wheels.py --wheels 1 4 8 16 64 [--size 2048] [--steps 90]
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.materials import rigid_wheel_sinkage_closed_form

RADIUS, WIDTH, MASS, SPEED, SPACING_M = 0.3, 0.2, 50.0, 1.0, 2.5


def wheel_scene(wheels: int, size: int = 2048, resolution: float = 0.02, material: str = "sand"):
    """`wheels` rig wheels on a square pattern SPACING_M apart, rolling along +x at SPEED."""
    sim = TerrainSimulator(GridGeometry(size, size, resolution), material_preset(material))
    sinkage = rigid_wheel_sinkage_closed_form(material, MASS * 9.81, 2 * RADIUS, WIDTH)
    side = math.ceil(math.sqrt(wheels))
    for k in range(wheels):
        position = (1.0 + SPACING_M * (k % side), 1.0 + SPACING_M * (k // side), RADIUS - sinkage)
        sim.add_body(RigidBody(f"wheel{k}", RADIUS, MASS, mode="rig", shape="cylinder", width=WIDTH,
                               position=position))
        sim.place_body(f"wheel{k}", position, (SPEED, 0.0, 0.0), angular_velocity=(0.0, SPEED / RADIUS, 0.0))
    return sim


def measure(wheels: int, size: int, steps: int) -> dict:
    sim = wheel_scene(wheels, size)
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        sim.step()
        times.append(time.perf_counter() - t0)
    settled = times[steps // 3:]
    phases = {name: 1e3 * s / sim.timers.steps for name, s in sim.timers.seconds.items()}
    return {"wheels": wheels, "median_ms": 1e3 * float(np.median(settled)), "phases_ms": phases}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--wheels", type=int, nargs="+", default=[1, 4, 8, 16, 64])
    parser.add_argument("--size", type=int, default=2048)
    parser.add_argument("--steps", type=int, default=90)
    args = parser.parse_args()
    for n in args.wheels:
        r = measure(n, args.size, args.steps)
        phases = "  ".join(f"{k} {v:.2f}" for k, v in r["phases_ms"].items())
        print(f"{n:4d} wheels  median {r['median_ms']:7.2f} ms/step   {phases}", flush=True)


if __name__ == "__main__":
    main()
