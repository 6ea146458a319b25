"""Figures of a run: the section tips over time, the arm in 3D at several instants, and the GIF."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable

import numpy as np

from ..model.parameters import N_ACTUATORS
from ..names import AXES, tip, vector
from ..plotting import pyplot, section_colors, write_figure
from .analysis import columns, tips_of
from .definitions import _INPUT_NAME, TIME_EPS, Scenario

BACKBONE_POINTS = 21          # xi samples per section when drawing the backbone
GIF_FPS = 15                  # frames per second of the animations (played at real time)
GIF_MAX_FRAMES = 450          # a longer run is played faster than real time (30 s of animation)
GIF_DPI = 96                  # dots per inch of the animation frames (480 px square)
GIF_MAX_BYTES = 5_000_000     # the animation is redrawn smaller (fewer dots) until it fits
FIGURE_DPI = 120              # dots per inch of the PNG figures


def _event_lines(ax, scenario: Scenario, stop: float, annotate: bool) -> None:
    """Dashed vertical lines at the input steps (after t = 0), labelled when there are few."""
    times = [t for t in scenario.event_times() if 0.0 < t < stop]
    labels = {t: ", ".join(e.label for e in scenario.events if e.time == t and e.label) for t in times}
    few = len(times) <= 6
    for k, t in enumerate(times):
        ax.axvline(t, color="0.45", linestyle="--", linewidth=0.8,
                   label=("input step" if few else "force change") if k == 0 else None)
        if annotate and few and labels[t]:
            ax.annotate(f"{labels[t]} at {t:g} s", xy=(t, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(3, -3), textcoords="offset points", va="top", fontsize=7, color="0.3")


def _save_over_time(plt, fig, axes, scenario: Scenario, t: np.ndarray, path: Path) -> Path:
    """Finish a figure of subplots over time (shared time axis, the scenario as title) and write it."""
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(t[0], t[-1])
    fig.suptitle(f"{scenario.name}: {scenario.description}", fontsize=10)
    fig.tight_layout()
    return write_figure(fig, path, FIGURE_DPI)


def plot_tips(scenario: Scenario, result: np.ndarray, inputs: np.ndarray, path: Path) -> Path:
    """Section tips over time (Fig. 9, 12, 14): one subplot per section (x, y, z) for up to three
    sections, else one per coordinate (every section); the inputs in the bottom subplot."""
    plt = pyplot()
    t = np.asarray(result["time"], dtype=float)
    n = scenario.n_sections
    tips = tips_of(result, n)
    per_section = n <= 3
    rows = n if per_section else 3
    has_inputs = bool(scenario.events)
    fig, axes = plt.subplots(rows + has_inputs, 1, sharex=True, figsize=(8.5, 2.1 * (rows + has_inputs) + 0.6),
                             squeeze=False)
    axes = axes[:, 0]
    name = {0: "base", n - 1: "distal"} if n == 3 else {}
    if n == 3:
        name[1] = "mid"
    if per_section:
        for i in range(n):
            ax = axes[i]
            for a, axis in enumerate(AXES):
                ax.plot(t, tips[:, i, a], label=f"{axis}", color=("C0", "C1", "C2")[a])
            title = f"section {i + 1}" + (f" ({name[i]})" if i in name else "")
            ax.set_ylabel(f"tip {i + 1} (m)")
            ax.set_title(f"{title}: tip $\\Psi_{i + 1}$", fontsize=9, loc="left")
            _event_lines(ax, scenario, t[-1], annotate=(i == 0))
            ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8)
            ax.grid(alpha=0.3)
    else:
        colors = plt.get_cmap("viridis")(np.linspace(0.0, 0.92, n))
        for a, axis in enumerate(AXES):
            ax = axes[a]
            for i in range(n):
                ax.plot(t, tips[:, i, a], color=colors[i], label=f"tip {i + 1}")
            ax.set_ylabel(f"{axis} (m)")
            ax.set_title(f"{axis} of every section tip", fontsize=9, loc="left")
            _event_lines(ax, scenario, t[-1], annotate=(a == 0))
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7)
    if has_inputs:
        ax = axes[-1]
        used = sorted({e.input for e in scenario.events}, key=lambda s: (s[0], int(_INPUT_NAME.match(s).group(2))))
        pressures = [u for u in used if u.startswith("p[")]
        forces = [u for u in used if u.startswith("tau[")]
        if pressures:
            for u in pressures:
                k = int(_INPUT_NAME.match(u).group(2))
                i, j = (k - 1) // N_ACTUATORS + 1, (k - 1) % N_ACTUATORS + 1
                ax.plot(t, result[f"p_limited[{k}]"], label=f"p_limited[{k}] (l{i}{j})")
            ax.set_ylabel("pressure (bar)")
            ax.set_title("rate-limited actuator pressures (FMU output p_limited)", fontsize=9, loc="left")
        if forces:
            for u in forces:
                ax.step(inputs["time"], inputs[u], where="post", linewidth=0.9, label=u)
            ax.set_ylabel("force (N)")
            ax.set_title("actuator force inputs tau", fontsize=9, loc="left")
        ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7, ncol=1 + len(used) // 10)
        ax.grid(alpha=0.3)
        _event_lines(ax, scenario, t[-1], annotate=False)
    return _save_over_time(plt, fig, axes, scenario, t, path)


def backbone(arm, q: np.ndarray, n_points: int = BACKBONE_POINTS) -> list[np.ndarray]:
    """Per section, the (n_points, 3) backbone from the modal kinematics (Eq. 2, 57), followed by the
    connector to the section's tip (its joint offset)."""
    tips = arm.tip_positions(q)
    lines = []
    for i in range(arm.n_sections):
        points = [arm.slice_pose(q, i, float(xi))[1] for xi in np.linspace(0.0, 1.0, n_points)]
        points.append(tips[i])
        lines.append(np.array(points))
    return lines


