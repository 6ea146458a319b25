"""Tools of control design around the arm: inverse statics (`pressures_for`) and the linear model at a rest
pose (`linearize`, `modes`).

Inverse statics. At rest (Eq. 58 with dq = ddq = 0) each pressure is explicit in the pose:
A_k p_k BAR = [G(q) + K(q) q]_k, one actuator per pressure (Sec. 5.1). So the unknowns are the pose q,
the pressures follow, and the problem is a smooth one on q (SLSQP):

    minimise sum_k p_k(q)  subject to  tip_i(q) = target_i,  p_k(q) in its window,  q in a branch,

with a first stage that brings the tips as near the targets as the constraints allow (an unreachable
target gets the nearest reachable point, and its distance). No inner equilibrium solve is needed, and the
equality constraints are the tips' kinematics, whose Jacobians are exact (Eq. 28-29).

The branches, and what the arm reaches from straight. With lmin = 0 the tanh law of Sec. 4.3 has a
fold: K(l) l rises to ~70 N at l ~ 0.3 mm and falls to ~7 N at l ~ 1.5 mm before it rises again as
Kmin l. Each actuator has a "lower" branch hugging lmin and an "upper" one, and one pressure set can hold
the arm at rest in several poses. Which one the arm reaches depends on its history; from the straight pose
(the FMU's default start) with the pressures ramped up by the rate limiter, an actuator stays on its
lower branch until its force passes the fold's peak and then snaps onto the upper one. So each branch
carries a window of pressure (`branch_windows`): the lower branch below the peak pressure (force / A BAR) by
BELOW_FOLD, the upper beyond it by ABOVE_FOLD, and the search keeps every actuator's pose and pressure
in its branch: starts are drawn as random pressure sets within the windows of random branches, each
held by the elastic law alone (`SEEDS`, batched kinematics), the nearest to the targets on distinct
branches polished, unstable rest poses discarded.

The windows are a rule of thumb: gravity and the dynamics of the snaps move the forces by tens of N. So
`pressures_for` simulates its candidates from straight (`rest_from_straight`, the FMU's model) and
returns what the arm does there; where it comes to rest elsewhere, the pressures are corrected on the
branches it reached (`_track`: Levenberg-Marquardt through the linearized statics) and simulated again.
Where no candidate rests on the targets, the poses of the first stage (which keep near their starts'
pressures) are simulated too, and then the whole search is run again with the upper windows down to
0 bar, for the actuators gravity and the others pull over their folds at low pressure.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear, minimize

from ..fmu.variables import P_MAX_DEFAULT
from ..model import statics
from ..model.actuation import BAR, elastic_force, elastic_stiffness
from ..model.arm import ContinuumArm
from ..simulation.integration import ArmSimulator

__all__ = ["LinearModel", "PathTable", "Reach", "Rest", "linearize", "pressures_along", "pressures_for",
           "rest_from_straight"]

BRANCH_STIFFNESS = 0.5     # of Kmin: the least elastic tangent stiffness of a length a solution may use
BRANCH_GRID = 20001        # points of the length grid on which the branches are found
BELOW_FOLD = 0.5           # before a fold, K(l) l and A p BAR at most its peak force / (1 + this)
ABOVE_FOLD = 0.1           # beyond a fold, A p BAR at least its peak force * (1 + this)
LENGTH_MARGIN = 3e-3       # m, beyond lmax that the grid covers (6/mu for the prototype's mu: 3e3 N on the stop)
LOW_MARGIN = 1e-5          # m, below lmin that it covers (5 N against the stop: pressures are >= 0)
BEYOND_SLACK = 1e-3        # m, beyond the fully extended straight arm's reach that `_beyond_length` allows
SEEDS = 20000              # random pressure sets whose tips rank the starts
STARTS = 8                 # starts polished by the optimisers
TIP_TOL = 1e-7             # m, a target is reached when its tip is this near
SLSQP_ITER = 200           # iterations per stage
WINDOW_TOL = 1e-3          # bar, the most a candidate's pressure may lie outside its window
VERIFIED = 3               # stable candidates, nearest and least pressure first, simulated from straight
FALLBACK = 8               # stage-1 poses simulated from straight when no least-pressure candidate reaches the targets
REBRANCH = 3               # simulations per candidate, each after tracking the target from the last rest pose
POSE_TOL = 1e-9            # m, a simulated rest pose this near the candidate's: tracking has nothing to correct
LM_START = 1e-6            # (m/bar)^2, the first damping of `_track`
LM_FACTOR = 4.0            # its change after a step that failed (x) or succeeded (/)
LM_ITER = 30               # its steps
LM_TRIES = 8               # damping increases per step
SETTLE_STEP = 2.0          # s, simulated between the checks of `rest_from_straight`
SETTLE_MAX = 40.0          # s, the longest `rest_from_straight` simulates
SETTLE_TOL = 1e-6          # m (and m/s): settled when the state is this near the equilibrium (and at rest)
MM = 1e3                   # the optimisers work in mm (tips) and bar (pressures): residuals of order 1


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


def branch_windows(arm: ContinuumArm, p_max: float, wide: bool = False) -> list[list[tuple[float, float, float, float]]]:
    """Per actuator, the branches a solution may use (module docstring), each (l_lo, l_hi, p_lo, p_hi):
    an interval of length where the elastic tangent stiffness d(K l)/dl is at least BRANCH_STIFFNESS *
    Kmin, ending where K(l) l is BELOW_FOLD short of the peak force of a fold after it (Sec. 4.3), and
    none where K(l) l is beyond what p_max holds; and the window of pressure that keeps an actuator on it
    when the pressures ramp up from straight: below the fold's peak pressure (its force / A BAR) by
    BELOW_FOLD for an interval before a fold, above it by ABOVE_FOLD beyond one (wide: from 0 bar, where
    gravity and the other actuators pull an actuator over its fold)."""
    Kmin, Kmax, mu, lmin, lmax = arm.stiffness_law
    area = arm.params.per_actuator("area") * BAR
    most = area * p_max
    out = []
    for k in range(arm.n_dof):
        l = np.linspace(lmin[k] - LOW_MARGIN, lmax[k] + LENGTH_MARGIN, BRANCH_GRID)
        law = (Kmin[k], Kmax, mu, lmin[k], lmax[k])
        ok = (elastic_stiffness(l, *law) >= BRANCH_STIFFNESS * Kmin[k]) & (elastic_force(l, *law) <= most[k])
        edges = np.flatnonzero(np.diff(np.r_[False, ok, False].astype(int)))
        intervals = [[a, b - 1] for a, b in zip(edges[::2], edges[1::2])]
        force = elastic_force(l, *law)
        windows = [[0.0, p_max] for _ in intervals]
        for j, before in enumerate(intervals[:-1]):   # a fold after it: short of its peak force
            peak = force[before[0]:before[1] + 1].max()
            before[1] = before[0] + int(np.flatnonzero(force[before[0]:before[1] + 1] <= peak / (1.0 + BELOW_FOLD))[-1])
            windows[j][1] = min(windows[j][1], peak / area[k] / (1.0 + BELOW_FOLD))
            if not wide:
                windows[j + 1][0] = max(windows[j + 1][0], peak / area[k] * (1.0 + ABOVE_FOLD))
        out.append([(float(l[a]), float(l[b]), *w) for (a, b), w in zip(intervals, windows) if a < b and w[0] < w[1]])
    return out


def branch_of(q, branches) -> list[tuple[float, float, float, float]]:
    """The branch of each actuator holding q_k (the nearest one if none does)."""
    return [min(intervals, key=lambda b: 0.0 if b[0] <= x <= b[1] else min(abs(x - b[0]), abs(x - b[1])))
            for x, intervals in zip(q, branches)]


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
    """p(q), the tips and their Jacobians for the optimisers, in bar and mm, on the branches `held` (one
    (l_lo, l_hi, p_lo, p_hi) per actuator, `branch_of`). The optimisers see u = q / unit, unit the
    length per bar of each actuator's elastic law in the middle of its interval: about 1e4 times shorter
    on the stiff lower branches than on the upper ones, so every u_k moves a pressure alike."""

    def __init__(self, arm: ContinuumArm, targets: dict[int, np.ndarray], p_max: float):
        self.arm, self.targets, self.p_max = arm, targets, p_max
        self.area = arm.params.per_actuator("area") * BAR   # N per bar

    def hold(self, held: np.ndarray) -> None:
        """Keep to the branches `held` (n_dof, 4)."""
        self.bounds = held[:, :2]
        self.p_lo, self.p_hi = held[:, 2], held[:, 3]
        self.unit = self.area / elastic_stiffness(self.bounds.mean(axis=1), *self.arm.stiffness_law)

    def pressures(self, q):
        return statics.residual(self.arm, q) / self.area

    def pressures_jac(self, q):
        return statics.tangent_stiffness(self.arm, q) / self.area[:, None]

    def gaps(self, q):
        """tip_i - target_i for the target sections (mm), stacked."""
        tips = self.arm.tip_positions(q)
        return MM * np.concatenate([tips[i - 1] - x for i, x in self.targets.items()])

    def gaps_jac(self, q):
        return MM * np.vstack([self.arm.tip_jacobian(q, i - 1) for i in self.targets])

    def nearest(self, q0):
        """Stage 1: the pose within the branches whose tips are nearest the targets, each pressure's
        excursion out of its window (bar) weighed as a gap (mm)."""
        def f(q):
            g, p = self.gaps(q), self.pressures(q)
            out = np.minimum(p - self.p_lo, 0.0) + np.maximum(p - self.p_hi, 0.0)
            return 0.5 * (g @ g + out @ out), self.gaps_jac(q).T @ g + self.pressures_jac(q).T @ out
        return self._minimize(f, q0, "L-BFGS-B", (), {"maxiter": SLSQP_ITER, "ftol": 1e-20, "gtol": 1e-12})

    def least_pressure(self, q0, goal):
        """Stage 2: the least total pressure with the tips at `goal` (the targets, or the nearest points),
        each pressure within its window."""
        saved, self.targets = self.targets, goal
        try:
            constraints = [{"type": "ineq", "fun": lambda q: self.pressures(q) - self.p_lo, "jac": self.pressures_jac},
                           {"type": "ineq", "fun": lambda q: self.p_hi - self.pressures(q),
                            "jac": lambda q: -self.pressures_jac(q)},
                           {"type": "eq", "fun": self.gaps, "jac": self.gaps_jac}]
            return self._minimize(lambda q: (self.pressures(q).sum(), self.pressures_jac(q).sum(axis=0)), q0,
                                  "SLSQP", constraints, {"maxiter": SLSQP_ITER, "ftol": 1e-10})
        finally:
            self.targets = saved

    def _minimize(self, f, q0, method, constraints, options):
        """scipy's minimize of f(q) (value, gradient) over u = q / unit within the branches; the pose."""
        unit = self.unit

        def f_u(u):
            value, grad = f(u * unit)
            return value, grad * unit
        scaled = [{"type": c["type"], "fun": (lambda fun: lambda u: fun(u * unit))(c["fun"]),
                   "jac": (lambda jac: lambda u: jac(u * unit) * unit)(c["jac"])} for c in constraints]
        u0 = np.clip(q0, *self.bounds.T) / unit
        return minimize(f_u, u0, jac=True, method=method, bounds=self.bounds / unit[:, None],
                        constraints=scaled, options=options).x * unit


