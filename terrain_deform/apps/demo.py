"""`make demo`: the paper's §4 experiment end to end through terrain_node over real ROS 2 topics.

Starts terrain_node on config/paper_scene.yaml and the scripted client (two processes, talking
only over topics and services), then renders what the client saw and times the algorithm parts
as the paper's Figure 1. Writes out/demo/: frames.png, trajectory.png, timing.png, demo.mcap,
summary.json. Exits non-zero when a figure leaves its band.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np

from ..core.explosion import crater_width
from ..core.measure import apparent_crater
from ..core.scenes import PAPER_TNT_KG, run_paper_scene
from ..core.simulator import STAGES

FULL_SECONDS = 8.0
WIDTH_BAND = 0.15  # crater width within +-15 % of eq. 10
MIN_HEADING_CHANGE_DEG = 5.0
MIN_REAL_TIME_FACTOR = 0.98  # paced at real time: 1.0 up to jitter where the machine keeps up


def config_path(name: str) -> pathlib.Path:
    """config/<name> of the source tree, or of the installed package's share directory."""
    local = pathlib.Path(__file__).resolve().parents[1] / "config" / name
    if local.is_file():
        return local
    from ament_index_python.packages import get_package_share_directory
    return pathlib.Path(get_package_share_directory("terrain_deform")) / "config" / name


def report_checks(checks: list[tuple[str, bool, str]]) -> int:
    """Print each (name, passed, detail) band; the exit code: 1 if any failed."""
    for name, ok, detail in checks:
        print(f"  {'ok  ' if ok else 'FAIL'} {name}: {detail}")
    return 0 if all(ok for _, ok, _ in checks) else 1


