"""Pictures of a run: the global map, each robot's trajectory, and the truth when known.

matplotlib is imported only when a picture is drawn (it is the ``plot`` extra), with the
non-interactive Agg backend, so the library and the jobs never need it.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ccslam.metrics import landmarks_in_local_frame, truth_in_local_frame
from ccslam.outputs import atomic_write
from ccslam.records import GlobalMap, Truth

_COLOURS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
)


def _ellipse(ax: Any, mean: np.ndarray, cov: np.ndarray, colour: str) -> None:
    from matplotlib.patches import Ellipse

    vals, vecs = np.linalg.eigh(cov)
    angle = float(np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1])))
    w, h = 2.0 * 2.0 * np.sqrt(np.maximum(vals[::-1], 0.0))  # 2 sigma
    ax.add_patch(
        Ellipse(
            (float(mean[0]), float(mean[1])),
            float(w),
            float(h),
            angle=angle,
            fill=False,
            lw=0.6,
            color=colour,
            alpha=0.8,
        )
    )


def plot_global_map(
    global_map: GlobalMap,
    path: str | os.PathLike[str],
    *,
    truth: Truth | None = None,
    title: str = "",
) -> None:
    """Draw the global map to a PNG: landmarks with 2-sigma ellipses, coloured by the
    robots that saw them, trajectories per robot, and truth (grey) when given."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = global_map
    fig, ax = plt.subplots(figsize=(9, 9), dpi=110)
    robots = sorted(g.placements)
    colour = {r: _COLOURS[i % len(_COLOURS)] for i, r in enumerate(robots)}
    if truth is not None and g.master in truth.robots:
        _, txy = landmarks_in_local_frame(truth, g.master)
        ax.scatter(
            txy[:, 0],
            txy[:, 1],
            marker="x",
            s=18,
            color="0.55",
            lw=0.8,
            label="true landmarks",
            zorder=1,
        )
        for rid in g.trajectories:
            if rid in truth.robots:
                tr = truth_in_local_frame(truth, rid, frame=g.master).trajectory
                ax.plot(tr[:, 1], tr[:, 2], color="0.7", lw=0.8, ls="--", zorder=1)
    for rid in robots:
        p = g.placements[rid]
        if rid in g.trajectories:
            tr = g.trajectories[rid]
            overlap = "" if p.overlap is None else f", overlap {p.overlap}"
            ax.plot(
                tr[:, 1],
                tr[:, 2],
                color=colour[rid],
                lw=1.2,
                label=f"robot {rid} ({p.method}{overlap})",
                zorder=2,
            )
            ax.plot(tr[0, 1], tr[0, 2], "o", color=colour[rid], ms=5, zorder=3)
        else:
            ax.plot([], [], color=colour[rid], label=f"robot {rid} (unaligned)")
    for mean, cov, who in zip(g.mean, g.cov, g.robots, strict=True):
        c = "black" if len(who) > 1 else colour.get(who[0], "black") if who else "black"
        ax.plot(mean[0], mean[1], ".", color=c, ms=4, zorder=4)
        _ellipse(ax, mean, cov, c)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (master robot's frame)")
    ax.set_ylabel("y [m]")
    shared = sum(1 for r in g.robots if len(r) > 1)
    ax.set_title(
        title
        or f"global map: {len(g.sig)} landmarks, {shared} seen by several "
        f"robots (black), master robot {g.master}"
    )
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, lw=0.3)
    fig.tight_layout()
    with atomic_write(path) as fh:  # format from the suffix, as savefig would take it
        fig.savefig(fh, format=os.path.splitext(os.fspath(path))[1][1:] or "png")
    plt.close(fig)
