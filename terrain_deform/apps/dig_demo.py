"""`make demo-dig`: a bucket on a scripted arm digs a trench in sand and dumps the spoil in a pile
beside it; a blade then levels the pile.

The arm is a script of kinematic poses (as a stack drives a bucket on its pose topic) on the core
simulator at 60 Hz; the terrain, the costmap and the wrenches go into an MCAP as the messages
terrain_node publishes. Writes out/dig/: relief.png (shaded relief before and after), blade.png
(the blade's draught over time against the earthmoving equation), soil.png (the mass balance),
costmap.png (before and after), dig.mcap, summary.json. Exits non-zero when a figure leaves its
band.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from ..core.cutting import MIN_CUT_DEPTH_M
from ..core.earthmoving import blade_force
from ..core.traversability import TraversabilityMap
from .demo import report_checks

SPACING = 0.02
SIZE_X, SIZE_Y = 200, 150  # 4 m x 3 m
DEPTH = 0.1  # the trench, m
TRENCH_Y, PILE_Y = 1.0, 2.0
BUCKET = (0.4, 0.5, 0.3)  # m: 0.06 m^3 struck
BLADE = (0.05, 1.0, 0.3)
BLADE_EDGE = 0.02  # m above the ground: the level the blade leaves the pile at
TRENCH_BAND = 0.1  # the trench's depth within 10 % of DEPTH
SOIL_BAND = 0.005  # the soil kept within 0.5 % of what was moved
LEVEL_BAND = 0.01  # the levelled strip at most this above the blade's edge


@dataclass
class DigLog:
    t: list = field(default_factory=list)
    ground_m3: list = field(default_factory=list)  # the terrain's volume change
    load_m3: list = field(default_factory=list)  # the bucket's
    draught: list = field(default_factory=list)  # the blade's, N (NaN while it does not cut)
    bare: list = field(default_factory=list)  # the equation without surcharge, N
    with_pile: list = field(default_factory=list)  # the equation with the pile's surcharge, N


def _tilt(angle_deg: float):
    half = math.radians(angle_deg) / 2.0
    return (math.cos(half), 0.0, math.sin(half), 0.0)


class DigScene:
    """The simulator, its bucket and blade, and the script that drives them."""

    def __init__(self, recorder=None):
        self.sim = TerrainSimulator(GridGeometry(SIZE_X, SIZE_Y, SPACING), material_preset("sand"))
        self.sim.add_body(RigidBody("bucket", 0.3, 80.0, mode="kinematic", shape="bucket", size=BUCKET,
                                    position=(0.5, TRENCH_Y, 1.0)))
        self.sim.add_body(RigidBody("blade", 0.5, 200.0, mode="kinematic", shape="box", size=BLADE, cutting=True,
                                    position=(0.3, PILE_Y, 1.2)))
        self.initial = self.sim.initial_heights.astype(np.float64)
        self.log = DigLog()
        self.recorder = recorder
        self.costs = TraversabilityMap(self.sim.geometry)
        self.costs.update(self.sim.surface)
        self.cost_before = self.costs.cost.copy()

    def move(self, name: str, start, end, seconds: float, tilt_deg: float = 0.0) -> None:
        steps = max(1, int(round(seconds / self.sim.dt)))
        for k in range(1, steps + 1):
            p = np.asarray(start, dtype=np.float64) + (np.asarray(end) - np.asarray(start)) * k / steps
            self.sim.set_body_pose(name, tuple(p), orientation=_tilt(tilt_deg))
            self._step()

    def _step(self) -> None:
        report = self.sim.step()
        h2 = SPACING * SPACING
        log = self.log
        log.t.append(self.sim.time)
        log.ground_m3.append(float(np.sum(self.sim.surface.astype(np.float64) - self.initial)) * h2)
        log.load_m3.append(self.sim.loads.get(0, 0.0))
        blade = report.bodies[1]
        if blade.cut is not None and blade.cut.depth >= MIN_CUT_DEPTH_M:
            # The blade's edge is above the ground: it pushes the pile's loose soil, no cohesion.
            sand = self.sim.material
            args = (BLADE[1], blade.cut.depth, sand.bulk_density, 0.0, sand.friction_angle_deg)
            log.draught.append(blade.cut.draught)
            log.bare.append(blade_force(*args).horizontal)
            log.with_pile.append(blade_force(*args, surcharge=blade.cut.surcharge).horizontal)
        else:
            log.draught.append(math.nan)
            log.bare.append(math.nan)
            log.with_pile.append(math.nan)
        if self.recorder is not None:
            self.recorder.record(self.sim, report, self.costs)

    def dig_and_dump(self, x: float) -> None:
        """One pass of the trench from x: in (lip first), along, out, over to the pile, tipped."""
        z_cut = -DEPTH + 0.5 * BUCKET[2]  # its floor that deep
        bucket = "bucket"
        self.move(bucket, self.sim.body_arrays.pos[0], (x, TRENCH_Y, 0.5 * BUCKET[2] + 0.01), 0.8)
        self.move(bucket, (x, TRENCH_Y, 0.5 * BUCKET[2] + 0.01), (x + 0.15, TRENCH_Y, z_cut), 0.5)
        self.move(bucket, (x + 0.15, TRENCH_Y, z_cut), (x + 0.45, TRENCH_Y, z_cut), 1.0)
        self.move(bucket, (x + 0.45, TRENCH_Y, z_cut), (x + 0.45, TRENCH_Y, 0.6), 0.8)
        self.move(bucket, (x + 0.45, TRENCH_Y, 0.6), (x + 0.45, PILE_Y, 0.6), 1.0)
        self.move(bucket, (x + 0.45, PILE_Y, 0.6), (x + 0.45, PILE_Y, 0.6), 1.5, tilt_deg=70.0)
        self.move(bucket, (x + 0.45, PILE_Y, 0.6), (x + 0.45, PILE_Y, 1.0), 0.4)

    def level(self, x0: float, x1: float) -> None:
        """The blade down to BLADE_EDGE at x0 and pushed along the pile to x1 at 0.3 m/s."""
        z = BLADE_EDGE + 0.5 * BLADE[2]
        self.move("blade", self.sim.body_arrays.pos[1], (x0, PILE_Y, z), 0.8)
        self.move("blade", (x0, PILE_Y, z), (x1, PILE_Y, z), (x1 - x0) / 0.3)
        self.move("blade", (x1, PILE_Y, z), (x1, PILE_Y, 1.2), 0.5)


class Recording:
    """The terrain, its costmap and the bodies' wrenches and contacts into an MCAP, as the
    messages terrain_node publishes: the heightmap and costmap every half second, the wrenches
    and contacts every step."""

    def __init__(self, path: pathlib.Path):
        from rclpy.serialization import serialize_message

        from .recording import McapRecorder
        self._serialize = serialize_message
        self._recorder = McapRecorder(path)
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import OccupancyGrid
        from terrain_deform_msgs.msg import BodyContact, HeightMap
        for topic, kind in (("/terrain/heightmap", HeightMap), ("/terrain/traversability", OccupancyGrid),
                            ("/bodies/bucket/wrench", WrenchStamped), ("/bodies/blade/wrench", WrenchStamped),
                            ("/bodies/bucket/contact", BodyContact), ("/bodies/blade/contact", BodyContact)):
            self._recorder.add_topic(topic, kind)
        self.messages = 0

    def record(self, sim: TerrainSimulator, report, costs: TraversabilityMap) -> None:
        from builtin_interfaces.msg import Time

        from ..ros.convert import contact_msg, heightmap_msg, occupancy_grid_msg, wrench_msg
        ns = int(round(sim.time * 1e9))
        stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        msgs = []
        for body in report.bodies:
            msgs.append((f"/bodies/{body.name}/wrench", wrench_msg(body, "map", stamp)))
            msgs.append((f"/bodies/{body.name}/contact", contact_msg(body, "map", stamp)))
        if sim.timers.steps % 30 == 1:
            costs.update(sim.surface)
            msgs.append(("/terrain/heightmap", heightmap_msg(sim.geometry, sim.surface, "map", stamp)))
            msgs.append(("/terrain/traversability", occupancy_grid_msg(sim.geometry, costs.cost, "map", stamp)))
        for topic, msg in msgs:
            self._recorder.write(topic, self._serialize(msg), ns)
            self.messages += 1

    def close(self) -> None:
        self._recorder.close()


def run(out: pathlib.Path, passes: int) -> tuple[DigScene, dict]:
    recording = Recording(out / "dig.mcap")
    scene = DigScene(recording)
    before = scene.sim.surface.astype(np.float64).copy()
    for k in range(passes):
        scene.dig_and_dump(0.6 + 0.45 * k)
    x_pile = 0.6 + 0.45 * (passes - 1) + 0.45
    dumped = scene.sim.surface.astype(np.float64).copy()
    scene.level(max(x_pile - 1.2, 0.3), min(x_pile + 1.0, SIZE_X * SPACING - 0.6))
    recording.close()
    after = scene.sim.surface.astype(np.float64)
    scene.costs.update(scene.sim.surface)
    return scene, {"before": before, "dumped": dumped, "after": after, "x_pile": x_pile,
                   "messages": recording.messages}


def _measure(scene: DigScene, grids: dict, passes: int) -> dict:
    g = scene.sim.geometry
    xs = g.origin_x + (np.arange(g.size_x) + 0.5) * SPACING
    ys = g.origin_y + (np.arange(g.size_y) + 0.5) * SPACING
    after = grids["after"]
    # The trench's middle: the bucket's middle 0.2 m, from the end of its first way in to its last cut.
    rows = np.abs(ys - TRENCH_Y) <= 0.1
    cols = (xs >= 0.6 + 0.2) & (xs <= 0.6 + 0.45 * passes + 0.1)
    trench = -float(np.mean(after[np.ix_(rows, cols)]))
    log = scene.log
    moved = max(log.load_m3) if log.load_m3 else 0.0
    moved_total = float(np.sum(np.maximum(-(grids["dumped"] - grids["before"]), 0.0))) * SPACING ** 2
    kept = max(abs(a + b) for a, b in zip(log.ground_m3, log.load_m3))
    # The strip the blade levelled, short of where it stopped with what it pushed, and its middle
    # 60 % (the windrows at the blade's ends slump back over the strip's edges).
    x1 = min(grids["x_pile"] + 1.0, g.size_x * SPACING - 0.6)
    strip_rows = np.abs(ys - PILE_Y) <= 0.3 * BLADE[1]
    strip_cols = (xs >= max(grids["x_pile"] - 1.2, 0.3) + 0.1) & (xs <= x1 - BLADE[0] - 0.1)
    levelled = float(np.max(after[np.ix_(strip_rows, strip_cols)]))
    pile_before = float(np.max(grids["dumped"][np.ix_(strip_rows, strip_cols)]))
    draught = np.array(log.draught)
    cutting = np.isfinite(draught)
    ratio = draught[cutting] / np.array(log.with_pile)[cutting] if cutting.any() else np.array([np.nan])
    return {"passes": passes, "trench_depth_m": trench, "trench_depth_set_m": DEPTH,
            "bucket_largest_load_m3": moved, "soil_moved_m3": moved_total,
            "soil_kept_worst_m3": kept, "soil_kept_share": kept / max(moved_total, 1e-12),
            "pile_height_m": pile_before, "levelled_height_m": levelled, "blade_edge_m": BLADE_EDGE,
            "blade_draught_median_n": float(np.median(draught[cutting])) if cutting.any() else math.nan,
            "blade_draught_over_equation": [float(np.min(ratio)), float(np.max(ratio))],
            "bucket_load_at_end_m3": log.load_m3[-1]}


def _render(out: pathlib.Path, scene: DigScene, grids: dict, summary: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LightSource

    g = scene.sim.geometry
    extent = (g.origin_x, g.origin_x + g.size_x * SPACING, g.origin_y, g.origin_y + g.size_y * SPACING)
    ls = LightSource(azdeg=315, altdeg=30)
    lo = min(float(grids[k].min()) for k in ("dumped", "after")) - 0.01
    hi = max(float(grids[k].max()) for k in ("dumped", "after")) + 0.01
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), layout="constrained")
    for ax, key, title in zip(axes, ("before", "dumped", "after"),
                              ("before", "trench dug, spoil dumped beside it", "the pile levelled by the blade")):
        relief = ls.shade(grids[key], cmap=plt.cm.gist_earth, vert_exag=3.0, blend_mode="soft", dx=SPACING,
                          dy=SPACING, vmin=lo, vmax=hi)
        ax.imshow(relief, origin="lower", extent=extent, interpolation="bilinear")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    fig.colorbar(plt.cm.ScalarMappable(cmap=plt.cm.gist_earth, norm=plt.Normalize(lo, hi)), ax=axes, shrink=0.8,
                 label="height (m)")
    fig.suptitle(f"Shaded relief (heights x3): a {DEPTH * 100:.0f} cm trench in sand by a 0.06 m^3 bucket, "
                 f"its spoil dumped and levelled", fontsize=10)
    fig.savefig(out / "relief.png", dpi=100)
    plt.close(fig)

    log = scene.log
    t = np.array(log.t)
    cutting = np.isfinite(np.array(log.draught))
    _time_plot(plt, out / "blade.png", t,
               [(log.draught, "k-", "the blade's draught (terrain)"),
                (log.with_pile, "r--", "earthmoving equation, the pile's surcharge"),
                (log.bare, "b:", "earthmoving equation, no surcharge")],
               "N against the travel", f"Levelling the pile: a {BLADE[1]:.1f} m blade at 0.3 m/s, its edge "
               f"{BLADE_EDGE * 100:.0f} cm above the ground (McKyes' factors)",
               (float(t[cutting].min()) - 0.2, float(t[cutting].max()) + 0.2) if cutting.any() else None)
    ground, load = np.array(log.ground_m3), np.array(log.load_m3)
    _time_plot(plt, out / "soil.png", t,
               [(ground * 1e3, "-", "the terrain's volume change"), (load * 1e3, "-", "in the bucket"),
                ((ground + load) * 1e3, "k-", "their sum")],
               "litres", f"The soil kept: the sum stays within {summary['soil_kept_worst_m3'] * 1e3:.2f} l of zero "
               f"while {summary['soil_moved_m3'] * 1e3:.0f} l are moved")

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    for ax, cost, title in zip(axes, (scene.cost_before, scene.costs.cost), ("before", "after")):
        shown = np.where(cost < 0, np.nan, cost.astype(np.float64))
        im = ax.imshow(shown, origin="lower", extent=extent, cmap="viridis", vmin=0, vmax=100)
        ax.set_title(f"terrain/traversability {title}", fontsize=9)
        ax.set_xlabel("x (m)")
    fig.colorbar(im, ax=axes, shrink=0.8, label="cost (100 lethal)")
    fig.savefig(out / "costmap.png", dpi=100)
    plt.close(fig)


def _time_plot(plt, path: pathlib.Path, t, curves, ylabel: str, title: str, xlim=None) -> None:
    """Curves (values, style, label) against simulated time, into path."""
    fig, ax = plt.subplots(figsize=(8, 3.8), layout="constrained")
    for values, style, label in curves:
        ax.plot(t, values, style, lw=1.2 if style.startswith("k") else 0.9, label=label)
    if xlim is not None:
        ax.set_xlim(*xlim)
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/dig")
    parser.add_argument("--passes", type=int, default=3, help="bucket passes along the trench")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    print(f"terrain_deform dig demo: {args.passes} bucket passes along a {DEPTH * 100:.0f} cm trench, then a blade",
          flush=True)
    scene, grids = run(out, args.passes)
    summary = _measure(scene, grids, args.passes)
    summary["recorded_messages"] = grids["messages"]
    summary["wall_s"] = time.monotonic() - t0
    summary["simulated_s"] = scene.sim.time
    _render(out, scene, grids, summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    s = summary
    print(f"{'trench depth (cm)':<34} {s['trench_depth_m'] * 100:>8.1f}   set {DEPTH * 100:.0f}")
    print(f"{'soil moved (l)':<34} {s['soil_moved_m3'] * 1e3:>8.1f}")
    print(f"{'soil kept, worst (l)':<34} {s['soil_kept_worst_m3'] * 1e3:>8.3f}")
    print(f"{'pile height before / after (cm)':<34} {s['pile_height_m'] * 100:>8.1f} / "
          f"{s['levelled_height_m'] * 100:.1f}")
    print(f"{'blade draught median (N)':<34} {s['blade_draught_median_n']:>8.0f}")
    print(f"{'simulated / wall (s)':<34} {s['simulated_s']:>8.1f} / {s['wall_s']:.1f}")
    print(f"wrote {out}/relief.png blade.png soil.png costmap.png dig.mcap summary.json")
    low, high = s["blade_draught_over_equation"]
    checks = [
        ("the trench is as deep as set", abs(s["trench_depth_m"] - DEPTH) <= TRENCH_BAND * DEPTH,
         f"{s['trench_depth_m'] * 100:.1f} cm (set {DEPTH * 100:.0f} cm, within {TRENCH_BAND:.0%})"),
        ("the soil is kept", s["soil_kept_share"] <= SOIL_BAND,
         f"at worst {s['soil_kept_worst_m3'] * 1e3:.3f} l of {s['soil_moved_m3'] * 1e3:.0f} l moved"),
        ("the bucket emptied into the pile", s["bucket_load_at_end_m3"] <= 1e-9 and s["pile_height_m"] > 0.05,
         f"pile {s['pile_height_m'] * 100:.1f} cm high, {s['bucket_load_at_end_m3'] * 1e3:.2f} l left"),
        ("the blade levelled the pile", s["levelled_height_m"] <= BLADE_EDGE + LEVEL_BAND,
         f"{s['levelled_height_m'] * 100:.1f} cm left where it passed (edge {BLADE_EDGE * 100:.0f} cm)"),
        ("the blade meets the earthmoving equation", 0.75 <= low and high <= 1.25,
         f"draught over the equation with the pile's surcharge {low:.2f} .. {high:.2f}"),
    ]
    return report_checks(checks)


if __name__ == "__main__":
    sys.exit(main())
