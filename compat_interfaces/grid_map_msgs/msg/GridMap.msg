# Stamp and frame of the map.
std_msgs/Header header

# Geometry of the map.
GridMapInfo info

# Names of the layers, one per entry of `data`.
string[] layers

# Optional: the layers that must hold a valid value for a cell to count as valid.
string[] basic_layers

# One matrix per layer.
std_msgs/Float32MultiArray[] data

# Index of the first row in the circular buffer (0 by default).
uint16 outer_start_index

# Index of the first column in the circular buffer (0 by default).
uint16 inner_start_index
