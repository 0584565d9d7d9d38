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

# Vertical (+z of header.frame_id) part of the contact force: the load the soil carries the
# body with, N (>= 0).
float64 normal_load_n

# Wheel terms: for cylinder bodies (axle along the body's y axis, as ROS wheels), NaN for other
# shapes. The heading is the horizontal direction the wheel rolls to when it spins positively
# about its axle (axle x up: +x for an axle along +y). v is the body's velocity along the
# heading, w its angular velocity about the axle (> 0 rolls it forward), r its radius.

# Slip ratio (r w - v) / max(|r w|, |v|), dimensionless: > 0 driven (the rim is faster than the
# ground; 1: spinning in place), < 0 braked (-1: locked), 0 rolling freely or standing. Wong's
# i = 1 - v / (r w) when driven, r w / v - 1 when braked. In [-1, 1] while rim and ground move the
# same way; up to +-2 when they move opposite ways (spinning forward while sliding back: > 1).
float64 slip_ratio

# Slip angle, rad, in [-pi/2, pi/2]: atan2(lateral velocity, |v|), > 0 when the wheel moves to
# the left of its heading.
float64 slip_angle_rad

# Drawbar pull, N: the contact force along the heading (> 0 pushes the wheel forward, the net
# traction; < 0 the soil holds it back).
float64 drawbar_pull_n

# Rolling-resistance torque, N*m: the soil's torque about the axle against the wheel's spin
# (> 0 resists it): what a drive must supply to keep the wheel turning.
float64 rolling_resistance_torque_nm

# The v and w the slip was computed from: m/s along the heading, rad/s about the axle.
float64 forward_speed_mps
float64 wheel_spin_rad_s

# Cutting bodies (a blade, a bucket; NaN for the others, and for a blade on a step it stands):
# the depth of ground it cut below its lowest edge, m; the surcharge the pile ahead puts on the
# failure wedge, Pa; the earthmoving equation's draught against its travel, N (in the wrench).
float64 cut_depth_m
float64 surcharge_pa
float64 draught_n

# A bucket's load: the volume of soil it holds, m^3, and its mass, kg (its weight is in the
# wrench); 0 for a blade, NaN where the fields above are.
float64 load_volume_m3
float64 load_mass_kg

# The contact law about the body's state at the step's end, for a client that integrates the body
# (two-way coupling with a robot simulator).
ContactLaw law
