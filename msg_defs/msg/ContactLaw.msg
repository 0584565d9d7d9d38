# The contact law a client integrates its body with until the next step (two-way coupling with
# a robot simulator). With x and v the body origin's position and velocity in the BodyContact's
# header frame, q = penetration_m - g . (x - position) is the body's penetration along the
# normal, g the normal less its part along the horizontal direction of velocity (travel along the
# body's motion meets as much ground ahead as it leaves behind; g = normal where velocity's
# horizontal part is below 1 mm/s). The normal force f(q) is elastic-plastic: from
# (penetration_m, force . normal) it rises along normal_stiffness (unloading and elastic
# loading) by yield_margin_n to the yield point (q_y, f_y), then along the soil's Bekker curve
# f_y ((q - q_y + L) / L)^loading_exponent, L = loading_exponent f_y / loading_stiffness, which
# leaves the yield point with slope loading_stiffness (a line of that slope where f_y is 0);
# below the deepest point the body has reached it falls back along normal_stiffness, and it is
# zero at q <= 0. Then
#
#   F(x, v) = force + (f(q) - force . normal) normal + damping (v - velocity)
#
# Each branch is a line or a hardening curve, so a client integrates it implicitly at any step
# (the curve along its tangent at the step's start), which is stable where
# integrating the wrench explicitly is not (the soil's stiffness over a wheel's mass is
# (100 rad/s)^2 and more). terrain_deform.core.contact_law.ContactCoupling implements it, with
# the deepest point; docs/MODEL.md gives the argument.

# The body's state the law is about: its origin and velocity at the step's end.
geometry_msgs/Point position
geometry_msgs/Vector3 velocity

# Contact force (N) and torque about the body origin (N m) at that state (the wrench of the
# BodyContact is the step's mean).
geometry_msgs/Vector3 force
geometry_msgs/Vector3 torque

# Unit contact normal, from the soil into the body (+z where the body does not touch).
geometry_msgs/Vector3 normal

# Metres along the normal: > 0 the normal force over normal_stiffness in contact, < 0 minus the
# clearance under the body where it does not touch.
float64 penetration_m

# Along the normal: the soil's elastic (unloading) stiffness, N/m; its damping, N s/m; its
# stiffness once it yields, N/m; the force it adds elastically before it yields, N (all >= 0).
float64 normal_stiffness_n_per_m
float64 normal_damping_n_s_per_m
float64 loading_stiffness_n_per_m
float64 yield_margin_n

# The exponent of the loading curve: the shape's Bekker load in its sinkage, k z^n over a flat
# face (n), a wheel on its rim (n + 1/2), a ball (n + 1); 1 is a line.
float64 loading_exponent

# dF/dx of the elastic contact (N/m) and dF/dv (N s/m, the shear's included), 3 x 3 row-major.
float64[9] stiffness
float64[9] damping
