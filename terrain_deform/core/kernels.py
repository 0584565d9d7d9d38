"""numba kernels of the surface particle system: forces, contact and the substep loops.

Everything here works on flat structure-of-arrays state owned by TerrainSimulator. The
substep loops run inside compiled code (stable steps are a fraction of a millisecond); the bond
lists come from the grid stencil (neighbors.py) and stay valid however far particles move.

Per particle i (free particles only; pinned ones stand for the static terrain):
    m a = gravity + support + sum_j (bond_ij + viscous_ij) - gamma v + blast + contact
bond_ij: eq. 6 (Lennard-Jones) or eq. 1 (mass-spring) with the rest length taken from the two
particles' rest anchors (home x, home y, rest height); viscous_ij: eq. 2; -gamma v: eq. 3.
support: elastic-perfectly-plastic soil column, min(max(m g + k_s (z_rest - z), 0), F_yield)
vertically, -k_s (x - home) horizontally.
"""
import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange


class ContactSamples(NamedTuple):
    """Points of the ground bodies are tested against: plan position, the particles whose
    heights they blend (bilinear weights; a node sample is its own particle with weight 1), the
    penalty stiffness (N/m), the most normal force it transmits (N) and the body whose broad
    phase found them."""

    xy: np.ndarray  # (T, 2) m
    particle: np.ndarray  # (T, 4) int64
    weight: np.ndarray  # (T, 4)
    stiffness: np.ndarray  # (T,)
    capacity: np.ndarray  # (T,) N, most normal force the ground there transmits
    body: np.ndarray  # (T,) int64


BOND_LENNARD_JONES = 0
BOND_MASS_SPRING = 1

MAX_SPEED = 2000.0  # m/s; bounds every velocity so that no input can produce inf
MIN_DISTANCE_RATIO = 0.25  # r >= r0/4 in the bond law: finite force under any overlap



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


