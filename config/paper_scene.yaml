# The paper's §4 scene (docs/MODEL.md): 2808 triangles (37 x 40 nodes at 8 m), a 45 kg sphere of
# 7.5 m radius rolling at 14 m/s. The 5000 t bomb is not a body here: a client drops it and sends
# the explosion on `explosions` when it reaches the ground (make demo does exactly that).
/**:  # every node name and namespace: a key naming the node would not match under a namespace
  ros__parameters:
    frame_id: map
    grid:
      size_x: 37
      size_y: 40
      resolution: 8.0
      initial_surface: flat
    material: paper               # the paper's 1 kg particles, e0 = 300 J, m = 2, n = 4
    particle_mass: 1.0            # kg, as in the paper
    step_rate_hz: 60.0            # the paper's 1/60 s step
    heightmap_rate_hz: 10.0
    mesh_rate_hz: 2.0
    mesh:
      tile_cells: 32
      max_cells: 256
    bodies:
      names: [sphere]
      sphere:
        mode: dynamic
        radius: 7.5               # the paper's "75 m" read as 7.5 m: see docs/MODEL.md
        mass: 45.0
        initial_position: [30.0, 110.0, 7.5]
        initial_velocity: [14.0, 0.0, 0.0]
        restitution: 0.3
        blast_exposure: 0.0       # the paper: no forces but gravity act on the objects
    limits:
      max_tnt_mass_kg: 10000000.0
      max_explosions_per_s: 2.0
      max_height_queries: 1000000
      max_pose_jump_m: 50.0
      max_body_speed_mps: 30.0
      max_charge_depth_m: 5.0
