"""A wheel and craters at the scales users run, for comparing two trees of the core:

    PYTHONPATH=. .venv/bin/python tools/scale_sweep.py
    PYTHONPATH=/path/to/other/tree .venv/bin/python tools/scale_sweep.py

A 500 N rig cylinder wheel (r 0.3 m, b 0.2 m) driven at 0.5 m/s and slip 0.2 over 1.4 m on every
material at 1, 2, 5 and 10 cm: its mean sinkage and drawbar pull over the second half (and the
pull's step-to-step spread), the rut's depth and the step time; then sand craters of 0.2 kg to 1 t
at 1 to 10 cm, 20 to 400 cells across.
"""
import time

import numpy as np

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.materials import PRESETS

SPACINGS = (0.01, 0.02, 0.05, 0.10)
# (spacing m, TNT kg, grid nodes a side): craters of 20 to 400 cells across
CHARGES = ((0.02, 0.2, 256), (0.02, 5.0, 256), (0.05, 20.0, 256), (0.10, 100.0, 256), (0.02, 1000.0, 1024),
           (0.01, 100.0, 1024))
STEPS = 180


def wheel_row(material: str, res: float) -> str:
    sim = TerrainSimulator(GridGeometry(int(round(2.4 / res)), int(round(1.0 / res)), res), material_preset(material))
    start = (0.5, 0.5, 0.3)
    sim.add_body(RigidBody("w", 0.3, 500 / 9.81, mode="rig", shape="cylinder", width=0.2, position=start))
    sim.place_body("w", start, (0.5, 0.0, 0.0), angular_velocity=(0.0, 0.5 / (0.3 * 0.8), 0.0))
    t0 = time.perf_counter()
    sinkage, pull = [], []
    for k in range(STEPS):
        report = sim.step().bodies[0]
        if k > STEPS // 2:
            sinkage.append(report.sinkage)
            pull.append(report.wheel.drawbar_pull)
    step_ms = (time.perf_counter() - t0) / STEPS * 1e3
    rut = float(np.min(sim.heights[:, :int(1.0 / res)]))
    return (f"{material:12s} {res * 100:4.0f} cm  sinkage {np.mean(sinkage) * 100:6.2f} cm  rut {rut * 100:6.2f} cm  "
            f"pull {np.mean(pull):7.1f} N (sd {np.std(pull):5.1f})  {step_ms:5.2f} ms/step")


def crater_row(res: float, tnt_kg: float, n: int) -> str:
    sim = TerrainSimulator(GridGeometry(n, n, res), material_preset("sand"))
    sim.explode((0.5 * n * res, 0.5 * n * res, 0.0), tnt_kg)
    for _ in range(900):
        sim.step()
        if sim.settled and not sim.blasts:
            break
    row = sim.heights[n // 2] - sim.initial_heights[n // 2]
    below = np.nonzero(row < -0.01 * max(1e-3, -row.min()))[0]
    cells = below.max() - below.min() + 1
    return (f"crater {tnt_kg:6.1f} kg at {res * 100:3.0f} cm: width {cells * res:5.2f} m ({cells} cells), "
            f"depth {-row.min():.3f} m")


def main() -> None:
    for material in sorted(PRESETS):
        if material != "paper":
            for res in SPACINGS:
                print(wheel_row(material, res), flush=True)
    for res, tnt_kg, n in CHARGES:
        print(crater_row(res, tnt_kg, n), flush=True)


if __name__ == "__main__":
    main()
