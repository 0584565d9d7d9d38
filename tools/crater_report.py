"""docs/VALIDATION.md's crater figures: a 1 t crater in sand at 2 cm in shaded relief with its profile
against the material's reference, and the resolution sweep table (markdown).

    .venv/bin/python tools/crater_report.py [--picture docs/images/crater_1t_sand.png] [--bands]

--bands adds the full grid: 1 kg, 1 t, 100 t and 5000 t in every soil preset at 20, 100 and 400
cells across W, each row checked against the bands of docs/MODEL.md.
"""
from __future__ import annotations

import argparse
import math
import pathlib
import time

import numpy as np

from terrain_deform.core import material_preset
from terrain_deform.core.measure import apparent_crater, crater_scene, reference_crater_width
from terrain_deform.core.warmup import warm_up

SWEEP = [(1.0, "sand", 16), (1.0, "sand", 400), (1000.0, "sand", 16), (1000.0, "sand", 48),
         (1000.0, "sand", 143), (1000.0, "sand", 356), (1000.0, "mud", 100), (1000.0, "wheat_field", 100),
         (1000.0, "asphalt", 100), (1.0e5, "sand", 400), (5.0e6, "sand", 32), (5.0e6, "asphalt", 400)]


def run(tnt_kg: float, material: str, cells_across: float):
    sim, centre, width = crater_scene(tnt_kg, material, cells_across)
    times = []
    while True:
        t0 = time.perf_counter()
        sim.step()
        times.append(time.perf_counter() - t0)
        if not sim.blasts:
            break
    return sim, centre, width, 1e3 * float(np.mean(times))


def figures(sim, width):
    g = sim.geometry
    change = sim.surface - sim.initial_heights
    size = apparent_crater(change, g.resolution, 0.01 * width)
    slope = max(np.abs(np.diff(sim.surface, axis=0)).max(), np.abs(np.diff(sim.surface, axis=1)).max())
    return size, float(change.max()), math.degrees(math.atan(slope / g.resolution))


def sweep_table() -> str:
    lines = ["| charge | material | cells across W | width m (reference) | depth m | rim height m | max slope "
             "| ms per step |",
             "|---|---|---|---|---|---|---|---|"]
    for tnt_kg, material, cells in SWEEP:
        sim, _, width, ms = run(tnt_kg, material, cells)
        size, rim, slope = figures(sim, width)
        charge = f"{tnt_kg / 1000:g} t" if tnt_kg >= 1000 else f"{tnt_kg:g} kg"
        lines.append(f"| {charge} | {material} | {cells} | {size.width:.3g} ({width:.3g}) | {size.depth:.3g} | "
                     f"{rim:.3g} | {slope:.1f}° | {ms:.1f} |")
        print(lines[-1], flush=True)
    return "\n".join(lines)


def band_sweep() -> int:
    """Every charge and soil preset at 20, 100 and 400 cells; returns the rows out of band."""
    failures = 0
    for tnt_kg in (1.0, 1000.0, 1.0e5, 5.0e6):
        for material in ("mud", "sand", "wheat_field", "asphalt"):
            cells_out = []
            for cells in (20, 100, 400):
                sim, _, width, ms = run(tnt_kg, material, cells)
                size, rim, slope = figures(sim, width)
                ok = (abs(size.width / width - 1.0) <= 0.15 and 0.15 <= size.depth / size.width <= 0.4
                      and rim <= 0.35 * size.depth
                      and slope <= material_preset(material).angle_of_repose_deg + 0.5)
                failures += not ok
                cells_out.append(f"{cells}: W {size.width / width:.3f}, D/W {size.depth / size.width:.3f}, "
                                 f"rim/D {rim / size.depth:.2f}, {slope:.1f}°, {ms:.1f} ms{'' if ok else ' OUT'}")
            print(f"{tnt_kg:>9g} kg {material:<12} " + " | ".join(cells_out), flush=True)
    print(f"rows out of band: {failures}")
    return failures


def picture(path: pathlib.Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LightSource
    sim, centre, width, _ = run(1000.0, "sand", width_cells := reference_crater_width(1000.0, "sand") / 0.02)
    g = sim.geometry
    size, rim, _ = figures(sim, width)
    xs, ys = g.node_xy()
    window = np.abs(xs - centre[0]) <= 0.8 * width
    z = sim.surface[np.ix_(window, window)]
    ext = [xs[window][0], xs[window][-1], ys[window][0], ys[window][-1]]
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.6), gridspec_kw={"width_ratios": [1, 1.3]})
    # Shaded relief: grey hillshade lit from the north-west, no colour map.
    shade = LightSource(azdeg=315, altdeg=40).hillshade(z, vert_exag=2.0, dx=g.resolution, dy=g.resolution)
    ax0.imshow(shade, origin="lower", extent=ext, cmap="gray", vmin=0.0, vmax=1.0)
    ax0.set_title(f"1 t TNT on sand at {g.resolution * 100:.0f} cm ({width_cells:.0f} cells across W)")
    ax0.set_xlabel("x (m)")
    ax0.set_ylabel("y (m)")
    row = int(np.argmin(np.abs(ys - centre[1])))
    x = xs - centre[0]
    ax1.plot(x, sim.surface[row] - sim.initial_heights[row], color="saddlebrown", label="simulated profile")
    r_ref = 0.5 * width
    depth_ref = r_ref / material_preset("sand").blast_depth_attenuation
    xr = np.linspace(-r_ref, r_ref, 200)
    ax1.plot(xr, -depth_ref * np.sqrt(np.clip(1 - (xr / r_ref) ** 2, 0, 1)), "--", color="k",
             label=f"reference: eq. 10 width {width:.2f} m, depth W/4")
    ax1.axhline(0.0, color="grey", lw=0.5)
    ax1.set_xlim(-0.8 * width, 0.8 * width)
    ax1.set_aspect(1.5)  # heights exaggerated 1.5 times
    ax1.set_xlabel("distance from the charge (m)")
    ax1.set_ylabel("height change (m, exaggerated 1.5x)")
    ax1.set_title(f"apparent width {size.width:.2f} m, depth {size.depth:.2f} m, rim {rim:.2f} m")
    ax1.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--picture", default="docs/images/crater_1t_sand.png")
    parser.add_argument("--no-table", action="store_true")
    parser.add_argument("--bands", action="store_true", help="also the full charge x material grid")
    args = parser.parse_args()
    warm_up()
    picture(pathlib.Path(args.picture))
    if not args.no_table:
        print(sweep_table())
    if args.bands:
        band_sweep()


if __name__ == "__main__":
    main()
