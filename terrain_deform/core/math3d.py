"""Quaternions and rotations, once for the whole package: unit quaternions (w, x, y, z), their
product, rotation of vectors, the rotation matrix, slerp and the angular velocity between two
orientations. numpy and math only; `rotation` is written so that numba compiles it unchanged
(shapes.rotation is its compiled twin, for the kernels)."""
from __future__ import annotations

import math

import numpy as np

MIN_QUATERNION_NORM = 1e-6  # shorter than this, a quaternion is taken for an unset (zero) one


def rotation(q):
    """Rotation matrix (body to world: the body axes as columns) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    r = np.empty((3, 3))
    r[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    r[0, 1] = 2.0 * (x * y - w * z)
    r[0, 2] = 2.0 * (x * z + w * y)
    r[1, 0] = 2.0 * (x * y + w * z)
    r[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    r[1, 2] = 2.0 * (y * z - w * x)
    r[2, 0] = 2.0 * (x * z - w * y)
    r[2, 1] = 2.0 * (y * z + w * x)
    r[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return r


def unit_quaternion(q) -> np.ndarray:
    """q (w, x, y, z) scaled to unit length; ValueError when it is not finite or about zero.

    The norm is taken of q / max|q_i|, so components near 1e308 do not overflow it to inf (which
    would normalise to the zero quaternion) and denormals do not underflow it to 0. In floats,
    not numpy: a pose a body and a step costs a microsecond, not ten."""
    try:
        w, x, y, z = (float(c) for c in q)
    except (TypeError, ValueError):
        raise ValueError("orientation must be four finite numbers (w, x, y, z)") from None
    if not (math.isfinite(w) and math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError("orientation must be four finite numbers (w, x, y, z)")
    scale = max(abs(w), abs(x), abs(y), abs(z))
    if scale == 0.0:
        raise ValueError("orientation is the zero quaternion")
    w, x, y, z = w / scale, x / scale, y / scale, z / scale
    length = math.sqrt(w * w + x * x + y * y + z * z)  # in [1, 2]
    if scale * length < MIN_QUATERNION_NORM:  # the product may be inf: that is long enough
        raise ValueError(f"orientation quaternion has length {scale * length:.3g}, about zero")
    return np.array((w / length, x / length, y / length, z / length))


def finite_vector3(values, what: str) -> tuple[float, float, float]:
    """values as three floats; ValueError naming `what` when they are not three finite numbers."""
    try:
        a, b, c = (float(v) for v in values)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be three finite numbers") from None
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        raise ValueError(f"{what} must be three finite numbers")
    return a, b, c


def quaternion_product(a, b) -> tuple:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def conjugate(q) -> tuple:
    w, x, y, z = q
    return (w, -x, -y, -z)


def rotate(q, v) -> tuple:
    """R(q) v, as v + 2 w (u x v) + 2 u x (u x v)."""
    w, ux, uy, uz = q
    vx, vy, vz = v
    tx = 2.0 * (uy * vz - uz * vy)
    ty = 2.0 * (uz * vx - ux * vz)
    tz = 2.0 * (ux * vy - uy * vx)
    return (vx + w * tx + uy * tz - uz * ty,
            vy + w * ty + uz * tx - ux * tz,
            vz + w * tz + ux * ty - uy * tx)


def slerp(a, b, s: float) -> tuple:
    dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
    if dot < 0.0:  # the shorter way round
        b, dot = tuple(-c for c in b), -dot
    if dot > 0.9995:  # nearly equal: linear, renormalised
        q = [ca + s * (cb - ca) for ca, cb in zip(a, b)]
        norm = math.sqrt(sum(c * c for c in q))
        return tuple(c / norm for c in q)
    theta = math.acos(dot)
    wa, wb = math.sin((1.0 - s) * theta), math.sin(s * theta)
    st = math.sin(theta)
    return tuple((wa * ca + wb * cb) / st for ca, cb in zip(a, b))


def angular_velocity(q_from, q_to, dt: float) -> np.ndarray:
    """The constant angular velocity (rad/s, in the frame both orientations are given in) that
    turns q_from into q_to in dt seconds, the short way round."""
    delta = quaternion_product(q_to, conjugate(q_from))
    if delta[0] < 0.0:
        delta = tuple(-c for c in delta)
    s = math.sqrt(delta[1] * delta[1] + delta[2] * delta[2] + delta[3] * delta[3])
    if s < 1e-12:
        return np.zeros(3)
    angle = 2.0 * math.atan2(s, delta[0])
    return np.array(delta[1:]) / s * (angle / dt)
