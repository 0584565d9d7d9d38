"""numba kernels of the surface particle system: forces, contact and the substep loops.

Everything here works on the grouped arrays of state.py with the constants of model.py. The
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
import types
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .contact_law import (
    LAW_DAMPING,
    LAW_FORCE,
    LAW_GAP,
    LAW_LOADING_STIFFNESS,
    LAW_NORMAL,
    LAW_NORMAL_DAMPING,
    LAW_NORMAL_STIFFNESS,
    LAW_STIFFNESS,
    LAW_TORQUE,
    LAW_YIELD_MARGIN,
)
from .model import BOND_MASS_SPRING
from .shapes import lowest_points_over, rotation, vertical_ray
from .state import (
    MODE_DYNAMIC,
    MODE_KINEMATIC,
    PATCH_AREA,
    PATCH_LOAD,
    PATCH_MX,
    PATCH_MY,
    PATCH_MZ,
    PATCH_WIDTH,
    ContactSamples,
    StepLoads,
)

MAX_SPEED = 2000.0  # m/s; bounds every velocity so that no input can produce inf
MIN_DISTANCE_RATIO = 0.25  # r >= r0/4 in the bond law: finite force under any overlap
MIN_YIELD_SINKAGE = 1e-3  # m: the yield's slope z^(n-1) is taken no shallower (n < 1 is infinite at 0)


def threaded_and_serial(function):
    """Two compiled versions of one loop, threaded and serial. numba's cache is keyed by the
    function's qualified name: the serial one gets a name of its own, or it would load the
    threaded machine code from the cache."""
    serial = types.FunctionType(function.__code__, function.__globals__, function.__name__ + "_serial",
                                function.__defaults__, function.__closure__)
    serial.__qualname__ = function.__qualname__ + "_serial"
    return njit(parallel=True, cache=True)(function), njit(cache=True)(serial)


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
def _bond_force_over_r(r, r0, e0_scale, m, n, model):
    """f / r for the bond force F_i = f (p_i - p_j) / r (f > 0 repulsive), so that the caller
    multiplies by the separation without a further division."""
    r_eff = max(r, MIN_DISTANCE_RATIO * r0)
    if model == BOND_MASS_SPRING:
        # Eq. 1 with the stiffness of eq. 6 at rest, k = e0 m n / r0^2 = e0_scale m n.
        return -e0_scale * m * n * (r_eff - r0) / r
    # Eq. 6 with e0 = e0_scale * r0^2 (resolution-independent stiffness): -dPhi/dr at r_eff.
    inv_r = 1.0 / r_eff
    x = r0 * inv_r
    x_m = _ipow(x, m)
    x_n = x_m * _ipow(x, n - m)
    dphi_dr = e0_scale * r0 * r0 * m * n / (m - n) * inv_r * (x_n - x_m)
    return -dphi_dr / r


@njit(cache=True, inline="always")
def column_yield(model, mass, bekker_k, z_virgin, z):
    """Bearing force of a soil column (N), its own layer's weight included. A column a body has
    loaded hardens (Bekker): it bears (k_c / b + k_phi) z_s^n over its area at the sinkage z_s
    below the undisturbed surface, so a plate sinks along the pressure-sinkage curve and a
    second pass finds the rut already hard. Others bear the material's bearing capacity."""
    if bekker_k <= 0.0:
        return model.yield_force
    sinkage = z_virgin - z
    if sinkage <= 0.0:
        return mass * model.gravity
    return mass * model.gravity + model.area * bekker_k * sinkage ** model.bekker_n


