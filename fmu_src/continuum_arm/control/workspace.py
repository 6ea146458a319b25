"""The reachable workspace: `continuum-arm workspace`, the section tips at rest for sampled pressures.

Pressure sets are drawn uniformly from [0, p_max]^3N (`--samples N --seed S`); each is held from the
straight pose (the FMU's default start) through the rate limiter until the arm is at rest
(`design.rest_from_straight`: the library's simulation, the FMU's model), in parallel through
`batch.run_many`. Out: a CSV of one row per sample (the pressures, the section tips, whether the arm had
settled) and one figure of the point cloud in 3D with its XY and XZ projections.
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from .. import names
from ..fmu.variables import P_MAX_DEFAULT
from ..model.parameters import ArmParameters
from ..simulation import batch

__all__ = ["RestJob", "plot_workspace", "sample_workspace", "write_csv"]

DEFAULT_SAMPLES = 60    # pressure sets of the default run (under a minute on two cores)
WORKSPACE_RTOL = 1e-6   # the solver tolerances of a sample (the library's defaults): the tips to ~1e-6 m
WORKSPACE_ATOL = 1e-9


@dataclass(frozen=True)
class RestJob:
    """One sample: the rest pose reached from straight under the pressures p (bar)."""

    params_json: str
    p: tuple[float, ...]
    order: int = 11

    def __call__(self) -> dict[str, Any]:
        from .design import rest_from_straight

        arm = batch.cached_arm(self.params_json, self.order)
        rest = rest_from_straight(arm, np.array(self.p), rtol=WORKSPACE_RTOL, atol=WORKSPACE_ATOL)
        return {"tips": rest.tips, "settled": rest.settled}


def sample_workspace(params: ArmParameters, samples: int = DEFAULT_SAMPLES, p_max: float | None = None,
                     seed: int = 0, order: int = 11, client: Any = None, max_workers: int | None = None,
                     progress: bool = True) -> dict[str, np.ndarray]:
    """{"p": (S, 3N) bar, "tips": (S, N, 3) m, "settled": (S,) bool} for `samples` uniform pressure sets."""
    if not (isinstance(samples, int) and not isinstance(samples, bool) and samples >= 1):
        raise ValueError(f"samples = {samples!r}: expected an integer >= 1")
    p_max = P_MAX_DEFAULT if p_max is None else float(p_max)
    if not (np.isfinite(p_max) and p_max > 0):
        raise ValueError(f"p_max = {p_max!r}: expected a finite pressure > 0 (bar)")
    p = np.random.default_rng(seed).uniform(0.0, p_max, size=(samples, params.n_dof))
    text = json.dumps(params.to_dict())
    rows = batch.run_many([RestJob(text, tuple(map(float, x)), order) for x in p], client, max_workers,
                          progress=progress, desc="workspace")
    return {"p": p, "tips": np.array([r["tips"] for r in rows]), "settled": np.array([r["settled"] for r in rows])}


def write_csv(cloud: dict[str, np.ndarray], path: str | PathLike) -> Path:
    """One row per sample: sample, p[k] (bar), tip[i].x/y/z (m), settled (1/0)."""
    path = Path(path)
    n_dof, n = cloud["p"].shape[1], cloud["tips"].shape[1]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(["sample", *(f"p[{k + 1}]" for k in range(n_dof)), *names.tips(n), "settled"])
        for s, (p, tips, settled) in enumerate(zip(cloud["p"], cloud["tips"], cloud["settled"])):
            writer.writerow([s, *map(repr, map(float, p)), *map(repr, map(float, tips.ravel())), int(settled)])
    return path


def plot_workspace(cloud: dict[str, np.ndarray], path: str | PathLike, sections: list[int] | None = None) -> Path:
    """The tips of `sections` (1-based, default all) in 3D and projected on XY and XZ, one colour per
    section, equal axis scales."""
    from ..plotting import pyplot, section_colors, write_figure

    plt = pyplot()
    tips = cloud["tips"]
    n = tips.shape[1]
    sections = list(range(1, n + 1)) if sections is None else sections
    colors = section_colors(plt, n)
    fig = plt.figure(figsize=(15, 5.2))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    axes = [fig.add_subplot(1, 3, 2), fig.add_subplot(1, 3, 3)]
    for i in sections:
        x, y, z = tips[:, i - 1].T
        kw = dict(s=6, color=colors[i - 1], alpha=0.6)
        ax3.scatter(x, y, z, label=f"tip {i}", **kw)
        axes[0].scatter(x, y, **kw)
        axes[1].scatter(x, z, **kw)
    half = np.abs(tips[:, [i - 1 for i in sections]]).max()
    ax3.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", xlim=(-half, half), ylim=(-half, half),
            zlim=(-half, half), title=f"section tips at rest, {tips.shape[0]} pressure sets")
    ax3.set_box_aspect((1, 1, 1))
    ax3.legend(loc="upper left", markerscale=3)
    for ax, (a, b) in zip(axes, (("x", "y"), ("x", "z"))):
        ax.set(xlabel=f"{a} (m)", ylabel=f"{b} (m)", title=f"{a}{b} projection", aspect="equal",
               xlim=(-half, half), ylim=(-half, half))
        ax.axhline(0.0, color="0.8", lw=0.5)
        ax.axvline(0.0, color="0.8", lw=0.5)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return write_figure(fig, path)
