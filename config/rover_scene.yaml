# `make demo-rover`: a four-wheel rover (terrain_deform/rover_client.py) drives through a crater's
# rim on sand. The wheels are kinematic cylinders whose poses come from the client's tf tree
# (map -> odom -> rover/base_link -> rover/wheel_XX); the client integrates the chassis on the
# wrenches this node returns. 8 m x 4 m at 2 cm.
/**:  # every node name and namespace: a key naming the node would not match under a namespace
  ros__parameters:
    frame_id: map
    material: sand
    step_rate_hz: 60.0
    heightmap_rate_hz: 10.0       # the client follows the ground ahead of each wheel on these
    heightmap_full_period_s: 1.0
    mesh_rate_hz: 1.0             # for Foxglove (recorded): changed tiles only
    diagnostics_rate_hz: 1.0
    # The client publishes each wheel pose as soon as it has the last step's wrenches, one pose
    # per step: the newest sample is the one for the next step, so it is taken as it is rather
    # than interpolated from the past.
    tf_lookup_delay_s: 0.0
    grid:
      size_x: 400
      size_y: 200
      resolution: 0.02
      initial_surface: flat
    mesh:
      tile_cells: 50
      max_cells: 200
    traversability:
      max_slope_deg: 30.0
      max_step_m: 0.1
      footprint_radius_m: 0.3     # about the rover's half-track
      period_s: 1.0
    limits:
      max_tnt_mass_kg: 100.0
      max_explosions_per_s: 1.0
      max_tf_age_s: 0.25
    bodies:
      names: [wheel_fl, wheel_fr, wheel_rl, wheel_rr]
      # Hubs at the client's start: chassis at (0.8, 2.4), wheelbase 0.6 m, track 0.5 m, each
      # wheel's rim on the sand (the client sinks them to Bekker's sinkage at once).
      wheel_fl:
        shape: cylinder
        radius: 0.15
        width: 0.10
        mass: 2.0
        mode: kinematic
        frame: rover/wheel_fl
        initial_position: [1.1, 2.65, 0.15]
        blast_exposure: 0.0
      wheel_fr:
        shape: cylinder
        radius: 0.15
        width: 0.10
        mass: 2.0
        mode: kinematic
        frame: rover/wheel_fr
        initial_position: [1.1, 2.15, 0.15]
        blast_exposure: 0.0
      wheel_rl:
        shape: cylinder
        radius: 0.15
        width: 0.10
        mass: 2.0
        mode: kinematic
        frame: rover/wheel_rl
        initial_position: [0.5, 2.65, 0.15]
        blast_exposure: 0.0
      wheel_rr:
        shape: cylinder
        radius: 0.15
        width: 0.10
        mass: 2.0
        mode: kinematic
        frame: rover/wheel_rr
        initial_position: [0.5, 2.15, 0.15]
        blast_exposure: 0.0
