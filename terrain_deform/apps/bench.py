"""`make bench`: speed and memory of the core and the node shell, as a table and JSON.

Each case runs in its own process (peak RSS per case), with the optimisations on (bond lists
rebuilt only when the particle set changes, lazy BVH refits) and off (both rebuilt every step),
as the paper's Figure 1 compares. Per step the simulator times its phases; the substep loop (forces,
integration, contact, all in compiled code) is split by timing its kernels alone on the final
state. Results: out/bench/results.json, one record per case and phase.

    python -m terrain_deform.apps.bench [--quick] [--cases NAME ...]
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import pathlib
import platform
import queue as queue_module
import resource
import time

import numpy as np

OUT = pathlib.Path("out/bench")
TARGETS_MS = {"paper_scene": 0.3, "paper_scene_fine": 1.0, "rolling_1024": 0.7, "vehicle_1024": 2.0,
              "wheels_16_2048": 1000.0 / 60.0, "wheels_64_2048": 40.0,
              "vehicle_4096": 2.4}
RK4_TARGET_MS = 20.0
BLAST_TARGETS_MS = {"mean": 1000.0 / 60.0, "max": 100.0}  # real time through a blast
MEMORY_TARGET_MB = 200.0


def _current_rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


def _percentiles(samples_s):
    a = np.asarray(samples_s) * 1e3
    return float(np.median(a)), float(np.percentile(a, 90))


def _kernel_split(sim, reps=20):
    """Median seconds of one force evaluation on the current state, as the substeps run it
    (threaded above kernels.PARALLEL_MIN_PARTICLES)."""
    from ..core import kernels
    from ..core.state import NO_BLAST
    p = sim.particles
    force = np.zeros((len(p.pos), 3))
    damping = np.zeros(len(p.pos))
    flowing = np.zeros(len(p.pos), dtype=np.bool_)
    bearing = np.zeros(len(p.pos))
    kernels.bearing_at(sim.model, p, bearing)
    t_f = []
    for _ in range(reps):
        t0 = time.perf_counter()
        kernels._forces(sim.model, p, p.pos, p.vel, sim.soil.neighbours.bonds, NO_BLAST, bearing, force, damping,
                        flowing)
        t_f.append(time.perf_counter() - t0)
    return float(np.median(t_f))


def _run_case(name, optimise, steps, queue):
    from ..core import GridGeometry, RigidBody, TerrainSimulator, material_preset
    from ..core.scenes import BOMB_RADIUS, BOMB_START, PAPER_TNT_KG, FallingBomb, paper_simulator
    from ..core.simulator import STAGES
    from ..core.warmup import warm_up
    warm_up()
    base_mb = _current_rss_mb()  # interpreter, numpy, scipy, numba and the compiled kernels
    rk4_substeps = 0
    rk4_time = 0.0
    if name.startswith("paper_scene"):
        sim = paper_simulator(optimise)
        if name == "paper_scene_fine":
            # The same scene at twice the resolution: about a thousand particles in the blast.
            from ..core.scenes import PAPER_GRID, PAPER_MATERIAL
            g = GridGeometry(2 * PAPER_GRID.size_x - 1, 2 * PAPER_GRID.size_y - 1, PAPER_GRID.resolution / 2)
            sim = TerrainSimulator(g, PAPER_MATERIAL.with_overrides(e0_reference_spacing=g.resolution),
                                   dt=sim.dt, particle_mass=1.0, optimise=optimise)
            sim.add_body(RigidBody("sphere", 7.5, 45.0, position=(30.0, 110.0, 7.5), velocity=(14.0, 0, 0),
                                    blast_exposure=0.0))
        bomb = FallingBomb(np.array(BOMB_START), np.zeros(3), BOMB_RADIUS, PAPER_TNT_KG)

        def before_step(k):
            if not bomb.exploded:
                bomb.advance(sim.dt)
                if bomb.touches(sim):
                    sim.explode(bomb.position, bomb.tnt_mass_kg)
                    bomb.exploded = True
    elif name in ("rolling_1024", "wheel_cylinder_1024") or name.startswith("vehicle_"):
        cells = 4096 if name.endswith("4096") else 1024
        sim = TerrainSimulator(GridGeometry(cells, cells, 0.02), material_preset("sand"), optimise=optimise)
        # One wheel, or four in a vehicle's layout (1.2 m wheelbase, 1.0 m track), rolling at 2 m/s:
        # 0.3 m spheres, or cylinders 0.3 m in radius and 0.2 m wide.
        single = name in ("rolling_1024", "wheel_cylinder_1024")
        wheels = [(2.0, 10.24)] if single else [(2.0 + 1.2 * (i // 2), 9.74 + 1.0 * (i % 2)) for i in range(4)]
        shape = "cylinder" if "cylinder" in name else "sphere"
        for i, (x, y) in enumerate(wheels):
            sim.add_body(RigidBody(f"wheel{i}", 0.3, 45.0, position=(x, y, 0.3), shape=shape, width=0.2))
            sim.place_body(f"wheel{i}", (x, y, 0.3), (2.0, 0.0, 0.0), angular_velocity=(0.0, 2.0 / 0.3, 0.0))

        def before_step(k):
            pass
    elif name in WHEELS_CASES:
        from ..core.scenes import wheel_square
        sim = wheel_square(WHEELS_CASES[name], 2048, 0.02, optimise=optimise)

        def before_step(k):
            pass
    elif name == "excavation_1024":
        # A bucket 0.4 m deep, 0.5 m wide, 0.3 m high (0.06 m^3) cutting 5 cm deep at 0.5 m/s,
        # mouth first: it fills in about 5 s and then piles what it cuts ahead of it.
        sim = TerrainSimulator(GridGeometry(1024, 1024, 0.02), material_preset("sand"), optimise=optimise)
        sim.add_body(RigidBody("bucket", 0.3, 80.0, mode="kinematic", shape="bucket", size=(0.4, 0.5, 0.3),
                               position=(2.0, 10.24, 0.1)))

        def before_step(k):
            sim.set_body_pose("bucket", (2.0 + 0.5 * (k + 1) * sim.dt, 10.24, 0.1))
    elif name == "box_foot_1024":
        # A walking robot's foot, 0.25 m x 0.15 m: pressed 3 cm in, lifted and set down 0.3 m on,
        # twice a second.
        sim = TerrainSimulator(GridGeometry(1024, 1024, 0.02), material_preset("sand"), optimise=optimise)
        sim.add_body(RigidBody("foot", 0.1, 20.0, mode="kinematic", shape="box", size=(0.25, 0.15, 0.05),
                               position=(2.0, 10.24, 0.1)))

        def before_step(k):
            phase = (k % 30) / 30.0
            x = 2.0 + 0.3 * (k // 30)
            z = 0.025 - 0.03 * math.sin(math.pi * phase / 0.5) if phase < 0.5 else 0.1
            sim.set_body_pose("foot", (x, 10.24, z))
    else:
        raise ValueError(name)
    step_times, free_counts = [], []
    phase_totals = None
    for k in range(steps):
        before_step(k)
        t0 = time.perf_counter()
        blast_on = bool(sim.blasts) or sim.charges_pending > 0
        sub_before = sim.timers.seconds["substeps"]
        report = sim.step()
        dt = time.perf_counter() - t0
        step_times.append(dt)
        free_counts.append(report.free_particles)
        if blast_on:
            rk4_substeps += report.substeps
            rk4_time += sim.timers.seconds["substeps"] - sub_before
    phase_totals = sim.timers.as_dict()
    terrain_bytes = sim.memory_bytes
    forces_one = _kernel_split(sim) if len(sim.particles.pos) else 0.0
    n_steps = phase_totals["steps"]
    sub_per_step = phase_totals["substep_count"] / n_steps
    # RK4 evaluates the forces four times a substep, symplectic Euler once.
    evaluations = phase_totals["substep_count"] + 3 * rk4_substeps
    forces_ms = forces_one * evaluations / n_steps * 1e3
    substeps_ms = phase_totals["substeps"] / n_steps * 1e3
    median, p90 = _percentiles(step_times)
    record = {
        "case": name, "optimised": optimise, "steps": steps, "median_ms": median, "p90_ms": p90,
        "particles_median": int(np.median(free_counts)), "particles_max": int(np.max(free_counts)),
        "substeps_per_step": sub_per_step, "neighbour_builds": phase_totals["neighbour_builds"],
        # The step's stages (simulator.STAGES), the substeps split into forces and the rest.
        "phases_ms_per_step": {
            **{stage: phase_totals[stage] / n_steps * 1e3 for stage in STAGES},
            "substeps.forces": min(forces_ms, substeps_ms),
            "substeps.contact_and_integration": max(substeps_ms - forces_ms, 0.0),
        },
        "rk4_ms_per_substep": (rk4_time / rk4_substeps * 1e3) if rk4_substeps else None,
        "terrain_bytes_per_node": terrain_bytes / sim.geometry.node_count,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "baseline_rss_mb": base_mb,
        "simulation_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0 - base_mb,
    }
    queue.put(record)


# Blast cases: grid (cells, spacing), material and the charges (x, y, kg, detonation step).
BLAST_CASES = {
    "explosion_1t_1024": (1024, 0.02, "sand", [(10.24, 10.24, 1000.0, 0)]),
    "explosion_1t_asphalt_1024": (1024, 0.02, "asphalt", [(10.24, 10.24, 1000.0, 0)]),
    "explosion_100t_2048": (2048, 0.05, "sand", [(51.2, 51.2, 1.0e5, 0)]),
    "salvo_10x50kg_1024": (1024, 0.02, "sand", [(5.74 + k, 10.24, 50.0, 12 * k) for k in range(10)]),
}


def _run_blast_case(name, optimise, queue):
    """From the first detonation until the last blast patch has ended: ms per step (mean, p90,
    max), wall time over simulated time, particles on the blast patches and on the terrain."""
    from ..core import GridGeometry, TerrainSimulator, material_preset
    from ..core.warmup import warm_up
    warm_up()
    base_mb = _current_rss_mb()
    cells, spacing, material, charges = BLAST_CASES[name]
    t0 = time.perf_counter()
    sim = TerrainSimulator(GridGeometry(cells, cells, spacing), material_preset(material), optimise=optimise)
    start_s = time.perf_counter() - t0
    step_times, patch_particles, terrain_particles = [], [], []
    k = 0
    while k <= charges[-1][3] or sim.blasts:
        for x, y, kg, at in charges:
            if at == k:
                sim.explode((x, y, 0.0), kg)
        t0 = time.perf_counter()
        report = sim.step()
        step_times.append(time.perf_counter() - t0)
        patch_particles.append(sum(len(p.soil.particles.pos) for p in sim.patches))
        terrain_particles.append(report.total_particles)
        k += 1
    times = np.asarray(step_times) * 1e3
    queue.put({
        "case": name, "optimised": optimise, "steps": len(times), "mean_ms": float(times.mean()),
        "median_ms": float(np.median(times)), "p90_ms": float(np.percentile(times, 90)),
        "max_ms": float(times.max()), "wall_over_simulated": float(times.sum() / 1e3 / (len(times) * sim.dt)),
        "patch_particles_max": int(max(patch_particles)), "terrain_particles_max": int(max(terrain_particles)),
        "start_s": start_s, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "simulation_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0 - base_mb,
    })


MAP_CASES = {"map_4096": 4096, "map_8192": 8192}  # nodes per side, at 2 cm
MAP_START_TARGET_S = 10.0
MAP_BYTES_PER_NODE_TARGET = 16.0
FIRST_HEIGHTMAP_TARGET_MS = 150.0


def _run_map_case(name, queue):
    """A big map at 2 cm: the core's start and memory per node, then terrain_node on the same
    grid: start, and its first full HeightMaps (build + publish)."""
    from rclpy.parameter import Parameter
    from terrain_deform_msgs.msg import HeightMap

    from ..core import GridGeometry, RigidBody, TerrainSimulator, material_preset
    from ..core.warmup import warm_up
    from ..ros.qos import LATCHED
    from ..testing import TerrainHarness
    warm_up()
    base_mb = _current_rss_mb()
    cells = MAP_CASES[name]
    t0 = time.perf_counter()
    sim = TerrainSimulator(GridGeometry(cells, cells, 0.02), material_preset("sand"))
    sim.add_body(RigidBody("wheel", 0.3, 45.0, position=(10.0, 10.0, 0.3), velocity=(2.0, 0.0, 0.0)))
    sim.step()
    core_start_s = time.perf_counter() - t0
    core_bytes = sim.memory_bytes
    core_rss_mb = _current_rss_mb() - base_mb
    del sim
    params = [Parameter("grid.size_x", value=cells), Parameter("grid.size_y", value=cells),
              Parameter("grid.resolution", value=0.02)]
    t0 = time.perf_counter()
    with TerrainHarness(parameter_overrides=params) as h:
        node_start_s = time.perf_counter() - t0
        received = h.wait_for_message(HeightMap, "terrain/heightmap", LATCHED, timeout_s=60.0) is not None
        first_received_s = time.perf_counter() - t0
        node_rss_mb = _current_rss_mb() - base_mb
        publish_ms = h.node.stats()["heightmap_publish_ms"]
    queue.put({
        "case": name, "nodes": cells * cells, "core_start_s": core_start_s,
        "terrain_bytes_per_node": core_bytes / (cells * cells), "core_rss_mb": core_rss_mb,
        "node_start_s": node_start_s, "first_heightmap_received_s": first_received_s if received else None,
        "first_heightmap_publish_ms": float(publish_ms[0]) if len(publish_ms) else None,
        "node_rss_mb": node_rss_mb, "baseline_rss_mb": base_mb,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    })


# (autosave period s, wheels from tf): poses on topics, with the autosave, or four cylinder wheels
# looked up through a map -> odom -> base_link -> wheel tree on /tf.
NODE_SHELL_CASES = {"node_shell_1024": (0.0, False), "node_shell_autosave_1024": (1.0, False),
                    "node_tf_rover_1024": (0.0, True)}


def _run_node_shell(name, steps, queue):
    """The ROS shell on a 1024 x 1024 grid: heightmap build + publish, and a 60 Hz loop with four
    kinematic bodies, ROS overhead per step beside the core's; with or without the background
    autosave (its snapshot is the only part the step waits for), or with four cylinder wheels on
    tf instead of pose topics (lookups, spin, wheel terms)."""
    import tempfile

    from geometry_msgs.msg import PoseStamped
    from rclpy.parameter import Parameter

    from ..ros import convert
    from ..testing import TerrainHarness, TfTreePublisher
    names = [f"wheel{i}" for i in range(4)]
    params = [Parameter("grid.size_x", value=1024), Parameter("grid.size_y", value=1024),
              Parameter("grid.resolution", value=0.02), Parameter("bodies.names", value=names),
              Parameter("heightmap_rate_hz", value=5.0), Parameter("mesh_rate_hz", value=1.0),
              Parameter("persistence.directory", value=tempfile.mkdtemp(prefix="terrain_bench_")),
              Parameter("persistence.autosave_period_s", value=NODE_SHELL_CASES[name][0])]
    via_tf = NODE_SHELL_CASES[name][1]
    for i, n in enumerate(names):
        params += [Parameter(f"bodies.{n}.mode", value="kinematic"),
                   Parameter(f"bodies.{n}.initial_position", value=[2.0, 3.0 + 4.0 * i, 0.29])]
        if via_tf:
            params += [Parameter(f"bodies.{n}.shape", value="cylinder"), Parameter(f"bodies.{n}.width", value=0.2),
                       Parameter(f"bodies.{n}.frame", value=f"rover/{n}")]
    with TerrainHarness(parameter_overrides=params) as h:
        node = h.node
        stamp = node.get_clock().now().to_msg()
        build, publish = [], []
        for _ in range(30):
            t0 = time.perf_counter()
            msg = convert.heightmap_msg(node.config.geometry, node.sim.surface, "map", stamp)
            t1 = time.perf_counter()
            node.outputs.heightmap_pub.publish(msg)
            t2 = time.perf_counter()
            build.append(t1 - t0)
            publish.append(t2 - t1)
        pubs = [h.probe.create_publisher(PoseStamped, f"bodies/{n}/pose", 10) for n in names]
        tree = TfTreePublisher(h)
        tree.set("map", "odom", static=True)
        h.spin_for(0.5)
        node.reset_stats()
        sim_t0, wall_t0 = node.sim.time, time.monotonic()
        pose = PoseStamped()
        pose.header.frame_id = "map"
        pose.pose.orientation.w = 1.0
        # A stack's controller: each body's pose at the step rate, the body driving at 1 m/s.
        next_pose = time.monotonic()
        while node.sim.timers.steps < steps + 30 and time.monotonic() - wall_t0 < 60:
            if time.monotonic() >= next_pose:
                next_pose += 1.0 / 60.0
                if via_tf:  # the rover's base moves; the wheels hang off it and spin to roll
                    x = 2.0 + 1.0 * node.sim.time
                    tree.set("odom", "rover/base_link", (x, 0.0, 0.29))
                    angle = x / 0.3
                    for i, n in enumerate(names):
                        tree.set("rover/base_link", f"rover/{n}", (0.0, 3.0 + 4.0 * i, 0.0),
                                 (math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0))
                    tree.publish()
                    h.executor.spin_once(timeout_sec=0.002)
                    continue
                for i, pub in enumerate(pubs):
                    pose.pose.position.x = 2.0 + 1.0 * node.sim.time
                    pose.pose.position.y = 3.0 + 4.0 * i
                    pose.pose.position.z = 0.29
                    pub.publish(pose)
            h.executor.spin_once(timeout_sec=0.002)
        wall = time.monotonic() - wall_t0
        rtf = (node.sim.time - sim_t0) / wall
        stats = node.stats()
        core, ros = stats["core_ms"], stats["ros_ms"]
        queue.put({
            "case": name, "optimised": True, "steps": int(len(core)),
            "autosaves": node.maps.autosaves, "autosave_snapshot_max_ms": node.maps.max_snapshot_ms,
            "heightmap_build_ms_median": float(np.median(build) * 1e3),
            "heightmap_publish_ms_median": float(np.median(publish) * 1e3),
            "core_ms_median": float(np.median(core)), "core_ms_p90": float(np.percentile(core, 90)),
            "ros_overhead_ms_median": float(np.median(ros)), "ros_overhead_ms_p90": float(np.percentile(ros, 90)),
            "real_time_factor": float(rtf), "overruns": stats["overruns"],
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        })


NODE_BLAST_CASES = {
    "node_blast_1t_1024": [(10.24, 10.24, 1000.0, 0.0)],
    # Ten 50 kg charges 1 m apart, one every 0.2 s (limits.max_explosions_per_s raised to 10).
    "node_salvo_10x50kg_1024": [(5.74 + k, 10.24, 50.0, 0.2 * k) for k in range(10)],
}


def _run_node_blast(name, queue):
    """terrain_node on 1024 x 1024 at 2 cm with charges from the explosions topic: the
    real-time factor and overruns from the first detonation until the blasts have settled."""
    from rclpy.parameter import Parameter
    from terrain_deform_msgs.msg import Explosion

    from ..testing import TerrainHarness
    params = [Parameter("grid.size_x", value=1024), Parameter("grid.size_y", value=1024),
              Parameter("grid.resolution", value=0.02), Parameter("heightmap_rate_hz", value=5.0),
              Parameter("mesh_rate_hz", value=1.0), Parameter("limits.max_explosions_per_s", value=10.0)]
    charges = NODE_BLAST_CASES[name]
    with TerrainHarness(parameter_overrides=params) as h:
        node = h.node
        pub = h.probe.create_publisher(Explosion, "explosions", 10)
        h.spin_for(0.5)
        overruns0 = node.stats()["overruns"]
        requests = node.requests
        accepted0 = requests.explosions_accepted
        node.reset_stats()
        sim_t0, wall_t0 = node.sim.time, time.monotonic()
        for x, y, kg, at in charges:
            h.spin_until(lambda at=at: time.monotonic() - wall_t0 >= at, at + 1.0)
            msg = Explosion()
            msg.header.frame_id = "map"
            msg.position.x, msg.position.y, msg.position.z = x, y, 0.0
            msg.tnt_mass_kg = kg
            pub.publish(msg)
        h.spin_until(lambda: requests.explosions_accepted - accepted0 >= len(charges) and bool(node.sim.blasts), 5.0)
        h.spin_until(lambda: not node.sim.blasts, 60.0)
        wall = time.monotonic() - wall_t0
        stats = node.stats()
        core = stats["core_ms"]
        queue.put({
            "case": name, "optimised": True, "steps": int(len(core)), "charges": len(charges),
            "accepted": requests.explosions_accepted - accepted0,
            "real_time_factor": float((node.sim.time - sim_t0) / wall), "overruns": stats["overruns"] - overruns0,
            "core_ms_mean": float(core.mean()), "core_ms_max": float(core.max()),
        })


# Traversability cost map on a grid (nodes per side, at 2 cm) with a settled 20 kg crater: the
# first full update, then incremental updates over the boxes the stack's publications bring.
# A world of (nodes a side, spacing m, metres driven): four wheels in vehicle_1024's layout, held
# at 2 m/s (rig spheres, as a driven rover), along the world's diagonal on a 1024^2 window that
# follows them (core.world).
WORLD_CASES = {"world_1km_2cm": (50_000, 0.02, 1000.0)}
WORLD_RSS_TARGET_MB = 2048.0
WORLD_STEP_RATIO_TARGET = 1.2


def _run_world_case(name, queue):
    """The rover's ms per step over the whole drive (window moves included), the window's moves,
    the tiles kept and the peak RSS; a save of every tile, then of what 10 m more changed; then
    the same rover on a plain 1024^2 grid, for the ratio."""
    from ..core import GridGeometry, RigidBody, TerrainSimulator, material_preset
    from ..core.warmup import warm_up
    from ..core.world import TiledWorld, WorldExtent
    warm_up()
    base_mb = _current_rss_mb()
    nodes, spacing, metres = WORLD_CASES[name]
    speed = 2.0
    heading = math.radians(45.0)
    along = np.array([math.cos(heading), math.sin(heading)])
    across = np.array([-along[1], along[0]])
    world = TiledWorld(WorldExtent(nodes, nodes, spacing), material_preset("sand"), window_nodes=1024,
                       tile_nodes=64, centre=(12.0, 12.0))

    def rover(sim, x0, y0, direction):
        v = speed * direction
        for i in range(4):
            x, y = np.array([x0, y0]) + 1.2 * (i // 2) * direction + 1.0 * (i % 2) * np.array([-direction[1],
                                                                                                  direction[0]])
            sim.add_body(RigidBody(f"wheel{i}", 0.3, 45.0, mode="rig", position=(x, y, 0.3)))
            # Rolling without slip: omega = z x v / r.
            sim.place_body(f"wheel{i}", (x, y, 0.3), (v[0], v[1], 0.0), angular_velocity=(-v[1] / 0.3, v[0] / 0.3, 0.0))

    start = np.array([10.0, 10.0]) - 0.5 * across
    rover(world.sim, start[0], start[1], along)
    t_start = time.perf_counter()
    steps = int(round(metres / speed / world.sim.dt))
    step_times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        world.step()
        step_times.append(time.perf_counter() - t0)
    wall_s = time.perf_counter() - t_start
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    median, p90 = _percentiles(step_times)
    distance = float(np.hypot(*(world.sim.body_arrays.pos[0, :2] - start)))
    moves, tiles_kept, tiles_mb = world.moves, len(world.store.tiles), world.store.nbytes / 1e6
    # Saves: the whole drive's tiles into a new directory, then what 10 m more changed.
    import tempfile

    from ..core.world_maps import save_world
    with tempfile.TemporaryDirectory() as directory:
        t0 = time.perf_counter()
        _, state = save_world(pathlib.Path(directory) / "world", world, "map", "sand", world.sim.time)
        first_save_s, first_tiles = time.perf_counter() - t0, len(state.layers[-1]["tiles"])
        for _ in range(int(round(10.0 / speed / world.sim.dt))):
            world.step()
        t0 = time.perf_counter()
        _, state = save_world(pathlib.Path(directory) / "world", world, "map", "sand", world.sim.time, state)
        next_save_s, next_tiles = time.perf_counter() - t0, len(state.layers[-1]["tiles"])
    record = {"case": name, "nodes_per_side": nodes, "spacing_m": spacing, "steps": steps,
              "distance_m": distance, "median_ms": median, "p90_ms": p90,
              "max_ms": float(np.max(step_times) * 1e3), "wall_s": wall_s, "window_moves": moves,
              "tiles_kept": tiles_kept, "tiles_mb": tiles_mb,
              "window_mb": world.sim.memory_bytes / 1e6, "peak_rss_mb": peak_mb, "baseline_rss_mb": base_mb,
              "first_save_s": first_save_s, "first_save_tiles": first_tiles, "next_save_s": next_save_s,
              "next_save_tiles": next_tiles}
    plain = TerrainSimulator(GridGeometry(1024, 1024, spacing), material_preset("sand"))
    rover(plain, 2.0, 9.74, np.array([1.0, 0.0]))
    plain_times = []
    for _ in range(300):
        t0 = time.perf_counter()
        plain.step()
        plain_times.append(time.perf_counter() - t0)
    record["plain_1024_median_ms"] = _percentiles(plain_times)[0]
    queue.put(record)


TRAVERSABILITY_CASES = {"traversability_1024": 1024}
TRAVERSABILITY_TARGETS_MS = {"full": 1000.0, "incremental": 5.0}
# One 0.2 s publication period of a wheel at 1 m/s: 0.2 m of travel plus the contact patch along
# x, the 0.3 m footprint and a berm of 4 nodes either side across it (rows, cols).
RUT_BOX_NODES = (23, 14)
CRATER_BOX_NODES = 125  # a 2.5 m square, a 20 kg crater and its ejecta
TRAVERSABILITY_REPEATS = 30


def _run_traversability_case(name, queue):
    from ..core import GridGeometry, TerrainSimulator, material_preset
    from ..core.traversability import TraversabilityMap
    from ..core.warmup import warm_up
    warm_up()
    cells = TRAVERSABILITY_CASES[name]
    g = GridGeometry(cells, cells, 0.02)
    sim = TerrainSimulator(g, material_preset("sand"))
    centre = 0.5 * cells * g.resolution
    sim.explode((centre, centre, 0.0), 20.0)
    for _ in range(300):
        sim.step()
        if sim.settled:
            break
    surface = sim.surface
    costs = TraversabilityMap(g)
    t0 = time.perf_counter()
    costs.update(surface)
    full_ms = (time.perf_counter() - t0) * 1e3
    full_again = []
    for _ in range(5):
        costs.set_limits(costs.max_slope_deg, costs.max_step_m, costs.footprint_radius_m)
        t0 = time.perf_counter()
        costs.update(surface)
        full_again.append(time.perf_counter() - t0)
    rows, cols = RUT_BOX_NODES
    mid = cells // 2
    # A wheel's strip moving on by its length each period, along a row beside the crater.
    rut_boxes = [(mid // 2, 20 + k * cols, mid // 2 + rows - 1, 20 + (k + 1) * cols - 1)
                 for k in range(TRAVERSABILITY_REPEATS)]
    half = CRATER_BOX_NODES // 2
    crater_boxes = [(mid - half, mid - half, mid + half, mid + half)] * TRAVERSABILITY_REPEATS
    timings = {}
    for label, boxes in (("rut", rut_boxes), ("crater", crater_boxes)):
        samples = []
        for box in boxes:
            t0 = time.perf_counter()
            costs.update(surface, box)
            samples.append(time.perf_counter() - t0)
        timings[label] = _percentiles(samples)
    queue.put({
        "case": name, "nodes": cells * cells, "window_half_width": costs.window_half_width,
        "full_first_ms": full_ms, "full_ms_median": float(np.median(full_again) * 1e3),
        "rut_box_nodes": list(RUT_BOX_NODES), "rut_ms_median": timings["rut"][0], "rut_ms_p90": timings["rut"][1],
        "crater_box_nodes": [CRATER_BOX_NODES] * 2, "crater_ms_median": timings["crater"][0],
        "crater_ms_p90": timings["crater"][1], "repeats": TRAVERSABILITY_REPEATS,
        "lethal_share": float(np.mean(costs.cost == 100)),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    })


# The MuJoCo rover (bridges.rover_model) driving at 1 m/s across 1024 x 1024 at 2 cm.
COUPLING_CASES = {"mujoco_rover_1024": 1024, "node_lockstep_rover_1024": 1024}
COUPLING_SECONDS = 6.0


def _run_lockstep_rover(name, queue):
    """The same rover as a client of terrain_node in lockstep (both in this process): the
    real-time factor and the round trip per step (poses out, clock, contact laws back)."""
    from ..bridges.lockstep_rover import drive
    from ..core import GridGeometry

    cells = COUPLING_CASES[name]
    run = drive(GridGeometry(cells, cells, 0.02), COUPLING_SECONDS, spin_rad_s=1.0 / 0.15, start_x=2.0)
    queue.put({
        "case": name, "terrain_steps": run.steps, "real_time_factor": run.sim_time / run.wall_s,
        "step_wall_ms": run.wall_s / run.steps * 1e3, "terrain_ms_per_step": float("nan"),
        "terrain_median_ms": float("nan"), "mujoco_ms_per_step": float("nan"), "bridge_ms_per_step": float("nan"),
        "distance_m": float(run.trajectory[-1][0] - run.trajectory[0][0]), "overruns": run.overruns,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    })


def _run_mujoco_rover(name, queue):
    """MuJoCo's and the terrain's share of each terrain step, and the real-time factor."""
    import mujoco

    from ..bridges.mujoco import MujocoTerrainBridge
    from ..bridges.rover_model import WHEEL_RADIUS, WHEELS, rover_mjcf
    from ..core import GridGeometry, TerrainSimulator, material_preset

    cells = COUPLING_CASES[name]
    terrain = TerrainSimulator(GridGeometry(cells, cells, 0.02), material_preset("sand"))
    model = mujoco.MjModel.from_xml_string(rover_mjcf(terrain, start=(2.0, None)))
    data = mujoco.MjData(model)
    bridge = MujocoTerrainBridge(model, data, terrain, list(WHEELS), hfield="terrain")
    while data.time < 1.0:  # start rolling; the kernels load
        data.ctrl[:] = data.time / WHEEL_RADIUS
        bridge.step()
    timers = bridge.timers
    marks = (timers.mujoco_s, timers.terrain_s, timers.bridge_s, timers.terrain_steps, len(timers.terrain_step_s))
    start_x, sim0, wall0 = float(data.body("chassis").xpos[0]), data.time, time.perf_counter()
    while data.time < 1.0 + COUPLING_SECONDS:
        data.ctrl[:] = 1.0 / WHEEL_RADIUS
        bridge.step()
    wall = time.perf_counter() - wall0
    steps = timers.terrain_steps - marks[3]
    terrain_ms = np.asarray(timers.terrain_step_s[marks[4]:]) * 1e3
    queue.put({
        "case": name, "terrain_steps": steps, "real_time_factor": (data.time - sim0) / wall,
        "step_wall_ms": wall / steps * 1e3, "terrain_median_ms": float(np.median(terrain_ms)),
        "terrain_ms_per_step": (timers.terrain_s - marks[1]) / steps * 1e3,
        "mujoco_ms_per_step": (timers.mujoco_s - marks[0]) / steps * 1e3,
        "bridge_ms_per_step": (timers.bridge_s - marks[2]) / steps * 1e3,
        "mujoco_steps_per_step": terrain.dt / model.opt.timestep,
        "distance_m": float(data.body("chassis").xpos[0]) - start_x,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    })


def _in_process(target, *args):
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=(*args, queue))
    proc.start()
    deadline = time.monotonic() + 900
    while True:
        try:
            result = queue.get(timeout=2.0)
            break
        except queue_module.Empty:
            # A case that dies before reporting ends the benchmark at once, not after the deadline.
            if not proc.is_alive() or time.monotonic() > deadline:
                proc.kill()
                raise RuntimeError(f"benchmark case {args[0] if args else target.__name__} ended without "
                                   f"a result (exit code {proc.exitcode})") from None
    proc.join(timeout=60)
    return result


STAGE_COLUMNS = {"activation": "activ", "cutting": "cut", "broad_phase": "broad", "neighbours": "nbrs",
                 "substeps.forces": "forces",
                 "substeps.contact_and_integration": "int+con", "berms": "berms", "write_back": "wback",
                 "retirement": "retire", "compaction": "compact"}


def _table(records):
    stages = " ".join(f"{label:>7}" for label in STAGE_COLUMNS.values())
    lines = [f"{'case':<24} {'opt':<4} {'steps':>5} {'median ms':>10} {'p90 ms':>8} {'particles':>9} "
             f"{'subst':>6} {'builds':>6} {stages} {'rk4/sub':>8} {'RSS MB':>7} {'sim MB':>7}"]
    for r in records:
        if r["case"] not in CASES:
            continue
        p = r["phases_ms_per_step"]
        rk4 = f"{r['rk4_ms_per_substep']:.2f}" if r["rk4_ms_per_substep"] else "-"
        stages = " ".join(f"{p[key]:>7.3f}" for key in STAGE_COLUMNS)
        lines.append(f"{r['case']:<24} {'on' if r['optimised'] else 'off':<4} {r['steps']:>5} {r['median_ms']:>10.3f} "
                     f"{r['p90_ms']:>8.3f} {r['particles_median']:>9} {r['substeps_per_step']:>6.1f} "
                     f"{r['neighbour_builds']:>6} {stages} {rk4:>8} "
                     f"{r['peak_rss_mb']:>7.0f} {r['simulation_mb']:>7.0f}")
    coupled = [r for r in records if r["case"] in COUPLING_CASES]
    if coupled:
        lines.append("")
        lines.append(f"{'coupled case':<24} {'steps':>5} {'RTF':>6} {'wall ms':>8} {'terrain':>8} {'median':>8} "
                     f"{'mujoco':>8} {'bridge':>8} {'distance m':>10}")
        for r in coupled:
            lines.append(f"{r['case']:<24} {r['terrain_steps']:>5} {r['real_time_factor']:>6.2f} "
                         f"{r['step_wall_ms']:>8.2f} {r['terrain_ms_per_step']:>8.2f} {r['terrain_median_ms']:>8.2f} "
                         f"{r['mujoco_ms_per_step']:>8.2f} {r['bridge_ms_per_step']:>8.2f} {r['distance_m']:>10.2f}")
    blasts = [r for r in records if r["case"] in BLAST_CASES]
    if blasts:
        lines.append("")
        lines.append(f"{'blast case':<26} {'opt':<4} {'steps':>5} {'mean ms':>8} {'p90 ms':>8} {'max ms':>8} "
                     f"{'wall/sim':>8} {'patch particles':>15} {'terrain particles':>17}")
        for r in blasts:
            lines.append(f"{r['case']:<26} {'on' if r['optimised'] else 'off':<4} {r['steps']:>5} "
                         f"{r['mean_ms']:>8.2f} {r['p90_ms']:>8.2f} {r['max_ms']:>8.1f} "
                         f"{r['wall_over_simulated']:>8.3f} {r['patch_particles_max']:>15} "
                         f"{r['terrain_particles_max']:>17}")
    maps = [r for r in records if r["case"] in MAP_CASES]
    if maps:
        lines.append("")
        lines.append(f"{'map case':<10} {'nodes':>10} {'core start s':>12} {'B/node':>7} {'core MB':>8} "
                     f"{'node start s':>12} {'1st HeightMap ms':>16} {'node MB':>8} {'base MB':>8}")
        for r in maps:
            first = r["first_heightmap_publish_ms"]
            lines.append(f"{r['case']:<10} {r['nodes']:>10} {r['core_start_s']:>12.2f} "
                         f"{r['terrain_bytes_per_node']:>7.2f} {r['core_rss_mb']:>8.0f} {r['node_start_s']:>12.2f} "
                         f"{first if first is not None else float('nan'):>16.1f} {r['node_rss_mb']:>8.0f} "
                         f"{r['baseline_rss_mb']:>8.0f}")
    for r in records:
        if r["case"] in WORLD_CASES:
            lines.append("")
            lines.append(f"{r['case']}: {r['nodes_per_side']}^2 nodes at {r['spacing_m'] * 100:.0f} cm, four "
                         f"wheels {r['distance_m']:.0f} m along its diagonal in {r['steps']} steps: "
                         f"{r['median_ms']:.2f} ms median "
                         f"(p90 {r['p90_ms']:.2f}, max {r['max_ms']:.1f}; the same rover on 1024^2 "
                         f"{r['plain_1024_median_ms']:.2f}), {r['window_moves']} window moves, "
                         f"{r['tiles_kept']} tiles kept ({r['tiles_mb']:.1f} MB), window {r['window_mb']:.0f} MB, "
                         f"peak RSS {r['peak_rss_mb']:.0f} MB (baseline {r['baseline_rss_mb']:.0f}); a save of "
                         f"every tile {r['first_save_s']:.2f} s ({r['first_save_tiles']} tiles), after 10 m more "
                         f"{r['next_save_s']:.3f} s ({r['next_save_tiles']} tiles)")
    for r in records:
        if r["case"] in NODE_BLAST_CASES:
            lines.append("")
            lines.append(f"terrain_node, {r['case']}: {r['accepted']} of {r['charges']} charges from the explosions "
                         f"topic accepted on 1024 x 1024 at 2 cm; {r['steps']} steps, core "
                         f"{r['core_ms_mean']:.2f} ms mean (max {r['core_ms_max']:.1f}), real-time factor "
                         f"{r['real_time_factor']:.3f}, overruns {r['overruns']}")
    for r in records:
        if r["case"] in NODE_SHELL_CASES:
            saves = (f"; {r['autosaves']} autosaves, snapshot at most {r['autosave_snapshot_max_ms']:.2f} ms"
                     if r["autosaves"] else "")
            lines.append("")
            bodies = "four cylinder wheels on tf" if NODE_SHELL_CASES[r["case"]][1] else "four kinematic bodies"
            lines.append(f"{r['case']}, {bodies} at 60 Hz: heightmap build "
                         f"{r['heightmap_build_ms_median']:.2f} ms + publish "
                         f"{r['heightmap_publish_ms_median']:.2f} ms; "
                         f"core {r['core_ms_median']:.2f} ms (p90 {r['core_ms_p90']:.2f}), ROS overhead "
                         f"{r['ros_overhead_ms_median']:.2f} ms (p90 {r['ros_overhead_ms_p90']:.2f}); "
                         f"real-time factor {r['real_time_factor']:.2f}; overruns {r['overruns']}{saves}")
    for r in records:
        if r["case"] in TRAVERSABILITY_CASES:
            target = TRAVERSABILITY_TARGETS_MS
            lines.append("")
            lines.append(f"{r['case']}, cost map with a {r['window_half_width']}-node half-width window: first full "
                         f"update {r['full_first_ms']:.1f} ms (again {r['full_ms_median']:.1f}; target "
                         f"{target['full']:.0f})")
            for label, box in (("rut", "rut_box_nodes"), ("crater", "crater_box_nodes")):
                rows, cols = r[box]
                lines.append(f"  incremental, {label} box {rows} x {cols}: median {r[label + '_ms_median']:.2f} ms, "
                             f"p90 {r[label + '_ms_p90']:.2f} ms over {r['repeats']} (target "
                             f"{target['incremental']:.1f})")
    return "\n".join(lines)


# Steps per case. The 1 t explosion frees 130 000 particles; its RK4 figures come from the
# ~300 substeps of its first steps.
REPEATS = 3
CASES = {"paper_scene": 480, "paper_scene_fine": 480, "rolling_1024": 300, "vehicle_1024": 300,
         "vehicle_4096": 300, "wheel_cylinder_1024": 300, "box_foot_1024": 300, "vehicle_4_cylinders_1024": 300,
         "excavation_1024": 300, "wheels_16_2048": 120, "wheels_64_2048": 60}
# Rig cylinder wheels 2.5 m apart on 2048 x 2048 at 2 cm (core.scenes.wheel_square).
WHEELS_CASES = {"wheels_16_2048": 16, "wheels_64_2048": 64}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps, optimisations on only")
    parser.add_argument("--cases", nargs="*",
                        default=list(CASES) + list(BLAST_CASES) + list(MAP_CASES) + list(NODE_SHELL_CASES)
                        + list(NODE_BLAST_CASES) + list(TRAVERSABILITY_CASES) + list(COUPLING_CASES)
                        + list(WORLD_CASES))
    args = parser.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    records = []
    for name in args.cases:
        if name in NODE_SHELL_CASES:
            records.append(_in_process(_run_node_shell, name, 60 if args.quick else 300))
        elif name in MAP_CASES:
            records.append(_in_process(_run_map_case, name))
        elif name in NODE_BLAST_CASES:
            records.append(_in_process(_run_node_blast, name))
        elif name in TRAVERSABILITY_CASES:
            records.append(_in_process(_run_traversability_case, name))
        elif name in WORLD_CASES:
            records.append(_in_process(_run_world_case, name))
        elif name in COUPLING_CASES:
            runner = _run_lockstep_rover if name.startswith("node_") else _run_mujoco_rover
            records.append(_in_process(runner, name))
        elif name in BLAST_CASES:
            variants = (True,) if args.quick else (True, False)
            records.extend(_in_process(_run_blast_case, name, optimise) for optimise in variants)
        else:
            steps = CASES[name] // 4 if args.quick else CASES[name]
            steps = max(steps, 2 if name.startswith("explosion") else 20)
            variants = (True,) if args.quick else (True, False)
            # Timings on shared machines drift by tens of percent: run the variants alternately,
            # REPEATS times, and keep each one's fastest run.
            best: dict[bool, dict] = {}
            for _ in range(1 if args.quick or name.startswith("explosion") else REPEATS):
                for optimise in variants:
                    record = _in_process(_run_case, name, optimise, steps)
                    if optimise not in best or record["median_ms"] < best[optimise]["median_ms"]:
                        best[optimise] = record
            records.extend(best[v] for v in variants)
        print(_table(records[-2:] if name in CASES or name in BLAST_CASES else records[-1:]), flush=True)
    table = _table(records)
    print("\n" + table)
    meta = {"machine": platform.machine(), "cpus": os.cpu_count(), "python": platform.python_version(),
            "targets_ms": TARGETS_MS, "rk4_target_ms": RK4_TARGET_MS, "blast_targets_ms": BLAST_TARGETS_MS,
            "memory_target_mb": MEMORY_TARGET_MB, "map_start_target_s": MAP_START_TARGET_S,
            "map_bytes_per_node_target": MAP_BYTES_PER_NODE_TARGET,
            "first_heightmap_target_ms": FIRST_HEIGHTMAP_TARGET_MS,
            "traversability_targets_ms": TRAVERSABILITY_TARGETS_MS, "world_rss_target_mb": WORLD_RSS_TARGET_MB,
            "world_step_ratio_target": WORLD_STEP_RATIO_TARGET}
    (OUT / "results.json").write_text(json.dumps({"meta": meta, "records": records}, indent=2))
    (OUT / "table.txt").write_text(table + "\n")
    print(f"\nwrote {OUT / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