def _particle_forces(pos, vel, mass, free, home_xy, z_rest, nbr_start, nbr_idx,
                    gravity, support_k, yield_force, gamma, bond_damping, e0_scale, lj_m, lj_n,
                    bond_model, area, blast_on, charge, p_total, r_epi, kappa, gamma_blast,
                    blast_reach, p_cap, out_force, out_damping):
    """All particle forces except body contact and global damping, into out_force (N); the
    global damping coefficient gamma of eq. 3 (N s/m) into out_damping, for the integrator to
    apply (implicitly in Euler steps). Pinned particles get zero.

    Bonds are the grid stencil's (neighbors.py), whatever the distance. The soil column holds
    each particle over its home node elastically (stiffness support_k in x and y); horizontal
    mass transport is carried by heights, not by particles leaving their columns."""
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
            fx -= support_k * (pos[i, 0] - ax)
            fy -= support_k * (pos[i, 1] - ay)
            for k in range(nbr_start[i], nbr_start[i + 1]):
                j = nbr_idx[k]
                dx = pos[i, 0] - pos[j, 0]
                dy = pos[i, 1] - pos[j, 1]
                dz = pos[i, 2] - pos[j, 2]
                r = math.sqrt(dx * dx + dy * dy + dz * dz)
                if r < 1e-12:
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
                # Every active charge loads the ground; fields that overlap in time superpose.
                p = 0.0
                g_blast = -1.0
                for k in range(charge.shape[0]):
                    rx = pos[i, 0] - charge[k, 0]
                    ry = pos[i, 1] - charge[k, 1]
                    rz = pos[i, 2] - charge[k, 2]
                    x_eff = math.sqrt(rx * rx + ry * ry + kappa * kappa * rz * rz)
                    # Eq. 13 (repaired), continued inside R_N: near a contact burst the ground
                    # shock exceeds the epicentre pressure; the load cap bounds it.
                    ratio = r_epi[k] / max(x_eff, 1e-9 * r_epi[k])
                    p += p_total[k] * ratio * ratio * ratio
                    # Soil inside a blast's reach flows plastically: its damping is the blast's
                    # (critical for the approach to the yield surface), not the elastic support's.
                    if x_eff < blast_reach[k] and gamma_blast[k] > g_blast:
                        g_blast = gamma_blast[k]
                if g_blast >= 0.0:
                    g = g_blast
                if p > p_cap:
                    p = p_cap
                # Eq. 7 and 14 over the particle's surface patch: the pressure integrated over
                # a patch whose plan area is A has the vertical resultant P A at any slope; the
                # horizontal part is borne by the column.
                fz -= p * area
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
def body_contacts(pos, vel, mass, samples, body_pos, body_vel, body_omega, body_radius, body_mass,
                  contact_damping_ratio, friction, friction_slip_speed, part_force, body_force,
                  body_torque, body_patch, touched):
    """Penalty contact of spheres with the soil columns (vertical rays, as terramechanics
    height-field models do).

    Each contact sample (ContactSamples) is a point of the ground in plan with its stiffness: a
    node, or on coarse grids a point inside a cell whose height and velocity are the bilinear
    blend of the cell's four particles. A sample inside the sphere stands above the sphere's
    lower surface, z_b = c_z - sqrt(R^2 - rho^2). The penalty acts along the sphere's normal n
    there, with the penetration measured along n ((z - z_b) |n_z|), damped for the pair's reduced
    mass and bounded by the sample's capacity, with regularised Coulomb friction bounded by mu
    times the normal force. The body feels the whole force; the particles its vertical part when
    that presses down (shared by the blend weights), which is what their columns can yield to;
    the horizontal part, and friction that would lift a column, are carried by the ground under
    it. body_patch[b] accumulates
    (sum f_n q, sum f_n) for the contact centroid.
    """
    for t in range(samples.body.shape[0]):
        ib = samples.body[t]
        radius = body_radius[ib]
        cx = body_pos[ib, 0]
        cy = body_pos[ib, 1]
        cz = body_pos[ib, 2]
        qx = samples.xy[t, 0]
        qy = samples.xy[t, 1]
        ex = qx - cx
        ey = qy - cy
        rho2 = ex * ex + ey * ey
        if rho2 >= radius * radius:
            continue
        z = 0.0
        vpx = 0.0
        vpy = 0.0
        vpz = 0.0
        m_ground = 0.0
        for k in range(4):
            j = samples.particle[t, k]
            w = samples.weight[t, k]
            z += w * pos[j, 2]
            vpx += w * vel[j, 0]
            vpy += w * vel[j, 1]
            vpz += w * vel[j, 2]
            m_ground += w * mass[j]
        half = math.sqrt(radius * radius - rho2)
        qz = cz - half
        rise = z - qz
        if rise <= 0.0 or z >= cz + half:
            continue
        # Inward normal at the contact point q (from the soil into the body).
        nx = -ex / radius
        ny = -ey / radius
        nz = half / radius
        delta = rise * nz
        # Velocity of the body's surface point relative to the ground.
        rx = qx - cx
        ry = qy - cy
        rz = qz - cz
        ox = body_omega[ib, 0]
        oy = body_omega[ib, 1]
        oz = body_omega[ib, 2]
        vrx = body_vel[ib, 0] + oy * rz - oz * ry - vpx
        vry = body_vel[ib, 1] + oz * rx - ox * rz - vpy
        vrz = body_vel[ib, 2] + ox * ry - oy * rx - vpz
        vn = vrx * nx + vry * ny + vrz * nz
        # Damped for the pair's reduced mass: the light ground side sets the stable step.
        k_c = samples.stiffness[t]
        m_eff = body_mass[ib] * m_ground / (body_mass[ib] + m_ground)
        damping = 2.0 * contact_damping_ratio * math.sqrt(k_c * m_eff)
        fn = k_c * delta - damping * vn
        if fn <= 0.0:
            continue
        # Overloaded soil flows at a bounded rate instead of being shot away: a body driven
        # into it faster than that meets its strength, not an ever stiffer spring.
        if fn > samples.capacity[t]:
            fn = samples.capacity[t]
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
        # A column carries compression only: friction that would lift it goes into the ground.
        push = -fz if fz > 0.0 else 0.0
        for k in range(4):
            j = samples.particle[t, k]
            w = samples.weight[t, k]
            part_force[j, 2] += w * push
            if w > 0.0:
                touched[j] = True


