"""Rigid body shapes as seen from the soil: a vertical ray through a plan point against a body.

The soil columns are vertical, so each contact sample asks where the vertical line through it
enters and leaves the body. All shapes are convex, so that is one interval [z_in, z_out], found
in the body frame: the ray (q_x, q_y, t) becomes a + t d with a = R^T ((q_x, q_y, 0) - c) and
d = R^T e_z (the third row of R). Its outward normal at z_in comes back in the world frame.
"""
import math

import numpy as np
from numba import njit

from . import math3d
from .types import BodyShape

# The kernels' ints of the shapes (types.BodyShape). dims: a sphere's radius; a cylinder's
# radius and half-width (axis along the body's y, the ROS wheel convention); a box's half-extents.
SPHERE = int(BodyShape.SPHERE)
CYLINDER = int(BodyShape.CYLINDER)
BOX = int(BodyShape.BOX)


# The kernels' rotation matrix: math3d.rotation, compiled.
rotation = njit(cache=True, inline="always")(math3d.rotation)


@njit(cache=True, inline="always")
def _slab(a, d, half):
    """Interval of t with |a + t d| <= half: (lo, hi); lo > hi when empty."""
    if abs(d) < 1e-12:
        if abs(a) <= half:
            return -np.inf, np.inf
        return np.inf, -np.inf
    t1 = (-half - a) / d
    t2 = (half - a) / d
    return min(t1, t2), max(t1, t2)


@njit(cache=True, inline="always")
def vertical_ray(kind, dims, r, cx, cy, cz, qx, qy):
    """(z_in, z_out, n_x, n_y, n_z): where the vertical line through (qx, qy) enters and leaves
    the body (z_in > z_out: it misses), and the body's outward unit normal (world) at z_in."""
    ex = qx - cx
    ey = qy - cy
    if kind == SPHERE:
        radius = dims[0]
        rho2 = ex * ex + ey * ey
        if rho2 >= radius * radius:
            return np.inf, -np.inf, 0.0, 0.0, -1.0
        half = math.sqrt(radius * radius - rho2)
        return cz - half, cz + half, ex / radius, ey / radius, -half / radius
    # Body frame: a = R^T (e - c_z e_z), d = R^T e_z.
    a0 = r[0, 0] * ex + r[1, 0] * ey - r[2, 0] * cz
    a1 = r[0, 1] * ex + r[1, 1] * ey - r[2, 1] * cz
    a2 = r[0, 2] * ex + r[1, 2] * ey - r[2, 2] * cz
    d0 = r[2, 0]
    d1 = r[2, 1]
    d2 = r[2, 2]
    # Body-frame outward normal at the entry.
    m0 = 0.0
    m1 = 0.0
    m2 = 0.0
    if kind == BOX:
        lo, hi = _slab(a0, d0, dims[0])
        t_in, t_out, axis = lo, hi, 0
        lo, hi = _slab(a1, d1, dims[1])
        if lo > t_in:
            t_in, axis = lo, 1
        t_out = min(t_out, hi)
        lo, hi = _slab(a2, d2, dims[2])
        if lo > t_in:
            t_in, axis = lo, 2
        t_out = min(t_out, hi)
        if t_in > t_out:
            return np.inf, -np.inf, 0.0, 0.0, -1.0
        if axis == 0:
            m0 = -1.0 if d0 > 0.0 else 1.0
        elif axis == 1:
            m1 = -1.0 if d1 > 0.0 else 1.0
        else:
            m2 = -1.0 if d2 > 0.0 else 1.0
    else:
        radius = dims[0]
        qa = d0 * d0 + d2 * d2
        if qa < 1e-12:  # axis vertical: the ray runs along it
            if a0 * a0 + a2 * a2 > radius * radius:
                return np.inf, -np.inf, 0.0, 0.0, -1.0
            t_in, t_out = -np.inf, np.inf
        else:
            qb = a0 * d0 + a2 * d2
            qc = a0 * a0 + a2 * a2 - radius * radius
            disc = qb * qb - qa * qc
            if disc < 0.0:
                return np.inf, -np.inf, 0.0, 0.0, -1.0
            root = math.sqrt(disc)
            t_in = (-qb - root) / qa
            t_out = (-qb + root) / qa
        lo, hi = _slab(a1, d1, dims[1])
        on_cap = lo > t_in
        if on_cap:
            t_in = lo
        t_out = min(t_out, hi)
        if t_in > t_out:
            return np.inf, -np.inf, 0.0, 0.0, -1.0
        if on_cap:
            m1 = -1.0 if d1 > 0.0 else 1.0
        else:
            m0 = (a0 + t_in * d0) / radius
            m2 = (a2 + t_in * d2) / radius
    # World coordinates: z of the point is t (the ray starts at z = 0); normal n = R m.
    nx = r[0, 0] * m0 + r[0, 1] * m1 + r[0, 2] * m2
    ny = r[1, 0] * m0 + r[1, 1] * m1 + r[1, 2] * m2
    nz = r[2, 0] * m0 + r[2, 1] * m1 + r[2, 2] * m2
    return t_in, t_out, nx, ny, nz


