"""PNG plots of a run record (trees/replay.py): the wrench and the TCP pose against cell time, and F_z against
depth, with the phases shaded (the spans in which a child of the procedure's sequence ran, :func:`phase_parent`).

Depth is how far the TCP has come down along -z of F_R since the first tick (the insertion axis of a top-down
target): what the robot measured, not the scoring's truth.
"""
from __future__ import annotations

from pathlib import Path
from typing import List, Tuple

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from recordings.run_reader import RunLog  # noqa: E402

#: project: figure size in inches and resolution of the written PNGs
FIGSIZE_IN = (10.0, 6.0)
DPI = 100
#: project: a node with more children than this is the procedure's sequence, whose children are the phases (above it
#: stand the wrappers: guarded()'s selector with its failure branch, the budget)
MAX_WRAPPER_CHILDREN = 2
M_TO_MM = 1e3


def phase_parent(nodes: List[str]) -> str:
    """The path of the node whose children are the phases: from the root down the first child, the first node
    with more than ``MAX_WRAPPER_CHILDREN`` children (the last one reached when none has)."""
    children = {}
    for path in nodes:
        if "/" in path:
            children.setdefault(path.rsplit("/", 1)[0], []).append(path)
    node = nodes[0]
    while node in children and len(children[node]) <= MAX_WRAPPER_CHILDREN:
        node = children[node][0]
    return node


def phases(log: RunLog) -> List[Tuple[str, float, float]]:
    """(name, start s, end s) of every span in which a child of :func:`phase_parent` ran, in the record's cell
    time."""
    t = log.ticks("t_s")
    parent = phase_parent(log.nodes)
    start, out = {}, []
    for i, changes in enumerate(log.changes()):
        for c in changes:
            if c.path.rsplit("/", 1)[0] != parent:
                continue
            if c.status == "RUNNING":
                start.setdefault(c.path, t[i])
            elif c.status in ("SUCCESS", "FAILURE"):
                out.append((c.name, start.pop(c.path, t[i]), t[i]))
    out.extend((p.rsplit("/", 1)[-1], s, t[-1]) for p, s in start.items())
    return sorted(out, key=lambda span: span[1])


def _shade(ax, spans) -> None:
    """Each phase that lasted (an instant one would only crowd the labels) as a band with its name."""
    for k, (name, t0, t1) in enumerate(s for s in spans if s[2] > s[1]):
        ax.axvspan(t0, t1, color=f"C{k % 10}", alpha=0.12, lw=0)
        ax.text(t0, 1.0, name, transform=ax.get_xaxis_transform(), fontsize=7, rotation=90, va="top")


def _time_pair(fig, axes, ylabels, spans, path: Path) -> Path:
    """Label, shade (the phases) and save a figure of two axes over cell time."""
    for ax, label in zip(axes, ylabels):
        ax.set_ylabel(label)
        _shade(ax, spans)
        ax.legend(loc="upper left", fontsize=7)
    axes[-1].set_xlabel("cell time, s")
    return _save(fig, path)


def plot_run(log: RunLog, out_dir) -> List[Path]:
    """Write wrench.png, pose.png and fz_depth.png of ``log`` into ``out_dir``; their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t, w, T = log.ticks("t_s"), log.ticks("wrench_G"), log.ticks("T_R_G")
    spans = phases(log)
    written = []

    fig, (af, at) = plt.subplots(2, 1, sharex=True, figsize=FIGSIZE_IN)
    for k, name in enumerate("xyz"):
        af.plot(t, w[:, k], label=f"f_{name}")
        at.plot(t, w[:, 3 + k], label=f"tau_{name}")
    peak = log.ticks("peak_force_n")
    if np.isfinite(peak).any():
        af.plot(t, peak, "k:", label="peak |f| (every control cycle)")
    written.append(_time_pair(fig, (af, at), ("force in F_G, N", "torque in F_G, N·m"), spans,
                              out_dir / "wrench.png"))

    fig, (ap, aw) = plt.subplots(2, 1, sharex=True, figsize=FIGSIZE_IN)
    for k, name in enumerate("xyz"):
        ap.plot(t, (T[:, k, 3] - T[0, k, 3]) * M_TO_MM, label=f"{name} - {name}(0)")
    aw.plot(t, log.ticks("gripper_width_m") * M_TO_MM, label="gripper width")
    written.append(_time_pair(fig, (ap, aw), ("TCP position in F_R, mm", "mm"), spans, out_dir / "pose.png"))

    fig, ax = plt.subplots(figsize=FIGSIZE_IN)
    ax.plot((T[0, 2, 3] - T[:, 2, 3]) * M_TO_MM, w[:, 2], ".-", ms=2)
    ax.set_xlabel("depth: TCP travel along -z of F_R since the start, mm")
    ax.set_ylabel("F_z in F_G, N")
    written.append(_save(fig, out_dir / "fz_depth.png"))
    return written


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