def _particle_forces(model, particles, pos, vel, bonds, blast, bearing, out_force, out_damping, out_flowing,
                     pairwise):
    """All particle forces at (pos, vel) except body contact and global damping, into out_force
    (N); the global damping coefficient gamma of eq. 3 (N s/m) into out_damping, for the
    integrator to apply (implicitly in Euler steps). Pinned particles get zero. bearing holds
    each column's column_yield at pos (the substeps keep it, bearing_at), or is empty: then it
    is computed here (the RK4 stages' states).

    With pairwise (serial only: it writes the other particle's force) a bond between two free
    particles is evaluated once, from the lower index, and added to both with opposite signs
    (the bond lists are symmetric); otherwise each side evaluates it. The same forces to the
    last bits of their sums.

    Bonds are the grid stencil's (neighbors.py), whatever the distance. The soil column holds
    each particle over its home node elastically (stiffness support_k in x and y); horizontal
    mass transport is carried by heights, not by particles leaving their columns."""
    free = particles.free
    mass = particles.mass
    home_xy = particles.home_xy
    z_rest = particles.z_rest
    z_virgin = particles.z_virgin
    bekker_k = particles.bekker_k
    neighbour = bonds.neighbour
    gravity = model.gravity
    support_k = model.support_k
    yield_force = model.yield_force
    gamma = model.gamma
    bond_damping = model.bond_damping
    e0_scale = model.e0_scale
    lj_m = model.lj_m
    lj_n = model.lj_n
    bond_model = model.bond_model
    area = model.area
    kappa = model.blast_depth_attenuation
    p_cap = model.blast_load_cap
    # -dPhi/dr / r of eq. 6 is lj_coefficient r0^2 (x^n - x^m) / r^2 (e0 = e0_scale r0^2).
    even_lj = bond_model != BOND_MASS_SPRING and lj_m % 2 == 0 and lj_n % 2 == 0
    half_m = lj_m // 2
    half_n = lj_n // 2
    lj_coefficient = -e0_scale * lj_m * lj_n / (lj_m - lj_n)
    min_ratio2 = MIN_DISTANCE_RATIO * MIN_DISTANCE_RATIO
    charge = blast.position
    p_total = blast.total_pressure
    r_epicentre = blast.epicentre_radius
    blast_damping = blast.damping
    blast_reach = blast.reach
    n_charges = charge.shape[0]
    kept_bearing = bearing.shape[0] > 0
    if pairwise:
        out_force[:, :] = 0.0
    for i in prange(pos.shape[0]):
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
            # A column that yields under a body flows plastically: while the body pushes it, its
            # dissipation is the plastic work, not the elastic support's damping (which would add
            # a rate-dependent gamma v to the Bekker pressure ahead of a rolling wheel). Such a
            # column is flagged flowing; the Euler update drops its damping while the column is
            # pushed and applies it once the push stops, so it does not overshoot.
            flowing = False
            if s > yield_force or bekker_k[i] > 0.0:
                if kept_bearing:
                    bears = bearing[i]
                else:
                    bears = column_yield(model, m_i, bekker_k[i], z_virgin[i], pos[i, 2])
                if s >= bears:
                    s = bears
                    flowing = bekker_k[i] > 0.0
            fz += s
            ax = home_xy[i, 0]
            ay = home_xy[i, 1]
            az = z_rest[i]
            fx -= support_k * (pos[i, 0] - ax)
            fy -= support_k * (pos[i, 1] - ay)
            for k in range(neighbour.shape[1]):
                j = neighbour[i, k]
                if j < 0:
                    continue
                pair = pairwise and free[j]
                if pair and j < i:
                    continue  # j's loop added this bond to both
                dx = pos[i, 0] - pos[j, 0]
                dy = pos[i, 1] - pos[j, 1]
                dz = pos[i, 2] - pos[j, 2]
                r2 = dx * dx + dy * dy + dz * dz
                if r2 < 1e-24:
                    continue
                bx = ax - home_xy[j, 0]
                by = ay - home_xy[j, 1]
                bz = az - z_rest[j]
                r0_2 = bx * bx + by * by + bz * bz
                if r0_2 < 1e-24:
                    continue
                if even_lj and r2 >= min_ratio2 * r0_2:
                    # Even exponents: x^m and x^n from x^2 = r0^2 / r^2, no square root; and
                    # r0^2 / r^2 is x^2 itself, so one division a bond.
                    x2 = r0_2 / r2
                    x_m = _ipow(x2, half_m)
                    f = lj_coefficient * x2 * (x_m * _ipow(x2, half_n - half_m) - x_m)
                else:
                    f = _bond_force_over_r(math.sqrt(r2), math.sqrt(r0_2), e0_scale, lj_m, lj_n, bond_model)
                # Eq. 2: viscous damping towards the neighbour's velocity.
                gx = f * dx + bond_damping * (vel[j, 0] - vel[i, 0])
                gy = f * dy + bond_damping * (vel[j, 1] - vel[i, 1])
                gz = f * dz + bond_damping * (vel[j, 2] - vel[i, 2])
                fx += gx
                fy += gy
                fz += gz
                if pair:
                    out_force[j, 0] -= gx
                    out_force[j, 1] -= gy
                    out_force[j, 2] -= gz
            g = gamma
            if n_charges:
                # Every active charge loads the ground; fields that overlap in time superpose.
                p = 0.0
                g_blast = -1.0
                for k in range(n_charges):
                    rx = pos[i, 0] - charge[k, 0]
                    ry = pos[i, 1] - charge[k, 1]
                    rz = pos[i, 2] - charge[k, 2]
                    x_eff = math.sqrt(rx * rx + ry * ry + kappa * kappa * rz * rz)
                    # Eq. 13 (repaired), continued inside R_N: near a contact burst the ground
                    # shock exceeds the epicentre pressure; the load cap bounds it.
                    r_epi = r_epicentre[k]
                    ratio = r_epi / max(x_eff, 1e-9 * r_epi)
                    p += p_total[k] * ratio * ratio * ratio
                    # Soil inside a blast's reach flows plastically: its damping is the blast's
                    # (critical for the approach to the yield surface), not the elastic support's.
                    if x_eff < blast_reach[k] and blast_damping[k] > g_blast:
                        g_blast = blast_damping[k]
                if g_blast >= 0.0:
                    g = g_blast
                    flowing = False
                if p > p_cap:
                    p = p_cap
                # Eq. 7 and 14 over the particle's surface patch: the pressure integrated over
                # a patch whose plan area is A has the vertical resultant P A at any slope; the
                # horizontal part is borne by the column.
                fz -= p * area
            out_damping[i] = g
            out_flowing[i] = flowing
        else:
            out_damping[i] = 0.0
            out_flowing[i] = False
        if pairwise:
            out_force[i, 0] += fx
            out_force[i, 1] += fy
            out_force[i, 2] += fz
        else:
            out_force[i, 0] = fx
            out_force[i, 1] = fy
            out_force[i, 2] = fz


# The same kernel twice: threads pay off for blasts (10^4 particles and more); for four wheels'
# thousand particles on two cores the substep loop measured slower threaded than serial.
particle_forces, particle_forces_serial = threaded_and_serial(_particle_forces)
PARALLEL_MIN_PARTICLES = 4000  # for the forces and the RK4 loops alike
# The contact loop takes threads from this many samples (fifteen wheels at 2 cm), a loop of about
# the forces' work at PARALLEL_MIN_PARTICLES: a parallel region waits for both cores, and on a
# machine whose other core is busy each of a step's regions can wait a scheduler slice, so only
# loops worth far more than that take threads.
PARALLEL_MIN_SAMPLES = 4000


@njit(cache=True)
def _forces(model, particles, pos, vel, bonds, blast, bearing, force, damping, flowing):
    """Threaded for large sets, serial (each bond once) for small ones."""
    if pos.shape[0] >= PARALLEL_MIN_PARTICLES:
        particle_forces(model, particles, pos, vel, bonds, blast, bearing, force, damping, flowing, False)
    else:
        particle_forces_serial(model, particles, pos, vel, bonds, blast, bearing, force, damping, flowing, True)


