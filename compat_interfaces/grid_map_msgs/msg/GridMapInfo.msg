# Cell size [m/cell].
float64 resolution

# Extent along x [m].
float64 length_x

# Extent along y [m].
float64 length_y

# Pose of the map centre in the header's frame [m].
geometry_msgs/Pose pose
