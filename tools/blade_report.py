"""A box blade cutting the soil against the earthmoving equation (core.earthmoving, McKyes' factors):
the draught the terrain gives a blade 0.5 m wide moved at 0.2 m/s at a set depth, against the
equation's for that depth and rake, over the distance cut.

    PYTHONPATH=. .venv/bin/python tools/blade_report.py [--materials sand wheat_field] [--depths 0.05 0.1 0.2]
        [--rakes 90 60] [--spacings 0.02]

The blade is a kinematic box 0.5 m wide, 0.05 m thick and 0.4 m high with `cutting` set, its lowest
edge at the depth below the undisturbed surface, upright (rake 90 deg) or leaning back (60 deg).
The equation takes the preset's friction angle, cohesion and bulk density, soil-blade friction two
thirds of the friction angle; "bare" is without surcharge, "pile" with the surcharge the terrain's
pile puts on the failure wedge at 0.7 m (the median over 0.1 m), as the draught is made. The soil
moved stays in the terrain: the last column is the surface's volume change over the volume cut
(--columns: the box without cutting, the column contact alone).
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.earthmoving import blade_force

WIDTH, THICKNESS, HEIGHT = 0.5, 0.05, 0.4
SPEED = 0.2
SPACING = 0.02


def blade_run(material: str, depth: float, rake_deg: float, seconds: float = 4.0, cutting: bool = True,
              spacing: float = SPACING):
    """(distance cut m, draught N, surcharge Pa) at every step, and the simulator."""
    length, breadth = 1.0 + SPEED * seconds + 0.5, 2.0
    sim = TerrainSimulator(GridGeometry(int(round(length / spacing)), int(round(breadth / spacing)), spacing),
                           material_preset(material))
    lean = math.radians(90.0 - rake_deg)  # about +y by -lean: the top leans back from the cutting edge
    orientation = (math.cos(-0.5 * lean), 0.0, math.sin(-0.5 * lean), 0.0)
    surface = float(sim.initial_heights[0, 0])
    centre_z = surface - depth + 0.5 * HEIGHT * math.cos(lean) + 0.5 * THICKNESS * math.sin(lean)
    x0, y = 0.8, 0.5 * breadth
    sim.add_body(RigidBody("blade", 0.5 * WIDTH, 50.0, mode="kinematic", shape="box", size=(THICKNESS, WIDTH, HEIGHT),
                           position=(x0, y, centre_z), cutting=cutting))
    distance, draught, surcharge = [], [], []
    for k in range(int(round(seconds / sim.dt))):
        x = x0 + SPEED * (k + 1) * sim.dt  # moving from the first step: it cuts its way in
        sim.set_body_pose("blade", (x, y, centre_z), orientation=orientation)
        report = sim.step().bodies[0]
        distance.append(x - x0)
        draught.append(-report.force[0])
        surcharge.append(report.cut.surcharge if report.cut is not None else 0.0)
    return np.array(distance), np.array(draught), np.array(surcharge), sim


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--materials", nargs="*", default=["sand", "wheat_field"])
    parser.add_argument("--depths", nargs="*", type=float, default=[0.05, 0.1, 0.2])
    parser.add_argument("--rakes", nargs="*", type=float, default=[90.0, 60.0])
    parser.add_argument("--spacings", nargs="*", type=float, default=[SPACING], help="grid spacings, m")
    parser.add_argument("--columns", action="store_true", help="the box without cutting: the column contact alone")
    args = parser.parse_args()
    print(f"{'material':>12} {'grid cm':>7} {'depth cm':>8} {'rake':>5} {'bare N':>7} {'at 0.2 m':>9} {'at 0.4 m':>9} "
          f"{'at 0.7 m':>9} {'q kPa':>6} {'pile N':>7} {'kept %':>7}")
    runs = [(material, spacing, depth, rake) for material in args.materials for spacing in args.spacings
            for depth in args.depths for rake in args.rakes]
    for material, spacing, depth, rake in runs:
        m = material_preset(material)
        bare = blade_force(WIDTH, depth, m.bulk_density, m.cohesion_pa, m.friction_angle_deg,
                           rake_angle_deg=rake).horizontal
        distance, draught, surcharge, sim = blade_run(material, depth, rake, cutting=not args.columns,
                                                      spacing=spacing)
        at = [float(np.median(draught[np.abs(distance - d) <= 0.05])) for d in (0.2, 0.4, 0.7)]
        q = float(np.median(surcharge[np.abs(distance - 0.7) <= 0.05]))
        pile = blade_force(WIDTH, depth, m.bulk_density, m.cohesion_pa, m.friction_angle_deg, rake_angle_deg=rake,
                           surcharge=q).horizontal
        change = float(np.sum(sim.soil.surface.astype(np.float64) - sim.initial_heights.astype(np.float64)))
        cut = WIDTH * depth * distance[-1] / spacing ** 2
        print(f"{material:>12} {spacing * 100:>7.0f} {depth * 100:>8.0f} {rake:>5.0f} {bare:>7.0f} {at[0]:>9.0f} "
              f"{at[1]:>9.0f} {at[2]:>9.0f} {q / 1e3:>6.2f} {pile:>7.0f} {100 * (1 + change / cut):>7.1f}", flush=True)

if __name__ == "__main__":
    main()