@njit(cache=True)
def _clamp_speed(vel, i):
    s2 = vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2]
    if s2 > MAX_SPEED * MAX_SPEED:
        scale = MAX_SPEED / math.sqrt(s2)
        vel[i, 0] *= scale
        vel[i, 1] *= scale
        vel[i, 2] *= scale


def _rk4_stage_state(pos, vel, kx, kv, a, pos_s, vel_s):
    for i in prange(pos.shape[0]):
        for d in range(3):
            pos_s[i, d] = pos[i, d] + a * kx[i, d]
            vel_s[i, d] = vel[i, d] + a * kv[i, d]


def _rk4_derivative(free, mass, vel_s, force, contact, damping, b, kx, kv, sum_x, sum_v):
    """The stage's derivative (kx, kv), added with its tableau weight b to the step's sums."""
    for i in prange(free.shape[0]):
        if free[i]:
            inv_m = 1.0 / mass[i]
            for d in range(3):
                kx[i, d] = vel_s[i, d]
                kv[i, d] = (force[i, d] + contact[i, d] - damping[i] * vel_s[i, d]) * inv_m
                sum_x[i, d] += b * kx[i, d]
                sum_v[i, d] += b * kv[i, d]
        else:
            for d in range(3):
                kx[i, d] = 0.0
                kv[i, d] = 0.0


def _rk4_combine(pos, vel, free, h, sum_x, sum_v):
    for i in prange(pos.shape[0]):
        if free[i]:
            for d in range(3):
                pos[i, d] += h * sum_x[i, d]
                vel[i, d] += h * sum_v[i, d]
            _clamp_speed(vel, i)


# Each RK4 helper threaded for large blasts and serial for a blast patch's few thousand
# particles, where launching threads nine times a substep costs more than the loops.
rk4_stage_state_threaded = njit(parallel=True, cache=True)(_rk4_stage_state)
rk4_stage_state_serial = njit(cache=True)(_rk4_stage_state)
rk4_derivative_threaded = njit(parallel=True, cache=True)(_rk4_derivative)
rk4_derivative_serial = njit(cache=True)(_rk4_derivative)
rk4_combine_threaded = njit(parallel=True, cache=True)(_rk4_combine)
rk4_combine_serial = njit(cache=True)(_rk4_combine)


@njit(cache=True)
def _rk4_step(pos, vel, mass, free, home_xy, z_rest, nbr_start, nbr_idx, gravity, support_k,
              yield_force, gamma, bond_damping, e0_scale, lj_m, lj_n, bond_model, area, blast_on,
              charge, p_total, r_epi, kappa, gamma_blast, blast_reach, p_cap, force, damping,
              contact, h, kx, kv, sum_x, sum_v, pos_s, vel_s):
    """Classic RK4 on (x, v) over one substep; the contact load is held constant over it."""
    threaded = pos.shape[0] >= PARALLEL_MIN_PARTICLES
    sum_x[:, :] = 0.0
    sum_v[:, :] = 0.0
    for stage in range(4):
        if threaded:
            rk4_stage_state_threaded(pos, vel, kx, kv, RK4_A[stage] * h, pos_s, vel_s)
        else:
            rk4_stage_state_serial(pos, vel, kx, kv, RK4_A[stage] * h, pos_s, vel_s)
        _forces(pos_s, vel_s, mass, free, home_xy, z_rest, nbr_start, nbr_idx, gravity,
                support_k, yield_force, gamma, bond_damping, e0_scale, lj_m, lj_n,
                bond_model, area, blast_on, charge, p_total, r_epi, kappa, gamma_blast,
                blast_reach, p_cap, force, damping)
        if threaded:
            rk4_derivative_threaded(free, mass, vel_s, force, contact, damping, RK4_B[stage], kx, kv,
                                    sum_x, sum_v)
        else:
            rk4_derivative_serial(free, mass, vel_s, force, contact, damping, RK4_B[stage], kx, kv,
                                  sum_x, sum_v)
    if threaded:
        rk4_combine_threaded(pos, vel, free, h, sum_x, sum_v)
    else:
        rk4_combine_serial(pos, vel, free, h, sum_x, sum_v)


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
def _forces(pos, vel, mass, free, home_xy, z_rest, nbr_start, nbr_idx, gravity, support_k,
            yield_force, gamma, bond_damping, e0_scale, lj_m, lj_n, bond_model, area, blast_on,
            charge, p_total, r_epi, kappa, gamma_blast, blast_reach, p_cap, force, damping):
    """The one call of the particle forces: threaded for blasts, serial for small sets."""
    if pos.shape[0] >= PARALLEL_MIN_PARTICLES:
        particle_forces(pos, vel, mass, free, home_xy, z_rest, nbr_start, nbr_idx, gravity,
                        support_k, yield_force, gamma, bond_damping, e0_scale, lj_m, lj_n,
                        bond_model, area, blast_on, charge, p_total, r_epi, kappa, gamma_blast,
                        blast_reach, p_cap, force, damping)
    else:
        particle_forces_serial(pos, vel, mass, free, home_xy, z_rest, nbr_start, nbr_idx, gravity,
                               support_k, yield_force, gamma, bond_damping, e0_scale, lj_m, lj_n,
                               bond_model, area, blast_on, charge, p_total, r_epi, kappa,
                               gamma_blast, blast_reach, p_cap, force, damping)


