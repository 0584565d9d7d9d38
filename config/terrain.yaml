# terrain_node parameters, every one with its default; written by `python -m terrain_deform.shell.settings`
# from terrain_deform/shell/settings.py (edit there). Units are SI; positions are in the terrain frame (ENU).
# Run: ros2 run terrain_deform terrain_node --ros-args --params-file config/terrain.yaml
# Parameters marked (run time) may be set while the node runs; the others are read at start.
# The key /** matches the node under any name and namespace (-r __ns:=/sim, -r __node:=...):
# rclpy matches a key against the node's fully qualified name, so `terrain_deform:` would only
# reach a node at /terrain_deform.
/**:
  ros__parameters:
    frame_id: map  # Terrain frame (ENU, metres): frame of every message in and out
    material: sand  # Material preset: mud, sand, wheat_field, asphalt, paper; material_constants.<name> overrides one constant of it
    optimise: true  # Bond lists rebuilt only when particles change, lazy BVH refits (false: both every step)
    particle_mass: 0.0  # Mass per particle, kg; 0: areal density x cell area [0, 1e+09]
    step_rate_hz: 60.0  # Simulation steps per second; each advances 1/step_rate_hz of sim time [1, 1000]
    heightmap_rate_hz: 5.0  # Most heightmap publications per second (only when changed): the changed sub-rectangle, or the full map when due [0, 100] (run time)
    heightmap_full_period_s: 1.0  # Least time between full heightmaps after the first (0: every publication); a new subscriber gets one at once [0, 3600] (run time)
    mesh_rate_hz: 2.0  # Most mesh publications per second (changed tiles only) [0, 100] (run time)
    diagnostics_rate_hz: 1.0  # Diagnostics publications per second [0.1, 100] (run time)
    tf_lookup_delay_s: 0.05  # Bodies on tf take their pose from this long before the step time, so that transforms still in flight have arrived and poses are interpolated between samples rather than held at the newest, s [0, 1] (run time)
    lockstep: false  # A step waits until every kinematic body on a pose topic has a pose stamped at the step's time (with use_sim_time: a client that owns /clock and integrates the bodies gets the same run every time)
    grid:
      size_x: 256  # Grid columns (nodes along +x) [2, 8192]
      size_y: 256  # Grid rows (nodes along +y) [2, 8192]
      resolution: 0.05  # Grid spacing, m [0.001, 1000]
      origin_x: 0.0  # x of the corner of cell (0, 0), m [-1e+12, 1e+12]
      origin_y: 0.0  # y of the corner of cell (0, 0), m [-1e+12, 1e+12]
      initial_surface: flat  # 'flat', 'hills', a saved map directory (or its map.yaml), a .npy / 16-bit greyscale .png height file, or an elevation model (.tif GeoTIFF, in a projected CRS in metres; read through rasterio, resampled bilinearly)
      crs_offset_x: 0.0  # An elevation model's CRS easting at the terrain frame's x = 0, m [-1e+12, 1e+12]
      crs_offset_y: 0.0  # An elevation model's CRS northing at the terrain frame's y = 0, m [-1e+12, 1e+12]
      height_scale: 1.0  # Metres per unit of an initial-surface file [1e-09, 1e+06]
      hills_amplitude: 1.0  # Amplitude of the 'hills' surface, m [0, 10000]
      world_size_x: 0  # Nodes along +x of a world the grid is a window over (core.world: the window, size_x nodes square, follows the bodies; origin_x is the world's corner); 0: the grid is the whole terrain [0, 1.04858e+06]
      world_size_y: 0  # Nodes along +y of such a world; 0: the grid is the whole terrain [0, 1.04858e+06]
      world_tile_nodes: 64  # Nodes per side of the tiles a world keeps the ground it changed in (a multiple of 32 that divides size_x) [32, 4096]
    outputs:
      window_frame: ""  # On a world (grid.world_size_*): the tf frame (e.g. the robot's base_link) its window follows, and with it every map, costmap and mesh (the window is the grid, size_x x resolution square); '': the window follows the bodies
    mesh:
      tile_cells: 32  # Decimated cells per mesh tile side [2, 256]
      max_cells: 256  # The mesh is decimated to at most this many cells per side [8, 4096]
    limits:
      max_tnt_mass_kg: 10000000.0  # Largest accepted charge, kg TNT [1e-06, 1e+12] (run time)
      max_explosions_per_s: 2.0  # Accepted explosions per second (token bucket) [0.01, 1000] (run time)
      max_edits_per_s: 20.0  # Accepted terrain edits per second (~/modify and terrain_edits, token bucket) [0.01, 1000] (run time)
      max_height_queries: 1000000  # Most points in one get_heights request [1, 1e+08] (run time)
      max_pose_jump_m: 50.0  # A kinematic pose further than this from the last is refused, m [0.001, 1e+09] (run time)
      max_body_speed_mps: 30.0  # A kinematic pose implying a faster motion teleports the body (no swept contact, counted as teleported.<name>), m/s [0.001, 1e+06] (run time)
      max_charge_depth_m: 5.0  # Deepest accepted charge below the local ground, m [0, 1e+06] (run time)
      max_future_stamp_s: 1.0  # A stamped pose or charge further ahead of the node clock than this is refused (as is a pose stamped before the last one; 0 stamps mean now), s [0, 1e+09] (run time)
      max_tf_age_s: 0.25  # A body's tf chain with no sample this close to the step time is stale (rejected.stale_tf; the body holds its last pose), s [0, 1e+06] (run time)
    traversability:
      max_slope_deg: 30.0  # Slope of the footprint's best-fit plane beyond which a cell is lethal, deg [0.1, 89.9] (run time)
      max_step_m: 0.1  # Height jump within the footprint, beyond its plane, beyond which a cell is lethal, m [0.001, 100] (run time)
      footprint_radius_m: 0.3  # Half-width of the square window slope, step and roughness are measured over, m [0.001, 100] (run time)
      period_s: 1.0  # Least time between traversability publications (only when the terrain changed); 0: off [0, 3600] (run time)
    persistence:
      directory: "~/.ros/terrain_deform"  # Maps are saved to and loaded from inside this directory only (~/save, ~/load, autosave)
      autosave_name: autosave  # Map directory the autosave writes, inside persistence.directory
      autosave_period_s: 0.0  # Seconds between background saves of the terrain; 0: off [0, 1e+06] (run time)
    bodies:
      names: [wheel]  # Names of the rigid bodies, each configured under bodies.<name>
      wheel:
        shape: sphere  # 'sphere' (radius), 'cylinder' (radius, width; axis along the body's y, as ROS wheels), 'box' (size) or 'bucket' (size; an open box, its mouth along the body's x: kinematic, it digs, holds and pours soil)
        radius: 0.3  # Radius of a sphere or cylinder, m [0.001, 10000]
        width: 0.2  # Width of a cylinder along its axis, m [0.001, 10000]
        size: [0.3, 0.2, 0.1]  # Edges of a box along the body's x, y, z, m
        mass: 45.0  # Mass, kg [1e-06, 1e+12]
        mode: dynamic  # 'kinematic' (pose from bodies/<name>/pose or tf) or 'dynamic' (integrated)
        frame: ""  # tf frame of the body. Kinematic: the frame it follows (e.g. rover/wheel_fl), looked up in the terrain frame through /tf and /tf_static each step ('': pose topics only). Dynamic: the frame its odometry names and the node broadcasts on /tf ('': the body's name)
        initial_position: [2.0, 6.4, 0.3]  # Initial position [x, y, z], m, terrain frame
        initial_velocity: [1.0, 0.0, 0.0]  # Initial velocity [vx, vy, vz], m/s
        restitution: 0.3  # Restitution of the contact (sets its damping) [0.01, 1]
        blast_exposure: 1.0  # Share of the blast impulse the body receives [0, 1]
        cutting: false  # A kinematic box that cuts (a blade): the soil above its lowest edge's path goes ahead of it as a pile, and it meets the earthmoving equation's draught (buckets always cut)
