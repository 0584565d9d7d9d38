"""numba kernels of the surface particle system: forces, contact and the substep loops.

Everything here works on flat structure-of-arrays state owned by TerrainSimulator. The
substep loops run inside compiled code (stable steps are a fraction of a millisecond) and return
early when a particle has moved far enough to invalidate the neighbour list (see neighbors.py).

Per particle i (free particles only; pinned ones stand for the static terrain):
    m a = gravity + support + sum_j (bond_ij + viscous_ij) - gamma v + blast + contact
bond_ij: eq. 6 (Lennard-Jones) or eq. 1 (mass-spring) with the rest length taken from the two
particles' rest anchors (home x, home y, rest height); viscous_ij: eq. 2; -gamma v: eq. 3.
support: elastic-perfectly-plastic soil column, min(max(m g + k_s (z_rest - z), 0), F_yield).
"""
import math

import numpy as np
from numba import njit, prange

BOND_LENNARD_JONES = 0
BOND_MASS_SPRING = 1

MAX_SPEED = 2000.0  # m/s; bounds every velocity so that no input can produce inf
MIN_DISTANCE_RATIO = 0.25  # r >= r0/4 in the bond law: finite force under any overlap

# Contact feature weights: a vertex belongs to six triangles of the grid, an edge to two.
VERTEX_WEIGHT = 1.0 / 6.0
EDGE_WEIGHT = 0.5


@njit(cache=True, inline="always")
def _ipow(x, k):
    result = 1.0
    for _ in range(k):
        result *= x
    return result


@njit(cache=True)
def lj_potential(r, r0, e0, m, n):
    """Eq. 6: Phi(r) = -e0/(m-n) (m (r0/r)^n - n (r0/r)^m)."""
    x = r0 / r
    return -e0 / (m - n) * (m * _ipow(x, n) - n * _ipow(x, m))


@njit(cache=True)
def lj_dphi_dr(r, r0, e0, m, n):
    """dPhi/dr = e0 m n / ((m - n) r) (x^n - x^m), x = r0/r."""
    x = r0 / r
    return e0 * m * n / ((m - n) * r) * (_ipow(x, n) - _ipow(x, m))


@njit(cache=True, inline="always")
def _bond_force_scalar(r, r0, e0_scale, m, n, model):
    """Magnitude f such that F_i = f * (p_i - p_j)/r (positive = repulsive)."""
    r_eff = max(r, MIN_DISTANCE_RATIO * r0)
    if model == BOND_MASS_SPRING:
        # Eq. 1 with the stiffness of eq. 6 at rest, k = e0 m n / r0^2 = e0_scale m n.
        return -e0_scale * m * n * (r_eff - r0)
    # Eq. 6 with e0 = e0_scale * r0^2 (resolution-independent stiffness).
    e0 = e0_scale * r0 * r0
    return -lj_dphi_dr(r_eff, r0, e0, m, n)


