"""The contact law a client integrates its body with between two terrain steps.

The terrain reports, per body and step, its contact force F0 at the body's state (x0, v0) at the
step's end with what the soil does about it: along the normal n an elastic-plastic spring, and
the shear's damping C = dF/dv. With q the penetration along n (q0 at x0: F0's normal part over
k_e in contact, minus the clearance under the body where it does not touch) the normal force is
elastic-plastic: from (q0, F0 . n) it rises along k_e, the unloading stiffness (the penalty in
series with the columns' support), by the yield margin M (what the columns bear elastically
before they yield) to the yield point (q_y, f_y), q_y = q0 + M / k_e, and beyond it along the
soil's Bekker curve, which leaves the yield point with slope k_l, the loading stiffness, and
bends as the shape's Bekker load does (a plate's k z^n, a wheel's z^(n + 1/2) as its contact
lengthens, a ball's z^(n + 1)): with p that exponent and L = p f_y / k_l,

    f_l(q) = f_y ((q - q_y + L) / L)^p   beyond the kink: the soil yields
    f(q) = f_k - k_e (q_k - q)           short of it: elastic (and zero at q <= 0)

(a line of slope k_l where f_y is zero: fresh soil). The kink (q_k, f_k = f_l(q_k)) is the yield
point, or the deepest penetration the body has reached since, if deeper
(the soil's memory, which the report cannot hold yet: a client's poses reach the terrain, and
its laws come back, a step or more late; without it a wheel that rebounds would find the soft
loading slope and be pumped up; ContactCoupling keeps it). Then
F(x, v) = F0 + (f(q) - F0 . n) n + C (v - v0). Each branch is a line or a hardening curve, so
a client integrates it implicitly at any step, the curve taken along its tangent at the step's
start (docs/MODEL.md, *Coupling a robot simulator*, gives the stability argument).
"""
from __future__ import annotations

import collections
import math
from typing import NamedTuple

import numpy as np

from .types import BodyShape

CYLINDER = int(BodyShape.CYLINDER)
SPHERE = int(BodyShape.SPHERE)

# Columns of a body's row of StepLoads.law (core.state), written by kernels.body_contacts.
LAW_STIFFNESS = 0  # 9: dF/dx, N/m, row-major
LAW_DAMPING = 9  # 9: dF/dv, N s/m, row-major
LAW_NORMAL_STIFFNESS = 18  # N/m: the soil's elastic stiffness along the normal
LAW_NORMAL_DAMPING = 19  # N s/m
LAW_GAP = 20  # m: least clearance under the body where it does not touch (inf: none seen)
LAW_NORMAL = 21  # 3: sum of f_n n, the contact normal's direction
LAW_FORCE = 24  # 3: N, the contact force
LAW_TORQUE = 27  # 3: N m about the body origin
LAW_LOADING_STIFFNESS = 30  # N/m: along the normal once the columns yield
LAW_YIELD_MARGIN = 31  # N: the normal force the columns add elastically before they yield
LAW_WIDTH = 32
MIN_TRAVEL_SPEED = 1e-3  # m/s: slower than this a body is taken as standing, not travelling
SAME_POSITION_M = 1e-6  # a remembered position this close to a law's is the state the law is about


