"""Rigid-body dynamics of eq. (9) on SE(3) and the plant that drives it from module commands.

Eq. (9) in the paper's frames (world NED, body FRD, gravity ``+g e3``)::

    p_dot     = v
    M_m v_dot = M_m g e3 + R f_c + f_d          f_d: world NED (N)
    R_dot     = R skew(omega)
    J_m w_dot = -omega x J_m omega + tau_c + tau_d    tau_d: body FRD (N m)

``f_c, tau_c`` (body FRD) are held constant over a step (zero-order hold of the
commands); ``f_d, tau_d`` are evaluated at the stage times, so a time-varying
disturbance is integrated to fourth order.

Integrator: Runge-Kutta-Munthe-Kaas of order 4 (RKMK4). The attitude is written
``R(t) = R_k exp(skew(theta(t)))`` with ``theta_dot = dexp^-1_{-theta}(omega)``; the classical
RK4 tableau is applied to ``(p, v, theta, omega)`` and ``R_{k+1} = R_k exp(theta)``, so R
stays on SO(3) to round-off (no renormalisation) and the step is fourth-order accurate.
``dexp^-1`` is truncated after the second bracket, enough for order 4.

The step is written out on Python floats: for 3-vectors a CPython float expression is
several times faster than a NumPy call. Euler's equation is integrated in the principal
axes of J_m (diagonal there), converted at the boundary (see :class:`RigidBody`).

>>> import numpy as np
>>> body = RigidBody(mass=2.0, inertia=np.diag([0.1, 0.1, 0.2]), gravity=9.81)
>>> body.step((0.0, 0.0, -2.0 * 9.81, 0.0, 0.0, 0.1), None, 0.0, 0.01)   # hover thrust, yaw torque
>>> s = body.state()
>>> bool(abs(s.velocity[2]) < 1e-15), round(float(s.angular_velocity[2]), 12)   # tau / J_z * dt
(True, 0.005)
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_model.state import RigidBodyState
from modular_vtol_model.vehicle import Vehicle
from modular_vtol_sim.actuators import ActuatorModel, ActuatorOptions
from modular_vtol_sim.disturbances import DisturbanceSet

#: Default plant step (s), the issue's 1 ms.
DEFAULT_TIME_STEP = 1e-3

#: Below this squared rotation angle (rad^2) the exponential map uses its Taylor series
#: to a^4: the first dropped term is a^6 / 5040 < 2e-16 for a < 0.01 rad, i.e. exact
#: in double precision, and it avoids the cancellation in (1 - cos a) / a^2.
SMALL_ANGLE_SQUARED = 1e-4

#: Off-diagonal inertia below this fraction of the largest entry counts as zero (the
#: body axes are then principal): 1e-12 is round-off on inertias assembled from module
#: positions, far below any physical product of inertia.
PRINCIPAL_AXIS_TOLERANCE = 1e-12

#: A function of time (s) giving the disturbance ``(f_d world NED (N) x3, tau_d body FRD (N m) x3)``.
DisturbanceFunction = Callable[[float], tuple[float, float, float, float, float, float]]


class DivergenceError(ArithmeticError):
    """The state became non-finite; the rigid body keeps its last finite state."""


def yaw_matrix(yaw: float) -> NDArray[np.float64]:
    """Rotation by ``yaw`` (rad) about the NED z axis, (3, 3)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_euler(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (ZYX, body FRD -> world NED), (3, 3)."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return yaw_matrix(yaw) @ ry @ rx


_NO_DISTURBANCE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
_TWELFTH = 1.0 / 12.0
# Taylor coefficients of sin(a)/a = 1 - a^2/6 + a^4/120 and (1 - cos a)/a^2 = 1/2 - a^2/24 + a^4/720.
_SIXTH, _S5, _C4, _C6 = 1.0 / 6.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 720.0


class RigidBody:
    """The rigid body of eq. (9), integrated by RKMK4 (see the module docstring).

    Internally the attitude and angular velocity are those of the principal axes of
    J_m (``R_p = R Q``, ``omega_p = Q^T omega`` with ``J_m = Q diag(J_p) Q^T``), where
    Euler's equation is diagonal; the paper itself assumes the body axes principal
    (Section II-C). Q is the identity when J_m is diagonal (every shipped vehicle
    without an off-axis payload), and every input and output is in body FRD.

    Args:
        mass: M_m (kg), modules plus payload.
        inertia: J_m, (3, 3) about the centre of mass, body FRD (kg m^2), symmetric
            positive definite (need not be diagonal).
        gravity: g (m/s^2), along +z of NED.
        state: initial state; at rest at the origin, level, by default.
    """

    def __init__(
        self, mass: float, inertia: ArrayLike, gravity: float, state: RigidBodyState | None = None
    ) -> None:
        inertia_m = np.asarray(inertia, dtype=float)
        if not (mass > 0 and math.isfinite(mass)):
            raise ValueError(f'mass must be finite and > 0, got {mass}')
        if inertia_m.shape != (3, 3) or not np.all(np.isfinite(inertia_m)):
            raise ValueError('inertia must be a finite (3, 3) matrix')
        scale = float(np.abs(inertia_m).max())
        if not np.allclose(inertia_m, inertia_m.T, rtol=0.0, atol=PRINCIPAL_AXIS_TOLERANCE * scale):
            raise ValueError('inertia must be symmetric')
        if np.linalg.eigvalsh(inertia_m).min() <= 0:
            raise ValueError('inertia must be positive definite')
        self.mass = float(mass)
        self.gravity = float(gravity)
        self.inertia = inertia_m.copy()
        off_diagonal = inertia_m - np.diag(np.diag(inertia_m))
        if np.abs(off_diagonal).max() <= PRINCIPAL_AXIS_TOLERANCE * scale:
            moments, axes = np.diag(inertia_m).copy(), None
        else:
            moments, axes = np.linalg.eigh(0.5 * (inertia_m + inertia_m.T))
            if np.linalg.det(axes) < 0:
                axes[:, 2] = -axes[:, 2]
        #: Q, (3, 3) principal axes as columns in body FRD; None when J_m is diagonal.
        self.principal_axes = axes
        self._axes_t = None if axes is None else tuple(float(v) for v in axes.T.ravel())  # Q^T row-major
        jx, jy, jz = (float(m) for m in moments)
        self._euler = (1.0 / jx, 1.0 / jy, 1.0 / jz, (jy - jz) / jx, (jz - jx) / jy, (jx - jy) / jz)
        self._x: tuple[float, ...] = ()
        self.set_state(state or RigidBodyState())

    # ----- state --------------------------------------------------------------------
    def set_state(self, state: RigidBodyState) -> None:
        """Replace the state; R is re-orthonormalised (nearest rotation) first.

        Raises:
            ValueError: a field has the wrong shape or is not finite, or R is not a
                proper rotation.
        """
        p = np.asarray(state.position, dtype=float)
        v = np.asarray(state.velocity, dtype=float)
        rot = np.asarray(state.rotation, dtype=float)
        w = np.asarray(state.angular_velocity, dtype=float)
        if p.shape != (3,) or v.shape != (3,) or w.shape != (3,) or rot.shape != (3, 3):
            raise ValueError('state needs position, velocity, angular_velocity (3,) and rotation (3, 3)')
        if not all(np.all(np.isfinite(x)) for x in (p, v, rot, w)):
            raise ValueError('state must be finite')
        if np.linalg.det(rot) <= 0:
            raise ValueError('rotation must be a proper rotation (det > 0)')
        u, _, vt = np.linalg.svd(rot)
        rot = u @ vt
        if self.principal_axes is not None:
            rot, w = rot @ self.principal_axes, self.principal_axes.T @ w
        self._x = tuple(float(c) for c in np.concatenate([p, v, rot.ravel(), w]))

    def state(self) -> RigidBodyState:
        """A copy of the current state (body FRD, world NED)."""
        x = np.array(self._x)
        rot, w = x[6:15].reshape(3, 3), x[15:18]
        if self.principal_axes is not None:
            rot, w = rot @ self.principal_axes.T, self.principal_axes @ w
        return RigidBodyState(position=x[0:3], velocity=x[3:6], rotation=rot, angular_velocity=w)

    def kinetic_energy(self) -> float:
        """1/2 M |v|^2 + 1/2 omega . J omega (J)."""
        s = self.state()
        return 0.5 * self.mass * float(s.velocity @ s.velocity) + 0.5 * float(
            s.angular_velocity @ self.inertia @ s.angular_velocity
        )

    def angular_momentum_world(self) -> NDArray[np.float64]:
        """R J omega, world NED (kg m^2/s), (3,): conserved without torque."""
        s = self.state()
        return s.rotation @ (self.inertia @ s.angular_velocity)

    # ----- eq. (9) ------------------------------------------------------------------
    def step(self, wrench: Sequence[float], disturbance: DisturbanceFunction | None, t: float, dt: float) -> None:
        """Advance eq. (9) by ``dt`` (s) from time ``t`` (s) with one RKMK4 step.

        Args:
            wrench: ``[f_c (N); tau_c (N m)]``, 6 numbers, body FRD, held over the step.
            disturbance: ``t -> (f_d world NED, tau_d body FRD)``, evaluated at t,
                t + dt/2 and t + dt; None for none.

        Raises:
            DivergenceError: the new state is not finite (the old one is kept).
        """
        (px, py, pz, vx, vy, vz, r00, r01, r02, r10, r11, r12, r20, r21, r22, wx, wy, wz) = self._x
        ix, iy, iz, ex, ey, ez = self._euler
        fx, fy, fz, tcx, tcy, tcz = wrench
        if disturbance is None:
            d1 = d2 = d4 = _NO_DISTURBANCE
            q1x, q1y, q1z = tcx, tcy, tcz
            q2x, q2y, q2z = q1x, q1y, q1z
            q4x, q4y, q4z = q1x, q1y, q1z
        else:
            d1 = disturbance(t)
            d2 = disturbance(t + 0.5 * dt)
            d4 = disturbance(t + dt)
            q1x, q1y, q1z = tcx + d1[3], tcy + d1[4], tcz + d1[5]
            q2x, q2y, q2z = tcx + d2[3], tcy + d2[4], tcz + d2[5]
            q4x, q4y, q4z = tcx + d4[3], tcy + d4[4], tcz + d4[5]
        if self._axes_t is not None:  # body FRD -> principal axes: Q^T x
            a00, a01, a02, a10, a11, a12, a20, a21, a22 = self._axes_t
            fx, fy, fz = a00 * fx + a01 * fy + a02 * fz, a10 * fx + a11 * fy + a12 * fz, a20 * fx + a21 * fy + a22 * fz
            q1x, q1y, q1z = (a00 * q1x + a01 * q1y + a02 * q1z, a10 * q1x + a11 * q1y + a12 * q1z,
                             a20 * q1x + a21 * q1y + a22 * q1z)
            q2x, q2y, q2z = (a00 * q2x + a01 * q2y + a02 * q2z, a10 * q2x + a11 * q2y + a12 * q2z,
                             a20 * q2x + a21 * q2y + a22 * q2z)
            q4x, q4y, q4z = (a00 * q4x + a01 * q4y + a02 * q4z, a10 * q4x + a11 * q4y + a12 * q4z,
                             a20 * q4x + a21 * q4y + a22 * q4z)  # fmt: skip
        h = dt
        hh = 0.5 * dt
        try:
            # Written out in full (no helper calls: this is the hot loop of every run).
            # Per stage: Euler's equation in principal axes,
            #   omega_dot_x = tau_x / J_x + (J_y - J_z) / J_x omega_y omega_z  (and cyclic);
            # the rotation-vector kinematics of R = R_k exp(skew(theta)) truncated for RKMK4,
            #   theta_dot = omega + 1/2 theta x omega + 1/12 theta x (theta x omega);
            # and the stage force b_i = exp(skew(theta_i)) f_c by Rodrigues' formula
            # (series below SMALL_ANGLE_SQUARED), rotated by R_k further down.
            # stage 1 (theta = 0, theta_dot = omega)
            a1x = q1x * ix + ex * wy * wz
            a1y = q1y * iy + ey * wz * wx
            a1z = q1z * iz + ez * wx * wy
            # stage 2
            w2x, w2y, w2z = wx + hh * a1x, wy + hh * a1y, wz + hh * a1z
            t2x, t2y, t2z = hh * wx, hh * wy, hh * wz
            cx = t2y * w2z - t2z * w2y
            cy = t2z * w2x - t2x * w2z
            cz = t2x * w2y - t2y * w2x
            k2x = w2x + 0.5 * cx + (t2y * cz - t2z * cy) * _TWELFTH
            k2y = w2y + 0.5 * cy + (t2z * cx - t2x * cz) * _TWELFTH
            k2z = w2z + 0.5 * cz + (t2x * cy - t2y * cx) * _TWELFTH
            a2x = q2x * ix + ex * w2y * w2z
            a2y = q2y * iy + ey * w2z * w2x
            a2z = q2z * iz + ez * w2x * w2y
            a2 = t2x * t2x + t2y * t2y + t2z * t2z
            if a2 < SMALL_ANGLE_SQUARED:
                s = 1.0 - a2 * (_SIXTH - a2 * _S5)
                c = 0.5 - a2 * (_C4 - a2 * _C6)
            else:
                a = math.sqrt(a2)
                s = math.sin(a) / a
                c = (1.0 - math.cos(a)) / a2
            cx = t2y * fz - t2z * fy
            cy = t2z * fx - t2x * fz
            cz = t2x * fy - t2y * fx
            b2x = fx + s * cx + c * (t2y * cz - t2z * cy)
            b2y = fy + s * cy + c * (t2z * cx - t2x * cz)
            b2z = fz + s * cz + c * (t2x * cy - t2y * cx)
            # stage 3
            w3x, w3y, w3z = wx + hh * a2x, wy + hh * a2y, wz + hh * a2z
            t3x, t3y, t3z = hh * k2x, hh * k2y, hh * k2z
            cx = t3y * w3z - t3z * w3y
            cy = t3z * w3x - t3x * w3z
            cz = t3x * w3y - t3y * w3x
            k3x = w3x + 0.5 * cx + (t3y * cz - t3z * cy) * _TWELFTH
            k3y = w3y + 0.5 * cy + (t3z * cx - t3x * cz) * _TWELFTH
            k3z = w3z + 0.5 * cz + (t3x * cy - t3y * cx) * _TWELFTH
            a3x = q2x * ix + ex * w3y * w3z
            a3y = q2y * iy + ey * w3z * w3x
            a3z = q2z * iz + ez * w3x * w3y
            a2 = t3x * t3x + t3y * t3y + t3z * t3z
            if a2 < SMALL_ANGLE_SQUARED:
                s = 1.0 - a2 * (_SIXTH - a2 * _S5)
                c = 0.5 - a2 * (_C4 - a2 * _C6)
            else:
                a = math.sqrt(a2)
                s = math.sin(a) / a
                c = (1.0 - math.cos(a)) / a2
            cx = t3y * fz - t3z * fy
            cy = t3z * fx - t3x * fz
            cz = t3x * fy - t3y * fx
            b3x = fx + s * cx + c * (t3y * cz - t3z * cy)
            b3y = fy + s * cy + c * (t3z * cx - t3x * cz)
            b3z = fz + s * cz + c * (t3x * cy - t3y * cx)
            # stage 4
            w4x, w4y, w4z = wx + h * a3x, wy + h * a3y, wz + h * a3z
            t4x, t4y, t4z = h * k3x, h * k3y, h * k3z
            cx = t4y * w4z - t4z * w4y
            cy = t4z * w4x - t4x * w4z
            cz = t4x * w4y - t4y * w4x
            k4x = w4x + 0.5 * cx + (t4y * cz - t4z * cy) * _TWELFTH
            k4y = w4y + 0.5 * cy + (t4z * cx - t4x * cz) * _TWELFTH
            k4z = w4z + 0.5 * cz + (t4x * cy - t4y * cx) * _TWELFTH
            a4x = q4x * ix + ex * w4y * w4z
            a4y = q4y * iy + ey * w4z * w4x
            a4z = q4z * iz + ez * w4x * w4y
            a2 = t4x * t4x + t4y * t4y + t4z * t4z
            if a2 < SMALL_ANGLE_SQUARED:
                s = 1.0 - a2 * (_SIXTH - a2 * _S5)
                c = 0.5 - a2 * (_C4 - a2 * _C6)
            else:
                a = math.sqrt(a2)
                s = math.sin(a) / a
                c = (1.0 - math.cos(a)) / a2
            cx = t4y * fz - t4z * fy
            cy = t4z * fx - t4x * fz
            cz = t4x * fy - t4y * fx
            b4x = fx + s * cx + c * (t4y * cz - t4z * cy)
            b4y = fy + s * cy + c * (t4z * cx - t4x * cz)
            b4z = fz + s * cz + c * (t4x * cy - t4y * cx)

            h6 = h / 6.0
            nwx = wx + h6 * (a1x + 2.0 * (a2x + a3x) + a4x)
            nwy = wy + h6 * (a1y + 2.0 * (a2y + a3y) + a4y)
            nwz = wz + h6 * (a1z + 2.0 * (a2z + a3z) + a4z)
            thx = h6 * (wx + 2.0 * (k2x + k3x) + k4x)
            thy = h6 * (wy + 2.0 * (k2y + k3y) + k4y)
            thz = h6 * (wz + 2.0 * (k2z + k3z) + k4z)

            # Translation: a_i = g e3 + (R_k b_i + f_d,i) / M, linear in R_k, so the
            # stage sums are rotated once. v: (a1 + 2 a2 + 2 a3 + a4) h/6;
            # p: h v_k + h^2/6 (a1 + a2 + a3).
            inv_m = 1.0 / self.mass
            g = self.gravity
            svx, svy, svz = fx + 2.0 * (b2x + b3x) + b4x, fy + 2.0 * (b2y + b3y) + b4y, fz + 2.0 * (b2z + b3z) + b4z
            spx, spy, spz = fx + b2x + b3x, fy + b2y + b3y, fz + b2z + b3z
            dvx = (r00 * svx + r01 * svy + r02 * svz + d1[0] + 4.0 * d2[0] + d4[0]) * inv_m
            dvy = (r10 * svx + r11 * svy + r12 * svz + d1[1] + 4.0 * d2[1] + d4[1]) * inv_m
            dvz = (r20 * svx + r21 * svy + r22 * svz + d1[2] + 4.0 * d2[2] + d4[2]) * inv_m + 6.0 * g
            dpx = (r00 * spx + r01 * spy + r02 * spz + d1[0] + 2.0 * d2[0]) * inv_m
            dpy = (r10 * spx + r11 * spy + r12 * spz + d1[1] + 2.0 * d2[1]) * inv_m
            dpz = (r20 * spx + r21 * spy + r22 * spz + d1[2] + 2.0 * d2[2]) * inv_m + 3.0 * g
            hh6 = h * h6
            npx, npy, npz = px + h * vx + hh6 * dpx, py + h * vy + hh6 * dpy, pz + h * vz + hh6 * dpz
            nvx, nvy, nvz = vx + h6 * dvx, vy + h6 * dvy, vz + h6 * dvz

            # R_{k+1} = R_k exp(skew(theta)), E = I + s K + c K^2.
            a2 = thx * thx + thy * thy + thz * thz
            if a2 < SMALL_ANGLE_SQUARED:
                s = 1.0 - a2 * (_SIXTH - a2 * _S5)
                c = 0.5 - a2 * (_C4 - a2 * _C6)
            else:
                a = math.sqrt(a2)
                s = math.sin(a) / a
                c = (1.0 - math.cos(a)) / a2
        except (ValueError, OverflowError) as exc:
            raise DivergenceError(f'state diverged at t = {t:.6g} s: {exc}') from None
        sx, sy, sz = s * thx, s * thy, s * thz
        cxy, cxz, cyz = c * thx * thy, c * thx * thz, c * thy * thz
        e00 = 1.0 - c * (thy * thy + thz * thz)
        e11 = 1.0 - c * (thx * thx + thz * thz)
        e22 = 1.0 - c * (thx * thx + thy * thy)
        e01, e10 = cxy - sz, cxy + sz
        e02, e20 = cxz + sy, cxz - sy
        e12, e21 = cyz - sx, cyz + sx
        new = (
            npx, npy, npz, nvx, nvy, nvz,
            r00 * e00 + r01 * e10 + r02 * e20, r00 * e01 + r01 * e11 + r02 * e21, r00 * e02 + r01 * e12 + r02 * e22,
            r10 * e00 + r11 * e10 + r12 * e20, r10 * e01 + r11 * e11 + r12 * e21, r10 * e02 + r11 * e12 + r12 * e22,
            r20 * e00 + r21 * e10 + r22 * e20, r20 * e01 + r21 * e11 + r22 * e21, r20 * e02 + r21 * e12 + r22 * e22,
            nwx, nwy, nwz,
        )  # fmt: skip
        check = npx + npy + npz + nvx + nvy + nvz + nwx + nwy + nwz + a2
        if check - check != 0.0:  # NaN or Inf anywhere above
            raise DivergenceError(f'state diverged at t = {t:.6g} s (non-finite)')
        self._x = new

    def rest_on_ground(self, ground_z: float) -> bool:
        """Keep the centre of mass at or above the plane ``z = ground_z`` (NED, m).

        Contact is inelastic and sticky: below the plane the vehicle is put on it and
        its velocity and angular velocity are zeroed while it pushes into the ground.
        A deliberately simple model (the issue asks for an optional ground plane, not
        landing dynamics). Returns whether the vehicle is in contact.
        """
        x = self._x
        if x[2] < ground_z:
            return False
        self._x = (x[0], x[1], ground_z, 0.0, 0.0, min(x[5], 0.0)) + x[6:15] + (0.0, 0.0, 0.0)
        return True


@dataclass(frozen=True)
class GroundPlane:
    """An optional ground: the plane ``z = height`` in world NED (m); height 0 is the origin's level."""

    height: float = 0.0


class Plant:
    """The simulated vehicle: actuators (eq. 2 with the actual thrust), eq. (9), disturbances.

    Call sequence (what the sim node and the headless loop do)::

        plant = Plant(vehicle, dt=1e-3, actuators=ActuatorOptions(thrust_time_constant=0.02),
                      disturbances=DisturbanceSet([...]), initial_state=RigidBodyState.at_rest([0, 0, -1]))
        plant.set_commands(commands)        # (N, 4) [T, ax, ay, az]; held until replaced
        plant.step()                        # advance dt; plant.time += dt
        plant.state                         # RigidBodyState (world NED, body FRD)
        plant.true_wrench                   # (6,) [f_c; tau_c] body FRD of the last step
        plant.disturbance_wrench_body       # (6,) [R^T f_d; tau_d] body FRD at plant.time
        plant.disturbances.set_runtime_wrench(force_ned, torque_frd)   # at run time

    Args:
        vehicle: the vehicle (mass, inertia, B_FA, limits; payload included).
        dt: plant step (s).
        actuators: actuator options (lag, vane rate limit).
        disturbances: f_d (world NED) and tau_d (body FRD) as functions of time.
        ground: optional ground plane.
        initial_state: initial state; at rest at the origin by default.
        initial_inputs: (N, 4) initial actual module inputs; hover by default.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        dt: float = DEFAULT_TIME_STEP,
        actuators: ActuatorOptions | None = None,
        disturbances: DisturbanceSet | None = None,
        ground: GroundPlane | None = None,
        initial_state: RigidBodyState | None = None,
        initial_inputs: ArrayLike | None = None,
    ) -> None:
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f'dt must be finite and > 0, got {dt}')
        self.vehicle = vehicle
        self.dt = float(dt)
        self.body = RigidBody(vehicle.total_mass, vehicle.inertia, vehicle.gravity, initial_state)
        self.actuators = ActuatorModel(vehicle, actuators or ActuatorOptions(), initial_inputs)
        self.disturbances = disturbances if disturbances is not None else DisturbanceSet()
        self.ground = ground
        self.time = 0.0  # s, plant time
        self._start_time = 0.0
        self.steps = 0
        self.diverged = False
        self.on_ground = False
        self._wrench: tuple[float, ...] = self.actuators.body_wrench()

    def set_commands(self, commands: ArrayLike) -> None:
        """Hold new module commands ``(N, 4) [T (N), alpha_x, alpha_y, alpha_z (rad)]``.

        Commands outside the input box are clipped (see :attr:`commands_clipped`).

        Raises:
            ValueError: wrong shape or non-finite; the previous commands stay in force.
        """
        self.actuators.set_commands(commands)

    @property
    def commands_clipped(self) -> bool:
        """Whether the held commands were outside the input box of eq. (4)."""
        return self.actuators.clipped

    def step(self, commands: ArrayLike | None = None) -> bool:
        """Advance by ``dt``; optionally set commands first. Returns False once diverged.

        After divergence the plant holds its last finite state and :attr:`diverged` is
        True; it never raises for it.
        """
        if commands is not None:
            self.set_commands(commands)
        if self.diverged:
            return False
        wrench = self.actuators.advance(self.dt)
        self._wrench = wrench
        disturbance = self.disturbances.evaluate if self.disturbances.active else None
        try:
            self.body.step(wrench, disturbance, self.time, self.dt)
        except DivergenceError:
            self.diverged = True
            return False
        if self.ground is not None:
            self.on_ground = self.body.rest_on_ground(self.ground.height)
        self.steps += 1
        self.time = self._start_time + self.steps * self.dt  # no accumulated round-off
        return True

    def run(self, duration: float) -> bool:
        """Step for ``duration`` (s) with the held commands; False once diverged."""
        for _ in range(int(round(duration / self.dt))):
            if not self.step():
                return False
        return True

    @property
    def state(self) -> RigidBodyState:
        """The current state (copy)."""
        return self.body.state()

    def reset(self, state: RigidBodyState | None = None, time: float = 0.0) -> None:
        """Restart at ``state`` (at rest at the origin by default), actuators at hover."""
        self.body.set_state(state or RigidBodyState())
        self.actuators.reset()
        self.time = self._start_time = float(time)
        self.steps = 0
        self.diverged = False
        self._wrench = self.actuators.body_wrench()

    @property
    def module_inputs(self) -> NDArray[np.float64]:
        """The actual inputs after lag and rate limit, (N, 4) [T (N), alpha (rad) x3]."""
        return self.actuators.inputs.copy()

    @property
    def true_wrench(self) -> NDArray[np.float64]:
        """[f_c; tau_c] body FRD (N, N m) applied over the last step, from eq. (2) with the actual thrust."""
        return np.array(self._wrench)

    @property
    def disturbance_force_world(self) -> NDArray[np.float64]:
        """f_d at :attr:`time`, world NED (N), (3,)."""
        return np.array(self.disturbances.evaluate(self.time)[0:3])

    @property
    def disturbance_torque_body(self) -> NDArray[np.float64]:
        """tau_d at :attr:`time`, body FRD (N m), (3,)."""
        return np.array(self.disturbances.evaluate(self.time)[3:6])

    @property
    def disturbance_wrench_body(self) -> NDArray[np.float64]:
        """[R^T f_d; tau_d] at :attr:`time`, both body FRD (N, N m), (6,): for a body-frame message."""
        d = np.array(self.disturbances.evaluate(self.time))
        rot = self.body.state().rotation
        return np.concatenate([rot.T @ d[0:3], d[3:6]])