@njit(cache=True)
def lowest_point(kind, dims, r, cz):
    """z of the body's lowest point."""
    if kind == SPHERE:
        return cz - dims[0]
    if kind == BOX:
        return cz - abs(r[2, 0]) * dims[0] - abs(r[2, 1]) * dims[1] - abs(r[2, 2]) * dims[2]
    u_z = r[2, 1]  # the cylinder axis (body y) in the world, its z component
    return cz - dims[1] * abs(u_z) - dims[0] * math.sqrt(max(0.0, 1.0 - u_z * u_z))


@njit(cache=True)
def lowest_points_over(shape, dims, quat, pos, heights, origin_x, origin_y, resolution):
    """Each body's lowest point (z) and the heights grid under its origin (bilinear as
    grid.bilinear_heights, NaN off the grid): a step's report for every body in one call."""
    n = pos.shape[0]
    lowest = np.empty(n)
    ground = np.empty(n)
    size_y, size_x = heights.shape
    for b in range(n):
        lowest[b] = lowest_point(shape[b], dims[b], rotation(quat[b]), pos[b, 2])
        fx = (pos[b, 0] - origin_x) / resolution - 0.5
        fy = (pos[b, 1] - origin_y) / resolution - 0.5
        if not (math.isfinite(fx) and math.isfinite(fy) and -0.5 <= fx <= size_x - 0.5
                and -0.5 <= fy <= size_y - 0.5):
            ground[b] = np.nan
            continue
        fx = min(max(fx, 0.0), size_x - 1.0)
        fy = min(max(fy, 0.0), size_y - 1.0)
        c0 = min(int(fx), size_x - 2)
        r0 = min(int(fy), size_y - 2)
        tx = fx - c0
        ty = fy - r0
        h00 = np.float64(heights[r0, c0])
        h01 = np.float64(heights[r0, c0 + 1])
        h10 = np.float64(heights[r0 + 1, c0])
        h11 = np.float64(heights[r0 + 1, c0 + 1])
        ground[b] = (1 - ty) * ((1 - tx) * h00 + tx * h01) + ty * ((1 - tx) * h10 + tx * h11)
    return lowest, ground


@njit(cache=True)
def world_half_extents(shape, dims, quat):
    """(B, 3) half-extents along the world axes of each body's bounding box (its shape as
    oriented now): a sphere's radius; a cylinder of radius r and half-width b along its axis u,
    b |u_a| + r sqrt(1 - u_a^2); a box, sum_k |R_ak| h_k. A wheel's box is then its own width
    across, not its bounding sphere's."""
    out = np.empty((shape.shape[0], 3))
    for b in range(shape.shape[0]):
        r = rotation(quat[b])
        for a in range(3):
            if shape[b] == CYLINDER:
                u = abs(r[a, 1])  # the body's y, a cylinder's axle, along world axis a
                out[b, a] = dims[b, 1] * u + dims[b, 0] * math.sqrt(max(1.0 - u * u, 0.0))
            elif shape[b] == BOX:
                out[b, a] = abs(r[a, 0]) * dims[b, 0] + abs(r[a, 1]) * dims[b, 1] + abs(r[a, 2]) * dims[b, 2]
            else:
                out[b, a] = dims[b, 0]
    return out