class ContactLaw(NamedTuple):
    position: np.ndarray  # (3,) m, the body origin x0 the law is about
    velocity: np.ndarray  # (3,) m/s, v0
    force: np.ndarray  # (3,) N, F0: the contact force at (x0, v0)
    torque: np.ndarray  # (3,) N m about x0
    normal: np.ndarray  # (3,) unit, from the soil into the body (+z where it does not touch)
    penetration: float  # m, q0: > 0 F0 . n / k_e in contact, < 0 minus the clearance under the body
    normal_stiffness: float  # N/m, k_e >= 0: unloading
    normal_damping: float  # N s/m, >= 0
    stiffness: np.ndarray  # (3, 3) N/m, dF/dx of the elastic contact
    damping: np.ndarray  # (3, 3) N s/m, dF/dv
    contact_point: np.ndarray  # (3,) m, where the force acts (for the torque of its change)
    loading_stiffness: float = 0.0  # N/m, k_l >= 0: along the normal once the soil yields
    yield_margin: float = 0.0  # N, M >= 0: the normal force the soil adds elastically before it yields
    loading_exponent: float = 1.0  # p > 0: the loading curve's exponent (1: a line)

    def penetration_at(self, position) -> float:
        """q at a body position, m."""
        return self.penetration - float(self._penetration_gradient() @ (np.asarray(position, dtype=np.float64)
                                                                        - self.position))

    def _penetration_gradient(self) -> np.ndarray:
        """-dq/dx: the normal, less its part along the body's horizontal travel. A body that rolls
        or slides on meets the same ground ahead as it leaves behind, so travel along its motion
        does not press it in (with the whole normal, a wheel whose contact faces forward would
        be pushed up by its own progress)."""
        vx, vy = float(self.velocity[0]), float(self.velocity[1])
        speed = math.hypot(vx, vy)
        if speed <= MIN_TRAVEL_SPEED:
            return self.normal
        ex, ey = vx / speed, vy / speed
        along = self.normal[0] * ex + self.normal[1] * ey
        return self.normal - along * np.array([ex, ey, 0.0])

    def normal_force(self, q: float, deepest: float) -> float:
        """f(q) given the deepest penetration reached, N (>= 0)."""
        if q <= 0.0 or self.normal_stiffness <= 0.0:
            return 0.0
        q_d, f_d = self._kink(deepest)
        if q > q_d:
            return max(self._loading(q)[0], 0.0)
        return max(f_d + self.normal_stiffness * (q - q_d), 0.0)

    def force_at(self, position, velocity, deepest: float = -np.inf) -> np.ndarray:
        """F(x, v) (N); zero where the body does not press on the soil."""
        f = self.normal_force(self.penetration_at(position), deepest)
        if f <= 0.0:
            return np.zeros(3)
        dv = np.asarray(velocity, dtype=np.float64) - self.velocity
        return self.force + (f - self._normal_part()) * self.normal + self.damping @ dv

    def wrench_at(self, position, velocity, deepest: float = -np.inf) -> tuple[np.ndarray, np.ndarray]:
        """(force, torque about the body origin): the torque is F0's plus the moment of the change
        of force about the contact point."""
        force = self.force_at(position, velocity, deepest)
        if not force.any():
            return force, np.zeros(3)
        arm = self.contact_point - self.position
        return force, self.torque + np.cross(arm, force - self.force)

    def implicit_velocity(self, mass: float, position, velocity, h: float, external=(0.0, 0.0, 0.0),
                          free=(True, True, True), deepest: float = -np.inf) -> np.ndarray:
        """The velocity after a step h of implicit Euler under the law and an external force
        (gravity, suspension, drive), m v' = m v + h (F(x + h v', v') + F_ext), on the free axes
        (the others keep their velocity, as a rig holds them). Each branch of f is linear in v', so
        a branch is one 3 x 3 solve, the loading curve taken along its tangent at the step's start
        (or at the kink, where the body is short of it); the one whose end point lies on it is
        taken."""
        x = np.asarray(position, dtype=np.float64)
        v = np.asarray(velocity, dtype=np.float64)
        f_ext = np.asarray(external, dtype=np.float64)
        free = np.asarray(free, dtype=bool)
        flight = v.copy()
        flight[free] += h * f_ext[free] / mass
        if self.normal_stiffness <= 0.0:
            return flight
        n = self.normal
        g = self._penetration_gradient()
        q_d, f_d = self._kink(deepest)
        q_now = self.penetration_at(x)
        q_tangent = max(q_now, q_d)
        f_tangent, k_tangent = self._loading(q_tangent) if q_tangent > q_d else (f_d, self._loading(q_d)[1])
        base = self.force - self._normal_part() * n - self.damping @ self.velocity + f_ext
        for q_a, f_a, slope, pressing in ((q_tangent, f_tangent, k_tangent, True),
                                          (q_d, f_d, self.normal_stiffness, False)):
            # f(q') = f_a + slope (q_now - h g.v' - q_a): linear in v'.
            rhs = mass * v + h * (base + (f_a + slope * (q_now - q_a)) * n)
            matrix = mass * np.eye(3) - h * self.damping + h * h * slope * np.outer(n, g)
            solved = _solve_free(matrix, rhs, v, free)
            q_end = q_now - h * float(g @ solved)
            if (q_end > q_d) == pressing:
                break
        if q_end <= 0.0 or f_a + slope * (q_end - q_a) <= 0.0:
            return flight  # it leaves the soil within the step
        return solved

    def _normal_part(self) -> float:
        return max(self.penetration, 0.0) * self.normal_stiffness

    def _yield_point(self) -> tuple[float, float]:
        """(q_y, f_y): where the soil starts to yield."""
        if self.penetration > 0.0:
            return self.penetration + self.yield_margin / self.normal_stiffness, self._normal_part() + self.yield_margin
        return 0.0, 0.0  # out of contact: fresh soil yields from its surface

    def _loading(self, q: float) -> tuple[float, float]:
        """(f_l(q), f_l'(q)) on the loading curve, q at or beyond the yield point."""
        q_y, f_y = self._yield_point()
        k_l = self.loading_stiffness
        p = self.loading_exponent
        if f_y <= 0.0 or k_l <= 0.0 or not p > 0.0 or p == 1.0:  # a line (p = 0: a sender that sets none)
            return f_y + k_l * (q - q_y), k_l
        length = p * f_y / k_l
        stretch = (q - q_y + length) / length
        return f_y * stretch ** p, k_l * stretch ** (p - 1.0)

    def _kink(self, deepest: float) -> tuple[float, float]:
        """(q_k, f_k): the kink, the yield point or the deepest point reached beyond it."""
        q_y, f_y = self._yield_point()
        if deepest > q_y:
            return deepest, self._loading(deepest)[0]
        return q_y, f_y


