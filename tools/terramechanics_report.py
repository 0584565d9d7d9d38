"""The terramechanics figures of docs/VALIDATION.md: a bevameter plate against Bekker for two soils,
and a driven wheel's drawbar pull against slip against Wong's closed form.

    PYTHONPATH=.:test .venv/bin/python tools/terramechanics_report.py

Writes docs/images/terramechanics.png and prints the errors (the rigs are test/terramechanics_cases.py).
"""
from __future__ import annotations

import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "test"))
from terramechanics_cases import (  # noqa: E402
    bekker_pressure,
    driven_wheel,
    plate_test,
    rigid_wheel_closed_form,
    rigid_wheel_sinkage_closed_form,
    wheel_at_rest,
)

OUT = pathlib.Path(__file__).resolve().parents[1] / "docs" / "images" / "terramechanics.png"
DEPTHS = [0.01, 0.02, 0.04, 0.07, 0.1, 0.14, 0.2]
SLIPS = [0.0, 0.1, 0.2, 0.3, 0.45, 0.6]


def main() -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    print(f"{'soil':<12} {'b m':>5} {'grid m':>6}  held pressure / Bekker at " + " ".join(f"{d:>5}" for d in DEPTHS))
    for material, colour in (("sand", "tab:orange"), ("wheat_field", "tab:green")):
        for width, spacing, marker in ((0.1, 0.01, "o"), (0.25, 0.02, "s")):
            sinkage, pressure, held = plate_test(material, width, spacing, DEPTHS)
            expected = bekker_pressure(material, width, np.array(DEPTHS))
            print(f"{material:<12} {width:>5} {spacing:>6}  " + " ".join(f"{r:>5.2f}" for r in held / expected))
            left.plot(sinkage * 100, pressure / 1e3, color=colour, alpha=0.35, lw=0.8)
            left.plot(np.array(DEPTHS) * 100, held / 1e3, marker, color=colour,
                      label=f"{material}, b = {width} m, {spacing * 100:.0f} cm grid")
            z = np.linspace(0.0, 0.2, 100)
            left.plot(z * 100, bekker_pressure(material, width, z) / 1e3, "--", color=colour, lw=1.0)
    left.set_xlabel("sinkage (cm)")
    left.set_ylabel("plate pressure (kPa)")
    left.set_title("Plate against Bekker p = (k_c/b + k_phi) z^n (dashed)")
    left.legend(fontsize=7)

    runs = [driven_wheel(s) for s in SLIPS]
    closed = [rigid_wheel_closed_form(s) for s in SLIPS]
    print("\nslip   drawbar pull N (closed form)   thrust N (closed form)   sinkage cm")
    for run, form in zip(runs, closed):
        thrust = run.drawbar_pull - runs[0].drawbar_pull
        print(f"{run.slip:>4.2f}   {run.drawbar_pull:>8.1f} ({form.drawbar_pull:>7.1f})        "
              f"{thrust:>8.1f} ({form.thrust:>7.1f})       {run.sinkage * 100:>5.2f} ({form.sinkage * 100:.2f})")
    rest, _ = wheel_at_rest("sand", 0.02)
    print(f"\nwheel at rest: sinkage {rest * 100:.2f} cm, closed form "
          f"{rigid_wheel_sinkage_closed_form('sand', 500.0, 0.6, 0.2, at_rest=True) * 100:.2f} cm")
    right.plot(SLIPS, [r.drawbar_pull for r in runs], "o-", label="simulated (rig, 2 cm grid)")
    right.plot(SLIPS, [c.drawbar_pull for c in closed], "k--", label="Wong's rigid wheel")
    right.axhline(0.0, color="grey", lw=0.6)
    right.set_xlabel("slip")
    right.set_ylabel("drawbar pull (N)")
    right.set_title("0.3 m x 0.2 m wheel, 500 N, dry sand, 0.5 m/s")
    right.legend(fontsize=8)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT, dpi=110, bbox_inches="tight")
    print(f"\nwrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
