"""Closed-loop tip tracking as a system of two FMUs: a controller FMU steering the arm FMU's tip 3 along
a circle, connected by OSP libcosim or Ecos themselves (`continuum-arm tracking`).

The design, and why. The arm is stiff on the lower branch of its tanh law and soft on the upper one
(Sec. 4.3): from straight, an actuator whose force passes the fold's ~70 N snaps out by 30 mm and more.
A circle is tracked where every actuator is on its upper branch, the arm bent and hanging under gravity,
and there the tip moves by ~0.1 m per bar: the pressures the circle needs vary by a few tenths of a bar
(`control.design.pressures_along`), and the slowest modes of the linear model are slow and lightly damped
(0.74 Hz, zeta 0.36; 1.17 Hz, zeta 0.12 at the circle's centre: `control.design.linearize`). So:

- feedforward carries the tracking: the inverse statics along the path (P0, the pressures holding the
  tip at rest at each point, continued on the branches the arm starts on) and its inverse dynamics
  (Eq. 58 along the path at a lap rate w: A p = G + K q + w D q' + w^2 (M q'' + C(q, q') q'), q' the
  derivative of the rest poses in the phase, so P1 = D q' / A and P2 = (M q'' + C q') / A per actuator
  area A). Without P1, P2 the arm lags by a few mm at 0.1 Hz (its damping: 110 N s/m per actuator);
- feedback corrects what the model does not know, slowly: p += Gp (Kp e + Ki int e), Gp the
  pseudo-inverse of the static gain d tip3/d p = -C A^-1 B of the linear model at the circle's centre
  (the least-norm pressures for a tip correction); its gains stay well below what the 1.17 Hz mode
  allows with the loop's delay of one communication step (Kp = 0.05, Ki = 0.2 1/s by default);
- the commands are clipped to [0, p_max] and rate-limited as the arm's are (from 0, 12.5 bar/s), with
  the integral held while either binds (anti-windup), each episode logged once by the controller.

The controller is kernel/controller_slave.c (its law is stated there), built as a standalone FMU
(`build_controller_fmu`) whose model file carries the path table and the gain (`design` computes them).
The circle: diameter 5 cm (radius RADIUS = 25 mm) in the horizontal plane of its first point, which is
tip 3 at rest from straight under P_START (so the start is where the arm goes by itself: the branches
the table is continued on are the ones it reaches), its centre RADIUS along -x from there, laps
counter-clockwise seen from +z; that plane is 0.63 m below the straight arm's tip (0.474 m): the arm
hangs. The controller holds the first point for t_hold (8 s: the arm comes from straight and settles)
before the target starts moving; the errors are summarised after the first lap.

The connections, for both engines: arm tip[3].x, .y, .z -> controller tip.x, .y, .z;
controller p[k] -> arm p[k]. Both engines step the two FMUs from the values exchanged at the last
communication point (Jacobi, see `continuum_arm.cosim.system`), so they run the same trajectory.
"""
from __future__ import annotations

import argparse
import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cosim import hosts
from ..cosim.system import connected_ecos, connected_libcosim
from ..fmu.controller_slave import start_values
from ..fmu.standalone import controller_model_file, package_standalone_fmu
from ..model.actuation import BAR
from ..model.arm import ContinuumArm
from ..names import AXES, tip, vector
from . import design as control_design  # the function design() below is the tracking design

__all__ = ["Design", "TrackingRun", "build_controller_fmu", "connections", "design", "run_tracking", "summary"]

ARM, CONTROLLER = "arm", "controller"   # instance names in both engines
SECTION = 3                # the tracked tip
P_START = np.array([4.8, 3.4, 3.4, 3.6, 3.0, 3.3, 3.3, 3.3, 3.3])   # bar: every actuator on its upper branch
RADIUS = 0.025             # m: a circle of 5 cm diameter
POINTS = 64                # rows of the path table (linear interpolation: 0.03 mm off the circle at most)
PATH_TOL = 1e-6            # m, the most a row's rest tip may miss its point
STEP = 1.0 / 32.0          # s, communication step (a power of two: exact times in both engines)
T_HOLD = 8.0               # s, the controller's default t_hold (fmu/controller_slave.py)
FREQUENCIES = (0.05, 0.1, 0.2)   # Hz, the reported runs
RMS_TARGET = 2e-3          # m, the target of the RMS tracking error
ENGINES = ("libcosim", "ecos")


@dataclass(frozen=True)
class Design:
    """The controller's tables (`design`): per point of the path (m points) the target (m, 3) m, the rest
    pose q (m, n) m, the pressures P0 (m, n) bar and the inverse-dynamics terms P1 (bar s), P2 (bar s^2);
    the gain Gp (n, 3) bar/m; the circle's centre (3,) m and radius (m)."""

    targets: np.ndarray
    q: np.ndarray
    p0: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    gain: np.ndarray
    centre: np.ndarray
    radius: float