@njit(cache=True)
def bearing_at(model, particles, bearing):
    """Each particle's column_yield at its height: the one transcendental power (Bekker's z^n)
    of a hardened column, kept by the updates that move it (once per substep) and read by the
    contact and the forces."""
    for i in range(particles.pos.shape[0]):
        bearing[i] = column_yield(model, particles.mass[i], particles.bekker_k[i], particles.z_virgin[i],
                                  particles.pos[i, 2])


@njit(cache=True, inline="always")
def _add_outer(law, ib, column, scale, ax, ay, az):
    """law[ib, column:column + 9] += scale a a^T (row-major 3 x 3)."""
    a = (ax, ay, az)
    for r in range(3):
        for c in range(3):
            law[ib, column + 3 * r + c] += scale * a[r] * a[c]


@njit(cache=True)
def contact_groups(samples, n_particles, n_bodies):
    """Bodies that may run their contact loops concurrently: two bodies whose samples name a
    common particle (they write its contact load, shear and modulus, and read them) are in one
    group. Returns (the bodies ordered by group then index, where each group starts in that order
    and, last, the body count, each body's first and end sample); one group where the samples
    are not ordered by body (the loop then runs serially over them)."""
    first = np.zeros(n_bodies, dtype=np.int64)
    end = np.zeros(n_bodies, dtype=np.int64)
    parent = np.arange(n_bodies)
    owner = np.full(n_particles, -1, dtype=np.int64)
    n_samples = samples.body.shape[0]
    ordered = True
    for t in range(n_samples):
        ib = samples.body[t]
        if t > 0 and ib < samples.body[t - 1]:
            ordered = False
        if t == 0 or ib != samples.body[t - 1]:
            first[ib] = t
        end[ib] = t + 1
        for k in range(4):
            j = samples.particle[t, k]
            other = owner[j]
            if other < 0:
                owner[j] = ib
            elif other != ib:  # union of the two bodies' groups
                a = other
                while parent[a] != a:
                    a = parent[a]
                b = ib
                while parent[b] != b:
                    b = parent[b]
                if a != b:
                    parent[max(a, b)] = min(a, b)
    group = np.empty(n_bodies, dtype=np.int64)
    n_groups = 0
    root_group = np.full(n_bodies, -1, dtype=np.int64)
    for ib in range(n_bodies):
        a = ib
        while parent[a] != a:
            a = parent[a]
        if not ordered:
            a = 0
        if root_group[a] < 0:
            root_group[a] = n_groups
            n_groups += 1
        group[ib] = root_group[a]
    counts = np.zeros(n_groups + 1, dtype=np.int64)
    for ib in range(n_bodies):
        counts[group[ib] + 1] += 1
    starts = np.cumsum(counts)
    order = np.empty(n_bodies, dtype=np.int64)
    filled = starts[:-1].copy()
    for ib in range(n_bodies):  # ascending: each group's bodies stay in index order
        order[filled[group[ib]]] = ib
        filled[group[ib]] += 1
    if not ordered:
        first[:] = 0
        end[:] = 0
        end[0] = n_samples
    return order, starts, first, end


@njit(cache=True)
def _groups_for(samples, n_particles, n_bodies, threaded):
    """contact_groups where the contact loop takes threads; one group (the serial loop) else."""
    if threaded:
        return contact_groups(samples, n_particles, n_bodies)
    nothing = np.zeros(n_bodies, dtype=np.int64)
    return np.arange(n_bodies), np.array([0, n_bodies]), nothing, nothing


@njit(cache=True)
def body_contacts(model, particles, samples, bodies, contact, loads, h, law_horizon=0.0):
    """Penalty contact of bodies with the soil columns (vertical rays, as terramechanics
    height-field models do).

    Each contact sample (ContactSamples) is a point of the ground in plan with its stiffness: a
    node, or on coarse grids a point inside a cell whose height and velocity are the bilinear
    blend of the cell's four particles. The vertical line through it enters the body at z_in
    (shapes.vertical_ray); ground standing above z_in (and below where the line leaves) presses
    on the body along its inward normal n there, with the penetration measured along n
    ((z - z_in) n_z), damped for the pair's reduced mass and bounded by a share of its columns'
    bearing force. Tangentially the soil shears (Janosi-Hanamoto): at most (c A + f_n tan phi)
    (1 - exp(-j / K)), j the shear displacement its columns have accumulated under the body,
    against the slip velocity (regularised below friction_slip_speed). The body feels the whole
    force (into loads, the torque about its origin); the particles its vertical part when that
    presses down (into contact, shared by the blend weights), which is what their columns can
    yield to; the horizontal part, and shear that would lift a column, are carried by the
    ground under it. Loaded columns take the body's Bekker modulus and gain shear displacement.

    With law_horizon > 0 (s: until the client's next law), each body's contact law goes into
    loads.law (core.contact_law): the unloading line (the penalty in series with its columns'
    support) of every sample in contact or that the body closes on within the horizon at its
    velocity; the loading line (the penalty in series with the slope of their Bekker yield) of
    those and of every sample within a cell of touching, the ground a deeper body reaches; the
    yield margin; the damping of the series (the penalty's and the column's, each acting on its
    own share of the motion); the normal, and the least clearance elsewhere. The law is the last
    substep's, so only that substep computes it.

    Bodies whose samples share no particle are independent (contact_groups): their groups run on
    threads, each group's bodies in order, so the result is the serial loop's bit for bit.
    """
    bearing = np.zeros(particles.pos.shape[0])
    bearing_at(model, particles, bearing)
    grouped_body_contacts(model, particles, samples, bodies, contact, bearing, loads, h, law_horizon,
                          contact_groups(samples, particles.pos.shape[0], bodies.pos.shape[0]),
                          samples.body.shape[0] >= PARALLEL_MIN_SAMPLES)


