"""`make demo-rover`: a four-wheel rover drives through a crater's rim on sand, through terrain_node.

Starts terrain_node on config/rover_scene.yaml and the rover client (terrain_deform/apps/rover_client.py,
a separate process that runs the rover in MuJoCo on the wheels' contact laws, in lockstep with
the node on the client's /clock; the two talk only over topics), then renders what the client saw.
Writes out/rover/: wheels.png (per-wheel sinkage, slip and load over time), chassis.png,
terrain.png (shaded relief of the final terrain), traversability.png (the costmap), rover.mcap and
summary.json. Exits non-zero when a figure of the full run leaves its band.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np

from ..bridges.rover_model import ROVER_MASS, STATIC_WHEEL_LOAD, WHEEL_RADIUS, WHEEL_WIDTH, WHEELS
from ..core.explosion import crater_width
from ..core.grid import GridGeometry, bilinear_heights
from ..core.materials import rigid_wheel_sinkage_closed_form
from ..core.measure import apparent_crater
from .demo import config_path, report_checks, run_client_beside_node
from .rover_client import LEFT as LEFT_WHEELS
from .rover_client import RoverScene

FULL_SECONDS = 6.5  # of driving: from x = 0.8 m through the rim (x 3 to 5.5 m) to x = 6.9 m
MIN_DISTANCE_SHARE = 0.8  # of speed x drive time
MIN_SPEED_SHARE = 0.5  # of the set speed, once up to speed: no stall
SINKAGE_TOLERANCE = 0.25  # around Bekker's band (at rest .. rolling) for the wheel's load
SLIP_BAND = (0.05, 0.5)  # mean slip on flat sand while driving
MAX_SLIP_P95 = 0.8  # no wheel spinning out
MIN_WALL_LETHAL = 0.5  # share of the crater wall's cells that are lethal
MAX_RUT_COST = 40  # the mean cost along the ruts on flat sand
FLAT_CLEARANCE_M = 1.6  # a wheel this far from the crater's centre is on flat sand (the ejecta ends at ~1.3 m)
UP_TO_SPEED_S = 1.2  # of driving: the ramp and the controller settled
MIN_SLIP_SPEED = 0.15  # m/s of ground or rim speed below which the slip ratio is not plotted
FRONT = np.array([w[-2] == "f" for w in WHEELS])


def flat_sinkage_band(material: str, load: float) -> tuple[float, float]:
    """Bekker's rigid-wheel sinkage for a load, m: (at rest, rolling)."""
    d = 2.0 * WHEEL_RADIUS
    return (rigid_wheel_sinkage_closed_form(material, load, d, WHEEL_WIDTH, at_rest=True),
            rigid_wheel_sinkage_closed_form(material, load, d, WHEEL_WIDTH))


class Run:
    """run.npz and client.json, with the columns by name."""

    def __init__(self, out: pathlib.Path):
        data = np.load(out / "run.npz")
        self.info = json.loads((out / "client.json").read_text())
        self.log = {name: data["log"][:, k] for k, name in enumerate(data["log_fields"])}
        self.wheel = {name: data["wheels"][:, :, k] for k, name in enumerate(data["wheel_fields"])}
        size_x, size_y, res, ox, oy = data["grid_info"]
        self.geometry = GridGeometry(int(size_x), int(size_y), float(res), float(ox), float(oy))
        self.final = data["final_heights"].astype(np.float64)
        self.crater = data["crater_heights"].astype(np.float64)
        self.before = data["before_heights"].astype(np.float64)
        self.cost = data["traversability"]
        self.t = self.log["t"]

    def extent(self):
        g = self.geometry
        return (g.origin_x, g.origin_x + g.size_x * g.resolution, g.origin_y, g.origin_y + g.size_y * g.resolution)


def _node_xy(geometry: GridGeometry):
    xs, ys = geometry.node_xy()
    return np.meshgrid(xs, ys)