def _seeds(arm: ContinuumArm, problem: _Problem, branches, rng, distinct: int) -> list[np.ndarray]:
    """STARTS poses whose tips are nearest the targets, each on other branches than the others on the first
    `distinct` actuators, among SEEDS random pressure sets held by the elastic law alone (gravity left to
    the polish): each pressure drawn within the window of a random branch of its actuator, its length
    where that branch's K(l) l equals A p BAR."""
    Kmin, Kmax, mu, lmin, lmax = arm.stiffness_law
    q = np.empty((SEEDS, arm.n_dof))
    pattern = rng.integers(2 ** 30, size=(SEEDS, arm.n_dof)) % [len(intervals) for intervals in branches]
    for k, intervals in enumerate(branches):
        for j, (lo, hi, p_lo, p_hi) in enumerate(intervals):
            l = np.linspace(lo, hi, BRANCH_GRID // 10)
            force = elastic_force(l, Kmin[k], Kmax, mu, lmin[k], lmax[k])
            on = pattern[:, k] == j
            q[on, k] = np.interp(rng.uniform(p_lo, p_hi, size=on.sum()) * problem.area[k], force, l)
    tips = arm.tip_positions(q)
    d = sum(np.linalg.norm(tips[:, i - 1] - x, axis=1) for i, x in problem.targets.items())
    starts, seen = [], set()
    for k in np.argsort(d):
        key = tuple(pattern[k, :distinct])
        if key not in seen:
            starts.append(q[k])
            seen.add(key)
            if len(starts) == STARTS:
                break
    return starts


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
    p = arm.as_vector(p, "p")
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
    ({section (1-based): (x, y, z) m, task frame}) at rest, reached from the straight pose; the least total
    pressure where several do; the nearest reachable tips, and their distances, where a target is out of
    reach (module docstring). q0: a rest pose to start the search from as well (default: only the random
    starts, drawn from `seed`).

    The pose returned is always the one `rest_from_straight` reaches under the pressures returned
    (`_search`). Where the search within the windows finds no pressures that rest on the targets, it is
    run again with the upper windows reaching down to 0 bar (`branch_windows`, wide) and starts on distinct
    branches of every actuator: the rest poses an actuator reaches only when gravity and the others pull
    it over its fold."""
    goals = _targets(arm, targets)
    p_max = P_MAX_DEFAULT if p_max is None else float(p_max)
    if not (np.isfinite(p_max) and p_max > 0):
        raise ValueError(f"p_max = {p_max!r}: expected a finite pressure > 0 (bar)")
    problem = _Problem(arm, goals, p_max)
    rng, best = np.random.default_rng(seed), None
    for wide in (False, True):   # the windows, then the upper ones down to 0 bar, distinct seeds on every actuator
        branches = branch_windows(arm, p_max, wide)
        starts = _seeds(arm, problem, branches, rng, arm.n_dof if wide else 3 * max(goals))
        if q0 is not None:
            starts.insert(0, arm.as_vector(q0, "q0"))
        best = min(filter(None, [best, _search(arm, problem, starts, goals, branches)]), key=_rank, default=None)
        if best is not None and (best.reachable or _beyond_length(arm, goals)):
            break
    if best is None:   # no candidate: what the arm does from straight with the pressures off
        best = _reach(arm, problem, rest_from_straight(arm, np.zeros(arm.n_dof)).q, goals, np.zeros(arm.n_dof))
    return best


def _beyond_length(arm: ContinuumArm, goals) -> bool:
    """Whether a target lies farther from the base than its section's tip on the straight arm with every
    actuator at lmax, by more than BEYOND_SLACK: no pose reaches it (a chord is no longer than its arc)."""
    longest = np.linalg.norm(arm.tip_positions(arm.stiffness_law[4] * np.ones(arm.n_dof)), axis=1)
    return any(np.linalg.norm(x) > longest[i - 1] + BEYOND_SLACK for i, x in goals.items())


def _search(arm: ContinuumArm, problem: _Problem, starts, goals, branches) -> Reach | None:
    """The statics polished from each start (`_solve`), the stable candidates, those within their windows
    first, then nearest and least pressure, simulated from straight (`_verified`: VERIFIED of them, one
    where the target is out of reach); where none rests on the targets, the stage-1 poses that reach them
    (FALLBACK of them, least pressure first), before stage 2 moved them to the windows' edges."""
    solved = [_solve(problem, start, branches) for start in starts]
    candidates = [c for c, in_windows in sorted(((c, w) for c, _, w in solved if _stable(arm, c.q)),
                                                key=lambda cw: (not cw[1], _rank(cw[0])))]
    best = _verified(arm, problem, candidates[:VERIFIED if candidates and candidates[0].reachable else 1], goals,
                     branches)
    if best is None or not best.reachable:
        nearest = sorted((c for _, c, _ in solved if c.reachable and _stable(arm, c.q)), key=_rank)
        best = min(filter(None, [best, _verified(arm, problem, nearest[:FALLBACK], goals, branches)]), key=_rank,
                   default=None)
    return best


def _verified(arm: ContinuumArm, problem: _Problem, candidates, goals, branches) -> Reach | None:
    """What the arm does from straight under the candidates' pressures (`rest_from_straight`), the nearest
    the targets and least pressure of them, stopping at the first that rests on its targets; where one comes
    to rest elsewhere, its pressures are corrected on the branches it reached (`_track`) and simulated again
    (REBRANCH simulations per candidate). None without candidates."""
    best = None
    for candidate in candidates:
        goal = goals if candidate.reachable else {i: candidate.tips[i - 1] for i in goals}   # or its nearest tips
        for _ in range(REBRANCH):
            rest = rest_from_straight(arm, candidate.p)
            reached = _reach(arm, problem, rest.q, goals, candidate.p)
            if best is None or _rank(reached) < _rank(best):
                best = reached
            if reached.reachable or not rest.settled or np.abs(rest.q - candidate.q).max() <= POSE_TOL:
                break
            candidate = _track(arm, problem, candidate.p, rest.q, goal, branches)
        if best.reachable:
            break
    return best


@dataclass(frozen=True)
class PathTable:
    """The outcome of `pressures_along`: per point of the path, the pressures p (n, 3N) bar, the rest pose
    q (n, 3N) m, the section tips (n, N, 3) m, and the distance of the point from its tip (n,) m."""

    p: np.ndarray
    q: np.ndarray
    tips: np.ndarray
    distance: np.ndarray


def pressures_along(arm: ContinuumArm, section: int, points, p_max: float | None = None, start=None,
                    closed: bool = False) -> PathTable:
    """Pressures holding tip `section` (1-based) at rest at each of `points` ((n, 3) m, task frame) in turn,
    the table of a feedforward: from the rest pose at the first point (`start` = (p, q) of a rest pose
    near it, default `pressures_for`'s, which the arm reaches from straight), each point's pressures are
    corrected from the last point's by `_track`, so the pose stays on the branches it started on and
    neighbouring points get neighbouring pressures (least total pressure at each point is not sought);
    where one reaches the edge of its branch's window the others take over, a kink in the table.

    closed: the points are a loop, and the table must close on itself. With more pressures than tip
    coordinates the continuation drifts (a lap of it does not bring the pressures back: the least-change
    steps are not integrable), so the drift of one lap, d = the pressures continued from the last point
    back to the first minus the first's, is spread over the lap: point j's pressures, less j/n d, are
    held at rest (`statics.equilibrium`) and corrected onto the point again (`_track`)."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
        raise ValueError(f"points: shape {points.shape}: expected (n, 3) finite coordinates (m)")
    _targets(arm, {section: points[0]})   # the section checked
    p_max = P_MAX_DEFAULT if p_max is None else float(p_max)
    if start is None:
        first = pressures_for(arm, {section: points[0]}, p_max=p_max)
        start = (first.p, first.q)
    p, q = (arm.as_vector(x, name) for x, name in zip(start, ("p", "q")))
    problem = _Problem(arm, {section: points[0]}, p_max)
    branches = branch_windows(arm, p_max)
    rows = []
    for x in points:
        step = _track(arm, problem, p, q, {section: x}, branches)
        p, q = step.p, step.q
        rows.append((p, q, step.tips, float(np.linalg.norm(step.tips[section - 1] - x))))
    if closed:
        drift = _track(arm, problem, p, q, {section: points[0]}, branches).p - rows[0][0]
        for j, (x, (p, q, _, _)) in enumerate(zip(points, list(rows))):
            p = p - drift * j / len(points)
            step = _track(arm, problem, p, statics.equilibrium(arm, p=p, q0=q).q, {section: x}, branches)
            rows[j] = (step.p, step.q, step.tips, float(np.linalg.norm(step.tips[section - 1] - x)))
    return PathTable(*(np.array(column) for column in zip(*rows)))


def _solve(problem: _Problem, start, branches) -> tuple[Reach, Reach, bool]:
    """The statics on the branches holding `start`: the least total pressure (stage 2) holding the nearest
    tips (stage 1), the stage-1 pose, and whether stage 2 ended with every pressure in its window."""
    problem.hold(np.array(branch_of(start, branches)))
    nearest = problem.nearest(start)
    tips = problem.arm.tip_positions(nearest)
    reached = all(np.linalg.norm(tips[i - 1] - x) <= TIP_TOL for i, x in problem.targets.items())
    q = problem.least_pressure(nearest, problem.targets if reached else {i: tips[i - 1] for i in problem.targets})
    p = problem.pressures(q)
    in_windows = bool(np.all((p >= problem.p_lo - WINDOW_TOL) & (p <= problem.p_hi + WINDOW_TOL)))
    return (_reach(problem.arm, problem, q, problem.targets), _reach(problem.arm, problem, nearest, problem.targets),
            in_windows)


def _track(arm: ContinuumArm, problem: _Problem, p, q, goals, branches) -> Reach:
    """Levenberg-Marquardt on the pressures from (p, q), q the rest pose the arm reached from straight
    under p: the tips of the rest pose Newton follows from q (`statics.equilibrium`) brought to `goals`,
    with d tip/dp = J K_t^-1 A BAR (the linearized statics); the pressures kept in their windows (or no
    farther out), and a step that leaves q's branches rejected, so the pose stays on those the arm reached."""
    held = np.array(branch_of(q, branches))
    lo, hi = np.minimum(held[:, 2], p), np.maximum(held[:, 3], p)
    lam = LM_START

    def gaps(q):
        return np.concatenate([arm.tip_positions(q)[i - 1] - x for i, x in goals.items()])

    r = gaps(q)
    for _ in range(LM_ITER):
        if all(np.linalg.norm(r[3 * j:3 * j + 3]) <= TIP_TOL for j in range(len(goals))):
            break
        J = np.vstack([arm.tip_jacobian(q, i - 1) for i in goals])
        S = J @ np.linalg.solve(statics.tangent_stiffness(arm, q), np.diag(problem.area))   # m per bar
        for _ in range(LM_TRIES):
            A = np.vstack([S, np.sqrt(lam) * np.eye(arm.n_dof)])
            step = lsq_linear(A, np.r_[-r, np.zeros(arm.n_dof)], bounds=(lo - p, hi - p)).x
            rest = statics.equilibrium(arm, p=p + step, q0=q)
            if rest.converged and np.all((held[:, 0] <= rest.q) & (rest.q <= held[:, 1])):
                r_trial = gaps(rest.q)
                if r_trial @ r_trial < r @ r:
                    p, q, r, lam = p + step, rest.q, r_trial, lam / LM_FACTOR
                    break
            lam *= LM_FACTOR
        else:
            break
    return Reach(p=p, q=q, tips=arm.tip_positions(q), distance={}, reachable=False)


def _stable(arm: ContinuumArm, q) -> bool:
    """Whether q is a stable rest pose: the static stiffness (`statics.tangent_stiffness`) positive definite."""
    K = statics.tangent_stiffness(arm, q)
    return bool(np.linalg.eigvalsh(0.5 * (K + K.T)).min() > 0.0)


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
    q = arm.as_vector(q, "q")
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