@njit(cache=True, parallel=True)
def grouped_body_contacts(model, particles, samples, bodies, contact, bearing, loads, h, law_horizon, groups,
                          threaded):
    """body_contacts with the step's contact_groups (the samples do not change within a step),
    on threads where `threaded` and there are several groups; bearing: each particle's
    column_yield at its height (bearing_at), kept where a body changes its modulus."""
    n_bodies = bodies.pos.shape[0]
    rotations = np.empty((n_bodies, 3, 3))
    for ib in range(n_bodies):
        rotations[ib] = rotation(bodies.quat[ib])
    order, starts, first, end = groups
    n_groups = starts.shape[0] - 1
    force = loads.force
    torque = loads.torque
    patch = loads.patch
    touched = loads.touched
    push = loads.push
    law = loads.law
    bekker_k = particles.bekker_k
    shear = particles.shear
    if n_groups <= 1 or not threaded:
        for t in range(samples.body.shape[0]):
            _sample_contact(model, particles, samples, bodies, rotations, h, law_horizon, t,
                            contact, bearing, force, torque, patch, touched, push, law, bekker_k, shear)
        return
    for g in prange(n_groups):
        for rank in range(starts[g], starts[g + 1]):
            ib = order[rank]
            for t in range(first[ib], end[ib]):
                _sample_contact(model, particles, samples, bodies, rotations, h, law_horizon, t,
                                contact, bearing, force, torque, patch, touched, push, law, bekker_k, shear)


