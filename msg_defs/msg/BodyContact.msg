# Contact state of one rigid body with the terrain, in the terrain frame.

# header.frame_id is the terrain frame; header.stamp the simulation time of the step.
std_msgs/Header header

# Name of the body as listed in the node's `bodies.names` parameter.
string body

# True while the body touches the terrain.
bool in_contact

# Centroid of the contact patch, metres, in header.frame_id.
geometry_msgs/Point contact_point

# Depth of the body's lowest point below the terrain's static surface under the body's
# origin, metres (>= 0).
float64 sinkage_m

# Plan area of the soil pressing on the body, square metres (>= 0): the contact patch.
float64 contact_area_m2

# What the terrain exerts on the body: force in N, torque in N*m about the body
# origin, both in header.frame_id.
geometry_msgs/Wrench wrench