def circle(centre, radius: float, points: int) -> np.ndarray:
    """(points, 3): the circle about `centre` in its horizontal plane, from centre + (radius, 0, 0),
    counter-clockwise seen from +z, at equal phases j / points."""
    phase = 2.0 * np.pi * np.arange(points) / points
    return np.asarray(centre, dtype=float) + radius * np.column_stack([np.cos(phase), np.sin(phase),
                                                                        np.zeros(points)])


def inverse_dynamics_terms(arm: ContinuumArm, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P1, P2 (m, n) of the closed path of rest poses q (m, n) at equal phases (module docstring): with
    q' and q'' the derivatives in the phase (laps) by periodic central differences,
    P1 = D q' / A and P2 = (M(q) q'' + C(q, q') q') / A (Eq. 58), A the actuator areas in N/bar."""
    m = q.shape[0]
    d1 = (np.roll(q, -1, axis=0) - np.roll(q, 1, axis=0)) * (m / 2.0)
    d2 = (np.roll(q, -1, axis=0) - 2.0 * q + np.roll(q, 1, axis=0)) * m ** 2
    area = arm.params.per_actuator("area") * BAR
    p1 = np.array([arm.damping_force(v) for v in d1]) / area
    p2 = np.array([arm.mass_matrix(x) @ a + arm.coriolis_force(x, v) for x, v, a in zip(q, d1, d2)]) / area
    return p1, p2


def static_gain(arm: ContinuumArm, q, p, section: int = SECTION) -> np.ndarray:
    """d tip/d p (3, n) m/bar of the tip `section` (1-based) at the rest pose q under p: the linear
    model's DC gain -C A^-1 B (`control_design.linearize`), its rows of that tip."""
    lm = control_design.linearize(arm, q, p=p)
    rows = slice(3 * (section - 1), 3 * section)
    return (-lm.C @ np.linalg.solve(lm.A, lm.B))[rows]


def design(arm: ContinuumArm, p_start=P_START, radius: float = RADIUS, points: int = POINTS) -> Design:
    """The tables of the controller for the circle of `radius` whose first point is tip 3 at rest from
    straight under `p_start` (module docstring): the inverse statics continued along it from that rest
    pose, their inverse dynamics and the gain at the centre. Raises ValueError when a point is not held
    within PATH_TOL (the circle leaves the branches the arm starts on)."""
    if not (math.isfinite(radius) and radius > 0):
        raise ValueError(f"radius = {radius!r}: expected a finite length > 0 (m)")
    if not (isinstance(points, int) and points >= 8):
        raise ValueError(f"points = {points!r}: expected an integer >= 8")
    p_start = arm.as_vector(p_start, "p_start")
    rest = control_design.rest_from_straight(arm, p_start)
    if not rest.settled:
        raise ValueError(f"p_start = {p_start.tolist()} bar: the arm had not settled from straight in {rest.time} s")
    centre = rest.tips[SECTION - 1] - [radius, 0.0, 0.0]
    targets = circle(centre, radius, points)
    table = control_design.pressures_along(arm, SECTION, targets, start=(p_start, rest.q), closed=True)
    worst = int(np.argmax(table.distance))
    if table.distance[worst] > PATH_TOL:
        raise ValueError(f"the circle of radius {radius} m about {centre.tolist()} m leaves the arm's branches: "
                           f"point {worst} is held {table.distance[worst]:.3g} m away (expected <= {PATH_TOL} m)")
    middle = control_design.pressures_along(arm, SECTION, centre[None], start=(p_start, rest.q))
    gain = np.linalg.pinv(static_gain(arm, middle.q[0], middle.p[0]))
    p1, p2 = inverse_dynamics_terms(arm, table.q)
    return Design(targets=targets, q=table.q, p0=table.p, p1=p1, p2=p2, gain=gain, centre=centre, radius=radius)


def build_controller_fmu(output: str | Path, d: Design, settings: dict[str, float] | None = None) -> Path:
    """The standalone controller FMU of the design `d` (kernel/controller_slave.c over fmi2.c, no Python at
    run time) at `output`; `settings` overrides the parameters' start values (fmu/controller_slave.py
    PARAMETERS). Needs a C compiler and fmpy (its FMI 2.0 headers) at build time."""
    from ..fmu.builder import controller_recipe

    model = controller_model_file(d.targets, d.p0, d.p1, d.p2, d.gain, start_values(d.targets[0], settings))
    return package_standalone_fmu(Path(output), controller_recipe(model, d.p0.shape[1]))


def connections(n: int, section: int = SECTION) -> list[tuple[str, str, str, str]]:
    """(source instance, output, sink instance, input) of every connection of the loop, n pressures."""
    return ([(ARM, out, CONTROLLER, inp) for out, inp in zip(tip(section), vector("tip"))] +
            [(CONTROLLER, f"p[{k}]", ARM, f"p[{k}]") for k in range(1, n + 1)])


