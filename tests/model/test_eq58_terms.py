"""Each term of Eq. 58, M ddq + C dq + D dq + G^e + G^g = tau, on its own, and the solver Jacobian.

Written for any kernel behind the public `ContinuumArm` API (mass_matrix, coriolis_force,
gravity_force, elastic_force, damping_force, forward_dynamics, state_jacobian); nothing here imports
`continuum_arm.dynamics`.

Why a separate file: in `test_dynamics.py` most random poses lie beyond lmax (its bend range scales
with r), where the 1e6 N/m barrier makes C dq and G^g 1e-7..1e-5 of the force balance, so a slip of a
few per cent in either would pass a ddq comparison.  Here every pose lies inside [lmin, lmax] of each
actuator (one extra pose per arm has one actuator just beyond lmax), the velocities are realistic
(|dq_k| <= 0.2 m/s), and every term is checked against its own oracle with a tolerance scaled to that
term's own magnitude:

- M (Eq. 8), G^g (Eq. 55): `brute_force` (quadrature of the kinetic and potential energy over the
  forward kinematics, complex-step Jacobians);
- C dq (Eq. 9): the Christoffel form built here from `brute_force.mass_matrix_derivatives` (central
  differences of the brute-force M);
- G^e = K(l) l (Eq. 56 with Sec. 4.3): the tanh law K(l) = Kmin + Kmax/2 (2 + tanh(mu (l - lmax))
  - tanh(mu (l - lmin))) written out with numpy;
- D dq (Eq. 58): D_i of each section on its three actuators;
- forward_dynamics (Eq. 58): the residual of the EoM with the oracles above, bounded by a fraction of
  the smallest term;
- state_jacobian: finite differences of forward_dynamics.
"""
from __future__ import annotations

import dataclasses
from functools import cached_property

import numpy as np
import pytest

from continuum_arm import ArmParameters
from continuum_arm.model import brute_force

SEED = 5806
DQ_MAX = 0.2                   # m/s, bound of each random actuator rate
TAU_RANGE = (-20.0, 40.0)      # N, range of each random actuator force
STIFF_EXCESS = 0.5e-3          # m, how far the stiff pose's actuator lies beyond lmax (1/mu at mu = 2000)

# Tolerances, each relative to the magnitude of its own term.  "measured": the largest error of
# the kernel of commit 229cf5d (numba) over the cases of this file.
TOL_M = 1e-10        # |dM_jk| / sqrt(M_jj M_kk), entry by entry; measured <= 2.3e-15
TOL_G = 1e-10        # of max |G^g|; measured <= 1.4e-15
# C dq oracle: brute-force dM/dq by central differences with step h = 1e-7 m.  Rounding: the
# brute-force M carries a few eps of relative error, which the difference divides by h while dM/dq ~ M / r,
# so ~ 10 eps r / h ~ 3e-10 relative; truncation (h / r)^2 / 6 ~ 1e-11.  The Christoffel sum cancels
# partly: measured <= 9.3e-10 of max |C dq| here, <= 1.9e-9 in a sweep of 10 other poses per arm.
# 1e-7 keeps a margin of 50 and is still 1e5 below a 1 % slip.
TOL_C = 1e-7
TOL_ELASTIC = 1e-11  # per entry; the tanh form loses ~3 ulp of 2 times Kmax/2 (7e-10 N/m) against
#                      K >= Kmin ~ 1e3 N/m, i.e. <= 5e-13; measured <= 5.3e-14
TOL_DAMPING = 1e-14  # per entry; one product per entry, measured 0
# EoM residual |M ddq + C dq + D dq + G^e + G^g - tau| (brute-force M, C dq, G^g, numpy G^e, D dq)
# against TOL_EOM times the SMALLEST of max|term| over the six terms.  The residual of an exact kernel
# is the oracles' error, dominated by C dq (TOL_C above); |C dq| is at most 18x the smallest term here,
# and the measured residual is <= 3.1e-9 of the smallest term (stiff poses included, where G^e is 1e5
# times C dq), so 1e-6 leaves a margin of 300.  A 1 % slip in any one term T puts 0.01 max|T| >=
# 0.01 min_T max|T| into the residual, 1e4 times the bound: test_eom_residual_bound_catches_a_one_percent_slip
# shows it for each term.
TOL_EOM = 1e-6
# Solver Jacobian against finite differences of forward_dynamics, column by column: the error of column
# s relative to max |column s| (a column-wise scale, so that the stiff barrier column of the stiff pose
# does not hide errors in the others).
# d ddq/dq: 6th-order central differences, step 2e-5 m.  Truncation ~ (2 mu h)^6 / 140 ~ 2e-8 in a
# column on a barrier (K varies on 1/(2 mu) = 0.17..0.25 mm), (h / r)^6 elsewhere.  Rounding,
# ~ eps cond(M) |ddq| / h, is what limits smaller steps: at the stiff pose |ddq| ~ 1e7 m/s^2 and
# cond(M) up to 7e4, and 2nd-order differences at 1e-7 m reach only ~1e-6 there (1e-4 at 1e-8 m).
# A full Jacobian assembled outside this file (today's J_q minus M^-1 (dG^g/dq + d(C dq)/dq), both by
# 6th-order differences of gravity_force and coriolis_force at 1e-4 m) meets this oracle to <= 7.3e-8
# at every case, so 1e-6 leaves a margin of 14; leaving out dG^g/dq alone, or d(C dq)/dq alone, misses
# it by >= 4.4e-6 (stiff poses) and >= 6.4e-5 (inside).
FD_STEP_Q = 2e-5
FD_ORDER_Q = 6
TOL_JAC_Q = 1e-6
# d ddq/d dq: ddq is exactly quadratic in dq (C dq quadratic, D dq linear), so a central difference has
# no truncation error at any step; a large one (1e-2 m/s) keeps the rounding small: measured <= 4.5e-10
# (up to 3e-6 at a 1e-6 m/s step).  The Coriolis part is >= 8.6e-4 of every column, so 1e-7 still
# catches a slip of 1.2e-4 in it.
FD_STEP_DQ = 1e-2
TOL_JAC_DQ = 1e-7


