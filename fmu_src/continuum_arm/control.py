"""Tools of control design around the arm: inverse statics (`pressures_for`) and the linear model at a rest
pose (`linearize`, `modes`).

Inverse statics. At rest (Eq. 58 with dq = ddq = 0) each pressure is explicit in the pose:
A_k p_k BAR = [G(q) + K(q) q]_k, one actuator per pressure (Sec. 5.1). So the unknowns are the pose q,
the pressures follow, and the problem is a smooth one on q (SLSQP):

    minimise sum_k p_k(q)  subject to  tip_i(q) = target_i,  0 <= p_k(q) <= p_max,  q in a stable branch,

with a first stage that brings the tips as near the targets as the constraints allow (an unreachable
target gets the nearest reachable point, and its distance). No inner equilibrium solve is needed, and the
equality constraints are the tips' kinematics, whose Jacobians are exact (Eq. 28-29).

The stable branches. With lmin = 0 the tanh law of Sec. 4.3 has a fold: K(l) l rises to ~70 N at
l ~ 0.3 mm and falls to ~5 N at l ~ 2 mm before it rises again as Kmin l. Lengths where the actuator's
tangent stiffness d(K l)/dl is below BRANCH_STIFFNESS * Kmin are excluded; what remains is a few intervals
per actuator (a "lower" one hugging lmin and an "upper" one), and every actuator keeps to the interval of
its start. Starts are drawn from the product of intervals (`SEEDS` random poses, batched kinematics), the
nearest to the targets polished; the least total pressure among them is returned.

Several rest poses can share one pressure set on this law, so which one an arm reaches depends on its
history. `rest_from_straight` simulates the arm from the straight pose (the FMU's default start) with the
pressures held, through the rate limiter, to rest: the check that the returned pose is the one reached.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear, minimize

from . import statics
from .actuation import BAR, elastic_force, elastic_stiffness
from .arm import ContinuumArm
from .fmu.variables import P_MAX_DEFAULT
from .simulation import ArmSimulator

__all__ = ["Reach", "Rest", "pressures_for", "rest_from_straight"]

BRANCH_STIFFNESS = 0.5     # of Kmin: the least elastic tangent stiffness of a length a solution may use
BRANCH_GRID = 20001        # points of the length grid on which the stable intervals are found
FOLD_MARGIN = 0.1          # K(l) l this fraction below a fold's peak force before it, above it beyond
LENGTH_MARGIN = 3e-3       # m, beyond lmax that the grid covers (6/mu for the prototype's mu: 3e3 N on the stop)
LOW_MARGIN = 1e-4          # m, below lmin that it covers (100 N against the stop: pressures are >= 0)
SEEDS = 20000              # random poses whose tips rank the starts
STARTS = 6                 # starts polished by SLSQP
TIP_TOL = 1e-7             # m, a target is reached when its tip is this near
SLSQP_ITER = 200           # SLSQP iterations per stage
VERIFIED = 3               # candidates, least pressure first, simulated from straight until one is reached
SETTLE_STEP = 2.0          # s, simulated between the checks of `rest_from_straight`
SETTLE_MAX = 40.0          # s, the longest `rest_from_straight` simulates
SETTLE_TOL = 1e-6          # m (and m/s): settled when the state is this near the equilibrium (and at rest)
LM_START = 1e-10           # (m/bar)^2, the first damping of `_settle_onto`
LM_FACTOR = 4.0            # its change after a step that failed (x) or succeeded (/)
LM_ITER = 30               # its steps
LM_TRIES = 6               # damping increases per step
MM = 1e3                   # the optimiser works in mm (tips) and bar (pressures): residuals of order 1


@dataclass(frozen=True)
class Reach:
    """The outcome of `pressures_for`: the pressures p (3N,) bar, the rest pose q (3N,) m, the section
    tips (N, 3) m, and per target section (1-based) the distance of its target from its tip (m);
    `reachable` when every distance is within TIP_TOL."""

    p: np.ndarray
    q: np.ndarray
    tips: np.ndarray
    distance: dict[int, float]
    reachable: bool


def _branches(arm: ContinuumArm, p_max: float) -> list[list[tuple[float, float]]]:
    """Per actuator, the intervals of length a solution may use (module docstring): where the elastic
    tangent stiffness d(K l)/dl is at least BRANCH_STIFFNESS * Kmin and, beyond a fold of the law, where
    K(l) l exceeds the fold's peak force by FOLD_MARGIN (Sec. 4.3); none where K(l) l is beyond what
    p_max holds."""
    Kmin, Kmax, mu, lmin, lmax = arm._stiffness_law
    most = arm.params.per_actuator("area") * BAR * p_max
    out = []
    for k in range(arm.n_dof):
        l = np.linspace(lmin[k] - LOW_MARGIN, lmax[k] + LENGTH_MARGIN, BRANCH_GRID)
        law = (Kmin[k], Kmax, mu, lmin[k], lmax[k])
        ok = (elastic_stiffness(l, *law) >= BRANCH_STIFFNESS * Kmin[k]) & (elastic_force(l, *law) <= most[k])
        edges = np.flatnonzero(np.diff(np.r_[False, ok, False].astype(int)))
        intervals = [[a, b - 1] for a, b in zip(edges[::2], edges[1::2])]
        force = elastic_force(l, *law)
        for before, after in zip(intervals, intervals[1:]):   # a fold between them: over its peak force
            peak = force[before[0]:before[1] + 1].max()
            before[1] = before[0] + int(np.flatnonzero(force[before[0]:before[1] + 1] <= peak / (1.0 + FOLD_MARGIN))[-1])
            after[0] = max(after[0], int(np.argmax((force >= (1.0 + FOLD_MARGIN) * peak) & (l > l[after[0]]))))
        out.append([(float(l[a]), float(l[b])) for a, b in intervals if a < b])
    return out


def _targets(arm: ContinuumArm, targets) -> dict[int, np.ndarray]:
    if not isinstance(targets, dict) or not targets:
        raise ValueError(f"targets = {targets!r}: expected a non-empty dict section (1-based) -> (x, y, z) in m")
    out = {}
    for i, x in targets.items():
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)) or not 1 <= i <= arm.n_sections:
            raise ValueError(f"targets: section {i!r}: expected a section number in 1..{arm.n_sections}")
        x = np.asarray(x, dtype=float)
        if x.shape != (3,) or not np.all(np.isfinite(x)):
            raise ValueError(f"targets[{i}] = {x.tolist()!r}: expected three finite coordinates (m)")
        out[int(i)] = x
    return out


class _Problem:
    """p(q), the tips and their Jacobians for SLSQP, in bar and mm."""

    def __init__(self, arm: ContinuumArm, targets: dict[int, np.ndarray], p_max: float):
        self.arm, self.targets, self.p_max = arm, targets, p_max
        self.scale = 1.0 / (arm.params.per_actuator("area") * BAR)   # bar per N

    def pressures(self, q):
        return statics.residual(self.arm, q) * self.scale

    def pressures_jac(self, q):
        return statics.tangent_stiffness(self.arm, q) * self.scale[:, None]

    def gaps(self, q):
        """tip_i - target_i for the target sections (mm), stacked."""
        tips = self.arm.tip_positions(q)
        return MM * np.concatenate([tips[i - 1] - x for i, x in self.targets.items()])

    def gaps_jac(self, q):
        return MM * np.vstack([self.arm.tip_jacobian(q, i - 1) for i in self.targets])

    def constraints(self) -> list[dict]:
        return [{"type": "ineq", "fun": self.pressures, "jac": self.pressures_jac},
                {"type": "ineq", "fun": lambda q: self.p_max - self.pressures(q), "jac": lambda q: -self.pressures_jac(q)},
                {"type": "eq", "fun": self.gaps, "jac": self.gaps_jac}]

    def nearest(self, q0, bounds):
        """Stage 1: the pose within `bounds` whose tips are nearest the targets (the pressures are left to
        stage 2; the bounds keep them near [0, p_max])."""
        def f(q):
            g = self.gaps(q)
            return 0.5 * g @ g, self.gaps_jac(q).T @ g
        return minimize(f, q0, jac=True, method="L-BFGS-B", bounds=bounds,
                        options={"maxiter": SLSQP_ITER, "ftol": 1e-20, "gtol": 1e-12}).x

    def nearest_pressures(self, q0, bounds, goal, p_ref):
        """The pose holding the tips at `goal` whose pressures are nearest p_ref."""
        def f(q):
            d = self.pressures(q) - p_ref
            return 0.5 * d @ d, self.pressures_jac(q).T @ d
        return self._with_goal(f, q0, bounds, goal)

    def least_pressure(self, q0, bounds, goal):
        """Stage 2: the least total pressure with the tips at `goal` (the targets, or the nearest points)."""
        return self._with_goal(lambda q: (self.pressures(q).sum(), self.pressures_jac(q).sum(axis=0)),
                               q0, bounds, goal)

    def _with_goal(self, f, q0, bounds, goal):
        saved, self.targets = self.targets, goal
        try:
            return minimize(f, np.clip(q0, *np.array(bounds).T), jac=True, method="SLSQP", bounds=bounds,
                            constraints=self.constraints(), options={"maxiter": SLSQP_ITER, "ftol": 1e-10}).x
        finally:
            self.targets = saved


def _seeds(arm: ContinuumArm, problem: _Problem, branches, rng) -> list[np.ndarray]:
    """The STARTS random poses (one branch per actuator, pressures within [0, p_max]) whose tips are nearest
    the targets."""
    q = np.empty((SEEDS, arm.n_dof))
    for k, intervals in enumerate(branches):
        pick = rng.integers(len(intervals), size=SEEDS)
        lo, hi = np.array(intervals).T
        q[:, k] = rng.uniform(lo[pick], hi[pick])
    tips = arm.tip_positions(q)
    d = sum(np.linalg.norm(tips[:, i - 1] - x, axis=1) for i, x in problem.targets.items())
    starts = []
    for k in np.argsort(d):
        p = problem.pressures(q[k])
        if np.all((p >= 0.0) & (p <= problem.p_max)):
            starts.append(q[k])
            if len(starts) == STARTS:
                break
    return starts


def _bounds_of(q, branches, margin: float = 0.0) -> list[tuple[float, float]]:
    """The interval of each actuator holding q_k (the nearest one if none does), `margin` inside its
    ends where it has room."""
    out = []
    for x, intervals in zip(q, branches):
        lo, hi = min(intervals, key=lambda iv: 0.0 if iv[0] <= x <= iv[1] else min(abs(x - iv[0]), abs(x - iv[1])))
        out.append((lo + margin, hi - margin) if hi - lo > 4 * margin else (lo, hi))
    return out


@dataclass(frozen=True)
class Rest:
    """The rest pose q the arm reaches from the straight pose with the pressures p held (`rest_from_straight`),
    its tips, the simulated time it took, and whether the simulated state had settled onto it."""

    q: np.ndarray
    tips: np.ndarray
    time: float
    settled: bool


def rest_from_straight(arm: ContinuumArm, p, rtol: float = 1e-8, atol: float = 1e-11) -> Rest:
    """Simulate the arm from the straight pose at rest (the FMU's default start), the pressure commands p
    (bar) held through the rate limiter, until it has settled: every SETTLE_STEP s the state is compared
    with the equilibrium Newton finds from it (`statics.equilibrium`), up to SETTLE_MAX s of simulated time.
    The same model as the FMU's (`simulation.ArmSimulator`)."""
    p = arm._vector(p, "p")
    sim = ArmSimulator(arm, 0.0, np.zeros(arm.n_dof), np.zeros(arm.n_dof), rtol=rtol, atol=atol)
    sim.set_inputs(np.zeros(arm.n_dof), p)
    rest = None
    while sim.t < SETTLE_MAX:
        sim.advance(sim.t + SETTLE_STEP)
        rest = statics.equilibrium(arm, p=p, q0=sim.q)
        if rest.converged and np.abs(sim.q - rest.q).max() < SETTLE_TOL and np.abs(sim.dq).max() < SETTLE_TOL:
            return Rest(q=rest.q, tips=arm.tip_positions(rest.q), time=sim.t, settled=True)
    return Rest(q=sim.q.copy(), tips=arm.tip_positions(sim.q), time=sim.t, settled=False)


def pressures_for(arm: ContinuumArm, targets, p_max: float | None = None, q0=None, seed: int = 0) -> Reach:
    """Pressures (bar, in [0, p_max], default the FMU's p_max) that hold the section tips at `targets`
    ({section (1-based): (x, y, z) m, task frame}) at rest, from the straight pose; the least total
    pressure where several do; the nearest reachable tips, and their distances, where a target is out of
    reach (module docstring). q0: a rest pose to start the search from as well (default: only the random
    starts, drawn from `seed`)."""
    goals = _targets(arm, targets)
    p_max = P_MAX_DEFAULT if p_max is None else float(p_max)
    if not (np.isfinite(p_max) and p_max > 0):
        raise ValueError(f"p_max = {p_max!r}: expected a finite pressure > 0 (bar)")
    branches = _branches(arm, p_max)
    last = max(goals)   # the sections beyond the last target carry no target: their actuators relaxed
    branches = branches[:3 * last] + [intervals[:1] for intervals in branches[3 * last:]]
    problem = _Problem(arm, goals, p_max)
    starts = _seeds(arm, problem, branches, np.random.default_rng(seed))
    if q0 is not None:
        starts.insert(0, arm._vector(q0, "q0"))
    candidates = []
    for start in starts:
        bounds = _bounds_of(start, branches)
        q = problem.nearest(np.clip(start, *np.array(bounds).T), bounds)
        tips = arm.tip_positions(q)
        reached = all(np.linalg.norm(tips[i - 1] - x) <= TIP_TOL for i, x in goals.items())
        q = problem.least_pressure(q, bounds, goals if reached else {i: tips[i - 1] for i in goals})
        candidates.append(_reach(arm, problem, q, goals))
    candidates.sort(key=_rank)
    best = None
    for candidate in candidates[:VERIFIED]:
        result = _settle_onto(arm, problem, candidate.p, goals if candidate.reachable else
                              {i: candidate.tips[i - 1] for i in goals})
        result = _reach(arm, problem, result.q, goals, result.p)
        if best is None or _rank(result) < _rank(best):
            best = result
        if best.reachable:
            break
    return best


def _settle_onto(arm, problem: _Problem, p, goals) -> Reach:
    """Levenberg-Marquardt on the pressures: the tips of the rest pose reached from straight
    (`rest_from_straight`) brought to `goals`, with d tip/dp = J K_t^-1 A from the linearized statics
    at that pose (exact within its branch; a step that jumps to another rest pose is rejected)."""
    area = arm.params.per_actuator("area") * BAR
    lam = LM_START

    def evaluate(p):
        rest = rest_from_straight(arm, p, rtol=1e-7, atol=1e-10)
        return rest, np.concatenate([rest.tips[i - 1] - x for i, x in goals.items()])

    rest, r = evaluate(p)
    for _ in range(LM_ITER):
        if all(np.linalg.norm(r[3 * j:3 * j + 3]) <= TIP_TOL for j in range(len(goals))):
            break
        J = np.vstack([arm.tip_jacobian(rest.q, i - 1) for i in goals])
        S = J @ np.linalg.solve(statics.tangent_stiffness(arm, rest.q), np.diag(area))   # m per bar
        for _ in range(LM_TRIES):
            A = np.vstack([S, np.sqrt(lam) * np.eye(arm.n_dof)])
            step = lsq_linear(A, np.r_[-r, np.zeros(arm.n_dof)], bounds=(-p, problem.p_max - p)).x
            trial, r_trial = evaluate(p + step)
            if r_trial @ r_trial < r @ r:
                p, rest, r, lam = p + step, trial, r_trial, lam / LM_FACTOR
                break
            lam *= LM_FACTOR
        else:
            break
    return Reach(p=p, q=rest.q, tips=rest.tips, distance={}, reachable=False)


def _reach(arm, problem, q, goals, p=None) -> Reach:
    tips = arm.tip_positions(q)
    distance = {i: float(np.linalg.norm(tips[i - 1] - x)) for i, x in goals.items()}
    p = np.clip(problem.pressures(q), 0.0, problem.p_max) if p is None else p
    return Reach(p=p, q=q, tips=tips, distance=distance, reachable=all(d <= TIP_TOL for d in distance.values()))


def _rank(r: Reach) -> tuple:
    """Nearer the targets first (reached ones alike), then less total pressure."""
    return (0.0 if r.reachable else sum(r.distance.values()), float(r.p.sum()))


# -- the linear model ----------------------------------------------------------------------------------

REST_TOL = 1e-6   # N, the largest force residual of Eq. 58 at which `linearize` accepts q as a rest pose
INPUTS = ("p", "tau")


@dataclass(frozen=True)
class LinearModel:
    """dx/dt = A x + B u, y = C x + D u about a rest pose (`linearize`): x = [q - q*, dq] (m, m/s), u the
    change of the inputs (`inputs`: "p", bar, or "tau", N), y the change of the section tips
    [tip_1, ..., tip_N] (m, stacked x, y, z)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    q: np.ndarray
    inputs: str

    def modes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(eigenvalues 1/s, natural frequencies Hz, damping ratios) of A, one entry per eigenvalue with
        Im >= 0, the slowest first: omega_n = |lambda|, zeta = -Re(lambda) / |lambda| (MATLAB's `damp`;
        a real eigenvalue, an overdamped motion, has zeta = 1)."""
        lam = np.linalg.eigvals(self.A)
        lam = lam[lam.imag >= 0.0]
        lam = lam[np.argsort(np.abs(lam))]
        wn = np.abs(lam)
        return lam, wn / (2.0 * np.pi), -lam.real / wn


def linearize(arm: ContinuumArm, q, p=None, tau=None, tip_forces=None, inputs: str = "p") -> LinearModel:
    """The linear model of Eq. 58 about the rest pose q under pressures p (bar, held: the rate limiter is
    not part of it), forces tau (N) and tip_forces ((N, 3) N, held; their change with the pose included).

    With dq = 0 the Coriolis term (quadratic in dq) drops, and at rest d(M^-1 (...))/dq = -M^-1 K_t:
    A = [[0, I], [-M^-1 K_t, -M^-1 D]], K_t the static stiffness (`statics.tangent_stiffness`);
    B = [[0], [M^-1 A_p]] with A_p = diag(A_k BAR) for pressures, I for forces; C = [[J_1; ...; J_N], 0],
    the tips' Jacobians (Eq. 28-29); D = 0. Raises ValueError when q is not at rest under the loads."""
    if inputs not in INPUTS:
        raise ValueError(f"inputs = {inputs!r}: expected one of {list(INPUTS)}")
    q = arm._vector(q, "q")
    r = statics.residual(arm, q, tau=tau, p=p, tip_forces=tip_forces)
    if not np.abs(r).max() <= REST_TOL:
        k = int(np.argmax(np.abs(r)))
        raise ValueError(f"q is not at rest under these loads: the force residual of Eq. 58 is {r[k]:.3g} N on "
                         f"q[{k + 1}] (expected |residual| <= {REST_TOL:g} N; statics.equilibrium finds a rest pose)")
    n = arm.n_dof
    M = arm.mass_matrix(q)
    K = statics.tangent_stiffness(arm, q, tip_forces)
    gain = np.diag(arm.params.per_actuator("area") * BAR) if inputs == "p" else np.eye(n)
    A = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-np.linalg.solve(M, K), -np.linalg.solve(M, np.diag(arm.params.per_actuator("D")))]])
    B = np.vstack([np.zeros((n, n)), np.linalg.solve(M, gain)])
    C = np.hstack([np.vstack([arm.tip_jacobian(q, i) for i in range(arm.n_sections)]),
                   np.zeros((3 * arm.n_sections, n))])
    return LinearModel(A=A, B=B, C=C, D=np.zeros((3 * arm.n_sections, n)), q=q, inputs=inputs)