@dataclass(frozen=True)
class TrackingRun:
    """Both FMUs' outputs at the communication points t (t_0 = 0, after initialization)."""

    engine: str
    t: np.ndarray           # (k+1,) s
    tip: np.ndarray         # (k+1, 3) m, the tracked tip
    target: np.ndarray      # (k+1, 3) m, the controller's target
    p: np.ndarray           # (k+1, n) bar, the controller's commands
    p_limited: np.ndarray   # (k+1, n) bar, the arm's rate limiter output

    @property
    def error(self) -> np.ndarray:
        """|target - tip| (k+1,) m."""
        return np.linalg.norm(self.target - self.tip, axis=1)


def run_tracking(arm_fmu: str | Path, controller_fmu: str | Path, stop_time: float, engine: str = "libcosim",
                 step_size: float = STEP, n: int = 9) -> TrackingRun:
    """Run the loop in `engine` ("libcosim" or "ecos") from 0 to stop_time, the engine connecting the FMUs."""
    if engine not in ENGINES:
        raise ValueError(f"engine = {engine!r}: expected one of {list(ENGINES)}")
    steps, t = hosts.grid(stop_time, step_size)
    links = connections(n)
    observed = ([(ARM, name) for name in tip(SECTION)] + [(CONTROLLER, name) for name in vector("target")] +
                [(CONTROLLER, f"p[{k}]") for k in range(1, n + 1)] +
                [(ARM, f"p_limited[{k}]") for k in range(1, n + 1)])
    fmus = {ARM: arm_fmu, CONTROLLER: controller_fmu}
    rows = (connected_libcosim(fmus, links, observed, t, {}, ARM) if engine == "libcosim"
            else connected_ecos(fmus, links, observed, step_size, steps, {}, ARM))
    return TrackingRun(engine=engine, t=t, tip=rows[:, 0:3], target=rows[:, 3:6], p=rows[:, 6:6 + n],
                       p_limited=rows[:, 6 + n:6 + 2 * n])


def summary(run: TrackingRun, frequency: float, t_hold: float = T_HOLD) -> dict[str, float]:
    """The RMS and the largest tracking error (m) after the first lap (from t_hold + 1/frequency on)."""
    after = run.t >= t_hold + 1.0 / frequency - 1e-9
    if not after.any():
        raise ValueError(f"the run ends at {run.t[-1]} s, before the first lap does ({t_hold + 1 / frequency} s)")
    e = run.error[after]
    return {"rms": float(np.sqrt(np.mean(e ** 2))), "max": float(e.max()), "from": float(t_hold + 1 / frequency)}