def _particle_forces(pos, vel, mass, free, home_xy, z_rest, normal_nbr, nbr_start, nbr_idx,
                    gravity, support_k, yield_force, gamma, bond_damping, e0_scale, lj_m, lj_n,
                    bond_model, cutoff, area, blast_on, charge, p_total, r_epi, kappa, gamma_blast,
                    blast_reach, p_cap, out_force, out_damping):
    """All particle forces except body contact and global damping, into out_force (N); the
    global damping coefficient gamma of eq. 3 (N s/m) into out_damping, for the integrator to
    apply (implicitly in Euler steps). Pinned particles get zero."""
    n_particles = pos.shape[0]
    for i in prange(n_particles):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        if free[i]:
            m_i = mass[i]
            fz -= m_i * gravity
            # Soil support: elastic up to the bearing force, never pulling down.
            s = m_i * gravity + support_k * (z_rest[i] - pos[i, 2])
            if s < 0.0:
                s = 0.0
            if s > yield_force:
                s = yield_force
            fz += s
            ax = home_xy[i, 0]
            ay = home_xy[i, 1]
            az = z_rest[i]
            for k in range(nbr_start[i], nbr_start[i + 1]):
                j = nbr_idx[k]
                dx = pos[i, 0] - pos[j, 0]
                dy = pos[i, 1] - pos[j, 1]
                dz = pos[i, 2] - pos[j, 2]
                r = math.sqrt(dx * dx + dy * dy + dz * dz)
                if r >= cutoff or r < 1e-12:
                    continue
                bx = ax - home_xy[j, 0]
                by = ay - home_xy[j, 1]
                bz = az - z_rest[j]
                r0 = math.sqrt(bx * bx + by * by + bz * bz)
                if r0 < 1e-12:
                    continue
                f = _bond_force_scalar(r, r0, e0_scale, lj_m, lj_n, bond_model) / r
                fx += f * dx
                fy += f * dy
                fz += f * dz
                # Eq. 2: viscous damping towards the neighbour's velocity.
                fx += bond_damping * (vel[j, 0] - vel[i, 0])
                fy += bond_damping * (vel[j, 1] - vel[i, 1])
                fz += bond_damping * (vel[j, 2] - vel[i, 2])
            g = gamma
            if blast_on:
                rx = pos[i, 0] - charge[0]
                ry = pos[i, 1] - charge[1]
                rz = pos[i, 2] - charge[2]
                x_eff = math.sqrt(rx * rx + ry * ry + kappa * kappa * rz * rz)
                p = p_total
                if x_eff > r_epi:
                    ratio = r_epi / x_eff
                    p = p_total * ratio * ratio * ratio
                if p > p_cap:
                    p = p_cap
                # Pressure acts along the inward surface normal (eq. 7, eq. 14).
                il = normal_nbr[i, 0]
                ir = normal_nbr[i, 1]
                idn = normal_nbr[i, 2]
                iup = normal_nbr[i, 3]
                ux = pos[ir, 0] - pos[il, 0]
                uy = pos[ir, 1] - pos[il, 1]
                uz = pos[ir, 2] - pos[il, 2]
                wx = pos[iup, 0] - pos[idn, 0]
                wy = pos[iup, 1] - pos[idn, 1]
                wz = pos[iup, 2] - pos[idn, 2]
                nx = uy * wz - uz * wy
                ny = uz * wx - ux * wz
                nz = ux * wy - uy * wx
                nn = math.sqrt(nx * nx + ny * ny + nz * nz)
                if nn > 1e-12 and nz > 0.0:
                    scale = -p * area / nn
                    fx += scale * nx
                    fy += scale * ny
                    fz += scale * nz
                else:
                    fz -= p * area
                # Soil inside the blast's reach flows plastically: its damping is the blast's
                # (critical for the approach to the yield surface), not the elastic support's.
                if x_eff < blast_reach:
                    g = gamma_blast
            out_damping[i] = g
        else:
            out_damping[i] = 0.0
        out_force[i, 0] = fx
        out_force[i, 1] = fy
        out_force[i, 2] = fz


# The same kernel twice: threads pay off for blasts (10^5 particles), not for the few hundred
# particles under a wheel, where launching them costs more than the loop.
particle_forces = njit(parallel=True, cache=True)(_particle_forces)
particle_forces_serial = njit(cache=True)(_particle_forces)
PARALLEL_MIN_PARTICLES = 4000


