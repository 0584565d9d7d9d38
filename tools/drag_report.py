"""A kinematic sphere held at a fixed depth and dragged, as a stack drives one: the table of
docs/MODEL.md's "Large deformation" (lowest and highest change, free particles 2 s after).

    .venv/bin/python tools/drag_report.py

A 0.3 m sphere is set at the depth in one step, dragged 1.2 m along x in 72 steps of 1/60 s,
lifted, and the terrain settles for 2 s; heights are relative to the start.
"""
from __future__ import annotations

import numpy as np

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset

CASES = [("sand", 0.02, 0.03), ("sand", 0.02, 0.06), ("sand", 0.02, 0.10), ("sand", 0.05, 0.10),
         ("sand", 0.01, 0.02), ("mud", 0.01, 0.03)]


def drag(material: str, spacing: float, depth: float, radius: float = 0.3, steps: int = 72,
         distance: float = 1.2, settle: int = 120):
    length = distance + 4 * radius + 0.4
    nx, ny = int(length / spacing), int((4 * radius + 0.4) / spacing)
    sim = TerrainSimulator(GridGeometry(nx, ny, spacing), material_preset(material))
    x0, y0 = 2 * radius, ny * spacing / 2
    sim.add_body(RigidBody("body", radius, 45.0, mode="kinematic", position=(x0, y0, radius + 0.05)))
    z = radius - depth
    sim.set_body_pose("body", (x0, y0, z))
    sim.step()
    x = x0
    for k in range(steps):
        x = x0 + distance * (k + 1) / steps
        sim.set_body_pose("body", (x, y0, z))
        sim.step()
    sim.set_body_pose("body", (x, y0, 2.0))
    sim.step()
    for _ in range(settle):
        sim.step()
    change = sim.surface - sim.initial_heights
    return float(change.min()), float(change.max()), int(sim.particles.free.sum())


def main() -> None:
    print("| material | spacing | depth (cells) | lowest | highest | free particles 2 s after |")
    print("|---|---|---|---|---|---|")
    for material, spacing, depth in CASES:
        low, high, free = drag(material, spacing, depth)
        print(f"| {material} | {spacing * 100:.0f} cm | {depth * 100:.0f} cm ({depth / spacing:.1f}) | "
              f"{low:+.3f} m | {high:+.3f} m | {free} |")


if __name__ == "__main__":
    np.seterr(all="raise")
    main()
