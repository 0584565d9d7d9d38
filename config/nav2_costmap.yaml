# nav2 costmap settings that read terrain_node's terrain/traversability (nav_msgs/OccupancyGrid,
# costs 0-100, latched) through the static layer with its gradient intact. Merge into your nav2
# parameters file. nav2's defaults (trinary_costmap: true) turn every cost from 1 to 99 into
# FREE_SPACE; with trinary_costmap false the static layer maps a cost v below
# lethal_cost_threshold to v / 100 * 254 (nav2_costmap_2d StaticLayer::interpretValue), and 100
# to LETHAL_OBSTACLE. test/test_consumers.py applies that mapping to these values.
global_costmap:
  global_costmap:
    ros__parameters:
      global_frame: map  # terrain_node's frame_id
      robot_base_frame: base_link
      resolution: 0.05  # match grid.resolution, or the layer resamples
      track_unknown_space: true
      trinary_costmap: false  # keep 1-99
      lethal_cost_threshold: 100  # the node's lethal cost
      unknown_cost_value: 255
      plugins: ["terrain_layer", "inflation_layer"]
      terrain_layer:
        plugin: "nav2_costmap_2d::StaticLayer"
        map_topic: /terrain/traversability  # with the node's namespace, if it has one
        map_subscribe_transient_local: true  # the node latches the costmap
        subscribe_to_updates: false  # the node republishes the whole costmap when it changes
      inflation_layer:
        plugin: "nav2_costmap_2d::InflationLayer"
        inflation_radius: 0.5
        cost_scaling_factor: 3.0