# Classic RK4: stage i evaluates at x + RK4_A[i] h k_(i-1); the step combines with RK4_B.
RK4_A = np.array([0.0, 0.5, 0.5, 1.0])
RK4_B = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0


@njit(cache=True)
def run_substeps(n_sub, h, use_rk4, pos, vel, mass, free, home_xy, z_rest,
                 nbr_start, nbr_idx, gravity, support_k, yield_force,
                 gamma, bond_damping, e0_scale, lj_m, lj_n, bond_model, area,
                 blast_on, charge, p_total, r_epi, kappa, gamma_blast, blast_reach, p_cap,
                 samples, body_pos, body_vel, body_quat, body_omega, body_radius,
                 body_mass, body_inertia, body_dynamic, kin_start, kin_velocity, frame_time0,
                 contact_damping_ratio, friction, friction_slip_speed,
                 acc_force, acc_torque, acc_patch, touched):
    """Advance n_sub substeps of length h.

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
    kx = np.zeros((n_rk, 3))
    kv = np.zeros((n_rk, 3))
    sum_x = np.zeros((n_rk, 3))
    sum_v = np.zeros((n_rk, 3))
    pos_s = np.empty((n_rk, 3))
    vel_s = np.empty((n_rk, 3))
    for s in range(n_sub):
        contact[:, :] = 0.0
        body_force[:, :] = 0.0
        body_torque[:, :] = 0.0
        patch[:, :] = 0.0
        body_contacts(pos, vel, mass, samples, body_pos, body_vel, body_omega, body_radius, body_mass,
                      contact_damping_ratio, friction, friction_slip_speed, contact, body_force,
                      body_torque, patch, touched)
        if not use_rk4:
            _forces(pos, vel, mass, free, home_xy, z_rest, nbr_start, nbr_idx, gravity, support_k,
                    yield_force, gamma, bond_damping, e0_scale, lj_m, lj_n, bond_model, area,
                    blast_on, charge, p_total, r_epi, kappa, gamma_blast, blast_reach, p_cap,
                    force, damping)
            _euler_update(pos, vel, free, mass, force, contact, damping, h)
        else:
            _rk4_step(pos, vel, mass, free, home_xy, z_rest, nbr_start, nbr_idx, gravity, support_k,
                      yield_force, gamma, bond_damping, e0_scale, lj_m, lj_n, bond_model, area,
                      blast_on, charge, p_total, r_epi, kappa, gamma_blast, blast_reach, p_cap,
                      force, damping, contact, h, kx, kv, sum_x, sum_v, pos_s, vel_s)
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
    return n_sub
