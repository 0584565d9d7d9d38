"""Step N rig-mode cylinder wheels rolling on one grid (core.scenes.wheel_square) and print the
median step time and its phases, as `make bench`'s wheels_* rows.

    PYTHONPATH=. python tools/many_wheels.py --wheels 1 4 8 16 64 [--size 2048] [--steps 90]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from terrain_deform.core.scenes import wheel_square


def measure(wheels: int, size: int, steps: int) -> dict:
    sim = wheel_square(wheels, size)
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