def run_client_beside_node(params_file: pathlib.Path, client_module: str, out: pathlib.Path, seconds: float,
                           node_args: tuple[str, ...] = ()) -> int:
    """terrain_node on params_file (and node_args, ROS arguments) and `python -m client_module
    --out out --seconds seconds`, two processes that talk only over ROS; the node is stopped with
    SIGINT when the client ends. Returns the client's exit code."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    node = subprocess.Popen([sys.executable, "-m", "terrain_deform.ros.node", "--ros-args", "--params-file",
                             str(params_file), *node_args, "--log-level", "warn"], env=env)
    try:
        client = subprocess.run([sys.executable, "-m", client_module, "--out", str(out), "--seconds", str(seconds)],
                                env=env, timeout=600)
    finally:
        node.send_signal(signal.SIGINT)
        try:
            node.wait(timeout=10)
        except subprocess.TimeoutExpired:
            node.kill()
    return client.returncode


def _heading(path: np.ndarray, start: int, stop: int) -> float:
    d = path[min(stop, len(path) - 1)] - path[min(start, len(path) - 1)]
    return float(np.degrees(np.arctan2(d[1], d[0])))


def _timing_figure1(seconds: float = 1.0) -> dict:
    """Phase times over `seconds` of simulation around the blast, optimisations on and off."""
    results = {}
    for optimise in (True, False):
        # Run up to just before the detonation, reset the timers, then time one simulated second.
        marks: dict[str, float] = {}

        def on_step(sim, report, bomb, marks=marks):
            if bomb.exploded and "start" not in marks:
                sim.timers.reset()
                marks["start"] = sim.time

        run = run_paper_scene(seconds=3.5 + seconds, with_bomb=True, optimise=optimise, on_step=on_step)
        t = run.sim.timers
        per_second = 1e3 / (t.steps * run.sim.dt)  # ms per 1000 ms of simulation
        results["optimised" if optimise else "unoptimised"] = {
            **{name.replace("_", " "): seconds * per_second for name, seconds in t.seconds.items()},
            "steps": t.steps, "neighbour builds": t.neighbour_builds}
    return results


def _render(out: pathlib.Path, data, timing: dict, summary: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    w, h, res, ox, oy = data["grid_info"]
    extent = (ox, ox + w * res, oy, oy + h * res)
    grids = data["snapshot_grids"]
    n = len(grids)
    lo = float(min(g.min() for g in grids)) if n else -1.0
    fig, axes = plt.subplots(1, max(n, 1), figsize=(3.2 * max(n, 1), 3.6), squeeze=False)
    for k in range(n):
        ax = axes[0, k]
        im = ax.imshow(grids[k], origin="lower", extent=extent, cmap="terrain", vmin=lo, vmax=max(1.0, -0.1 * lo))
        sphere = data["snapshot_sphere"][k]
        ax.add_patch(Circle(sphere[:2], 7.5, facecolor="white", edgecolor="black", lw=1.0))
        k_path = data["path_with"][: int(round(data["snapshot_t"][k] * 60))]
        if len(k_path):
            ax.plot(k_path[:, 0], k_path[:, 1], "w--", lw=0.8)
        bomb = data["snapshot_bomb"][k]
        if np.all(np.isfinite(bomb)):
            ax.add_patch(Circle(bomb[:2], 4.0, facecolor="black"))
            ax.annotate(f"bomb {bomb[2]:.0f} m up", bomb[:2], xytext=(5, 8), textcoords="offset points", fontsize=7)
        ax.set_title(f"t = {data['snapshot_t'][k]:.1f} s", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    if n:
        fig.colorbar(im, ax=axes[0, :].tolist(), shrink=0.8, label="height (m)")
    fig.suptitle("Paper scene through terrain_node: 45 kg sphere, 5000 t TNT (heights from terrain/heightmap)",
                 fontsize=10)
    fig.savefig(out / "frames.png", dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.imshow(data["final_grid"], origin="lower", extent=extent, cmap="gray", alpha=0.6)
    for key, label, style in (("path_without", "without bomb", "b-"), ("path_with", "with bomb", "r-")):
        p = data[key]
        if len(p):
            ax.plot(p[:, 0], p[:, 1], style, label=label)
    b = data["bomb_path"]
    if len(b):
        ax.plot(b[-1, 0], b[-1, 1], "kx", ms=10, label="charge")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"Sphere path from bodies/sphere/odom; heading change {summary['heading_change_deg']:.1f} deg")
    ax.legend(loc="upper left")
    fig.savefig(out / "trajectory.png", dpi=110, bbox_inches="tight")
    plt.close(fig)

    parts = [name.replace("_", " ") for name in STAGES]
    fig, ax = plt.subplots(figsize=(7, 3.8))
    x = np.arange(len(parts))
    for k, (key, label) in enumerate((("unoptimised", "bond lists and BVH rebuilt every step"),
                                      ("optimised", "bond lists on change, lazy BVH"))):
        ax.bar(x + (k - 0.5) * 0.38, [timing[key][p] for p in parts], 0.38, label=label)
    ax.set_xticks(x)
    ax.set_xticklabels([p.replace(" ", "\n", 1) for p in parts], fontsize=8)
    ax.set_ylabel("ms per 1000 ms of simulation")
    ax.set_title("Time per algorithm part (paper scene, the second after the blast)")
    ax.legend(fontsize=8)
    fig.savefig(out / "timing.png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/demo")
    parser.add_argument("--seconds", type=float, default=FULL_SECONDS, help="simulated seconds per run")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    print(f"terrain_deform demo: the paper's scene, {args.seconds:g} s without and with a 5000 t bomb", flush=True)
    code = run_client_beside_node(config_path("paper_scene.yaml"), "terrain_deform.apps.demo_client", out, args.seconds,
                                  node_args=("-p", "use_sim_time:=true"))
    if code != 0:
        print("demo: the client failed", file=sys.stderr)
        return code
    data = dict(np.load(out / "run.npz"))
    info = json.loads((out / "client.json").read_text())
    print("timing the algorithm parts (paper's Figure 1) ...", flush=True)
    timing = _timing_figure1()

    res = float(data["grid_info"][2])
    w_eq10 = float(crater_width(PAPER_TNT_KG / 1000.0))
    # The scene starts flat, so the final heights are the height change.
    crater = apparent_crater(data["final_grid"].astype(np.float64), res, 0.01 * w_eq10)
    width, depth = crater.width, crater.depth
    detonated = info.get("detonated_at_s")
    det_step = int(round(detonated * 60)) if detonated else len(data["path_with"]) // 2
    late = (det_step + 60, len(data["path_with"]) - 1)
    heading_change = _heading(data["path_with"], *late) - _heading(data["path_without"], *late)
    diag = info["diagnostics"]
    rejected = {k.split(".", 1)[1]: int(v) for k, v in diag.items() if k.startswith("rejected.")}
    summary = {
        "simulated_seconds_per_run": args.seconds,
        "detonated_at_s": detonated,
        "crater_width_m": width, "crater_width_eq10_m": w_eq10,
        "crater_width_error": (width - w_eq10) / w_eq10 if width else None,
        "crater_depth_m": depth, "crater_depth_to_width": depth / width if width else None,
        "heading_change_deg": heading_change,
        "step_time_median_ms": float(diag.get("step_time_median_ms", "nan")),
        "step_time_p90_ms": float(diag.get("step_time_p90_ms", "nan")),
        "ros_overhead_median_ms": float(diag.get("ros_overhead_median_ms", "nan")),
        # Lockstep on the client's /clock, paced at real time: simulated over wall seconds.
        "real_time_factor": 2 * args.seconds / sum(info["wall_s"].values()),
        "real_time_capacity": (1000.0 / 60.0) / max(float(diag.get("step_time_median_ms", "nan")), 1e-9),
        "rejected_inputs": rejected, "rejected_total": int(diag.get("rejected_total", 0)),
        "recorded_messages": info["recorded_messages"],
        "figure1_ms_per_simulated_second": timing,
        "wall_s": time.monotonic() - t_start,
    }
    _render(out, data, timing, summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))

    checks = []
    if args.seconds >= FULL_SECONDS:
        checks = [
            ("crater width within 15 % of eq. 10", width > 0 and abs(width - w_eq10) <= WIDTH_BAND * w_eq10,
             f"{width:.1f} m vs {w_eq10:.1f} m"),
            ("visible heading change", abs(heading_change) >= MIN_HEADING_CHANGE_DEG, f"{heading_change:.1f} deg"),
        ]
    print()
    print(f"{'figure':<28} {'value':>14}")
    print(f"{'crater width (m)':<28} {width:>14.1f}   eq. 10: {w_eq10:.1f}")
    print(f"{'crater depth (m)':<28} {depth:>14.1f}")
    print(f"{'heading change (deg)':<28} {heading_change:>14.1f}")
    print(f"{'step time median/p90 (ms)':<28} {summary['step_time_median_ms']:>7.2f} "
          f"/{summary['step_time_p90_ms']:>5.2f}")
    print(f"{'real-time factor':<28} {summary['real_time_factor']:>14.2f}   "
          f"capacity {summary['real_time_capacity']:.0f}x")
    print(f"{'rejected inputs':<28} {summary['rejected_total']:>14d}")
    print(f"{'recorded messages':<28} {sum(info['recorded_messages'].values()):>14d}")
    print(f"wrote {out}/frames.png trajectory.png timing.png demo.mcap summary.json in {summary['wall_s']:.0f} s")
    code = report_checks(checks)
    rtf = summary["real_time_factor"]
    if rtf >= MIN_REAL_TIME_FACTOR:
        print(f"  ok   real time held: factor {rtf:.2f}, capacity {summary['real_time_capacity']:.0f}x")
    else:  # the machine is busy or slow: the run is the same, only slower
        print(f"  note real time not held on this machine: factor {rtf:.2f}, capacity "
              f"{summary['real_time_capacity']:.1f}x; the node steps in lockstep on the client's /clock, "
              f"so every figure above is as it would be in real time")
    return code


if __name__ == "__main__":
    sys.exit(main())