def _solve_free(matrix, rhs, velocity, free):
    """Solve matrix v' = rhs for the free components of v', the others held at velocity's."""
    held = ~free
    solved = velocity.copy()
    if free.any():
        a = matrix[np.ix_(free, free)]
        b = rhs[free] - matrix[np.ix_(free, held)] @ velocity[held]
        solved[free] = np.linalg.solve(a, b)
    return solved


class ContactCoupling:
    """A client's side of the coupling for one body: the latest ContactLaw and the deepest
    penetration the body has reached since the state it is about (the client's last `memory`
    positions: poses reach the terrain, and its laws come back, a few steps late)."""

    def __init__(self, memory: int = 4):
        self.law: ContactLaw | None = None
        self._recent: collections.deque[np.ndarray] = collections.deque(maxlen=memory)
        self.deepest = -np.inf

    def update(self, law: ContactLaw) -> None:
        """A new law. Its deepest point is the deepest the body has reached since the state the
        law is about, where that state is among the remembered positions (the terrain has seen
        the body's path up to it); otherwise over all of them."""
        self.law = law
        recent = list(self._recent)
        for k in range(len(recent) - 1, -1, -1):
            if float(np.sum((recent[k] - law.position) ** 2)) <= SAME_POSITION_M ** 2:
                recent = recent[k + 1:]
                break
        self.deepest = max((law.penetration_at(p) for p in recent), default=-np.inf)

    def observe(self, position) -> None:
        """Remember a position the body has reached (a client with its own integrator calls
        this each of its steps; step() does it itself)."""
        x = np.array(position, dtype=np.float64)
        self._recent.append(x)
        if self.law is not None:
            self.deepest = max(self.deepest, self.law.penetration_at(x))

    def step(self, mass: float, position, velocity, h: float, external=(0.0, 0.0, 0.0),
             free=(True, True, True)) -> np.ndarray:
        """The body's velocity after h (implicit Euler under the law); remembers the new position."""
        x = np.asarray(position, dtype=np.float64)
        v = np.asarray(velocity, dtype=np.float64)
        if self.law is None:
            mask = np.asarray(free, dtype=bool)
            v = v.copy()
            v[mask] += h * np.asarray(external, dtype=np.float64)[mask] / mass
        else:
            v = self.law.implicit_velocity(mass, x, v, h, external, free, self.deepest)
        self.observe(x + h * v)
        return v

    def wrench(self, position, velocity) -> tuple[np.ndarray, np.ndarray]:
        """The law's force and torque at the body's state (for a client with its own integrator)."""
        if self.law is None:
            return np.zeros(3), np.zeros(3)
        return self.law.wrench_at(position, velocity, self.deepest)


def loading_exponent(shape: int, bekker_n: float) -> float:
    """The exponent of a shape's Bekker load in its sinkage z: a flat face bears k z^n over a
    fixed area (p = n), a wheel on its rim over a contact as long as sqrt(D z) (p = n + 1/2:
    Bekker's rigid wheel, materials.rigid_wheel_sinkage_closed_form), a ball over a disc of area
    pi D z (p = n + 1)."""
    kind = int(shape)  # an int compare: a step asks once for every body
    if kind == CYLINDER:
        return bekker_n + 0.5
    if kind == SPHERE:
        return bekker_n + 1.0
    return bekker_n


def contact_law_from_columns(law_row: np.ndarray, position: np.ndarray, velocity: np.ndarray,
                             contact_point: np.ndarray, normal: np.ndarray, penetration: float,
                             normal_stiffness: float, exponent: float = 1.0) -> ContactLaw:
    """A ContactLaw from one body's row of StepLoads.law (the LAW_* columns of core.state, its
    arrays views of the row), the body's state at the step's end, the normal, penetration and
    unloading stiffness the row gives (kernels.body_report_values) and its loading curve's
    exponent (loading_exponent)."""
    return ContactLaw(position, velocity, law_row[LAW_FORCE:LAW_FORCE + 3], law_row[LAW_TORQUE:LAW_TORQUE + 3],
                      normal, penetration, normal_stiffness, float(law_row[LAW_NORMAL_DAMPING]),
                      law_row[LAW_STIFFNESS:LAW_STIFFNESS + 9].reshape(3, 3),
                      law_row[LAW_DAMPING:LAW_DAMPING + 9].reshape(3, 3), contact_point,
                      float(law_row[LAW_LOADING_STIFFNESS]), float(law_row[LAW_YIELD_MARGIN]), exponent)
