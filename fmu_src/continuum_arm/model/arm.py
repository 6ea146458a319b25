"""`ContinuumArm`: the modal kinematics and dynamics of one arm (Eq. 2, 3, 9, 55-58)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.integrate import quad

from ..kernel import binding
from ..tables.cache import check_order, load_tables
from . import actuation, kinematics
from .parameters import ArmParameters


DM_STEP = 1e-5  # m, step of the central differences of M in mass_matrix_derivatives


class ContinuumArm:
    """A multisection continuum arm with modal kinematics of a given order.

    q holds the actuator length changes, q[3*i + j] for actuator j of section i (0-based).
    An arm serves one thread at a time: a call while another thread is inside one of its compiled
    calls raises `binding.ConcurrentUseError` (threads at once need an arm each).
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
        # (Kmin, Kmax, mu, lmin, lmax) per actuator: the arguments of actuation.elastic_force (Eq. 56)
        self.stiffness_law = (params.per_actuator("Kmin"), params.Kmax, params.mu,
                              params.per_actuator("lmin"), params.per_actuator("lmax"))
        self._D = params.per_actuator("D")
        # the compiled kernel (binding.Model): what simulation, statics and the coupled model evaluate
        self.kernel = binding.Model(self.tables, params, self._B, self._c, self._RJ, self._pJ, owner=repr(self))

    def __repr__(self) -> str:
        s = "s" if self.n_sections > 1 else ""
        return f"<ContinuumArm of {self.n_sections} section{s}, order {self.order}, at {id(self):#x}>"

    @property
    def n_sections(self) -> int:
        return self.params.n_sections

    @property
    def n_dof(self) -> int:
        return self.params.n_dof

    # -- input checks ------------------------------------------------------------------------
    def as_vector(self, value, name: str, batch: bool = False) -> np.ndarray:
        """`value` as a float array of shape (3N,) (or (..., 3N) with batch), all finite."""
        x = np.asarray(value, dtype=float)
        if x.shape[-1:] != (self.n_dof,) or (x.ndim != 1 and not batch):
            expected = f"(..., {self.n_dof})" if batch else f"({self.n_dof},)"
            raise ValueError(f"{name}: expected shape {expected}, got {x.shape}")
        if not np.isfinite(np.add.reduce(x, axis=None)) and not np.all(np.isfinite(x)):  # a sum: one pass
            bad = tuple(int(i) for i in np.argwhere(~np.isfinite(x))[0])
            where = bad[0] if len(bad) == 1 else bad
            raise ValueError(f"{name}[{where}] = {x[bad]}: expected a finite number")
        return x

    def as_tip_forces(self, value, name: str = "tip_forces") -> np.ndarray | None:
        """`value` (forces at the section tips, N, task frame) as a float array (N, 3), all finite; None
        stays None (no forces)."""
        if value is None:
            return None
        F = np.asarray(value, dtype=float)
        if F.shape != (self.n_sections, 3):
            raise ValueError(f"{name}: expected shape ({self.n_sections}, 3), one force per section tip, "
                             f"got {F.shape}")
        if not np.all(np.isfinite(F)):
            i, a = (int(k) for k in np.argwhere(~np.isfinite(F))[0])
            raise ValueError(f"{name}[{i}, {a}] = {F[i, a]}: expected a finite number (N)")
        return np.ascontiguousarray(F)

    def section_index(self, i) -> int:
        """`i` as a section index (0-based), or ValueError naming it."""
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)) or not 0 <= i < self.n_sections:
            raise ValueError(f"i = {i!r}: expected a section index in 0..{self.n_sections - 1}")
        return int(i)

    # -- kinematics --------------------------------------------------------------------------
    def slice_pose(self, q, i: int, xi: float) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of the slice at xi in [0, 1] of section i (0-based), in the task frame (Eq. 2)."""
        q = self.as_vector(q, "q")
        i = self.section_index(i)
        if not 0.0 <= xi <= 1.0:
            raise ValueError(f"xi = {xi}: expected a number in [0, 1]")
        return kinematics.slice_pose(self.tables, self.params, q, i, xi)

    def tip_positions(self, q) -> np.ndarray:
        """Section tips (N, 3) in the task frame, after each joint transform (Eq. 57).

        q may also be a batch (..., 3N), giving (..., N, 3): the batch goes through the vectorised
        kinematics, a single pose through the compiled recursion (the FMU's outputs at every step).
        """
        q = self.as_vector(q, "q", batch=True)
        if q.ndim == 1:
            return self.kernel.tips(np.ascontiguousarray(q))
        return kinematics.tip_positions(self.tables, self.params, q)

    def tip_jacobian(self, q, i: int) -> np.ndarray:
        """J_i = d tip_i / dq (3, 3N), task frame; the columns of the sections beyond i are zero (Eq. 28-29:
        the recursion's derivatives of the base frames, mapped to q)."""
        i = self.section_index(i)
        return self.kernel.tip_kinematics(np.ascontiguousarray(self.as_vector(q, "q")))["J"][i]

    def tip_frames(self, q) -> np.ndarray:
        """The section tips' frame rotations (N, 3, 3) in the task frame, as the modal kinematics give them
        (Theta of prod_{k<=i} T_k(1) T_k^J, the frame after the tip's connector): orthogonal only up to the
        truncation of the series."""
        return self.kernel.tip_kinematics(np.ascontiguousarray(self.as_vector(q, "q")))["R"]

    def tip_velocities(self, q, dq) -> np.ndarray:
        """d tip_i / dt = J_i(q) dq for every section tip (N, 3), m/s, task frame."""
        q, dq = (np.ascontiguousarray(self.as_vector(x, name)) for x, name in ((q, "q"), (dq, "dq")))
        return self.kernel.tip_kinematics(q, dq)["v"]

    def external_force(self, q, tip_forces) -> np.ndarray:
        """tau_ext = sum_i J_i(q)^T F_i (3N,), the generalized force of forces F_i (N, task frame) at the
        section tips (virtual work: tau_ext . dq = sum_i F_i . d tip_i); tip_forces has shape (N, 3)."""
        q = np.ascontiguousarray(self.as_vector(q, "q"))
        return self.kernel.terms(q, F=self.as_tip_forces(tip_forces))["tau_ext"]

    # -- dynamics ----------------------------------------------------------------------------
    # The compiled kernel (`kernel.binding`) runs the recursion in the section coordinates w = (u, v, s), which are
    # affine in q (w_i = B_i q_i + c_i), and maps M, G and C dq to q: exact, and the tables need no r or L0.
    def _terms(self, q, dq=None) -> dict:
        q = np.ascontiguousarray(self.as_vector(q, "q"))
        dq = None if dq is None else np.ascontiguousarray(self.as_vector(dq, "dq"))
        return self.kernel.terms(q, dq)

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) (Eq. 8, 17, 39-51)."""
        return self._terms(q)["M"]

    def mass_matrix_derivatives(self, q) -> np.ndarray:
        """dM/dq, shape (3N, 3N, 3N), entry [j, k, s] = dM_jk / dq_s (Eq. 40-52), by fourth-order central
        differences of M (step DM_STEP; about 1e-10 relative). The dynamics never form it: the kernel
        contracts Eq. 40-52 with the velocity (`coriolis_force`)."""
        q = self.as_vector(q, "q")
        dM = np.empty((self.n_dof,) * 3)
        for s in range(self.n_dof):
            e = np.zeros(self.n_dof)
            e[s] = DM_STEP
            dM[:, :, s] = (8 * (self.mass_matrix(q + e) - self.mass_matrix(q - e))
                           - (self.mass_matrix(q + 2 * e) - self.mass_matrix(q - 2 * e))) / (12 * DM_STEP)
        return dM

    def coriolis_matrix(self, q, dq) -> np.ndarray:
        """[C]_kj = sum_h Gamma_kjh dq_h with the Christoffel symbols of M (Eq. 9)."""
        dM, dq = self.mass_matrix_derivatives(q), self.as_vector(dq, "dq")
        return 0.5 * (np.einsum("kjh,h->kj", dM, dq) + np.einsum("khj,h->kj", dM, dq)
                      - np.einsum("hjk,h->kj", dM, dq))

    def coriolis_force(self, q, dq) -> np.ndarray:
        """C(q, dq) dq (Eq. 9), contracted section by section without forming dM/dq."""
        return self._terms(q, dq)["Cdq"]

    def gravity_force(self, q) -> np.ndarray:
        """G^g(q) = dP_g/dq (Eq. 55)."""
        return self._terms(q)["G"]

    def elastic_force(self, q) -> np.ndarray:
        """G^e(q) = K(l) l with the tanh stiffness law (Eq. 56, Sec. 4.3)."""
        return actuation.elastic_force(self.as_vector(q, "q"), *self.stiffness_law)

    def damping_force(self, dq) -> np.ndarray:
        """D dq with D = Diag(D_i, D_i, D_i) per section (Eq. 58)."""
        return self._D * self.as_vector(dq, "dq")

    def _state(self, q, dq, tau, tip_forces) -> tuple[np.ndarray, ...]:
        return (*(np.ascontiguousarray(self.as_vector(x, name)) for x, name in ((q, "q"), (dq, "dq"), (tau, "tau"))),
                self.as_tip_forces(tip_forces))

    def forward_dynamics(self, q, dq, tau, tip_forces=None) -> np.ndarray:
        """ddq solving M ddq + C dq + D dq + G = tau + tau_ext (Eq. 58), tau_ext the generalized force of
        the forces at the section tips (`external_force`; tip_forces (N, 3) N, or None for none)."""
        return self.kernel.forward_dynamics(*self._state(q, dq, tau, tip_forces))

    def state_jacobian(self, q, dq, tau, tip_forces=None) -> tuple[np.ndarray, np.ndarray]:
        """(d ddq/dq, d ddq/d dq) of Eq. 58, every term included, by central differences of the compiled
        ddq (fourth order in q, step 1e-5 m; in dq, where ddq is quadratic, exact; about 1e-7 relative).
        CVODE gets the forward-difference one (`kernel/solver.c`), a third of the cost; `make bench`
        shows the solver's counts with both."""
        return self.kernel.state_jacobian(*self._state(q, dq, tau, tip_forces))

    # -- energy ------------------------------------------------------------------------------
    def kinetic_energy(self, q, dq) -> float:
        """1/2 dq^T M dq (Eq. 4)."""
        dq = self.as_vector(dq, "dq")
        return 0.5 * dq @ self.mass_matrix(q) @ dq

    def gravity_energy(self, q) -> float:
        """P_g = -sum_i m_i int Psi_i . g dxi (Eq. 25)."""
        return self._terms(q)["P_g"]

    def elastic_energy(self, q) -> float:
        """P_e = sum over actuators of int_0^l K(x) x dx (Eq. 26 with the tanh law), by quadrature."""
        q = self.as_vector(q, "q")
        Kmin, Kmax, mu, lo, hi = self.stiffness_law

        def integral(k: int) -> float:
            def force(x: float) -> float:
                return float(actuation.elastic_force(x, Kmin[k], Kmax, mu, lo[k], hi[k]))
            points = [x for x in (lo[k], hi[k]) if min(0.0, q[k]) < x < max(0.0, q[k])]
            return quad(force, 0.0, q[k], points=points or None, limit=200)[0]

        return float(sum(integral(k) for k in range(self.n_dof)))
