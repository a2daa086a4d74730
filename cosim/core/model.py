"""Linear rigid-body model of the table: mass, stiffness, actuator and sensor matrices."""

from __future__ import annotations

from functools import cached_property

import numpy as np

from .errors import ParameterError
from .parameters import AvisParameters

__all__ = ["AvisModel", "skew", "point_jacobian"]


def skew(p) -> np.ndarray:
    """Cross-product matrix ``[p]x`` with ``skew(p) @ v == np.cross(p, v)``.

    Parameters
    ----------
    p : array_like, shape (3,)
        A vector.
    """
    px, py, pz = np.asarray(p, dtype=float)
    return np.array([[0.0, -pz, py], [pz, 0.0, -px], [-py, px, 0.0]])


def point_jacobian(p) -> np.ndarray:
    """``J(p) = [I3, -[p]x]`` (3x6): small motion of body point ``p`` is ``J(p) q``.

    Parameters
    ----------
    p : array_like, shape (3,)
        A point of the plate [m].
    """
    return np.hstack([np.eye(3), -skew(p)])


#: geometry key -> its matrices (read-only), the oldest dropped past _GEOMETRY_KEPT
_GEOMETRY: dict = {}
_GEOMETRY_KEPT = 8


class AvisModel:
    """Matrices of the 6-DoF table for given :class:`AvisParameters`.

    Equation of motion (docs/theory.md)::

        M ddq = -K (q - q_b) - D (dq - dq_b) + Ba f,     f = Ba⁺ U

    with ``q = [x y z phi_x phi_y phi_z]``. The state is ``X = [q; dq]`` (12),
    ``U`` the generalised force ``[f_x f_y f_z tau_x tau_y tau_z]`` and the
    ground input ``[q_b; dq_b]`` (12).

    Parameters
    ----------
    params : AvisParameters, optional
        The table's parameters (default: Table 1).

    Raises
    ------
    ParameterError
        If ``Ba`` or ``R`` is rank deficient (an axis is neither actuated nor
        observable).
    """

    n = 12
    m_out = 6
    #: The matrices that depend on the geometry alone (not on the mass or inertias).
    GEOMETRY = ("K", "D", "Ba", "R")

    def __init__(self, params: AvisParameters | None = None):
        self.params = AvisParameters() if params is None else params
        if not isinstance(self.params, AvisParameters):
            raise ParameterError(
                f"params must be an AvisParameters, got {type(self.params).__name__}")
        # a sweep over the mass builds a model a run: its geometry's matrices once (keyed
        # on every input of K, D, Ba and R)
        p = self.params
        key = b"".join(np.ascontiguousarray(a).tobytes() for a in (
            p.spring_positions, p.spring_stiffness, p.spring_damping,
            p.actuator_positions, p.actuator_directions, p.sensor_positions,
            p.sensor_directions))
        known = _GEOMETRY.get(key)
        if known is not None:
            self.__dict__.update(known)
            return
        for name, mat in (("Ba", self.Ba), ("R", self.R)):
            rank = np.linalg.matrix_rank(mat)
            if rank < 6:
                raise ParameterError(
                    f"{name} has rank {rank}, expected 6: the actuator/sensor geometry "
                    f"leaves an axis {'unactuated' if name == 'Ba' else 'unobserved'}; "
                    "check the lever arms (l_* for Ba, L_* for R)")
        if len(_GEOMETRY) >= _GEOMETRY_KEPT:
            _GEOMETRY.pop(next(iter(_GEOMETRY)))
        _GEOMETRY[key] = {name: getattr(self, name) for name in self.GEOMETRY}

    # --- mechanical matrices ----------------------------------------------------------
    @cached_property
    def M(self) -> np.ndarray:
        """Mass matrix ``diag(m, m, m, Jxx, Jyy, Jzz)``."""
        p = self.params
        return np.diag([p.m, p.m, p.m, p.Jxx, p.Jyy, p.Jzz])

    @cached_property
    def Minv(self) -> np.ndarray:
        return np.diag(1.0 / np.diag(self.M))

    def _spring_sum(self, coeff: np.ndarray) -> np.ndarray:
        out = np.zeros((6, 6))
        for p_i, c_i in zip(self.params.spring_positions, coeff, strict=True):
            J = point_jacobian(p_i)
            out += J.T @ np.diag(c_i) @ J
        return out

    @cached_property
    def K(self) -> np.ndarray:
        """Stiffness matrix ``sum_i J_i' diag(k_i) J_i`` (6x6, symmetric)."""
        return self._spring_sum(self.params.spring_stiffness)

    @cached_property
    def D(self) -> np.ndarray:
        """Damping matrix ``sum_i J_i' diag(c_i) J_i`` (6x6, symmetric)."""
        return self._spring_sum(self.params.spring_damping)

    # --- actuators and sensors --------------------------------------------------------
    @cached_property
    def Ba(self) -> np.ndarray:
        """Actuator matrix (6x8): column j is ``[e_j; p_j x e_j]``."""
        p = self.params
        cols = [np.concatenate([e, np.cross(r, e)])
                for r, e in zip(p.actuator_positions, p.actuator_directions, strict=True)]
        return np.column_stack(cols)

    @cached_property
    def Ba_pinv(self) -> np.ndarray:
        """Minimum-norm force allocation ``Ba'(Ba Ba')^-1`` (8x6), Eq. (8)."""
        Ba = self.Ba
        return Ba.T @ np.linalg.inv(Ba @ Ba.T)

    @cached_property
    def R(self) -> np.ndarray:
        """Sensor matrix (8x6): sensor ``i`` reads ``e_i' J(p_i) q`` (Eq. A4)."""
        p = self.params
        rows = [e @ point_jacobian(r)
                for r, e in zip(p.sensor_positions, p.sensor_directions, strict=True)]
        return np.vstack(rows)

    @cached_property
    def R_pinv(self) -> np.ndarray:
        """Least-squares pose reconstruction ``(R'R)^-1 R'`` (6x8)."""
        R = self.R
        return np.linalg.inv(R.T @ R) @ R.T

    # --- state space ------------------------------------------------------------------
    @cached_property
    def A(self) -> np.ndarray:
        """``[[0, I], [-M^-1 K, -M^-1 D]]`` (12x12)."""
        Z, I = np.zeros((6, 6)), np.eye(6)
        return np.block([[Z, I], [-self.Minv @ self.K, -self.Minv @ self.D]])

    @cached_property
    def B(self) -> np.ndarray:
        """Input matrix of the generalised force ``U``: ``[0; M^-1]`` (12x6)."""
        return np.vstack([np.zeros((6, 6)), self.Minv])

    @cached_property
    def Ba_state(self) -> np.ndarray:
        """Input matrix of the actuator forces ``f``: ``B Ba`` (12x8)."""
        return self.B @ self.Ba

    @cached_property
    def Bg(self) -> np.ndarray:
        """Input matrix of the ground motion ``[q_b; dq_b]``: ``[0 0; M^-1 K, M^-1 D]``."""
        return np.vstack([np.zeros((6, 12)), self.Minv @ np.hstack([self.K, self.D])])

    @cached_property
    def C(self) -> np.ndarray:
        """Pose output ``Y = [I 0] X`` (6x12)."""
        return np.hstack([np.eye(6), np.zeros((6, 6))])

    @cached_property
    def ground_velocity_gain(self) -> np.ndarray:
        """``M^-1 D``: jump of ``dq`` per unit step of ``q_b`` (the damper impulse)."""
        return self.Minv @ self.D

    def natural_frequencies(self) -> np.ndarray:
        """Undamped natural frequencies [Hz], sorted, from ``K v = w^2 M v``."""
        Ls = np.diag(1.0 / np.sqrt(np.diag(self.M)))
        w2 = np.linalg.eigvalsh(Ls @ self.K @ Ls)
        return np.sqrt(np.clip(w2, 0.0, None)) / (2 * np.pi)

    # freeze the cached arrays, so a caller cannot corrupt the model by accident
    def __getattribute__(self, name):
        value = super().__getattribute__(name)
        if isinstance(value, np.ndarray) and value.flags.writeable and name[0].isupper():
            value.setflags(write=False)
        return value