def _frame_index(t: np.ndarray, instant: float) -> int:
    return int(np.argmin(np.abs(t - instant)))


def _limits(lines: Iterable[list[np.ndarray]]) -> tuple[np.ndarray, float]:
    """Centre and half-width of a cube holding every backbone (equal aspect)."""
    points = np.concatenate([np.concatenate(ls) for ls in lines] + [np.zeros((1, 3))])
    lo, hi = points.min(axis=0), points.max(axis=0)
    return (lo + hi) / 2, max(float((hi - lo).max()) / 2 * 1.05, 0.05)


def _draw_arm(ax, lines: list[np.ndarray], colors, centre: np.ndarray, half: float, legend: bool,
              view: tuple[float, float]) -> list:
    artists = []
    for i, line in enumerate(lines):
        (art,) = ax.plot(line[:, 0], line[:, 1], line[:, 2], color=colors[i], linewidth=2.2,
                         label=f"section {i + 1}" if legend else None)
        artists.append(art)
    tips = np.array([line[-1] for line in lines])
    artists.append(ax.plot(tips[:, 0], tips[:, 1], tips[:, 2], "o", color="k", markersize=2.5,
                           label="section tips" if legend else None)[0])
    ax.plot([0.0], [0.0], [0.0], "s", color="0.3", markersize=4)
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=view[0], azim=view[1])
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.set_zlabel("z (m)", fontsize=8)
    ax.tick_params(labelsize=6)
    return artists


def plot_snapshots(scenario: Scenario, result: np.ndarray, arm, path: Path) -> Path:
    """The arm in 3D at the scenario's snapshot instants (Fig. 6, 10, 11, 13), one subplot per instant,
    the same cube for all (equal aspect, metres)."""
    plt = pyplot()
    t = np.asarray(result["time"], dtype=float)
    q = columns(result, "q[{}]", scenario.n_dof)
    instants = [s for s in (scenario.snapshots or (0.0, t[-1])) if s <= t[-1] + TIME_EPS] or [t[-1]]
    frames = [_frame_index(t, s) for s in instants]
    lines = [backbone(arm, q[k]) for k in frames]
    centre, half = _limits(lines)
    cols = min(len(frames), 3)
    rows = math.ceil(len(frames) / cols)
    fig = plt.figure(figsize=(4.0 * cols, 4.0 * rows + 0.5))
    colors = section_colors(plt, scenario.n_sections)
    for m, (k, ls) in enumerate(zip(frames, lines)):
        ax = fig.add_subplot(rows, cols, m + 1, projection="3d")
        _draw_arm(ax, ls, colors, centre, half, legend=(m == 0), view=scenario.view)
        ax.set_title(f"t = {t[k]:.2f} s", fontsize=9, pad=0)
        if m == 0:
            handles, labels = ax.get_legend_handles_labels()
    fig.suptitle(f"{scenario.name}: the arm at {len(frames)} instants (backbone from the FMU's q, "
                 f"base at the origin)", fontsize=10)
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 11), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0.0, 0.04, 1.0, 0.97))
    fig.subplots_adjust(hspace=0.18)  # room for the titles below the x labels of the row above
    return write_figure(fig, path, FIGURE_DPI)