@njit(cache=True, inline="always")
def _sample_contact(model, particles, samples, bodies, rotations, h, law_horizon, t,
                    contact, bearing_of, force, torque, patch, touched, pushed, law, bekker_k, shear):
    """One contact sample's penalty, shear and share of its body's contact law (body_contacts);
    what it writes comes as arrays of their own (a threaded loop does not write through a tuple)."""
    with_law = law_horizon > 0.0
    pos = particles.pos
    vel = particles.vel
    shear_k = model.shear_modulus_k
    band = model.resolution
    gamma = model.gamma
    ib = samples.body[t]
    cx = bodies.pos[ib, 0]
    cy = bodies.pos[ib, 1]
    cz = bodies.pos[ib, 2]
    qx = samples.xy[t, 0]
    qy = samples.xy[t, 1]
    ex = qx - cx
    ey = qy - cy
    bound = bodies.bound[ib]
    if ex * ex + ey * ey >= bound * bound:
        return
    z_in, z_out, ox, oy, oz = vertical_ray(bodies.shape[ib], bodies.dims[ib], rotations[ib], cx, cy, cz, qx, qy)
    if z_in > z_out:
        return
    z = 0.0
    vpx = 0.0
    vpy = 0.0
    vpz = 0.0
    m_ground = 0.0
    bearing = 0.0
    j_shear = 0.0
    share_of_column = samples.area[t] / model.area
    k_column = model.support_k * share_of_column
    k_yielding = 0.0  # the columns' stiffness once they yield: the slope of their yield
    margin = 0.0  # N, what they bear elastically before they yield
    # A node's sample is its own particle (weight 1, the other three 0): read it once.
    blends = samples.weight[t, 0] != 1.0
    if blends:
        for k in range(4):
            z += samples.weight[t, k] * pos[samples.particle[t, k], 2]
    else:
        z = pos[samples.particle[t, 0], 2]
    rise = z - z_in
    if z >= z_out or (rise <= 0.0 and not with_law):
        return  # most samples of a body's box: the columns' strength is not needed
    for k in range(4 if blends else 1):
        j = samples.particle[t, k]
        w = samples.weight[t, k]
        vpx += w * vel[j, 0]
        vpy += w * vel[j, 1]
        vpz += w * vel[j, 2]
        m_ground += w * particles.mass[j]
    for k in range(4):
        j = samples.particle[t, k]
        w = samples.weight[t, k]
        if w > 0.0:
            k_bekker = bodies.bekker_k[ib] if bodies.bekker_k[ib] > 0.0 else bekker_k[j]
            if k_bekker == bekker_k[j]:
                yield_j = bearing_of[j]
            else:
                yield_j = column_yield(model, particles.mass[j], k_bekker, particles.z_virgin[j], pos[j, 2])
            bearing += w * yield_j
            j_shear += w * shear[j]
            if not with_law:
                continue
            support = particles.mass[j] * model.gravity + model.support_k * (particles.z_rest[j] - pos[j, 2])
            if support < yield_j:
                margin += w * (yield_j - support) * share_of_column
            if k_bekker > 0.0:  # hardening: its yield rises along the Bekker curve
                sunk = max(particles.z_virgin[j] - pos[j, 2], MIN_YIELD_SINKAGE)
                slope = k_bekker * model.bekker_n * sunk ** (model.bekker_n - 1.0) * samples.area[t]
                k_yielding += w * min(slope, k_column)
    # Inward normal at the contact point q (from the soil into the body).
    nx = -ox
    ny = -oy
    nz = -oz
    delta = rise * nz
    k_c = samples.stiffness[t]
    k_elastic = k_c * k_column / (k_c + k_column)
    if with_law:
        k_loading = k_c * k_yielding / (k_c + k_yielding) if k_yielding > 0.0 else 0.0
        if rise <= 0.0:
            if -delta < law[ib, LAW_GAP]:
                law[ib, LAW_GAP] = -delta
            if -delta < band:  # loading the body reaches it: the contact widens along Bekker's curve
                law[ib, LAW_LOADING_STIFFNESS] += k_loading
            closing = -(bodies.vel[ib, 0] * nx + bodies.vel[ib, 1] * ny + bodies.vel[ib, 2] * nz)
            if -delta < closing * law_horizon:  # touched before the next law: part of the elastic line
                _add_outer(law, ib, LAW_STIFFNESS, -k_elastic, nx, ny, nz)
                law[ib, LAW_NORMAL_STIFFNESS] += k_elastic
        else:
            _add_outer(law, ib, LAW_STIFFNESS, -k_elastic, nx, ny, nz)
            law[ib, LAW_NORMAL_STIFFNESS] += k_elastic
            law[ib, LAW_LOADING_STIFFNESS] += k_loading
            law[ib, LAW_YIELD_MARGIN] += margin
    if rise <= 0.0:
        return
    # Velocity of the body's surface point relative to the ground.
    rx = ex
    ry = ey
    rz = z_in - cz
    wx = bodies.omega[ib, 0]
    wy = bodies.omega[ib, 1]
    wz = bodies.omega[ib, 2]
    vrx = bodies.vel[ib, 0] + wy * rz - wz * ry - vpx
    vry = bodies.vel[ib, 1] + wz * rx - wx * rz - vpy
    vrz = bodies.vel[ib, 2] + wx * ry - wy * rx - vpz
    vn = vrx * nx + vry * ny + vrz * nz
    # Damped for the pair's reduced mass: the light ground side sets the stable step.
    body_mass = bodies.mass[ib]
    m_eff = body_mass * m_ground / (body_mass + m_ground)
    damping = 2.0 * bodies.damping_ratio[ib] * math.sqrt(k_c * m_eff)
    fn = k_c * delta - damping * vn
    if fn <= 0.0:
        return
    # Overloaded soil flows at a bounded rate instead of being shot away: a body driven
    # into it faster than that meets its strength, not an ever stiffer spring.
    capacity = samples.share[t] * bearing
    if fn > capacity:
        fn = capacity
    tx = vrx - vn * nx
    ty = vry - vn * ny
    tz = vrz - vn * nz
    vt = math.sqrt(tx * tx + ty * ty + tz * tz)
    fx = fn * nx
    fy = fn * ny
    fz = fn * nz
    if with_law:
        # The penalty and the column in series: each damper acts on its own share of the
        # body's motion (k_column / (k_c + k_column) of it the penalty's, the rest the column's).
        penalty_share = k_column / (k_c + k_column)
        column_share = 1.0 - penalty_share
        c_series = (damping * penalty_share * penalty_share
                    + gamma * share_of_column * column_share * column_share)
        _add_outer(law, ib, LAW_DAMPING, -c_series, nx, ny, nz)
        law[ib, LAW_NORMAL_DAMPING] += c_series
        law[ib, LAW_NORMAL] += fn * nx
        law[ib, LAW_NORMAL + 1] += fn * ny
        law[ib, LAW_NORMAL + 2] += fn * nz
    strength = model.cohesion * samples.area[t] + fn * bodies.friction[ib]
    if shear_k > 0.0:
        strength *= 1.0 - math.exp(-j_shear / shear_k)
    ft = 0.0
    if vt > 1e-12:
        ft = strength * min(vt / model.friction_slip_speed, 1.0)
        fx -= ft * tx / vt
        fy -= ft * ty / vt
        fz -= ft * tz / vt
    # Shear against the slip: dF/dv = -(strength / v_slip) over the tangent plane while
    # regularised, -(f_t / v_t) across the slip direction once it slides.
    if with_law and vt < model.friction_slip_speed:
        c_t = strength / model.friction_slip_speed
        _add_outer(law, ib, LAW_DAMPING, c_t, nx, ny, nz)
        for d in range(3):
            law[ib, LAW_DAMPING + 4 * d] -= c_t
    elif with_law:
        c_t = ft / vt
        _add_outer(law, ib, LAW_DAMPING, c_t, nx, ny, nz)
        _add_outer(law, ib, LAW_DAMPING, c_t, tx / vt, ty / vt, tz / vt)
        for d in range(3):
            law[ib, LAW_DAMPING + 4 * d] -= c_t
    force[ib, 0] += fx
    force[ib, 1] += fy
    force[ib, 2] += fz
    torque[ib, 0] += ry * fz - rz * fy
    torque[ib, 1] += rz * fx - rx * fz
    torque[ib, 2] += rx * fy - ry * fx
    patch[ib, PATCH_MX] += fn * qx
    patch[ib, PATCH_MY] += fn * qy
    patch[ib, PATCH_MZ] += fn * z_in
    patch[ib, PATCH_LOAD] += fn
    patch[ib, PATCH_AREA] += samples.area[t]
    # A column carries compression only: shear that would lift it goes into the ground.
    push = -fz if fz > 0.0 else 0.0
    for k in range(4):
        j = samples.particle[t, k]
        w = samples.weight[t, k]
        contact[j, 2] += w * push
        if w > 0.0:
            touched[j] = True
            pushed[j] -= w * push * h  # push is the downward force on the column
            if bodies.bekker_k[ib] > 0.0 and bekker_k[j] != bodies.bekker_k[ib]:
                bekker_k[j] = bodies.bekker_k[ib]
                bearing_of[j] = column_yield(model, particles.mass[j], bekker_k[j], particles.z_virgin[j], pos[j, 2])
            shear[j] += w * vt * h


@njit(cache=True, inline="always")
def _clamp_speed(vel, i):
    s2 = vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2]
    if s2 > MAX_SPEED * MAX_SPEED:
        scale = MAX_SPEED / math.sqrt(s2)
        vel[i, 0] *= scale
        vel[i, 1] *= scale
        vel[i, 2] *= scale


