# A TNT-equivalent point charge detonating at a position in the terrain frame.
#
# header.frame_id must name the terrain frame (the node's `frame_id` parameter);
# header.stamp is the detonation time (zero: detonate on receipt).

std_msgs/Header header

# Centre of the charge, metres, in header.frame_id. z may lie above the ground
# (an air burst makes a smaller crater, or none) or slightly below it.
geometry_msgs/Point position

# TNT-equivalent mass of the charge, kg. Must be > 0. The model's reference
# unit is one metric ton: N tons = tnt_mass_kg / 1000.
float64 tnt_mass_kg
