"""The contact law against the soil it describes: a kinematic 0.15 m x 0.1 m wheel pressed into
each material at 1, 2, 5 and 10 cm grids and moved up and down by 0.1 mm at 5 Hz; the soil's
vertical force fitted to position and velocity, beside the law's elastic stiffness and normal
damping (docs/MODEL.md, *Coupling a robot simulator*).

    PYTHONPATH=. .venv/bin/python tools/contact_law_fit.py
"""
from __future__ import annotations

import numpy as np

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset

RADIUS, WIDTH, MASS = 0.15, 0.1, 5.0
AMPLITUDE, FREQUENCY = 0.5e-4, 5.0  # m (0 .. 0.1 mm above the pressed depth), Hz


def fit(material: str, spacing: float, depth: float) -> tuple[float, float, float, float]:
    """(fitted stiffness N/m, law's k_e, fitted damping N s/m, law's normal damping)."""
    cells = int(round(1.6 / spacing))
    sim = TerrainSimulator(GridGeometry(cells, cells, spacing), material_preset(material))
    sim.add_body(RigidBody("wheel", RADIUS, MASS, mode="kinematic", shape="cylinder", width=WIDTH,
                           position=(0.8, 0.8, RADIUS)))
    rows = []
    for k in range(320):
        z = RADIUS - min(k, 60) / 60 * depth
        if k >= 120:
            z += AMPLITUDE * (1 - np.cos(2 * np.pi * FREQUENCY * (k - 120) * sim.dt))
        sim.set_body_pose("wheel", (0.8, 0.8, z))
        law = sim.step().bodies[0].law
        if k >= 160:
            rows.append((z, law.velocity[2], law.force[2], law.normal_stiffness, law.normal_damping))
    r = np.array(rows)
    coef, *_ = np.linalg.lstsq(np.column_stack([np.ones(len(r)), r[:, 0], r[:, 1]]), r[:, 2], rcond=None)
    return -coef[1], float(r[:, 3].mean()), -coef[2], float(r[:, 4].mean())


def main() -> None:
    print(f"{'material':<12} {'grid':>5} {'depth':>6} {'fitted k':>10} {'law k_e':>10} {'fitted c':>9} {'law c':>7}")
    for material in ("sand", "mud", "wheat_field", "asphalt"):
        depth = 0.002 if material == "asphalt" else 0.01
        for spacing in (0.01, 0.02, 0.05, 0.10):
            k, k_law, c, c_law = fit(material, spacing, depth)
            print(f"{material:<12} {spacing * 100:>3.0f}cm {depth * 100:>4.1f}cm {k / 1e3:>9.0f}k {k_law / 1e3:>9.0f}k "
                  f"{c:>9.0f} {c_law:>7.0f}")


if __name__ == "__main__":
    main()