class Workspace(NamedTuple):
    """Scratch arrays of the substep loop: forces, and the RK4 stage state and sums."""

    force: np.ndarray  # (n, 3)
    damping: np.ndarray  # (n,) N s/m, the global damping (eq. 3) each particle feels
    flowing: np.ndarray  # (n,) bool, its column yields under a body (_particle_forces)
    bearing: np.ndarray  # (n,) N, each particle's column_yield at its height (bearing_at)
    contact: np.ndarray  # (n, 3)
    kx: np.ndarray  # (n_rk, 3); n_rk is n in blast steps, else 1
    kv: np.ndarray
    sum_x: np.ndarray
    sum_v: np.ndarray
    pos_s: np.ndarray
    vel_s: np.ndarray


# The arrays of a tuple are bound to locals before a prange loop: numba's parallel loops do not
# write through a tuple's fields.
def _rk4_stage_state(particles, work, a):
    pos = particles.pos
    vel = particles.vel
    kx = work.kx
    kv = work.kv
    pos_s = work.pos_s
    vel_s = work.vel_s
    for i in prange(pos.shape[0]):
        for d in range(3):
            pos_s[i, d] = pos[i, d] + a * kx[i, d]
            vel_s[i, d] = vel[i, d] + a * kv[i, d]


def _rk4_derivative(particles, work, b):
    """The stage's derivative (kx, kv), added with its tableau weight b to the step's sums."""
    free = particles.free
    mass = particles.mass
    force = work.force
    contact = work.contact
    damping = work.damping
    vel_s = work.vel_s
    kx = work.kx
    kv = work.kv
    sum_x = work.sum_x
    sum_v = work.sum_v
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


def _rk4_combine(particles, work, h):
    pos = particles.pos
    vel = particles.vel
    free = particles.free
    sum_x = work.sum_x
    sum_v = work.sum_v
    for i in prange(pos.shape[0]):
        if free[i]:
            for d in range(3):
                pos[i, d] += h * sum_x[i, d]
                vel[i, d] += h * sum_v[i, d]
            _clamp_speed(vel, i)


# Each RK4 helper threaded for large blasts and serial for a blast patch's few thousand
# particles, where launching threads nine times a substep costs more than the loops.
rk4_stage_state_threaded, rk4_stage_state_serial = threaded_and_serial(_rk4_stage_state)
rk4_derivative_threaded, rk4_derivative_serial = threaded_and_serial(_rk4_derivative)
rk4_combine_threaded, rk4_combine_serial = threaded_and_serial(_rk4_combine)

# Classic RK4: stage i evaluates at x + RK4_A[i] h k_(i-1); the step combines with RK4_B.
RK4_A = np.array([0.0, 0.5, 0.5, 1.0])
RK4_B = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0


@njit(cache=True, inline="always")
def _yield_limit(model, particles, bearing, i):
    """Height above the particle at which its column's rest height stops (return mapping of the
    soil support: the rest height follows a yielding particle down); bearing: its column_yield."""
    return (bearing - particles.mass[i] * model.gravity) / model.support_k


@njit(cache=True)
def _euler_update(model, particles, work, h):
    """Symplectic Euler: velocity first, then position with the new velocity. The global damping
    (eq. 3) is taken implicitly, v' = (v + h F/m) / (1 + h gamma/m), so it never limits the step.
    Then the column's plastic flow. Serial: a light loop, cheaper than launching threads."""
    pos = particles.pos
    vel = particles.vel
    free = particles.free
    mass = particles.mass
    z_rest = particles.z_rest
    force = work.force
    contact = work.contact
    damping = work.damping
    flowing = work.flowing
    bearing = work.bearing
    for i in range(pos.shape[0]):
        if free[i]:
            inv_m = 1.0 / mass[i]
            g = damping[i]
            if flowing[i] and contact[i, 2] < 0.0:  # a flowing column: undamped while a body pushes it
                g = 0.0
            relax = 1.0 / (1.0 + h * g * inv_m)
            for d in range(3):
                vel[i, d] = (vel[i, d] + h * (force[i, d] + contact[i, d]) * inv_m) * relax
            _clamp_speed(vel, i)
            for d in range(3):
                pos[i, d] += h * vel[i, d]
            bearing[i] = column_yield(model, mass[i], particles.bekker_k[i], particles.z_virgin[i], pos[i, 2])
            # A hardening column that was not at its yield bears its load elastically: its rest
            # height stays (the next force evaluation caps its support and flags it flowing).
            if not flowing[i] and particles.bekker_k[i] > 0.0:
                continue
            limit = pos[i, 2] + _yield_limit(model, particles, bearing[i], i)
            if z_rest[i] > limit:
                z_rest[i] = limit


@njit(cache=True)
def _integrate_particles(model, particles, bonds, blast, work, h):
    """One substep of the particles: classic RK4 while a blast acts (the contact load held over
    the substep), symplectic Euler otherwise, then the columns' plastic flow. The forces are
    evaluated here and only here."""
    rk4 = blast.position.shape[0] > 0
    threaded = particles.pos.shape[0] >= PARALLEL_MIN_PARTICLES
    stages = RK4_A.shape[0] if rk4 else 1
    if rk4:
        work.sum_x[:, :] = 0.0
        work.sum_v[:, :] = 0.0
    for stage in range(stages):
        if rk4:
            if threaded:
                rk4_stage_state_threaded(particles, work, RK4_A[stage] * h)
            else:
                rk4_stage_state_serial(particles, work, RK4_A[stage] * h)
            pos = work.pos_s
            vel = work.vel_s
        else:
            pos = particles.pos
            vel = particles.vel
        _forces(model, particles, pos, vel, bonds, blast, work.bearing[:0] if rk4 else work.bearing,
                work.force, work.damping, work.flowing)
        if rk4:
            if threaded:
                rk4_derivative_threaded(particles, work, RK4_B[stage])
            else:
                rk4_derivative_serial(particles, work, RK4_B[stage])
    if not rk4:
        _euler_update(model, particles, work, h)
        return
    if threaded:
        rk4_combine_threaded(particles, work, h)
    else:
        rk4_combine_serial(particles, work, h)
    pos = particles.pos
    z_rest = particles.z_rest
    bearing = work.bearing
    for i in range(pos.shape[0]):
        if particles.free[i]:
            bearing[i] = column_yield(model, particles.mass[i], particles.bekker_k[i], particles.z_virgin[i],
                                      pos[i, 2])
            z_rest[i] = min(z_rest[i], pos[i, 2] + _yield_limit(model, particles, bearing[i], i))


