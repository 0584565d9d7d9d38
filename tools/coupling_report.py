"""The figures of docs/MODEL.md's "Coupling a robot simulator": a client that integrates a wheel's
height from the terrain's report, explicitly from the wrench or implicitly under the contact law,
with the report 0 to 3 steps late, against the wheel the terrain integrates itself (in substeps
short enough that its sinkage no longer depends on them).

    PYTHONPATH=.:test .venv/bin/python tools/coupling_report.py [--sweep]

A 0.3 m x 0.2 m cylinder on sand at 2 cm, released at rest on the surface (test/coupling_cases.py);
--sweep also at 1 and 5 cm.
"""
from __future__ import annotations

import argparse

import numpy as np
from coupling_cases import GRAVITY, client_wheel
from terramechanics_cases import driven_wheel, wheel_at_rest

from terrain_deform.core.materials import rigid_wheel_sinkage_closed_form

DELAYS = (0, 1, 2, 3)
# The core's own wheel in substeps it no longer depends on (48 a step; test_contact_law.py).
OWN_SUBSTEP = 1.0 / 60.0 / 48


def sweep(spacings=(0.01, 0.02, 0.05), masses=(25.0, 100.0)) -> None:
    """The settled error at each delay, spacing and mass, against the core's own wheel there."""
    print(f"\n{'spacing cm':>10} {'mass kg':>8} {'terrain cm':>10} " + " ".join(f"{f'delay {d} %':>9}" for d in DELAYS))
    for spacing in spacings:
        for mass in masses:
            own = wheel_at_rest(spacing=spacing, load=mass * GRAVITY, seconds=4.0, max_substep=OWN_SUBSTEP)[0]
            errors = [(client_wheel(mass, d, seconds=4.0, spacing=spacing).settled / own - 1) * 100 for d in DELAYS]
            print(f"{spacing * 100:>10.0f} {mass:>8.0f} {own * 100:>10.2f} " + " ".join(f"{e:>+9.1f}" for e in errors))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sweep", action="store_true", help="also at 1 and 5 cm")
    args = parser.parse_args()
    print(f"{'mass kg':>8} {'client':>10} {'delay':>5} {'settled cm':>10} {'terrain cm':>10} {'error %':>8} "
          f"{'overshoot cm':>12} {'largest |F| N':>13}")
    for mass in (25.0, 100.0):
        own = wheel_at_rest(load=mass * GRAVITY, seconds=4.0, max_substep=OWN_SUBSTEP)[0]
        explicit = client_wheel(mass, delay=1, seconds=2.0, law=False)
        away = f"{np.abs(explicit.sinkage).max():.1f} m off"
        print(f"{mass:>8.0f} {'explicit':>10} {1:>5} {away:>10} {own * 100:>10.2f} {'':>8} {'':>12} "
              f"{np.abs(explicit.force_z).max():>13.0f}")
        for delay in DELAYS:
            run = client_wheel(mass, delay=delay, seconds=6.0)
            print(f"{mass:>8.0f} {'law':>10} {delay:>5} {run.settled * 100:>10.2f} {own * 100:>10.2f} "
                  f"{(run.settled / own - 1) * 100:>+8.1f} {run.overshoot * 100:>12.2f} "
                  f"{np.abs(run.force_z).max():>13.0f}")
    load = 500.0
    rig = driven_wheel(0.2, load=load)
    start = rigid_wheel_sinkage_closed_form("sand", load, 0.6, 0.2)
    print(f"\ndrawbar pull at slip 0.2, {load:.0f} N: the terrain's rig {rig.drawbar_pull:.1f} N")
    for delay in DELAYS:
        run = client_wheel(load / GRAVITY, delay, seconds=3.0, slip=0.2, start_sinkage=start)
        print(f"  law client, delay {delay}: {run.drawbar_pull:.1f} N, sinkage {run.settled * 100:.2f} cm")
    if args.sweep:
        sweep()


if __name__ == "__main__":
    main()