def plot(run: TrackingRun, frequency: float, path: str | Path, t_hold: float = T_HOLD) -> Path:
    """The figure of a run: the target and actual paths seen from above and over time, the pressures."""
    from ..plotting import pyplot, write_figure

    plt = pyplot()

    s = summary(run, frequency, t_hold)
    fig = plt.figure(figsize=(13, 8.5))
    grid = fig.add_gridspec(3, 2, width_ratios=(1, 1.6))
    top = fig.add_subplot(grid[:2, 0])
    after = run.t >= s["from"]
    top.plot(run.target[:, 0] * 1e3, run.target[:, 1] * 1e3, "k--", lw=1.2, label="target")
    top.plot(run.tip[~after, 0] * 1e3, run.tip[~after, 1] * 1e3, color="tab:orange", lw=0.8,
             label="tip 3, first lap and hold")
    top.plot(run.tip[after, 0] * 1e3, run.tip[after, 1] * 1e3, color="tab:blue", lw=1.2, label="tip 3, after")
    centre, radius = (run.target.max(axis=0) + run.target.min(axis=0)) / 2, np.ptp(run.target[:, :2], axis=0).max() / 2
    top.set(xlabel="x (mm)", ylabel="y (mm)", title="seen from above (the swing from straight leaves the frame)",
            aspect="equal", xlim=(np.array([-1.6, 1.6]) * radius + centre[0]) * 1e3,
            ylim=(np.array([-1.6, 1.6]) * radius + centre[1]) * 1e3)
    top.legend(fontsize=8)
    err = fig.add_subplot(grid[2, 0])
    err.plot(run.t, run.error * 1e3, color="tab:red", lw=1)
    err.axvline(s["from"], color="gray", ls=":")
    err.set(xlabel="t (s)", ylabel="|error| (mm)", yscale="log",
            title=f"after the first lap: RMS {s['rms'] * 1e3:.2f} mm, largest {s['max'] * 1e3:.2f} mm")
    for row, axis in enumerate(AXES[:2]):
        ax = fig.add_subplot(grid[row, 1])
        ax.plot(run.t, run.target[:, row] * 1e3, "k--", lw=1.2, label="target")
        ax.plot(run.t, run.tip[:, row] * 1e3, color="tab:blue", lw=1, label="tip 3")
        ax.set(ylabel=f"{axis} (mm)", ylim=(np.array([-1.6, 1.6]) * radius + centre[row]) * 1e3)
        ax.legend(fontsize=8, loc="upper right")
    ax = fig.add_subplot(grid[2, 1])
    for k in range(run.p.shape[1]):
        ax.plot(run.t, run.p[:, k], lw=1, label=f"p[{k + 1}]")
    ax.set(xlabel="t (s)", ylabel="command (bar)", ylim=(np.floor(run.p[run.t >= t_hold].min() * 4) / 4,
                                                          np.ceil(run.p[run.t >= t_hold].max() * 4) / 4))
    ax.legend(fontsize=7, ncol=9, loc="upper center")
    fig.suptitle(f"tip 3 on a 50 mm circle at {frequency:g} Hz ({run.engine}, step {STEP} s, hold {t_hold:g} s)")
    fig.tight_layout()
    return write_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> int:
    """`continuum-arm tracking`: build both FMUs, run the loop at each frequency, print the errors, write
    the figures; exit status 1 when a run misses RMS_TARGET."""
    parser = argparse.ArgumentParser(prog="continuum-arm tracking", description=main.__doc__)
    add_arguments(parser)
    return run_command(parser.parse_args(argv))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frequencies", type=float, nargs="+", default=list(FREQUENCIES),
                   help="laps per second (default %(default)s)")
    p.add_argument("--engine", choices=ENGINES, default="libcosim", help="the co-simulation engine (default %(default)s)")
    p.add_argument("--laps", type=int, default=2, help="laps after the hold (default %(default)s: the last is summarised)")
    p.add_argument("--params", type=Path, help="ArmParameters JSON of the arm, e.g. identify's FITTED.json: the "
                                               "controller is designed on it (default: the prototype)")
    p.add_argument("--p-start", type=float, nargs="+", help="the pressures (bar) whose rest tip from straight starts "
                                                            "the circle (default: P_START, every actuator of the "
                                                            "prototype on its upper branch)")
    p.add_argument("--arm-fmu", type=Path, help="the arm FMU to steer (default: the standalone FMU of --params, built "
                                                "now); another arm than the design's shows the feedback at work")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="a parameter of the controller FMU, e.g. --set dynamics=0 --set Ki=0 (fmu/controller_slave.py; "
                        "default: none, the design's)")
    p.add_argument("-o", "--output", type=Path, default=Path("results/tracking"),
                   help="folder of the figures tracking_<f>Hz.png (default %(default)s)")


def run_command(args: argparse.Namespace) -> int:
    from ..fmu.standalone import build_standalone_fmu
    from ..model.parameters import ArmParameters

    if args.laps < 2:
        raise ValueError(f"--laps {args.laps}: expected 2 or more (the first lap is not summarised)")
    settings = {}
    for item in args.set or []:
        name, sep, value = item.partition("=")
        try:
            settings[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise ValueError(f"--set {item!r}: expected NAME=NUMBER")
    start_values((0.0, 0.0, 0.0), settings)   # an unknown name refused before the long part
    t_hold = settings.get("t_hold", T_HOLD)
    params = ArmParameters.load_json(args.params) if args.params else ArmParameters.prototype()
    d = design(ContinuumArm(params), P_START if args.p_start is None else args.p_start)
    failed = 0
    with tempfile.TemporaryDirectory(prefix="continuum_arm_tracking_") as tmp:
        arm_fmu = args.arm_fmu or build_standalone_fmu(Path(tmp) / "ContinuumArm.fmu", params)
        for f in args.frequencies:
            if not (math.isfinite(f) and f > 0):
                raise ValueError(f"--frequencies {f}: expected a frequency > 0 (Hz)")
            controller = build_controller_fmu(Path(tmp) / f"Controller_{f:g}Hz.fmu", d, {**settings, "frequency": f})
            stop = round((t_hold + args.laps / f) / STEP) * STEP
            run = run_tracking(arm_fmu, controller, stop, args.engine, n=params.n_sections * 3)
            s = summary(run, f, t_hold)
            png = plot(run, f, args.output / f"tracking_{f:g}Hz.png", t_hold)
            ok = s["rms"] <= RMS_TARGET
            failed += not ok
            print(f"{f:g} Hz ({args.engine}): RMS {s['rms'] * 1e3:.3f} mm, largest {s['max'] * 1e3:.3f} mm after "
                  f"t = {s['from']:g} s ({'within' if ok else 'MISSES'} the {RMS_TARGET * 1e3:g} mm target); {png}")
    return 1 if failed else 0