# ---------------------------------------------------------------------------------------------- arms

def distinct_arm() -> ArmParameters:
    """Three sections that differ in every field (limits, stiffness law and gravity included)."""
    proximal = ArmParameters.prototype().sections[0]
    middle = dataclasses.replace(proximal, L0=0.12, r=0.010, m=0.10, Ixx=2.0e-5, Kmin=1700.0, D=90.0,
                                 lmin=0.002, lmax=0.050, joint_angle=-0.7, joint_offset=0.015)
    distal = dataclasses.replace(proximal, L0=0.09, r=0.015, m=0.07, Ixx=5.0e-6, Kmin=1500.0, D=80.0,
                                 lmin=-0.004, lmax=0.070, joint_angle=1.9, joint_offset=0.0)
    return ArmParameters(sections=(proximal, middle, distal), gravity=(0.8, -1.7, -9.6), Kmax=5e5, mu=3000.0)


def shared_arm() -> ArmParameters:
    """Three sections, the first and the last alike (the kernel evaluates their tables from the same
    chunks), the middle one of another mass and inertia (another table)."""
    proximal = ArmParameters.prototype().sections[0]
    middle = dataclasses.replace(proximal, m=0.10, Ixx=2.0e-5)
    return ArmParameters(sections=(proximal, middle, proximal))


ARMS = {
    "prototype": ArmParameters.prototype,
    "uniform1": lambda: ArmParameters.uniform(1),
    "uniform2": lambda: ArmParameters.uniform(2),
    "uniform4": lambda: ArmParameters.uniform(4),
    "distinct3": distinct_arm,
    "shared3": shared_arm,
}
N_INSIDE = {"prototype": 8, "uniform1": 8, "uniform2": 8, "uniform4": 4, "distinct3": 8, "shared3": 4}

INSIDE = [(a, f"inside{k}") for a in ARMS for k in range(N_INSIDE[a])]
STIFF = [(a, "stiff") for a in ARMS]
POSE_NAMES = [f"inside{k}" for k in range(max(N_INSIDE.values()))] + ["stiff"]


def case_id(c):
    return "-".join(c)


# ---------------------------------------------------------------------------------------- oracles

