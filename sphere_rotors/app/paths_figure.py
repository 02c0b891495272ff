"""The contact path of a plan as a static figure in the style of the paper's Figs. 6-7: on the
plane (left) and on the sphere in the shell frame (right), coloured by manoeuvre part.

``paths.png`` of every run folder (:mod:`sphere_rotors.app.play`), and Figs. 6-7 of
``scripts/reproduce_paper.py``. The colours are those of the Rerun views and the video
(:data:`~sphere_rotors.app.views.PART_COLOURS`); the minimum-time motion's landing gets a darker
shade of its launch's, so that its two parts read apart.
"""

from __future__ import annotations

import io
import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..planning.orientation import contact_point_on_sphere
from ..planning.plan import Plan
from .atomic import write_atomic
from .views import PART_COLOURS

#: Colours (RGB 0-1) of the kinds a figure draws: the views' piece kinds, and the minimum-time
#: motion's launch and landing (its pieces are both of kind ``optimal``).
FIGURE_COLOURS: dict[str, tuple[float, ...]] = {
    **{k: tuple(c / 255 for c in rgb) for k, rgb in PART_COLOURS.items()},
    "launch": tuple(c / 255 for c in PART_COLOURS["optimal"]),
    "landing": (0.55, 0.30, 0.02),
    "refined": (0.35, 0.35, 0.35),
}
#: Legend labels of the kinds, in legend order.
FIGURE_LABELS: dict[str, str] = {
    "trivial_start": "trivial rolls",
    "heading": "part 1 (heading)",
    "position_a": "part 2: (43)-(44)",
    "position_b": "part 2: (45)-(46)",
    "launch": "minimum-time motion: launch",
    "cruise": "minimum-time motion: cruise",
    "landing": "minimum-time motion: landing",
    "refined": "refined motion",
}
#: The singular great circle ϑ = ±π/2 as the Rerun sphere view draws it.
SINGULAR_COLOUR = (200 / 255, 0.0, 200 / 255)
_GREY = ("trivial_start", "trivial_end", "pole_roll")


def sample_pieces(
    plan: Plan, parts: Sequence[str] | None = None, per_second: int = 100
) -> dict[str, NDArray[Any]]:
    """The plan sampled piece by piece (``per_second`` samples per second of plan time, at least
    two per piece), over the segments of ``parts`` (None: all).

    Returns ``t``, ``state`` (N, 5) and the ``kind`` of every sample: the piece's kind, with the
    minimum-time motion's pieces named by their part (``launch``, ``landing``).
    """
    segs = [s for s in plan.segments if parts is None or s.part in parts]
    if not segs:
        return {"t": np.zeros(0), "state": np.zeros((0, 5)), "kind": np.zeros(0, dtype=object)}
    ts, kinds = [], []
    for seg in segs:
        t0 = seg.t0
        for piece in seg.pieces:
            n = max(2, math.ceil(piece.duration * per_second) + 1)
            tt = np.linspace(t0, t0 + piece.duration, n)
            # Stay inside the piece so sample() does not pick the next one at the boundary.
            tt[-1] = np.nextafter(tt[-1], -np.inf)
            kind = piece.kind
            if kind == "optimal":
                kind = "launch" if seg.iteration == 0 else "landing"
            ts.append(tt)
            kinds.append(np.full(n, kind, dtype=object))
            t0 += piece.duration
    t = np.concatenate(ts)
    return {"t": t, "state": plan.sample(t).state, "kind": np.concatenate(kinds)}


def coloured_path(ax: Any, xs: NDArray, ys: NDArray, kinds: NDArray, *zs: NDArray,
              lw: float = 1.0) -> None:  # fmt: skip
    """Plot a path piecewise by kind (breaking the line where the kind changes); an empty path
    (a plan of zero length: the start is the goal) draws nothing."""
    if len(kinds) == 0:
        return
    change = np.flatnonzero(kinds[1:] != kinds[:-1]) + 1
    bounds = [0, *change.tolist(), len(kinds)]
    for i0, i1 in itertools.pairwise(bounds):
        j1 = min(i1 + 1, len(kinds))
        args = [xs[i0:j1], ys[i0:j1]] + [z[i0:j1] for z in zs]
        ax.plot(*args, color=FIGURE_COLOURS.get(kinds[i0], "k"), lw=lw)


def style_plane(ax: Any, title: str, *, fontsize: float = 8, **legend: Any) -> None:
    """The plane's axes as every contact-path figure has them: one scale for x and y, in
    metres, a grid, the legend (``legend``: its placement, default the best place), the title."""
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=fontsize, **(legend or {"loc": "best"}))
    ax.set_title(title)