def analyse(run: Run, scene: RoverScene, drive_s: float) -> tuple[dict, dict]:
    """The summary's figures and the masks the pictures use."""
    info = run.info
    t = run.t
    cx, cy = scene.charge_xy
    g = run.geometry
    phase = run.log["phase"]
    driving = phase == 2
    t0 = info["drive_from_s"] or 0.0
    up = driving & (t - t0 >= UP_TO_SPEED_S)
    hub_x, hub_y, hub_z = run.wheel["hub_x"], run.wheel["hub_y"], run.wheel["hub_z"]
    off_crater = np.hypot(hub_x - cx, hub_y - cy) > FLAT_CLEARANCE_M
    flat = up[:, None] & off_crater  # (steps, 4)
    on_rim = driving[:, None] & ~off_crater
    before = run.before
    ground0 = np.stack([bilinear_heights(g, before, hub_x[:, i], hub_y[:, i])[0] for i in range(4)], axis=1)
    depth = ground0 - (hub_z - WHEEL_RADIUS)  # the rim's lowest point below the undisturbed surface
    x = run.log["x"]
    distance = float(x[driving][-1] - x[driving][0]) if driving.any() else 0.0
    speed = run.log["speed"]

    # The crater as opened (before the rover drove), against eq. 10.
    w_eq10 = float(crater_width(scene.charge_kg / 1000.0))
    change = run.crater - before
    crater = apparent_crater(change, g.resolution, 0.01 * w_eq10)
    gx, gy = _node_xy(g)
    r_c = np.hypot(gx - cx, gy - cy)
    radius = 0.5 * crater.width
    rim_height = float(change[r_c < 1.5 * radius].max()) if crater.width else 0.0

    wheels = {}
    for i, w in enumerate(WHEELS):
        m = flat[:, i]
        load = float(np.mean(run.wheel["load"][m, i])) if m.any() else float("nan")
        rest, rolling = flat_sinkage_band(scene.material, load) if m.any() else (float("nan"),) * 2
        slip = run.wheel["slip"][:, i]
        wheels[w] = {
            "flat_samples": int(m.sum()),
            "mean_load_flat_n": load,
            "mean_sinkage_flat_m": float(np.mean(run.wheel["sinkage"][m, i])) if m.any() else float("nan"),
            "mean_depth_below_undisturbed_flat_m": float(np.mean(depth[m, i])) if m.any() else float("nan"),
            "bekker_sinkage_at_rest_m": rest, "bekker_sinkage_rolling_m": rolling,
            "mean_slip_flat": float(np.mean(slip[m])) if m.any() else float("nan"),
            "slip_p95_driving": float(np.percentile(np.abs(slip[up]), 95)) if up.any() else float("nan"),
            "max_load_rim_n": float(run.wheel["load"][on_rim[:, i], i].max()) if on_rim[:, i].any() else 0.0,
            "max_sinkage_rim_m": float(run.wheel["sinkage"][on_rim[:, i], i].max()) if on_rim[:, i].any() else 0.0,
            "rim_climb_m": float(hub_z[on_rim[:, i], i].max() - hub_z[flat[:, i], i].mean())
            if on_rim[:, i].any() and flat[:, i].any() else 0.0,
        }

    # The costmap: lethal on the crater's walls, cheap along the ruts on flat sand.
    cost = run.cost
    wall = (r_c > 0.4 * radius) & (r_c < 0.9 * radius)
    rut_mask = np.zeros(g.node_count, dtype=bool).reshape(g.size_y, g.size_x)
    for i in range(4):
        m = flat[:, i]
        cols = ((hub_x[m, i] - g.origin_x) / g.resolution).astype(int)
        rows = ((hub_y[m, i] - g.origin_y) / g.resolution).astype(int)
        ok = (cols >= 0) & (cols < g.size_x) & (rows >= 0) & (rows < g.size_y)
        rut_mask[rows[ok], cols[ok]] = True
    known = cost >= 0 if cost.size else np.zeros_like(rut_mask)
    summary_cost = {
        "wall_cells": int(wall.sum()),
        "wall_lethal_share": float(np.mean(cost[wall] == 100)) if cost.size and wall.any() else 0.0,
        "rut_cells": int(rut_mask.sum()),
        "rut_mean_cost": float(np.mean(cost[rut_mask & known])) if cost.size and (rut_mask & known).any() else None,
        "rut_max_cost": int(cost[rut_mask & known].max()) if cost.size and (rut_mask & known).any() else None,
        "rut_lethal_cells": int(np.sum(cost[rut_mask] == 100)) if cost.size else 0,
        "unknown_cells": int(np.sum(cost < 0)) if cost.size else 0,
    }
    roll, pitch = np.degrees(run.log["roll"]), np.degrees(run.log["pitch"])
    diag = info["diagnostics"]
    rejected = {k.split(".", 1)[1]: int(v) for k, v in diag.items() if k.startswith("rejected.")}
    summary = {
        "drive_seconds": drive_s, "speed_set_mps": scene.speed,
        "detonated_at_s": info["crater_from_s"], "crater_settled_at_s": info["drive_from_s"],
        "charge_kg_tnt": scene.charge_kg, "charge_xy_m": list(scene.charge_xy), "path_y_m": scene.path_y,
        "crater_width_m": crater.width, "crater_width_eq10_m": w_eq10, "crater_depth_m": crater.depth,
        "crater_rim_height_m": rim_height,
        "distance_m": distance,
        "mean_speed_up_to_speed_mps": float(np.mean(speed[up])) if up.any() else 0.0,
        "min_speed_up_to_speed_mps": float(np.min(speed[up])) if up.any() else 0.0,
        "max_lateral_offset_m": float(np.max(np.abs(run.log["y"][driving] - scene.path_y))) if driving.any() else 0.0,
        "max_roll_deg": float(np.max(np.abs(roll[driving]))) if driving.any() else 0.0,
        "max_pitch_deg": float(np.max(np.abs(pitch[driving]))) if driving.any() else 0.0,
        "wheels": wheels,
        "traversability": summary_cost,
        "steps": info["steps"],
        "step_time_median_ms": float(diag.get("step_time_median_ms", "nan")),
        "step_time_p90_ms": float(diag.get("step_time_p90_ms", "nan")),
        "ros_overhead_median_ms": float(diag.get("ros_overhead_median_ms", "nan")),
        "real_time_factor": float(diag.get("real_time_factor", "nan")),
        "overruns": int(diag.get("overruns", 0)),
        "rejected_inputs": rejected, "rejected_total": int(diag.get("rejected_total", 0)),
        "recorded_messages": info["recorded_messages"],
    }
    masks = {"flat": flat, "on_rim": on_rim, "driving": driving, "depth": depth, "wall": wall, "rut": rut_mask,
             "radius": radius}
    return summary, masks