@njit(cache=True)
def _advance_bodies(model, bodies, loads, h, frame_time):
    """Explicit (symplectic) Euler for dynamic bodies (the angular velocity in the body's
    principal axes, without the gyroscopic term); kinematic ones follow their path; a rig's
    body keeps its horizontal and angular velocity and sinks under its weight."""
    for b in range(bodies.pos.shape[0]):
        mode = bodies.mode[b]
        if mode == MODE_KINEMATIC:
            for d in range(3):
                bodies.vel[b, d] = bodies.path_velocity[b, d]
                bodies.pos[b, d] = bodies.path_start[b, d] + frame_time * bodies.path_velocity[b, d]
        else:
            first = 0 if mode == MODE_DYNAMIC else 2  # a rig's body: only z is free
            for d in range(first, 3):
                bodies.vel[b, d] += h * loads.force[b, d] / bodies.mass[b]
            bodies.vel[b, 2] -= h * model.gravity
            if mode == MODE_DYNAMIC:
                r = rotation(bodies.quat[b])
                for k in range(3):  # body-frame torque over the principal moment, back to the world
                    tau_k = r[0, k] * loads.torque[b, 0] + r[1, k] * loads.torque[b, 1] + r[2, k] * loads.torque[b, 2]
                    dw = h * tau_k / bodies.inertia[b, k]
                    for d in range(3):
                        bodies.omega[b, d] += r[d, k] * dw
            _clamp_speed(bodies.vel, b)
            for d in range(3):
                bodies.pos[b, d] += h * bodies.vel[b, d]
        # Orientation: q += h/2 * (0, omega) * q, renormalised.
        q = bodies.quat
        w = q[b, 0]
        x = q[b, 1]
        y = q[b, 2]
        z = q[b, 3]
        ox = bodies.omega[b, 0]
        oy = bodies.omega[b, 1]
        oz = bodies.omega[b, 2]
        nw = w + 0.5 * h * (-ox * x - oy * y - oz * z)
        nx = x + 0.5 * h * (ox * w + oy * z - oz * y)
        ny = y + 0.5 * h * (oy * w + oz * x - ox * z)
        nz = z + 0.5 * h * (oz * w + ox * y - oy * x)
        norm = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        q[b, 0] = nw / norm
        q[b, 1] = nx / norm
        q[b, 2] = ny / norm
        q[b, 3] = nz / norm


@njit(cache=True)
def body_report_values(shape, dims, quat, pos, heights, origin_x, origin_y, resolution, loads, dt):
    """The numbers of each body's report from a step's loads (their time integrals over dt):
    (force, torque, contact point, contact area, sinkage, in contact, and the contact law's
    normal, penetration and unloading stiffness). The contact point is the force-weighted centroid
    of the patch, or the lowest point where the body does not touch; the sinkage its lowest point
    below the heights grid under its origin. In loads.law a body no sample was under gets its
    clearance to the ground as its gap. The law's terms (core.contact_law): the normal is the
    direction of the summed f_n n (+z without contact); the unloading stiffness is never softer
    than the loading one (the elastic line counts only what touches, or will within a step; the
    loading line also the ground a deeper body reaches); the penetration is the force along the
    normal over it in contact, else minus the gap."""
    n = pos.shape[0]
    lowest, ground = lowest_points_over(shape, dims, quat, pos, heights, origin_x, origin_y, resolution)
    force = loads.force / dt
    torque = loads.torque / dt
    point = np.empty((n, 3))
    area = loads.patch[:, PATCH_AREA] / dt
    sinkage = np.zeros(n)
    touching = np.zeros(n, dtype=np.bool_)
    normal = np.zeros((n, 3))
    penetration = np.empty(n)
    k_unloading = np.empty(n)
    law = loads.law
    for b in range(n):
        weight = loads.patch[b, PATCH_LOAD]
        touching[b] = weight > 0.0
        if touching[b]:
            point[b, 0] = loads.patch[b, PATCH_MX] / weight
            point[b, 1] = loads.patch[b, PATCH_MY] / weight
            point[b, 2] = loads.patch[b, PATCH_MZ] / weight
        else:
            point[b, 0] = pos[b, 0]
            point[b, 1] = pos[b, 1]
            point[b, 2] = lowest[b]
        grounded = math.isfinite(ground[b])
        if grounded and touching[b]:
            sinkage[b] = max(ground[b] - lowest[b], 0.0)
        if not math.isfinite(law[b, LAW_GAP]):  # no sample under it: its clearance to the ground
            law[b, LAW_GAP] = max(lowest[b] - ground[b], 0.0) if grounded else 0.0
        k_n = max(law[b, LAW_NORMAL_STIFFNESS], law[b, LAW_LOADING_STIFFNESS])
        k_unloading[b] = k_n
        dx = law[b, LAW_NORMAL]
        dy = law[b, LAW_NORMAL + 1]
        dz = law[b, LAW_NORMAL + 2]
        size = math.sqrt(dx * dx + dy * dy + dz * dz)
        if size > 0.0:
            normal[b, 0] = dx / size
            normal[b, 1] = dy / size
            normal[b, 2] = dz / size
            along = (law[b, LAW_FORCE] * normal[b, 0] + law[b, LAW_FORCE + 1] * normal[b, 1]
                     + law[b, LAW_FORCE + 2] * normal[b, 2])
            penetration[b] = max(along / k_n, 0.0) if k_n > 0.0 else 0.0
        else:
            normal[b, 2] = 1.0
            gap = law[b, LAW_GAP]
            penetration[b] = -gap if math.isfinite(gap) else -np.inf
    return force, torque, point, area, sinkage, touching, normal, penetration, k_unloading


