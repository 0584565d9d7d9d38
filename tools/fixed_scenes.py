"""Run fixed scenes and write every result array to an .npz, or compare two such files bit for bit:
what a restructuring of the core must leave unchanged.

    PYTHONPATH=. .venv/bin/python tools/fixed_scenes.py run after.npz
    PYTHONPATH=/path/to/other/tree .venv/bin/python tools/fixed_scenes.py run before.npz
    .venv/bin/python tools/fixed_scenes.py compare before.npz after.npz

The scenes: four rolling rig wheels on 256^2 at 2 cm for 60 steps (berm updates, compaction, the
contact laws), a 3 cm dig under them and 20 steps more; bodies that share soil (two wheels in tandem
and a foot pressed between them) beside two that share none, 60 steps; a 2 kg charge beside a
dynamic sphere, then two overlapping 1 kg charges (patch merging, ejecta, slope relaxation), to
1200 steps.
"""
import argparse
import sys

import numpy as np

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.edits import EditOperation, EditShape, TerrainEdit
from terrain_deform.core.scenes import wheel_square


def run() -> dict[str, np.ndarray]:
    out = {}
    sim = wheel_square(4, 256)
    for _ in range(60):
        report = sim.step()
    out["wheels_surface"] = np.array(sim.surface)
    out["wheels_heights"] = np.array(sim.heights)
    out["wheels_force"] = np.array([b.force for b in report.bodies])
    out["wheels_pos"] = np.array(sim.body_positions)
    out["wheels_law"] = np.array([[b.law.normal_stiffness, b.law.loading_stiffness, b.law.penetration]
                                  for b in report.bodies])
    sim.modify(TerrainEdit(EditOperation.DIG, EditShape.CIRCLE, centre=(2.5, 2.5), radius_x=1.5, amount=0.03))
    for _ in range(20):
        sim.step()
    out["edit_surface"] = np.array(sim.surface)
    out["edit_pos"] = np.array(sim.body_positions)
    sim = TerrainSimulator(GridGeometry(256, 256, 0.02), material_preset("sand"))
    wheels = [(1.0, 1.0), (1.45, 1.0), (1.0, 3.5), (3.5, 3.5)]  # the first two overlap
    for k, (x, y) in enumerate(wheels):
        sim.add_body(RigidBody(f"wheel{k}", 0.3, 50.0, mode="rig", shape="cylinder", width=0.2,
                               position=(x, y, 0.29)))
        sim.place_body(f"wheel{k}", (x, y, 0.29), (1.0, 0.0, 0.0), angular_velocity=(0.0, 1.0 / 0.3, 0.0))
    sim.add_body(RigidBody("foot", 0.1, 20.0, mode="kinematic", shape="box", size=(0.25, 0.15, 0.05),
                           position=(1.3, 1.2, 0.02)))
    for k in range(60):
        sim.set_body_pose("foot", (1.3 + 0.01 * k, 1.2, 0.02))
        report = sim.step()
    out["shared_surface"] = np.array(sim.surface)
    out["shared_force"] = np.array([b.force for b in report.bodies])
    out["shared_pos"] = np.array(sim.body_positions)
    sim = TerrainSimulator(GridGeometry(96, 96, 0.1), material_preset("sand"))
    sim.add_body(RigidBody("ball", 0.3, 45.0, position=(2.0, 4.8, 0.3)))
    sim.explode((4.8, 4.8, 0.0), 2.0)
    steps = 0
    while steps < 600:
        sim.step()
        steps += 1
        if steps > 5 and sim.settled:
            break
    sim.explode((5.5, 4.8, 0.0), 1.0)
    for _ in range(30):
        sim.step()
    sim.explode((5.0, 4.0, 0.0), 1.0)
    while steps < 1200:
        sim.step()
        steps += 1
        if sim.settled:
            break
    out["crater_steps"] = np.array([steps])
    out["crater_surface"] = np.array(sim.surface)
    out["crater_volumes"] = np.array(sim.last_crater_volumes)
    out["crater_ball"] = np.array(sim.body_positions)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("run").add_argument("out")
    compare = sub.add_parser("compare")
    compare.add_argument("before")
    compare.add_argument("after")
    args = parser.parse_args(argv)
    if args.command == "run":
        np.savez(args.out, **run())
        return 0
    before, after = np.load(args.before), np.load(args.after)
    differ = [k for k in before.files if k not in after.files or not np.array_equal(before[k], after[k])]
    print("equal bit for bit" if not differ else f"differ: {differ}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