def contact_paths_figure(
    plan: Plan,
    title: str,
    *,
    goal: ArrayLike | None = None,
    parts: Sequence[str] | None = None,
    simulated: ArrayLike | None = None,
) -> Any:
    """Figs. 6-7: the contact point on the plane (left) and on the sphere in the shell frame
    (right: the lower hemisphere where the path stays in it, else the whole sphere, with the
    singular great circle ϑ = ±π/2, the shell's equator, drawn as in the Rerun sphere view).

    Parameters
    ----------
    plan : Plan
    title : str
    goal : array_like, optional
        The goal state (its x, y marked on the plane; default the plan's end).
    parts : sequence of str, optional
        Only the segments of these parts (the paper's figures show its nontrivial manoeuvre).
    simulated : array_like, shape (N, 5), optional
        MuJoCo's states along the run: its contact path is drawn over the plan's, thin and black.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = sample_pieces(plan, parts)
    x, kinds = s["state"], s["kind"]
    start = x[0] if len(x) else np.asarray(plan.start, dtype=float)
    end = np.asarray(goal, dtype=float) if goal is not None else (x[-1] if len(x) else start)
    fig = plt.figure(figsize=(12, 5.6))
    fig.suptitle(title)
    a = fig.add_subplot(1, 2, 1)
    coloured_path(a, x[:, 3], x[:, 4], kinds)
    if simulated is not None:
        sim = np.asarray(simulated, dtype=float)
        sim = sim[:: max(1, len(sim) // 4000)]
        a.plot(sim[:, 3], sim[:, 4], color="k", lw=0.5, alpha=0.6, ls=(0, (2, 2)),
               label="MuJoCo's contact path")  # fmt: skip
    a.plot([start[3]], [start[4]], "ko", ms=4, label="start")
    a.plot([end[3]], [end[4]], "k*", ms=9, label="goal")
    present = set(kinds.tolist())
    for kind, label in FIGURE_LABELS.items():
        if kind in present or (kind == "trivial_start" and present & set(_GREY)):
            a.plot([], [], color=FIGURE_COLOURS[kind], label=label)
    style_plane(a, "contact point on the plane")
    b = fig.add_subplot(1, 2, 2, projection="3d")
    c = contact_point_on_sphere(x[:, 0], x[:, 1], 1.0)
    # The lower hemisphere, raised as far as the path goes above the equator (a minimum-time
    # motion crosses the singular line), in tenths of R.
    top = max(0.0, math.ceil(10 * float(c[:, 2].max())) / 10) if len(c) else 0.0
    lower = top == 0.0
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 37),
                       np.linspace(math.acos(min(top, 1.0)), np.pi, 10))  # fmt: skip
    b.plot_wireframe(np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v), color="0.82",
                     lw=0.4)  # fmt: skip
    w = np.linspace(0, 2 * np.pi, 181)
    b.plot(np.cos(w), np.sin(w), 0 * w, color=SINGULAR_COLOUR, lw=2.0,
           label="singular great circle ϑ = ±π/2")  # fmt: skip
    b.plot([0], [0], [-1], "k.", ms=6, label="south pole ϑ = ϕ = 0")
    coloured_path(b, c[:, 0], c[:, 1], kinds, c[:, 2], lw=1.4)
    b.set_xlim(-1, 1)
    b.set_ylim(-1, 1)
    b.set_zlim(-1, top)
    b.set_box_aspect((2, 2, 1 + top))
    for setter in (b.set_xticks, b.set_yticks):
        setter([-1, 0, 1])
    b.set_zticks([-1, -0.5, 0] + ([top] if top >= 0.2 else []))
    b.set_xlabel("shell x [m]", labelpad=2)
    b.set_ylabel("shell y [m]", labelpad=2)
    b.set_zlabel("shell z [m]", labelpad=2)
    b.tick_params(labelsize=8, pad=0)
    b.view_init(elev=-22, azim=-60)
    # Under the 3-D axes, where no axis label is (in the upper left it covered "shell x [m]").
    b.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, 0.02), ncol=2, frameon=False)
    b.set_title("contact point on the sphere (shell frame, "
                + ("lower hemisphere)" if lower else f"up to z = {top:g} R)"))  # fmt: skip
    fig.tight_layout()
    return fig


def png_bytes(fig: Any, dpi: int = 110) -> bytes:
    """The figure as PNG bytes (and closed)."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def write_paths_png(plan: Plan, path: str | Path, title: str, *, goal: ArrayLike | None = None,
                    simulated: ArrayLike | None = None) -> Path:  # fmt: skip
    """``paths.png``: :func:`contact_paths_figure` of the whole plan, written atomically."""
    p = Path(path)
    write_atomic(p, png_bytes(contact_paths_figure(plan, title, goal=goal, simulated=simulated)))
    return p