@njit(cache=True)
def closest_point_triangle(p, a, b, c):
    """Closest point of triangle abc to p (Ericson, Real-Time Collision Detection, 5.1.5).

    Returns (q, u, v, w, feature): barycentrics of q and 0 = face, 1 = edge, 2 = vertex.
    """
    abx = b[0] - a[0]; aby = b[1] - a[1]; abz = b[2] - a[2]
    acx = c[0] - a[0]; acy = c[1] - a[1]; acz = c[2] - a[2]
    apx = p[0] - a[0]; apy = p[1] - a[1]; apz = p[2] - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return 1.0, 0.0, 0.0, 2
    bpx = p[0] - b[0]; bpy = p[1] - b[1]; bpz = p[2] - b[2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return 0.0, 1.0, 0.0, 2
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return 1.0 - v, v, 0.0, 1
    cpx = p[0] - c[0]; cpy = p[1] - c[1]; cpz = p[2] - c[2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return 0.0, 0.0, 1.0, 2
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return 1.0 - w, 0.0, w, 1
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return 0.0, 1.0 - w, w, 1
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return 1.0 - v - w, v, w, 0


@njit(cache=True)
def body_contacts(pos, vel, mass, cand_tri, cand_body, body_pos, body_vel, body_omega, body_radius,
                  body_mass, contact_k, contact_damping_ratio, friction, friction_slip_speed,
                  part_force, body_force, body_torque, body_patch, touched):
    """Sphere-triangle penalty contact; adds reactions to part_force and loads to body arrays.

    Each candidate triangle contributes k_t * delta along the normal from its closest point, with
    weight 1 (face), 1/2 (edge) or 1/6 (vertex), so a feature shared by several triangles counts
    once. Friction is regularised Coulomb, bounded by mu times the normal force.
    body_patch[b] accumulates (sum f_n q, sum f_n) for the contact centroid.
    """
    p = np.empty(3)
    a = np.empty(3)
    b = np.empty(3)
    c = np.empty(3)
    for t in range(cand_tri.shape[0]):
        ib = cand_body[t]
        i0 = cand_tri[t, 0]
        i1 = cand_tri[t, 1]
        i2 = cand_tri[t, 2]
        for d in range(3):
            p[d] = body_pos[ib, d]
            a[d] = pos[i0, d]
            b[d] = pos[i1, d]
            c[d] = pos[i2, d]
        u, v, w, feature = closest_point_triangle(p, a, b, c)
        qx = u * a[0] + v * b[0] + w * c[0]
        qy = u * a[1] + v * b[1] + w * c[1]
        qz = u * a[2] + v * b[2] + w * c[2]
        nx = p[0] - qx
        ny = p[1] - qy
        nz = p[2] - qz
        dist = math.sqrt(nx * nx + ny * ny + nz * nz)
        radius = body_radius[ib]
        if dist >= radius:
            continue
        if dist < 1e-9:
            nx = 0.0
            ny = 0.0
            nz = 1.0
        else:
            nx /= dist
            ny /= dist
            nz /= dist
        weight = 1.0
        if feature == 1:
            weight = EDGE_WEIGHT
        elif feature == 2:
            weight = VERTEX_WEIGHT
        k = contact_k * weight
        delta = radius - dist
        # Velocity of the body's surface point relative to the terrain point.
        rx = qx - p[0]
        ry = qy - p[1]
        rz = qz - p[2]
        ox = body_omega[ib, 0]
        oy = body_omega[ib, 1]
        oz = body_omega[ib, 2]
        vbx = body_vel[ib, 0] + oy * rz - oz * ry
        vby = body_vel[ib, 1] + oz * rx - ox * rz
        vbz = body_vel[ib, 2] + ox * ry - oy * rx
        vtx = u * vel[i0, 0] + v * vel[i1, 0] + w * vel[i2, 0]
        vty = u * vel[i0, 1] + v * vel[i1, 1] + w * vel[i2, 1]
        vtz = u * vel[i0, 2] + v * vel[i1, 2] + w * vel[i2, 2]
        vrx = vbx - vtx
        vry = vby - vty
        vrz = vbz - vtz
        vn = vrx * nx + vry * ny + vrz * nz
        # Damped for the pair's reduced mass: the light particle side sets the stable step.
        m_terrain = u * mass[i0] + v * mass[i1] + w * mass[i2]
        m_eff = body_mass[ib] * m_terrain / (body_mass[ib] + m_terrain)
        damping = 2.0 * contact_damping_ratio * math.sqrt(k * m_eff)
        fn = k * delta - damping * vn
        if fn <= 0.0:
            continue
        # Tangential slip and friction.
        tx = vrx - vn * nx
        ty = vry - vn * ny
        tz = vrz - vn * nz
        vt = math.sqrt(tx * tx + ty * ty + tz * tz)
        fx = fn * nx
        fy = fn * ny
        fz = fn * nz
        if vt > 1e-12:
            ft = friction * fn * min(vt / friction_slip_speed, 1.0)
            fx -= ft * tx / vt
            fy -= ft * ty / vt
            fz -= ft * tz / vt
        body_force[ib, 0] += fx
        body_force[ib, 1] += fy
        body_force[ib, 2] += fz
        body_torque[ib, 0] += ry * fz - rz * fy
        body_torque[ib, 1] += rz * fx - rx * fz
        body_torque[ib, 2] += rx * fy - ry * fx
        body_patch[ib, 0] += fn * qx
        body_patch[ib, 1] += fn * qy
        body_patch[ib, 2] += fn * qz
        body_patch[ib, 3] += fn
        part_force[i0, 0] -= u * fx
        part_force[i0, 1] -= u * fy
        part_force[i0, 2] -= u * fz
        part_force[i1, 0] -= v * fx
        part_force[i1, 1] -= v * fy
        part_force[i1, 2] -= v * fz
        part_force[i2, 0] -= w * fx
        part_force[i2, 1] -= w * fy
        part_force[i2, 2] -= w * fz
        touched[i0] = True
        touched[i1] = True
        touched[i2] = True


@njit(cache=True)
def _clamp_speed(vel, i):
    s2 = vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2]
    if s2 > MAX_SPEED * MAX_SPEED:
        scale = MAX_SPEED / math.sqrt(s2)
        vel[i, 0] *= scale
        vel[i, 1] *= scale
        vel[i, 2] *= scale


@njit(parallel=True, cache=True)
def _rk4_stage_state(pos, vel, kx, kv, a, pos_s, vel_s):
    for i in prange(pos.shape[0]):
        for d in range(3):
            pos_s[i, d] = pos[i, d] + a * kx[i, d]
            vel_s[i, d] = vel[i, d] + a * kv[i, d]


@njit(parallel=True, cache=True)
def _rk4_derivative(free, mass, vel_s, force, contact, damping, kx, kv):
    for i in prange(free.shape[0]):
        if free[i]:
            inv_m = 1.0 / mass[i]
            for d in range(3):
                kx[i, d] = vel_s[i, d]
                kv[i, d] = (force[i, d] + contact[i, d] - damping[i] * vel_s[i, d]) * inv_m
        else:
            for d in range(3):
                kx[i, d] = 0.0
                kv[i, d] = 0.0


@njit(parallel=True, cache=True)
def _rk4_combine(pos, vel, free, h, k1x, k1v, k2x, k2v, k3x, k3v, k4x, k4v):
    for i in prange(pos.shape[0]):
        if free[i]:
            for d in range(3):
                pos[i, d] += h / 6.0 * (k1x[i, d] + 2.0 * k2x[i, d] + 2.0 * k3x[i, d] + k4x[i, d])
                vel[i, d] += h / 6.0 * (k1v[i, d] + 2.0 * k2v[i, d] + 2.0 * k3v[i, d] + k4v[i, d])
            _clamp_speed(vel, i)


@njit(cache=True)
def _euler_update(pos, vel, free, mass, force, contact, damping, h):
    """Symplectic Euler: velocity first, then position with the new velocity. The global damping
    (eq. 3) is taken implicitly, v' = (v + h F/m) / (1 + h gamma/m), so it never limits the step.
    Serial: for the few hundred particles under bodies threads cost more than the loop."""
    for i in range(pos.shape[0]):
        if free[i]:
            inv_m = 1.0 / mass[i]
            relax = 1.0 / (1.0 + h * damping[i] * inv_m)
            for d in range(3):
                vel[i, d] = (vel[i, d] + h * (force[i, d] + contact[i, d]) * inv_m) * relax
            _clamp_speed(vel, i)
            for d in range(3):
                pos[i, d] += h * vel[i, d]


@njit(cache=True)
def _plastic_update(pos, mass, free, z_rest, gravity, support_k, yield_force):
    """Return mapping of the soil support: the rest height follows a yielding particle down."""
    for i in range(pos.shape[0]):
        if free[i]:
            limit = pos[i, 2] + (yield_force - mass[i] * gravity) / support_k
            if z_rest[i] > limit:
                z_rest[i] = limit


@njit(cache=True)
def _max_displacement_exceeded(pos, pos_at_build, free, limit):
    limit2 = limit * limit
    for i in range(pos.shape[0]):
        if free[i]:
            dx = pos[i, 0] - pos_at_build[i, 0]
            dy = pos[i, 1] - pos_at_build[i, 1]
            dz = pos[i, 2] - pos_at_build[i, 2]
            if dx * dx + dy * dy + dz * dz > limit2:
                return True
    return False


@njit(cache=True)
def _advance_bodies(h, gravity, body_pos, body_vel, body_quat, body_omega, body_mass,
                    body_inertia, body_dynamic, body_force, body_torque, kin_start, kin_velocity,
                    frame_time):
    """Explicit (symplectic) Euler for dynamic bodies; kinematic ones follow their path."""
    for b in range(body_pos.shape[0]):
        if body_dynamic[b]:
            for d in range(3):
                body_vel[b, d] += h * body_force[b, d] / body_mass[b]
            body_vel[b, 2] -= h * gravity
            for d in range(3):
                body_omega[b, d] += h * body_torque[b, d] / body_inertia[b]
            s2 = body_vel[b, 0] ** 2 + body_vel[b, 1] ** 2 + body_vel[b, 2] ** 2
            if s2 > MAX_SPEED * MAX_SPEED:
                scale = MAX_SPEED / math.sqrt(s2)
                for d in range(3):
                    body_vel[b, d] *= scale
            for d in range(3):
                body_pos[b, d] += h * body_vel[b, d]
        else:
            for d in range(3):
                body_vel[b, d] = kin_velocity[b, d]
                body_pos[b, d] = kin_start[b, d] + frame_time * kin_velocity[b, d]
        # Orientation: q += h/2 * (0, omega) * q, renormalised.
        w = body_quat[b, 0]
        x = body_quat[b, 1]
        y = body_quat[b, 2]
        z = body_quat[b, 3]
        ox = body_omega[b, 0]
        oy = body_omega[b, 1]
        oz = body_omega[b, 2]
        nw = w + 0.5 * h * (-ox * x - oy * y - oz * z)
        nx = x + 0.5 * h * (ox * w + oy * z - oz * y)
        ny = y + 0.5 * h * (oy * w + oz * x - ox * z)
        nz = z + 0.5 * h * (oz * w + ox * y - oy * x)
        norm = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        body_quat[b, 0] = nw / norm
        body_quat[b, 1] = nx / norm
        body_quat[b, 2] = ny / norm
        body_quat[b, 3] = nz / norm


@njit(cache=True)
def run_substeps(n_sub, h, use_rk4, pos, vel, mass, free, home_xy, z_rest, normal_nbr,
                 nbr_start, nbr_idx, pos_at_build, skin_half, gravity, support_k, yield_force,
                 gamma, bond_damping, e0_scale, lj_m, lj_n, bond_model, cutoff, area,
                 blast_on, charge, p_total, r_epi, kappa, gamma_blast, blast_reach, p_cap,
                 cand_tri, cand_body, body_pos, body_vel, body_quat, body_omega, body_radius,
                 body_mass, body_inertia, body_dynamic, kin_start, kin_velocity, frame_time0,
                 contact_k, contact_damping_ratio, friction, friction_slip_speed,
                 acc_force, acc_torque, acc_patch, touched, check_every):
    """Advance n_sub substeps of length h. Returns how many were done before the neighbour
    list went stale (max displacement since its build > skin/2), at most n_sub.

    Euler frames: symplectic Euler for particles and bodies. Blast frames (use_rk4): classic RK4
    for the particles, the contact loads held over the substep, Euler for the bodies.
    acc_force/acc_torque accumulate the time integral of each body's contact load.
    """
    n = pos.shape[0]
    n_bodies = body_pos.shape[0]
    force = np.zeros((n, 3))
    damping = np.zeros(n)
    contact = np.zeros((n, 3))
    body_force = np.zeros((n_bodies, 3))
    body_torque = np.zeros((n_bodies, 3))
    patch = np.zeros((n_bodies, 4))
    n_rk = n if use_rk4 else 1
    k1x = np.zeros((n_rk, 3)); k1v = np.zeros((n_rk, 3))
    k2x = np.zeros((n_rk, 3)); k2v = np.zeros((n_rk, 3))
    k3x = np.zeros((n_rk, 3)); k3v = np.zeros((n_rk, 3))
    k4x = np.zeros((n_rk, 3)); k4v = np.zeros((n_rk, 3))
    pos_s = np.empty((n_rk, 3))
    vel_s = np.empty((n_rk, 3))
    done = 0
    for s in range(n_sub):
        contact[:, :] = 0.0
        body_force[:, :] = 0.0
        body_torque[:, :] = 0.0
        patch[:, :] = 0.0
        body_contacts(pos, vel, mass, cand_tri, cand_body, body_pos, body_vel, body_omega, body_radius,
                      body_mass, contact_k, contact_damping_ratio, friction, friction_slip_speed,
                      contact, body_force, body_torque, patch, touched)
        if not use_rk4:
            if n >= PARALLEL_MIN_PARTICLES:
                particle_forces(pos, vel, mass, free, home_xy, z_rest, normal_nbr, nbr_start, nbr_idx,
                                gravity, support_k, yield_force, gamma, bond_damping, e0_scale, lj_m,
                                lj_n, bond_model, cutoff, area, blast_on, charge, p_total, r_epi,
                                kappa, gamma_blast, blast_reach, p_cap, force, damping)
            else:
                particle_forces_serial(pos, vel, mass, free, home_xy, z_rest, normal_nbr, nbr_start,
                                       nbr_idx, gravity, support_k, yield_force, gamma, bond_damping,
                                       e0_scale, lj_m, lj_n, bond_model, cutoff, area, blast_on, charge,
                                       p_total, r_epi, kappa, gamma_blast, blast_reach, p_cap, force, damping)
            _euler_update(pos, vel, free, mass, force, contact, damping, h)
        else:
            # Classic RK4 on (x, v); the contact load is held constant over the substep.
            for stage in range(4):
                if stage == 0:
                    _rk4_stage_state(pos, vel, k1x, k1v, 0.0, pos_s, vel_s)
                    kx = k1x
                    kv = k1v
                elif stage == 1:
                    _rk4_stage_state(pos, vel, k1x, k1v, 0.5 * h, pos_s, vel_s)
                    kx = k2x
                    kv = k2v
                elif stage == 2:
                    _rk4_stage_state(pos, vel, k2x, k2v, 0.5 * h, pos_s, vel_s)
                    kx = k3x
                    kv = k3v
                else:
                    _rk4_stage_state(pos, vel, k3x, k3v, h, pos_s, vel_s)
                    kx = k4x
                    kv = k4v
                particle_forces(pos_s, vel_s, mass, free, home_xy, z_rest, normal_nbr, nbr_start,
                                nbr_idx, gravity, support_k, yield_force, gamma, bond_damping,
                                e0_scale, lj_m, lj_n, bond_model, cutoff, area, blast_on, charge,
                                p_total, r_epi, kappa, gamma_blast, blast_reach, p_cap, force, damping)
                _rk4_derivative(free, mass, vel_s, force, contact, damping, kx, kv)
            _rk4_combine(pos, vel, free, h, k1x, k1v, k2x, k2v, k3x, k3v, k4x, k4v)
        _plastic_update(pos, mass, free, z_rest, gravity, support_k, yield_force)
        _advance_bodies(h, gravity, body_pos, body_vel, body_quat, body_omega, body_mass,
                        body_inertia, body_dynamic, body_force, body_torque, kin_start,
                        kin_velocity, frame_time0 + (s + 1) * h)
        for b in range(n_bodies):
            for d in range(3):
                acc_force[b, d] += h * body_force[b, d]
                acc_torque[b, d] += h * body_torque[b, d]
            for d in range(4):
                acc_patch[b, d] += h * patch[b, d]
        done = s + 1
        if check_every > 0 and done % check_every == 0:
            if _max_displacement_exceeded(pos, pos_at_build, free, skin_half):
                return done
    return done