def animate(scenario: Scenario, result: np.ndarray, arm, path: Path, progress: bool = True) -> Path:
    """A GIF of the arm, GIF_FPS frames per second (PillowWriter), at most GIF_MAX_BYTES: at real time, or
    as many times faster as keeps it to GIF_MAX_FRAMES frames (a run of minutes)."""
    plt = pyplot()
    from matplotlib.animation import FuncAnimation, PillowWriter
    from tqdm import tqdm

    t = np.asarray(result["time"], dtype=float)
    q = columns(result, "q[{}]", scenario.n_dof)
    speed = max(1.0, t[-1] * GIF_FPS / GIF_MAX_FRAMES)
    grid = np.arange(0.0, t[-1] + TIME_EPS, speed / GIF_FPS)
    clock = "" if speed == 1.0 else f"   ({speed:.3g} x real time)"
    frames = sorted({_frame_index(t, s) for s in grid})
    lines = [backbone(arm, q[k]) for k in tqdm(frames, desc=f"{scenario.name} frames", disable=not progress,
                                                leave=False)]
    centre, half = _limits(lines)
    colors = section_colors(plt, scenario.n_sections)
    dpi = GIF_DPI
    while True:
        fig = plt.figure(figsize=(5.0, 5.0))
        ax = fig.add_subplot(projection="3d")
        artists = _draw_arm(ax, lines[0], colors, centre, half, legend=scenario.n_sections <= 3,
                            view=scenario.view)
        if scenario.n_sections <= 3:
            ax.legend(loc="upper left", fontsize=6)
        title = ax.set_title("", fontsize=9)

        def update(m: int):
            for i, line in enumerate(lines[m]):
                artists[i].set_data_3d(line[:, 0], line[:, 1], line[:, 2])
            tips = np.array([line[-1] for line in lines[m]])
            artists[-1].set_data_3d(tips[:, 0], tips[:, 1], tips[:, 2])
            title.set_text(f"{scenario.name}   t = {t[frames[m]]:5.2f} s{clock}")
            return artists

        anim = FuncAnimation(fig, update, frames=len(frames), blit=False)
        with tqdm(total=len(frames), desc=f"encoding {path.name} ({dpi} dpi)", unit="frame",
                  disable=not progress) as bar:
            anim.save(str(path), writer=PillowWriter(fps=GIF_FPS), dpi=dpi,
                      progress_callback=lambda done, total: bar.update(1))
        plt.close(fig)
        if path.stat().st_size <= GIF_MAX_BYTES or dpi <= 30:
            return path
        dpi = int(dpi * 0.8)


def plot_coupling(scenario: Scenario, result: np.ndarray, comparison: dict, path: Path) -> Path:
    """A two-FMU run against the monolithic simulation (`analysis.compare_with_monolithic`): the payload
    tip and the mass in the motion's plane (x, z), both runs, and the tip's deviation with its
    first-order bound for the coupling step (log scale)."""
    plt = pyplot()
    t = np.asarray(result["time"], dtype=float)
    s = scenario.coupled_section
    mono = comparison["monolithic"]
    plane = [0, 2]   # the axes of the motion's plane, x and z
    tip_names, mass_names = tip(s), vector("mass")
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8.5, 7.2))
    for ax, label, cosim, reference in (
            (axes[0], f"tip {s}", [result[tip_names[a]] for a in plane], mono.tips[:, s - 1][:, plane].T),
            (axes[1], "payload mass", [result[mass_names[a]] for a in plane], mono.mass[:, plane].T)):
        for k, a in enumerate(plane):
            ax.plot(t, cosim[k], color=f"C{k}", label=f"{AXES[a]}, two FMUs in libcosim")
            ax.plot(t, reference[k], color="k", linestyle=(0, (2, 3)), linewidth=1.0,
                    label="one ODE (library)" if k == 0 else None)
        ax.set_ylabel(f"{label} (m)")
        ax.set_title(f"{label}: co-simulation at h = {scenario.coupling_step:.4g} s and the monolithic simulation",
                     fontsize=9, loc="left")
        _event_lines(ax, scenario, t[-1], annotate=(ax is axes[0]))
        ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7)
        ax.grid(alpha=0.3)
    ax = axes[2]
    ax.semilogy(t[1:], np.maximum(comparison["deviation"][1:], 1e-12), color="C3", label="|deviation|")
    ax.semilogy(comparison["bound_t"][1:], comparison["bound"][1:], color="k", linewidth=1.0,
                label="first-order bound")
    ax.set_ylabel(f"tip {s} deviation (m)")
    ax.set_title("the co-simulation's deviation from the monolithic run, and its bound (Jacobi coupling)",
                 fontsize=9, loc="left")
    ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7)
    ax.grid(alpha=0.3, which="both")
    return _save_over_time(plt, fig, axes, scenario, t, path)
