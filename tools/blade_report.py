"""A box blade cutting the soil against the earthmoving equation (core.earthmoving, McKyes' factors):
the draught the terrain gives a blade 0.5 m wide moved at 0.2 m/s at a set depth, against the
equation's for that depth and rake, over the distance cut.

    PYTHONPATH=. .venv/bin/python tools/blade_report.py [--materials sand wheat_field] [--depths 0.05 0.1 0.2]

The blade is a kinematic box 0.5 m wide, 0.05 m thick and 0.4 m high, its lowest edge at the depth
below the undisturbed surface, upright (rake 90 deg) or leaning back (60 deg). The equation takes
the preset's friction angle and cohesion, soil-blade friction two thirds of the friction angle, no
surcharge, and a bulk density the presets do not carry (BULK_DENSITY below).
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.earthmoving import blade_force

BULK_DENSITY = {"sand": 1600.0, "wheat_field": 1500.0}  # kg/m^3: dry sand, a tilled sandy loam
WIDTH, THICKNESS, HEIGHT = 0.5, 0.05, 0.4
SPEED = 0.2
SPACING = 0.02


def blade_run(material: str, depth: float, rake_deg: float, seconds: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """(distance cut m, draught N) at every step."""
    length, breadth = 1.0 + SPEED * seconds + 0.5, 2.0
    sim = TerrainSimulator(GridGeometry(int(round(length / SPACING)), int(round(breadth / SPACING)), SPACING),
                           material_preset(material))
    lean = math.radians(90.0 - rake_deg)  # about +y by -lean: the top leans back from the cutting edge
    orientation = (math.cos(-0.5 * lean), 0.0, math.sin(-0.5 * lean), 0.0)
    surface = float(sim.initial_heights[0, 0])
    centre_z = surface - depth + 0.5 * HEIGHT * math.cos(lean) + 0.5 * THICKNESS * math.sin(lean)
    x0, y = 0.8, 0.5 * breadth
    sim.add_body(RigidBody("blade", 0.5 * WIDTH, 50.0, mode="kinematic", shape="box", size=(THICKNESS, WIDTH, HEIGHT),
                           position=(x0, y, centre_z)))
    sim.set_body_pose("blade", (x0, y, centre_z), orientation=orientation)
    sim.step()  # turned to its rake before it moves
    distance, draught = [], []
    for k in range(int(round(seconds / sim.dt))):
        x = x0 + SPEED * (k + 1) * sim.dt
        sim.set_body_pose("blade", (x, y, centre_z), orientation=orientation)
        report = sim.step().bodies[0]
        distance.append(x - x0)
        draught.append(-report.force[0])
    return np.array(distance), np.array(draught)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--materials", nargs="*", default=["sand", "wheat_field"])
    parser.add_argument("--depths", nargs="*", type=float, default=[0.05, 0.1, 0.2])
    parser.add_argument("--rakes", nargs="*", type=float, default=[90.0, 60.0])
    args = parser.parse_args()
    print(f"{'material':>12} {'depth cm':>8} {'rake':>5} {'equation N':>10} {'at 0.2 m':>9} {'at 0.4 m':>9} "
          f"{'at 0.7 m':>9} {'ratio':>6}")
    for material in args.materials:
        m = material_preset(material)
        for depth in args.depths:
            for rake in args.rakes:
                reference = blade_force(WIDTH, depth, BULK_DENSITY[material], m.cohesion_pa, m.friction_angle_deg,
                                        rake_angle_deg=rake).horizontal
                distance, draught = blade_run(material, depth, rake)
                at = [float(np.median(draught[np.abs(distance - d) <= 0.05])) for d in (0.2, 0.4, 0.7)]
                print(f"{material:>12} {depth * 100:>8.0f} {rake:>5.0f} {reference:>10.0f} {at[0]:>9.0f} {at[1]:>9.0f} "
                      f"{at[2]:>9.0f} {at[2] / reference:>6.2f}", flush=True)


if __name__ == "__main__":
    main()
