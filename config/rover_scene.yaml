# `make demo-rover`: a four-wheel rover drives through a crater's rim on sand. The client
# (terrain_deform/apps/rover_client.py) runs the rover in MuJoCo and owns /clock; the wheels are
# kinematic cylinders on their pose topics, and this node steps in lockstep with the client
# (each step waits for the wheels' poses at its time). 8 m x 4 m at 2 cm.
/**:  # every node name and namespace: a key naming the node would not match under a namespace
  ros__parameters:
    frame_id: map
    use_sim_time: true
    lockstep: true
    material: sand
    step_rate_hz: 60.0
    heightmap_rate_hz: 10.0       # the client's MuJoCo hfield follows the terrain on these
    heightmap_full_period_s: 1.0
    mesh_rate_hz: 1.0             # for Foxglove (recorded): changed tiles only
    diagnostics_rate_hz: 1.0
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
    bodies:
      names: [wheel_fl, wheel_fr, wheel_rl, wheel_rr]
      # Hubs at the client's start (bridges/rover_model.py): chassis at (0.8, 2.4), wheelbase and
      # track 0.6 m, each wheel's rim on the sand.
      wheel_fl:
        shape: cylinder
        radius: 0.15
        width: 0.10
        mass: 5.0
        mode: kinematic
        initial_position: [1.1, 2.7, 0.15]
        blast_exposure: 0.0
      wheel_fr:
        shape: cylinder
        radius: 0.15
        width: 0.10
        mass: 5.0
        mode: kinematic
        initial_position: [1.1, 2.1, 0.15]
        blast_exposure: 0.0
      wheel_rl:
        shape: cylinder
        radius: 0.15
        width: 0.10
        mass: 5.0
        mode: kinematic
        initial_position: [0.5, 2.7, 0.15]
        blast_exposure: 0.0
      wheel_rr:
        shape: cylinder
        radius: 0.15
        width: 0.10
        mass: 5.0
        mode: kinematic
        initial_position: [0.5, 2.1, 0.15]
        blast_exposure: 0.0
