"""`ContinuumArm`: the modal kinematics and dynamics of one arm (Eq. 2, 3, 9, 55-58)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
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
        TJ = kinematics.joint_transforms(params)
        self._RJ = np.array([T[:3, :3] for T in TJ])
        self._pJ = np.array([T[:3, 3] for T in TJ])
        self._m = np.array([sec.m for sec in params.sections])
        self._Ixx = np.array([sec.Ixx for sec in params.sections])
        self._offsets = self.tables.offsets(dynamics.TABLE_ORDER)
        self._top = int(self.tables.exponents.max())
        self._g = np.asarray(params.gravity, dtype=float)
        self._stiffness_law = (params.per_actuator("Kmin"), params.Kmax, params.mu,
                               params.per_actuator("lmin"), params.per_actuator("lmax"))
        self._D = params.per_actuator("D")
        C = self.tables.coeffs
        Kmin, Kmax, mu, lmin, lmax = self._stiffness_law
        self._kernel_constants = (self._B, self._c, self.tables.exponents, self._top, C.indptr, C.indices,
                                  C.data, self._offsets, self._m, self._Ixx, self._RJ, self._pJ, self._g,
                                  Kmin, float(Kmax), float(mu), lmin, lmax, self._D)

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
    # The recursion runs in the section coordinates w = (u, v, s) of every section, which are affine
    # in q (w_i = B_i q_i + c_i), so M_q = B^T M_w B, G_q = B^T G_w and (C dq)_q = B^T (C_w dw) with
    # dw = B dq and B = Diag(B_1, ..., B_N): exact, and the tables need no r or L0.
    def _recursion(self, q: np.ndarray, with_derivatives: bool, dq: np.ndarray | None = None):
        """(M, dM, G, P_g, tips, C_w dw) in w-coordinates (Algorithm 1); dM empty unless asked for,
        C_w dw empty unless a velocity dq is given."""
        w = kinematics.section_coordinates(self.params, q)
        dw = np.zeros(0) if dq is None else np.einsum("iab,ib->ia", self._B, dq.reshape(-1, 3)).ravel()
        C = self.tables.coeffs
        vals = dynamics.evaluate_tables(w, self.tables.exponents, self._top, C.indptr, C.indices, C.data)
        return dynamics.recursion(vals, self._offsets, self._m, self._Ixx, self._RJ, self._pJ, self._g,
                                  with_derivatives, dw)

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) (Eq. 8, 17, 39-51)."""
        Mw = self._recursion(self._vector(q, "q"), False)[0]
        return dynamics.inertia_to_q(self._B, Mw)

    def mass_matrix_derivatives(self, q) -> np.ndarray:
        """dM/dq, shape (3N, 3N, 3N), entry [j, k, s] = dM_jk / dq_s (Eq. 40-52)."""
        dMw = self._recursion(self._vector(q, "q"), True)[1]
        return dynamics.derivatives_to_q(self._B, dMw)

    def coriolis_matrix(self, q, dq) -> np.ndarray:
        """C(q, dq) from the Christoffel symbols of M (Eq. 9)."""
        return dynamics.coriolis_matrix(self.mass_matrix_derivatives(q), self._vector(dq, "dq"))

    def coriolis_force(self, q, dq) -> np.ndarray:
        """C(q, dq) dq (Eq. 9), contracted section by section without forming dM/dq."""
        q, dq = self._vector(q, "q"), self._vector(dq, "dq")
        return dynamics.force_to_q(self._B, self._recursion(q, False, dq)[5])

    def gravity_force(self, q) -> np.ndarray:
        """G^g(q) = dP_g/dq (Eq. 55)."""
        return dynamics.force_to_q(self._B, self._recursion(self._vector(q, "q"), False)[2])

    def elastic_force(self, q) -> np.ndarray:
        """G^e(q) = K(l) l with the tanh stiffness law (Eq. 56, Sec. 4.3)."""
        return actuation.elastic_force(self._vector(q, "q"), *self._stiffness_law)

    def damping_force(self, dq) -> np.ndarray:
        """D dq with D = Diag(D_i, D_i, D_i) per section (Eq. 58)."""
        return self._D * self._vector(dq, "dq")

    def forward_dynamics(self, q, dq, tau) -> np.ndarray:
        """ddq solving M ddq + C dq + D dq + G = tau (Eq. 58)."""
        q, dq, tau = self._vector(q, "q"), self._vector(dq, "dq"), self._vector(tau, "tau")
        return dynamics.dynamics(q, dq, tau, *self._kernel_constants, False)[0]

    def state_jacobian(self, q, dq, tau) -> tuple[np.ndarray, np.ndarray]:
        """(d ddq/dq, d ddq/d dq) of Eq. 58 without the slow gravity and Coriolis-in-q terms.

        Exact in the stiff parts (inertia, elastic tangent stiffness, damping, Coriolis in dq);
        the omitted dG/dq and d(C dq)/dq are small beside them.  Meant for implicit solvers.
        """
        q, dq, tau = self._vector(q, "q"), self._vector(dq, "dq"), self._vector(tau, "tau")
        _, J_q, J_dq = dynamics.dynamics(q, dq, tau, *self._kernel_constants, True)
        return J_q, J_dq

    # -- energy ------------------------------------------------------------------------------
    def kinetic_energy(self, q, dq) -> float:
        """1/2 dq^T M dq (Eq. 4)."""
        dq = self._vector(dq, "dq")
        return 0.5 * dq @ self.mass_matrix(q) @ dq

    def gravity_energy(self, q) -> float:
        """P_g = -sum_i m_i int Psi_i . g dxi (Eq. 25)."""
        return self._recursion(self._vector(q, "q"), False)[3]

    def elastic_energy(self, q) -> float:
        """P_e = sum over actuators of int_0^l K(x) x dx (Eq. 26 with the tanh law), by quadrature."""
        q = self._vector(q, "q")
        Kmin, Kmax, mu, lo, hi = self._stiffness_law

        def integral(k: int) -> float:
            def force(x: float) -> float:
                return float(actuation.elastic_force(x, Kmin[k], Kmax, mu, lo[k], hi[k]))
            points = [x for x in (lo[k], hi[k]) if min(0.0, q[k]) < x < max(0.0, q[k])]
            return quad(force, 0.0, q[k], points=points or None, limit=200)[0]

        return float(sum(integral(k) for k in range(self.n_dof)))
