"""The run report: its Markdown and the figure of the limit that binds the time plan."""

from __future__ import annotations

import io
from pathlib import Path

from ..planning.timing import LIMITS, TimePlan
from .atomic import write_atomic


def plot_binding(tp: TimePlan, path: str | Path) -> Path:
    """PNG of demand over limit for each limit along the executed motion, the binding one
    marked; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b = tp.binding
    fig, ax = plt.subplots(figsize=(9, 3.2), dpi=110)
    colours = ("tab:red", "tab:blue", "tab:green")
    for i, (name, col) in enumerate(zip(LIMITS, colours, strict=True)):
        if b.t.size:
            ax.plot(b.t, b.ratio[:, i], color=col, lw=0.8, label=name)
    if b.t.size:
        act = b.active
        for i, col in enumerate(colours):
            m = act == i
            ax.fill_between(b.t, 1.02, 1.08, where=m, color=col, step="post", lw=0)
    ax.set_ylim(0, 1.1)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("demand / limit")
    ax.set_title(
        f"{tp.law} time plan: {tp.executed_duration:.1f} s "
        f"(uniform factor {tp.uniform.scale:g}: {tp.uniform.scale * tp.source.duration:.1f} s)"
    )
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    p = Path(path)
    write_atomic(p, buf.getvalue())
    return p
