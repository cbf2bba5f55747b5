"""Wrench-feasible workspace maps over a grid of positions, and their plots."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gateway.robot import RobotModel
from tools.cli.output import UsageError


@dataclass(frozen=True, slots=True)
class GridAxis:
    index: int
    """Pose coordinate the axis varies."""
    name: str
    values: np.ndarray


def parse_grid(text: str, pose_names: tuple[str, ...]) -> list[GridAxis]:
    """'x=-1:1:21,y=-1:1:11' → axes; each NAME=MIN:MAX:COUNT with a pose coordinate name."""
    axes = []
    for part in filter(None, text.replace(" ", "").split(",")):
        name, _, spec = part.partition("=")
        if name not in pose_names:
            raise UsageError(f"--grid: unknown axis {name!r} (pose has {', '.join(pose_names)})")
        try:
            lo, hi, count = spec.split(":")
            lo_f, hi_f, n = float(lo), float(hi), int(count)
        except ValueError:
            raise UsageError(f"--grid: {part!r} is not NAME=MIN:MAX:COUNT") from None
        if not (lo_f < hi_f and 2 <= n <= 500):
            raise UsageError(f"--grid: {part!r} needs MIN < MAX and 2 ≤ COUNT ≤ 500")
        axes.append(GridAxis(pose_names.index(name), name, np.linspace(lo_f, hi_f, n)))
    if not 1 <= len(axes) <= 3 or len({a.index for a in axes}) != len(axes):
        raise UsageError("--grid: give 1 to 3 distinct axes")
    return axes


def feasibility_map(
    model: RobotModel, base_pose: np.ndarray, axes: list[GridAxis]
) -> tuple[np.ndarray, np.ndarray]:
    """Feasible flags and margins (N) over the grid, shape (len(axis0), len(axis1), ...)."""
    shape = tuple(a.values.size for a in axes)
    feasible = np.zeros(shape, dtype=bool)
    margin = np.full(shape, np.nan)
    for index in itertools.product(*(range(n) for n in shape)):
        pose = base_pose.copy()
        for axis, k in zip(axes, index, strict=True):
            pose[axis.index] = axis.values[k]
        result = model.pose_feasible(pose)
        feasible[index] = result.feasible
        margin[index] = result.margin_N
    return feasible, margin


def plot_slice(
    model: RobotModel,
    axes: list[GridAxis],
    margin: np.ndarray,
    base_pose: np.ndarray,
    path: Path,
) -> None:
    """PNG of the margin over a two-axis slice; infeasible cells blank."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if len(axes) != 2:
        raise UsageError("--png: needs a grid of exactly 2 axes")
    fig, ax = plt.subplots(figsize=(7, 5.5), dpi=110)
    mesh = ax.pcolormesh(
        axes[0].values, axes[1].values, margin.T, shading="nearest", cmap="viridis"
    )
    fig.colorbar(mesh, ax=ax, label="tension margin to the box, N (blank: infeasible)")
    base = model.geometry.base_anchors_m
    if all(a.index < base.shape[1] for a in axes):
        ax.scatter(
            base[:, axes[0].index],
            base[:, axes[1].index],
            marker="^",
            color="k",
            label="base anchors",
        )
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), frameon=False)
    fixed = ", ".join(
        f"{n}={v:g}"
        for k, (n, v) in enumerate(zip(model.pattern.pose_names, base_pose, strict=True))
        if k not in {a.index for a in axes}
    )
    ax.set_title(f"{model.profile.name}: wrench-feasible workspace ({fixed})")
    ax.set_xlabel(axes[0].name)
    ax.set_ylabel(axes[1].name)
    ax.set_aspect("equal" if all(a.index < 3 for a in axes) else "auto")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