def elastic_oracle(params: ArmParameters, l: np.ndarray) -> np.ndarray:
    """G^e = K(l) l, K(l) = Kmin + Kmax/2 (2 + tanh(mu (l - lmax)) - tanh(mu (l - lmin))) (Eq. 56,
    Sec. 4.3), with Kmin, lmin, lmax of each section on its three actuators."""
    Kmin, lmin, lmax = (np.repeat([getattr(sec, name) for sec in params.sections], 3)
                        for name in ("Kmin", "lmin", "lmax"))
    mu = params.mu
    K = Kmin + params.Kmax / 2 * (2 + np.tanh(mu * (l - lmax)) - np.tanh(mu * (l - lmin)))
    return K * l


def damping_oracle(params: ArmParameters, dq: np.ndarray) -> np.ndarray:
    """D dq with D = Diag(D_i, D_i, D_i) per section (Eq. 58)."""
    return np.concatenate([s.D * dq[3 * i: 3 * i + 3] for i, s in enumerate(params.sections)])


def christoffel_force(dM: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """(C dq)_k = sum_jh (dM_kj/dq_h - 1/2 dM_jh/dq_k) dq_j dq_h (Eq. 9); dM[j, k, s] = dM_jk/dq_s."""
    return np.einsum("kjh,j,h->k", dM, dq, dq) - 0.5 * np.einsum("jhk,j,h->k", dM, dq, dq)


class Case:
    """One arm at one state (q, dq, tau), its brute-force quantities computed once."""

    def __init__(self, arm, q, dq, tau):
        self.arm, self.params, self.q, self.dq, self.tau = arm, arm.params, q, dq, tau

    @cached_property
    def M(self):
        return brute_force.mass_matrix(self.arm, self.q)

    @cached_property
    def G(self):
        return brute_force.gravity_force(self.arm, self.q)

    @cached_property
    def Cdq(self):
        return christoffel_force(brute_force.mass_matrix_derivatives(self.arm, self.q), self.dq)

    @cached_property
    def eom_terms(self):
        """The six terms of Eq. 58 at the kernel's ddq: M ddq, C dq, D dq, G^e, G^g and tau."""
        ddq = self.arm.forward_dynamics(self.q, self.dq, self.tau)
        return {"inertia": self.M @ ddq, "coriolis": self.Cdq,
                "damping": damping_oracle(self.params, self.dq),
                "elastic": elastic_oracle(self.params, self.q), "gravity": self.G, "tau": self.tau}


@pytest.fixture(scope="module")
def case(make_arm):
    arms, cases = {}, {}

    def get(arm_name, pose):
        key = (arm_name, pose)
        if key not in cases:
            if arm_name not in arms:
                arms[arm_name] = make_arm(ARMS[arm_name]())
            arm = arms[arm_name]
            p = arm.params
            rng = np.random.default_rng([SEED, list(ARMS).index(arm_name), POSE_NAMES.index(pose)])
            lmin, lmax = p.per_actuator("lmin"), p.per_actuator("lmax")
            q = rng.uniform(lmin, lmax)
            if pose == "stiff":
                k = rng.integers(p.n_dof)
                q[k] = lmax[k] + STIFF_EXCESS
            dq = rng.uniform(-DQ_MAX, DQ_MAX, p.n_dof)
            tau = rng.uniform(*TAU_RANGE, p.n_dof)
            cases[key] = Case(arm, q, dq, tau)
        return cases[key]

    return get


def rel_err(x, oracle):
    return float(np.abs(np.asarray(x) - oracle).max() / np.abs(oracle).max())


# ------------------------------------------------------------------------------------ each term alone

@pytest.mark.parametrize("arm_name, pose", INSIDE + STIFF, ids=map(case_id, INSIDE + STIFF))
def test_poses_are_what_they_claim(case, arm_name, pose):
    """Guard of the sampling: inside poses have every actuator in [lmin, lmax], stiff poses exactly one
    STIFF_EXCESS beyond lmax; every rate within DQ_MAX, and not all of them small."""
    c = case(arm_name, pose)
    lmin, lmax = c.params.per_actuator("lmin"), c.params.per_actuator("lmax")
    beyond = c.q > lmax
    assert np.all(c.q >= lmin) and np.all(c.q <= lmax + STIFF_EXCESS)
    assert beyond.sum() == (1 if pose == "stiff" else 0)
    np.testing.assert_allclose(c.q[beyond], lmax[beyond] + STIFF_EXCESS, rtol=0, atol=1e-15)
    assert np.all(np.abs(c.dq) <= DQ_MAX) and np.abs(c.dq).max() > 0.25 * DQ_MAX


@pytest.mark.parametrize("arm_name, pose", INSIDE, ids=map(case_id, INSIDE))
def test_mass_matrix(case, arm_name, pose):
    """M(q) (Eq. 8) against brute-force quadrature, each entry relative to sqrt(M_jj M_kk)."""
    c = case(arm_name, pose)
    d = np.sqrt(np.diag(c.M))
    err = float((np.abs(c.arm.mass_matrix(c.q) - c.M) / np.outer(d, d)).max())
    assert err < TOL_M, f"M error {err:.2e} (entry-scaled) at q = {c.q.tolist()}"


@pytest.mark.parametrize("arm_name, pose", INSIDE, ids=map(case_id, INSIDE))
def test_coriolis_force(case, arm_name, pose):
    """C(q, dq) dq (Eq. 9) against the Christoffel form of the brute-force dM/dq."""
    c = case(arm_name, pose)
    err = rel_err(c.arm.coriolis_force(c.q, c.dq), c.Cdq)
    assert err < TOL_C, (f"C dq error {err:.2e} of max |C dq| = {np.abs(c.Cdq).max():.3g} N "
                         f"at q = {c.q.tolist()}, dq = {c.dq.tolist()}")


@pytest.mark.parametrize("arm_name, pose", INSIDE, ids=map(case_id, INSIDE))
def test_gravity_force(case, arm_name, pose):
    """G^g(q) = dP_g/dq (Eq. 55) against the complex-step gradient of the brute-force potential."""
    c = case(arm_name, pose)
    err = rel_err(c.arm.gravity_force(c.q), c.G)
    assert err < TOL_G, f"G error {err:.2e} of max |G| = {np.abs(c.G).max():.3g} N at q = {c.q.tolist()}"


@pytest.mark.parametrize("arm_name, pose", INSIDE, ids=map(case_id, INSIDE))
def test_damping_force(case, arm_name, pose):
    """D dq (Eq. 58), D_i of section i on its three actuators."""
    c = case(arm_name, pose)
    np.testing.assert_allclose(c.arm.damping_force(c.dq), damping_oracle(c.params, c.dq),
                               rtol=TOL_DAMPING, atol=0)


@pytest.mark.parametrize("arm_name", list(ARMS))
def test_elastic_force(make_arm, arm_name):
    """G^e = K(l) l with the tanh law (Eq. 56, Sec. 4.3), entry by entry: inside the limits, at them,
    across them (the steep part of the barrier) and well beyond them."""
    params = ARMS[arm_name]()
    arm = make_arm(params)
    lmin, lmax = params.per_actuator("lmin"), params.per_actuator("lmax")
    rng = np.random.default_rng([SEED, list(ARMS).index(arm_name), 56])
    width = 3.0 / params.mu                                      # the barrier's transition zone
    poses = [rng.uniform(lmin, lmax) for _ in range(4)]          # inside
    poses += [lmin, lmax, np.zeros_like(lmin)]                   # at the limits, and at rest
    poses += [rng.uniform(lmin - width, lmin + width), rng.uniform(lmax - width, lmax + width)]  # across
    poses += [lmin - 10 * width, lmax + 10 * width]              # far beyond: K = Kmin + Kmax
    for q in poses:
        np.testing.assert_allclose(arm.elastic_force(q), elastic_oracle(params, q), rtol=TOL_ELASTIC,
                                   atol=0, err_msg=f"q = {q.tolist()}")
    # the stiff zone really is in these poses: the force at lmax + 10 width is dominated by Kmax
    far = lmax + 10 * width
    assert np.all(arm.elastic_force(far) > 0.99 * (lmax + 10 * width) * params.Kmax)


# ----------------------------------------------------------------------------------- Eq. 58, assembled

def eom_residual(terms: dict) -> np.ndarray:
    """M ddq + C dq + D dq + G^e + G^g - tau (Eq. 58)."""
    return (terms["inertia"] + terms["coriolis"] + terms["damping"] + terms["elastic"] + terms["gravity"]
            - terms["tau"])


def eom_bound(terms: dict) -> float:
    """TOL_EOM times the smallest term's magnitude: the residual must be small beside EVERY term."""
    return TOL_EOM * min(float(np.abs(t).max()) for t in terms.values())


EOM_CASES = INSIDE + STIFF


@pytest.mark.parametrize("arm_name, pose", EOM_CASES, ids=map(case_id, EOM_CASES))
def test_forward_dynamics_balances_every_term(case, arm_name, pose):
    """forward_dynamics (Eq. 58): the kernel's ddq with the oracles' M, C dq, D dq, G^e and G^g leaves
    a residual below TOL_EOM of the smallest term; at the stiff pose G^e is up to 1e5 times C dq and G^g."""
    c = case(arm_name, pose)
    terms = c.eom_terms
    res = float(np.abs(eom_residual(terms)).max())
    sizes = ", ".join(f"{k} {np.abs(v).max():.3g}" for k, v in terms.items())
    assert res < eom_bound(terms), (f"residual {res:.3g} N, bound {eom_bound(terms):.3g} N; "
                                    f"max |term|: {sizes}; q = {c.q.tolist()}")


@pytest.mark.parametrize("term", ["inertia", "coriolis", "damping", "elastic", "gravity"])
def test_eom_residual_bound_catches_a_one_percent_slip(case, term):
    """The bound of the test above fails when one term slips by 1 % (as a kernel error in that term
    would make it), at every case: it is not swamped by the elastic term or tau."""
    for arm_name, pose in EOM_CASES:
        terms = dict(case(arm_name, pose).eom_terms)
        terms[term] = 1.01 * terms[term]
        res = float(np.abs(eom_residual(terms)).max())
        assert res > 100 * eom_bound(terms), (arm_name, pose, res, eom_bound(terms))


# ------------------------------------------------------------------------------------ solver Jacobian

def central_differences(f, x, h, order):
    """df/dx column by column by central differences of order 2, 4 or 6."""
    weights = {2: ((1, 1 / 2),),
               4: ((1, 2 / 3), (2, -1 / 12)),
               6: ((1, 3 / 4), (2, -3 / 20), (3, 1 / 60))}[order]
    J = np.zeros((x.size, x.size))
    for s in range(x.size):
        e = np.zeros(x.size)
        e[s] = h
        for k, w in weights:
            J[:, s] += w * (f(x + k * e) - f(x - k * e)) / h
    return J


def column_err(J, oracle):
    """max over columns of max |J - oracle| in the column / max |oracle| in the column."""
    return float((np.abs(J - oracle).max(axis=0) / np.abs(oracle).max(axis=0)).max())


JAC_CASES = [(a, f"inside{k}") for a in ARMS for k in range(3)] + STIFF


@pytest.mark.parametrize("arm_name, pose", JAC_CASES, ids=map(case_id, JAC_CASES))
def test_state_jacobian_in_q(case, arm_name, pose):
    """d ddq/dq of Eq. 58, the full one (inertia, elastic tangent stiffness, dG^g/dq, d(C dq)/dq,
    dM/dq ddq), against 6th-order finite differences of forward_dynamics, column by column."""
    c = case(arm_name, pose)
    J_q, _ = c.arm.state_jacobian(c.q, c.dq, c.tau)
    fd = central_differences(lambda x: c.arm.forward_dynamics(x, c.dq, c.tau), c.q, FD_STEP_Q, FD_ORDER_Q)
    err = column_err(J_q, fd)
    assert err < TOL_JAC_Q, f"d ddq/dq column error {err:.2e} at q = {c.q.tolist()}"


@pytest.mark.parametrize("arm_name, pose", JAC_CASES, ids=map(case_id, JAC_CASES))
def test_state_jacobian_in_dq(case, arm_name, pose):
    """d ddq/d dq of Eq. 58 (damping D and the Coriolis terms in dq) against central differences of
    forward_dynamics, column by column."""
    c = case(arm_name, pose)
    _, J_dq = c.arm.state_jacobian(c.q, c.dq, c.tau)
    fd = central_differences(lambda x: c.arm.forward_dynamics(c.q, x, c.tau), c.dq, FD_STEP_DQ, 2)
    err = column_err(J_dq, fd)
    assert err < TOL_JAC_DQ, f"d ddq/d dq column error {err:.2e} at q = {c.q.tolist()}"
