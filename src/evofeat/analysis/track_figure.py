"""Top view of a racecar track: walls, centreline, the 110 section ticks and the start."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evofeat.envs.track import CORRIDOR_WIDTH, N_SECTIONS, Track


def draw_track(track: Track, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    closed = np.vstack([track.points, track.points[:1]])
    tangents = np.vstack([track.tangents, track.tangents[:1]])
    normals = np.stack([-tangents[:, 1], tangents[:, 0]], axis=1)
    half = CORRIDOR_WIDTH / 2
    fig, ax = plt.subplots(figsize=(8, 8))
    for side in (1, -1):
        wall = closed + side * half * normals
        ax.plot(wall[:, 0], wall[:, 1], color="black", linewidth=1.2)
    ax.plot(closed[:, 0], closed[:, 1], color="tab:blue", linewidth=0.6, linestyle="--", label="centreline")
    for k, s in enumerate(track.section_boundaries[:-1]):
        point, heading = track.pose_at(s)
        normal = np.array([-np.sin(heading), np.cos(heading)])
        a, b = point - half * normal, point + half * normal
        ax.plot([a[0], b[0]], [a[1], b[1]], color="tab:gray", linewidth=0.5)
        if k % 10 == 0:
            ax.annotate(str(k), point + 1.6 * half * normal, fontsize=7, ha="center", va="center")
    start, heading = track.pose_at(0.0)
    ax.annotate(
        "start", start, xytext=start + 4 * np.array([np.cos(heading), np.sin(heading)]),
        arrowprops={"arrowstyle": "<-", "color": "tab:red"}, color="tab:red",
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"racecar track {track.seed}: {track.length:.0f} m, {N_SECTIONS} sections, "
        f"tightest turn {track.min_radius:.1f} m"
    )
    ax.legend(loc="upper right")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