def _zoom(run: Run, scene: RoverScene, radius: float):
    """The region of the ruts and the crater."""
    x0, x1, y0, y1 = run.extent()
    hx, hy = run.wheel["hub_x"], run.wheel["hub_y"]
    cx, cy = scene.charge_xy
    lo_x = max(x0, min(hx.min(), cx - 1.5 * radius) - 0.3)
    hi_x = min(x1, max(hx.max(), cx + 1.5 * radius) + 0.3)
    lo_y = max(y0, min(hy.min(), cy - 1.5 * radius) - 0.3)
    hi_y = min(y1, max(hy.max(), cy + 1.5 * radius) + 0.3)
    return lo_x, hi_x, lo_y, hi_y


def _render(out: pathlib.Path, run: Run, scene: RoverScene, summary: dict, masks: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LightSource, ListedColormap
    from matplotlib.patches import Circle

    t = run.t
    driving = masks["driving"]
    colours = {"wheel_fl": "tab:blue", "wheel_fr": "tab:red", "wheel_rl": "tab:cyan", "wheel_rr": "tab:orange"}
    rim_spans = []
    for i in range(4):  # when each wheel is within the crater's reach
        on = masks["on_rim"][:, i]
        if on.any():
            rim_spans.append((t[on].min(), t[on].max()))

    def shade(ax):
        if rim_spans:
            ax.axvspan(min(s[0] for s in rim_spans), max(s[1] for s in rim_spans), color="0.9", zorder=0)
        if run.info["crater_from_s"]:
            ax.axvline(run.info["crater_from_s"], color="k", lw=0.6, ls=":")
        if run.info["drive_from_s"]:
            ax.axvline(run.info["drive_from_s"], color="g", lw=0.6, ls="--")

    fig, axes = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True)
    rolling = np.maximum(np.abs(run.wheel["forward_speed"]), np.abs(run.wheel["spin"]) * WHEEL_RADIUS)
    for i, w in enumerate(WHEELS):
        c = colours[w]
        axes[0].plot(t, run.wheel["sinkage"][:, i] * 100, color=c, lw=0.9, label=w)
        axes[0].plot(t, np.where(masks["flat"][:, i], masks["depth"][:, i], np.nan) * 100, color=c, lw=0.7, ls="--")
        # The slip ratio is a ratio of speeds: near standstill it is noise.
        slip = np.where((driving | (run.log["phase"] == 3)) & (rolling[:, i] > MIN_SLIP_SPEED), run.wheel["slip"][:, i],
                        np.nan)
        axes[1].plot(t, slip, color=c, lw=0.9, label=w)
        axes[2].plot(t, run.wheel["load"][:, i], color=c, lw=0.9, label=w)
    for axle, style in ((FRONT, "tab:purple"), (~FRONT, "tab:olive")):
        bands = [summary["wheels"][w] for i, w in enumerate(WHEELS) if axle[i]]
        rest = [b["bekker_sinkage_at_rest_m"] for b in bands if np.isfinite(b["bekker_sinkage_at_rest_m"])]
        roll = [b["bekker_sinkage_rolling_m"] for b in bands if np.isfinite(b["bekker_sinkage_rolling_m"])]
        if rest and roll:
            lo, hi = 100 * float(np.mean(rest)), 100 * float(np.mean(roll))
            axes[0].axhspan(lo, hi, color=style, alpha=0.1)
    for ax in axes:
        shade(ax)
    axes[0].set_ylabel("sinkage (cm)")
    axes[0].set_title("Wheel contact from bodies/<wheel>/contact. Sinkage: solid sinkage_m (below the static "
                      "surface under the wheel), dashed the rim's depth\nbelow the undisturbed sand on flat sand; "
                      "bands Bekker's rigid wheel for the mean load, at rest .. rolling (purple front, olive rear); "
                      "grey: some wheel on the crater's rim and ejecta", fontsize=7.5)
    axes[0].legend(fontsize=7, ncol=4, loc="upper left")
    axes[0].set_ylim(-0.5, max(4.0, float(np.nanmax(run.wheel["sinkage"][driving])) * 100 + 0.5)
                     if driving.any() else 4.0)
    axes[1].set_ylabel("slip ratio")
    axes[1].set_ylim(-1.0, 1.0)
    axes[1].axhspan(*SLIP_BAND, color="g", alpha=0.06)
    axes[2].set_ylabel("normal load (N)")
    axes[2].axhline(STATIC_WHEEL_LOAD, color="k", lw=0.5, ls=":")
    axes[2].set_xlabel("simulated time (s)   (dotted: detonation, dashed: drive starts)")
    fig.savefig(out / "wheels.png", dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    axes[0].plot(t, run.log["speed"], "k-", lw=0.9, label="chassis speed over ground")
    axes[0].plot(t, run.log["speed_wanted"], "g--", lw=0.8, label="set")
    axes[0].plot(t, run.log["spin_cmd"] * WHEEL_RADIUS, "b-", lw=0.6, label="mean rim speed")
    axes[0].set_ylabel("m/s")
    axes[0].legend(fontsize=7, loc="upper left")
    axes[1].plot(t, np.degrees(run.log["roll"]), "r-", lw=0.9, label="roll")
    axes[1].plot(t, np.degrees(run.log["pitch"]), "b-", lw=0.9, label="pitch")
    axes[1].set_ylabel("deg")
    axes[1].legend(fontsize=7, loc="upper left")
    axes[2].plot(t, run.log["z"], "k-", lw=0.9, label="chassis height")
    axes[2].set_ylabel("z (m)")
    ax2 = axes[2].twinx()
    ax2.plot(t, run.log["y"], "m-", lw=0.7)
    ax2.set_ylabel("y (m)", color="m")
    axes[2].set_xlabel("simulated time (s)")
    for ax in axes:
        shade(ax)
    axes[0].set_title("Chassis (MuJoCo's free body on four sprung wheels)", fontsize=9)
    fig.savefig(out / "chassis.png", dpi=110, bbox_inches="tight")
    plt.close(fig)

    zoom = _zoom(run, scene, masks["radius"])
    extent = run.extent()
    ls = LightSource(azdeg=315, altdeg=30)
    g = run.geometry
    fig, (ax, ax_rim) = plt.subplots(2, 1, figsize=(11, 8.4), layout="constrained",
                                     gridspec_kw={"height_ratios": [1.0, 0.75]})
    z = run.final
    relief = ls.shade(z, cmap=plt.cm.gist_earth, vert_exag=4.0, blend_mode="soft", dx=g.resolution, dy=g.resolution,
                      vmin=float(z.min()), vmax=float(z.max()) + 0.05)
    ax.imshow(relief, origin="lower", extent=extent, interpolation="bilinear")
    sm = plt.cm.ScalarMappable(cmap=plt.cm.gist_earth, norm=plt.Normalize(float(z.min()), float(z.max()) + 0.05))
    fig.colorbar(sm, ax=ax, shrink=0.8, label="height (m)")
    ax.plot(run.log["x"][driving], run.log["y"][driving], "w--", lw=0.7, label="chassis path")
    ax.add_patch(Circle(scene.charge_xy, masks["radius"], fill=False, ec="w", lw=0.5, ls=":"))
    ax.set_xlim(zoom[0], zoom[1])
    ax.set_ylim(zoom[2], zoom[3])
    ax.set_aspect("equal")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"Final terrain from terrain/heightmap, shaded relief (heights x4): the ruts with their berms, "
                 f"and the {summary['crater_width_m']:.2f} m crater\nof {scene.charge_kg:g} kg TNT (dotted: its "
                 f"radius) whose rim and ejecta the right wheels run over", fontsize=9)
    # An inset: the heights across the ruts on flat sand.
    inset = ax.inset_axes((0.03, 0.1, 0.28, 0.26))
    col = int((2.0 - g.origin_x) / g.resolution)
    ys = g.origin_y + (np.arange(g.size_y) + 0.5) * g.resolution
    sel = (ys > scene.path_y - 0.45) & (ys < scene.path_y + 0.45)
    inset.plot(ys[sel], z[sel, col] * 100, "k-", lw=0.8)
    inset.set_title("heights across the ruts at x = 2 m (cm) against y (m)", fontsize=6)
    inset.tick_params(labelsize=5)
    inset.patch.set_alpha(0.8)
    # Below: where the right wheels cross the rim, heights clipped to the rim's so that the ruts show.
    cx, cy = scene.charge_xy
    radius = masks["radius"]
    right = ~LEFT_WHEELS
    near = masks["on_rim"] & right[None, :]
    if near.any():
        hx, hy = run.wheel["hub_x"][near], run.wheel["hub_y"][near]
        box = (float(hx.min()) - 0.3, float(hx.max()) + 0.3, float(hy.min()) - 0.35, float(hy.max()) + 0.5)
    else:
        box = (cx - 1.5 * radius, cx + 1.5 * radius, cy + 0.5 * radius, cy + 1.8 * radius)
    lo, hi = -0.08, max(0.05, float(z.max()))
    relief = ls.shade(np.clip(z, lo, hi), cmap=plt.cm.gist_earth, vert_exag=2.0, blend_mode="soft",
                      dx=g.resolution, dy=g.resolution, vmin=lo, vmax=hi)
    ax_rim.imshow(relief, origin="lower", extent=extent, interpolation="bilinear")
    sm = plt.cm.ScalarMappable(cmap=plt.cm.gist_earth, norm=plt.Normalize(lo, hi))
    fig.colorbar(sm, ax=ax_rim, shrink=0.8, label=f"height (m), clipped to {lo:g} .. {hi:.2f}")
    for k in (int(j) for j in np.nonzero(right)[0]):
        m = masks["driving"]
        ax_rim.plot(run.wheel["hub_x"][m, k], run.wheel["hub_y"][m, k], ":", color="k", lw=0.6)
    ax_rim.add_patch(Circle(scene.charge_xy, radius, fill=False, ec="k", lw=0.5, ls=":"))
    ax_rim.set_xlim(box[0], box[1])
    ax_rim.set_ylim(box[2], box[3])
    ax_rim.set_aspect("equal")
    ax_rim.set_xlabel("x (m)")
    ax_rim.set_ylabel("y (m)")
    ax_rim.set_title("The rim crossing: the right wheels' ruts over the rim and its ejecta (dotted: their hubs' "
                     "paths), heights x2", fontsize=9)
    fig.savefig(out / "terrain.png", dpi=120, bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(11, 6))
    cost = run.cost.astype(float)
    cmap = ListedColormap(plt.cm.RdYlGn_r(np.linspace(0.0, 1.0, 101)))
    cmap.set_bad("0.6")
    shown = np.where(cost < 0, np.nan, cost)
    im = ax.imshow(shown, origin="lower", extent=extent, cmap=cmap, vmin=0, vmax=100, interpolation="nearest")
    fig.colorbar(im, ax=ax, shrink=0.8, label="cost (0 free .. 100 lethal; grey unknown)")
    ax.plot(run.log["x"][driving], run.log["y"][driving], "k--", lw=0.7, label="chassis path")
    for i in range(4):
        m = masks["flat"][:, i]
        ax.plot(run.wheel["hub_x"][m, i], run.wheel["hub_y"][m, i], ",", color="b")
    ax.add_patch(Circle(scene.charge_xy, masks["radius"], fill=False, ec="k", lw=0.6, ls=":"))
    ax.set_xlim(zoom[0], zoom[1])
    ax.set_ylim(zoom[2], zoom[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    c = summary["traversability"]
    rut = "n/a" if c["rut_mean_cost"] is None else f"{c['rut_mean_cost']:.0f}"
    ax.set_title(f"terrain/traversability after the drive: {100 * c['wall_lethal_share']:.0f} % of the crater "
                 f"wall lethal, mean cost along the ruts on flat sand {rut}", fontsize=9)
    ax.legend(loc="upper right", fontsize=8)
    fig.savefig(out / "traversability.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


def _finite(value):
    """The summary with None for NaN and inf (strict JSON has neither)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def checks_of(summary: dict, scene: RoverScene) -> list[tuple[str, bool, str]]:
    checks = []
    need = MIN_DISTANCE_SHARE * scene.speed * summary["drive_seconds"]
    checks.append(("the rover keeps moving", summary["distance_m"] >= need
                   and summary["min_speed_up_to_speed_mps"] >= MIN_SPEED_SHARE * scene.speed,
                   f"{summary['distance_m']:.2f} m (need {need:.2f}), slowest "
                   f"{summary['min_speed_up_to_speed_mps']:.2f} m/s once up to speed"))
    for w, f in summary["wheels"].items():
        lo = f["bekker_sinkage_at_rest_m"] * (1 - SINKAGE_TOLERANCE)
        hi = f["bekker_sinkage_rolling_m"] * (1 + SINKAGE_TOLERANCE)
        z = f["mean_depth_below_undisturbed_flat_m"]
        checks.append((f"{w} sinkage on flat sand in Bekker's band", bool(lo <= z <= hi),
                       f"{100 * z:.2f} cm at {f['mean_load_flat_n']:.0f} N, band {100 * lo:.2f} .. {100 * hi:.2f} cm"))
        s = f["mean_slip_flat"]
        checks.append((f"{w} slip while driving", bool(SLIP_BAND[0] <= s <= SLIP_BAND[1]
                                                       and f["slip_p95_driving"] <= MAX_SLIP_P95),
                       f"mean {s:.2f} on flat sand (band {SLIP_BAND[0]} .. {SLIP_BAND[1]}), "
                       f"p95 {f['slip_p95_driving']:.2f} (at most {MAX_SLIP_P95})"))
    c = summary["traversability"]
    checks.append(("the costmap marks the crater", c["wall_lethal_share"] >= MIN_WALL_LETHAL,
                   f"{100 * c['wall_lethal_share']:.0f} % of {c['wall_cells']} wall cells lethal "
                   f"(at least {100 * MIN_WALL_LETHAL:.0f} %)"))
    rut_ok = c["rut_mean_cost"] is not None and c["rut_mean_cost"] <= MAX_RUT_COST and c["rut_lethal_cells"] == 0
    checks.append(("the ruts on flat sand stay cheap", rut_ok,
                   f"mean {c['rut_mean_cost']}, max {c['rut_max_cost']}, lethal {c['rut_lethal_cells']} "
                   f"(mean at most {MAX_RUT_COST}, none lethal)"))
    return checks


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/rover")
    parser.add_argument("--seconds", type=float, default=FULL_SECONDS, help="simulated seconds of driving")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scene = RoverScene()
    t_start = time.monotonic()
    print(f"terrain_deform rover demo: {ROVER_MASS:g} kg four-wheel MuJoCo rover on sand, {scene.charge_kg:g} kg "
          f"TNT beside its path, {args.seconds:g} s of driving at {scene.speed:g} m/s", flush=True)
    code = run_client_beside_node(config_path("rover_scene.yaml"), "terrain_deform.apps.rover_client", out,
                                  args.seconds)
    if code != 0:
        print("rover demo: the client failed", file=sys.stderr)
        return code
    run = Run(out)
    summary, masks = analyse(run, scene, args.seconds)
    summary["wall_s"] = time.monotonic() - t_start
    _render(out, run, scene, summary, masks)
    (out / "summary.json").write_text(json.dumps(_finite(summary), indent=2))

    checks = checks_of(summary, scene) if args.seconds >= FULL_SECONDS else []
    print()
    print(f"{'figure':<34} {'value':>10}")
    print(f"{'crater width / eq. 10 (m)':<34} {summary['crater_width_m']:>10.2f}   "
          f"{summary['crater_width_eq10_m']:.2f}")
    print(f"{'crater depth / rim height (m)':<34} {summary['crater_depth_m']:>10.2f}   "
          f"{summary['crater_rim_height_m']:.2f}")
    print(f"{'distance driven (m)':<34} {summary['distance_m']:>10.2f}")
    print(f"{'speed mean / min up to speed (m/s)':<34} {summary['mean_speed_up_to_speed_mps']:>10.2f}   "
          f"{summary['min_speed_up_to_speed_mps']:.2f}")
    print(f"{'max roll / pitch (deg)':<34} {summary['max_roll_deg']:>10.1f}   {summary['max_pitch_deg']:.1f}")
    print(f"{'max lateral offset (m)':<34} {summary['max_lateral_offset_m']:>10.2f}")
    print(f"{'wheel':<10} {'load N':>7} {'depth cm':>9} {'Bekker cm':>13} {'sinkage cm':>11} {'slip':>6} "
          f"{'rim load N':>11} {'rim climb cm':>13}")
    for w, f in summary["wheels"].items():
        print(f"{w:<10} {f['mean_load_flat_n']:>7.0f} {100 * f['mean_depth_below_undisturbed_flat_m']:>9.2f} "
              f"{100 * f['bekker_sinkage_at_rest_m']:>6.2f}..{100 * f['bekker_sinkage_rolling_m']:<5.2f} "
              f"{100 * f['mean_sinkage_flat_m']:>11.2f} {f['mean_slip_flat']:>6.2f} {f['max_load_rim_n']:>11.0f} "
              f"{100 * f['rim_climb_m']:>13.1f}")
    c = summary["traversability"]
    print(f"{'crater wall lethal (%)':<34} {100 * c['wall_lethal_share']:>10.0f}")
    print(f"{'rut cost mean / max':<34} {c['rut_mean_cost'] if c['rut_mean_cost'] is not None else float('nan'):>10.1f}"
          f"   {c['rut_max_cost']}")
    print(f"{'step time median / p90 (ms)':<34} {summary['step_time_median_ms']:>10.2f}   "
          f"{summary['step_time_p90_ms']:.2f}")
    print(f"{'real-time factor':<34} {summary['real_time_factor']:>10.2f}")
    print(f"{'terrain steps':<34} {summary['steps']:>10d}")
    print(f"{'rejected inputs':<34} {summary['rejected_total']:>10d}")
    print(f"{'recorded messages':<34} {sum(summary['recorded_messages'].values()):>10d}")
    print(f"wrote {out}/wheels.png chassis.png terrain.png traversability.png rover.mcap summary.json "
          f"in {summary['wall_s']:.0f} s")
    return report_checks(checks)


if __name__ == "__main__":
    sys.exit(main())
