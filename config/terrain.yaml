# terrain_node parameters. Run: ros2 run terrain_deform terrain_node --ros-args --params-file config/terrain.yaml
# Units are SI; positions are in the terrain frame (ENU).
terrain_deform:
  ros__parameters:
    frame_id: map                 # terrain frame; messages in any other frame are rejected
    grid:
      size_x: 256                 # columns (nodes along +x)
      size_y: 256                 # rows (nodes along +y)
      resolution: 0.05            # m between nodes; 256 x 0.05 = a 12.8 m square
      origin_x: 0.0               # corner of cell (0, 0), m
      origin_y: 0.0
      initial_surface: flat       # flat | hills | path to .npy or 16-bit .png
      height_scale: 1.0           # m per unit of a height file
      hills_amplitude: 0.3        # m, for 'hills'
    material: sand                # mud | sand | wheat_field | asphalt (docs/MODEL.md)
    # material_constants:         # optional overrides of the preset, SI units
    #   bearing_capacity: 20000.0
    optimise: true                # bond lists rebuilt only when particles change, lazy BVH refits
    step_rate_hz: 60.0            # steps per second, each 1/step_rate_hz of sim time
    heightmap_rate_hz: 5.0        # most heightmap publications per second (only on change)
    mesh_rate_hz: 2.0             # most mesh publications per second (changed tiles only)
    diagnostics_rate_hz: 1.0
    mesh:
      tile_cells: 32              # decimated cells per marker tile side
      max_cells: 256              # mesh decimated to at most this many cells per side
    bodies:
      names: [wheel]
      wheel:
        mode: dynamic             # dynamic: integrated here; kinematic: follows bodies/wheel/pose
        radius: 0.3               # m
        mass: 45.0                # kg
        initial_position: [2.0, 6.4, 0.3]
        initial_velocity: [1.0, 0.0, 0.0]
        restitution: 0.3
        blast_exposure: 1.0       # share of a blast impulse the body feels
    limits:
      max_tnt_mass_kg: 10000000.0 # 10 kt
      max_explosions_per_s: 2.0
      max_height_queries: 1000000
      max_pose_jump_m: 50.0
      max_body_speed_mps: 30.0 # a pose implying more teleports the body: no swept contact
      max_charge_depth_m: 5.0
      max_future_stamp_s: 1.0     # stamped inputs further ahead of the node clock are refused
    persistence:
      directory: ~/.ros/terrain_deform  # ~/save, ~/load and the autosave stay inside it
      autosave_name: autosave     # map directory the autosave writes
      autosave_period_s: 0.0      # seconds between background saves; 0: off
