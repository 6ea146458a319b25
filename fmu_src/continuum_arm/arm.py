"""`ContinuumArm`: the modal kinematics and dynamics of one arm (Eq. 2, 3, 9, 55-58)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.sparse as sparse
from scipy.integrate import quad

from . import actuation, dynamics, kinematics
from .modal import load_tables
from .parameters import ArmParameters, check_order


class ContinuumArm:
    """A multisection continuum arm with modal kinematics of a given order.

    q holds the actuator length changes, q[3*i + j] for actuator j of section i (0-based).
    """

    def __init__(self, params: ArmParameters, order: int = 11, cache_dir: Path | None = None,
                 progress: bool = True):
        if not isinstance(params, ArmParameters):
            raise TypeError(f"params: expected ArmParameters, got {type(params).__name__}")
        self.params = params
        self.order = check_order(order)
        self.tables = load_tables(self.order, cache_dir=cache_dir, progress=progress)
        maps = [kinematics.section_map(sec.r, sec.L0) for sec in params.sections]
        self._B = np.array([B for B, _ in maps])
        self._c = np.array([c for _, c in maps])
        self._operator = sparse.block_diag([self.tables.section_operator(B) for B in self._B],
                                           format="csr")
        self._sections = [
            dynamics.SectionConstants(m=sec.m, Ixx=sec.Ixx, RJ=TJ[:3, :3].copy(), pJ=TJ[:3, 3].copy())
            for sec, TJ in zip(params.sections, kinematics.joint_transforms(params))
        ]
        self._g = np.asarray(params.gravity, dtype=float)
        sections = params.sections
        self._Kmin = np.repeat([sec.Kmin for sec in sections], 3)
        self._lmin = np.repeat([sec.lmin for sec in sections], 3)
        self._lmax = np.repeat([sec.lmax for sec in sections], 3)
        self._D = np.repeat([sec.D for sec in sections], 3)

    @property
    def n_sections(self) -> int:
        return self.params.n_sections

    @property
    def n_dof(self) -> int:
        return self.params.n_dof

    # -- input checks ------------------------------------------------------------------------
    def _vector(self, value, name: str, batch: bool = False) -> np.ndarray:
        """`value` as a float array of shape (3N,) (or (..., 3N) with batch), all finite."""
        x = np.asarray(value, dtype=float)
        if x.shape[-1:] != (self.n_dof,) or (x.ndim != 1 and not batch):
            expected = f"(..., {self.n_dof})" if batch else f"({self.n_dof},)"
            raise ValueError(f"{name}: expected shape {expected}, got {x.shape}")
        if not np.all(np.isfinite(x)):
            bad = tuple(int(i) for i in np.argwhere(~np.isfinite(x))[0])
            where = bad[0] if len(bad) == 1 else bad
            raise ValueError(f"{name}[{where}] = {x[bad]}: expected a finite number")
        return x

    # -- kinematics --------------------------------------------------------------------------
    def slice_pose(self, q, i: int, xi: float) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of the slice at xi in [0, 1] of section i (0-based), in the task frame (Eq. 2)."""
        q = self._vector(q, "q")
        if not 0 <= i < self.n_sections:
            raise ValueError(f"i = {i}: expected a section index in 0..{self.n_sections - 1}")
        if not 0.0 <= xi <= 1.0:
            raise ValueError(f"xi = {xi}: expected a number in [0, 1]")
        return kinematics.slice_pose(self.tables, self.params, q, i, xi)

    def tip_positions(self, q) -> np.ndarray:
        """Section tips (N, 3) in the task frame, after each joint transform (Eq. 57).

        q may also be a batch (..., 3N), giving (..., N, 3).
        """
        q = self._vector(q, "q", batch=True)
        return kinematics.tip_positions(self.tables, self.params, q)

    # -- dynamics ----------------------------------------------------------------------------
    def section_tables(self, q) -> list[dict]:
        """The precomputed integrals of every section evaluated at q, in q-coordinates."""
        w = self._c + np.einsum("nab,nb->na", self._B, np.asarray(q).reshape(-1, 3))
        values = (self._operator @ self.tables.monomials(w).ravel()).reshape(self.n_sections, -1)
        return [self.tables.unpack(row) for row in values]

    def _terms(self, q, with_derivatives: bool) -> dynamics.RecursionResult:
        return dynamics.recursion(self.section_tables(q), self._sections, self._g, with_derivatives)

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) (Eq. 8, 17, 39-51)."""
        return self._terms(self._vector(q, "q"), False).M

    def mass_matrix_derivatives(self, q) -> np.ndarray:
        """dM/dq, shape (3N, 3N, 3N), entry [j, k, s] = dM_jk / dq_s (Eq. 40-52)."""
        return self._terms(self._vector(q, "q"), True).dM

    def coriolis_matrix(self, q, dq) -> np.ndarray:
        """C(q, dq) from the Christoffel symbols of M (Eq. 9)."""
        dM = self._terms(self._vector(q, "q"), True).dM
        return dynamics.coriolis_matrix(dM, self._vector(dq, "dq"))

    def gravity_force(self, q) -> np.ndarray:
        """G^g(q) = dP_g/dq (Eq. 55)."""
        return self._terms(self._vector(q, "q"), False).G

    def elastic_force(self, q) -> np.ndarray:
        """G^e(q) = K(l) l with the tanh stiffness law (Eq. 56, Sec. 4.3)."""
        p = self.params
        return actuation.elastic_force(self._vector(q, "q"), self._Kmin, p.Kmax, p.mu, self._lmin,
                                       self._lmax)

    def damping_force(self, dq) -> np.ndarray:
        """D dq with D = Diag(D_i, D_i, D_i) per section (Eq. 58)."""
        return self._D * self._vector(dq, "dq")

    def forward_dynamics(self, q, dq, tau) -> np.ndarray:
        """ddq solving M ddq + C dq + D dq + G = tau (Eq. 58)."""
        q, dq, tau = self._vector(q, "q"), self._vector(dq, "dq"), self._vector(tau, "tau")
        terms = self._terms(q, True)
        p = self.params
        rhs = (tau - dynamics.coriolis_force(terms.dM, dq) - self._D * dq - terms.G
               - actuation.elastic_force(q, self._Kmin, p.Kmax, p.mu, self._lmin, self._lmax))
        return np.linalg.solve(terms.M, rhs)

    # -- energy ------------------------------------------------------------------------------
    def kinetic_energy(self, q, dq) -> float:
        """1/2 dq^T M dq (Eq. 4)."""
        dq = self._vector(dq, "dq")
        return 0.5 * dq @ self.mass_matrix(q) @ dq

    def gravity_energy(self, q) -> float:
        """P_g = -sum_i m_i int Psi_i . g dxi (Eq. 25)."""
        return self._terms(self._vector(q, "q"), False).P

    def elastic_energy(self, q) -> float:
        """P_e = sum over actuators of int_0^l K(x) x dx (Eq. 26 with the tanh law), by quadrature."""
        p = self.params
        q = self._vector(q, "q")
        lo, hi = self._lmin, self._lmax

        def integral(k: int) -> float:
            def force(x: float) -> float:
                return float(actuation.elastic_force(x, self._Kmin[k], p.Kmax, p.mu, lo[k], hi[k]))
            points = [x for x in (lo[k], hi[k]) if min(0.0, q[k]) < x < max(0.0, q[k])]
            return quad(force, 0.0, q[k], points=points or None, limit=200)[0]

        return float(sum(integral(k) for k in range(self.n_dof)))