# Ground a body may reach within a step beyond what its velocity at the start carries it: the
# fall under gravity, and this share of a cell for what its contacts accelerate it by.
REACH_MARGIN_CELLS = 0.25


@njit(cache=True)
def samples_in_reach(model, particles, samples, bodies, duration):
    """The samples a body may touch within duration (s): those whose ground point lies within
    the body's bounding sphere grown by how far its points and the ground's travel in that time
    (their speeds now, the fall under gravity, REACH_MARGIN_CELLS), as the broad phase bounds a
    body's travel. The others return before they write anything (_sample_contact) until then:
    the substeps that compute no contact law skip them, with the same result."""
    n_bodies = bodies.pos.shape[0]
    body_reach = np.empty(n_bodies)
    fall = 0.5 * model.gravity * duration * duration + REACH_MARGIN_CELLS * model.resolution
    for ib in range(n_bodies):
        v = bodies.vel[ib]
        u = bodies.path_velocity[ib]
        w = bodies.omega[ib]
        speed = math.sqrt(max(v[0] * v[0] + v[1] * v[1] + v[2] * v[2], u[0] * u[0] + u[1] * u[1] + u[2] * u[2]))
        speed += math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) * bodies.bound[ib]
        body_reach[ib] = bodies.bound[ib] + speed * duration + fall
    n = samples.body.shape[0]
    keep = np.empty(n, dtype=np.int64)
    count = 0
    pos = particles.pos
    vel = particles.vel
    for t in range(n):
        ib = samples.body[t]
        z = 0.0
        ground_v2 = 0.0
        for k in range(4):
            j = samples.particle[t, k]
            w = samples.weight[t, k]
            if w > 0.0:
                z += w * pos[j, 2]
                ground_v2 = max(ground_v2, vel[j, 0] * vel[j, 0] + vel[j, 1] * vel[j, 1] + vel[j, 2] * vel[j, 2])
        reach = body_reach[ib] + math.sqrt(ground_v2) * duration
        dx = samples.xy[t, 0] - bodies.pos[ib, 0]
        dy = samples.xy[t, 1] - bodies.pos[ib, 1]
        dz = z - bodies.pos[ib, 2]
        if dx * dx + dy * dy + dz * dz <= reach * reach:
            keep[count] = t
            count += 1
    kept = keep[:count]
    return ContactSamples(samples.xy[kept], samples.particle[kept], samples.weight[kept], samples.stiffness[kept],
                          samples.share[kept], samples.area[kept], samples.body[kept])


@njit(cache=True)
def run_substeps(n_sub, h, model, particles, bonds, blast, samples, bodies, totals):
    """Advance n_sub substeps of length h: the particles and the soil's plastic flow
    (_integrate_particles), and the bodies (symplectic Euler) under the contact loads.
    totals accumulates the time integral of each body's contact load and the touched particles.
    """
    n = particles.pos.shape[0]
    n_bodies = bodies.pos.shape[0]
    n_rk = n if blast.position.shape[0] > 0 else 1
    work = Workspace(np.zeros((n, 3)), np.zeros(n), np.zeros(n, dtype=np.bool_), np.zeros(n), np.zeros((n, 3)),
                     np.zeros((n_rk, 3)), np.zeros((n_rk, 3)), np.zeros((n_rk, 3)), np.zeros((n_rk, 3)),
                     np.empty((n_rk, 3)), np.empty((n_rk, 3)))
    bearing_at(model, particles, work.bearing)
    loads = StepLoads(np.zeros((n_bodies, 3)), np.zeros((n_bodies, 3)), np.zeros((n_bodies, PATCH_WIDTH)),
                      totals.touched, totals.push, totals.law)
    threaded_contacts = samples.body.shape[0] >= PARALLEL_MIN_SAMPLES
    groups = _groups_for(samples, n, n_bodies, threaded_contacts)
    # The substeps before the last (the one that computes the laws) need only the samples in reach.
    # Their loop takes threads as the whole set's does: the samples out of reach cost next to
    # nothing there, so the work is the same (and a set just over the threshold stays threaded).
    near = samples_in_reach(model, particles, samples, bodies, n_sub * h)
    near_groups = _groups_for(near, n, n_bodies, threaded_contacts)
    for s in range(n_sub):
        work.contact[:, :] = 0.0
        loads.force[:, :] = 0.0
        loads.torque[:, :] = 0.0
        loads.patch[:, :] = 0.0
        loads.law[:, :] = 0.0
        loads.law[:, LAW_GAP] = np.inf
        if s == n_sub - 1:
            grouped_body_contacts(model, particles, samples, bodies, work.contact, work.bearing, loads, h,
                                  n_sub * h, groups, threaded_contacts)
        else:
            grouped_body_contacts(model, particles, near, bodies, work.contact, work.bearing, loads, h, 0.0,
                                  near_groups, threaded_contacts)
        for b in range(n_bodies):  # the law's force and torque are this substep's
            for d in range(3):
                loads.law[b, LAW_FORCE + d] = loads.force[b, d]
                loads.law[b, LAW_TORQUE + d] = loads.torque[b, d]
        _integrate_particles(model, particles, bonds, blast, work, h)
        _advance_bodies(model, bodies, loads, h, (s + 1) * h)
        for b in range(n_bodies):
            for d in range(3):
                totals.force[b, d] += h * loads.force[b, d]
                totals.torque[b, d] += h * loads.torque[b, d]
            for d in range(PATCH_WIDTH):
                totals.patch[b, d] += h * loads.patch[b, d]
    return n_sub
