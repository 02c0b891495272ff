"""What is drawn over a video frame: the time, the video's speed, the manoeuvre part and the
steering iteration (upper left), and a legend of the path colours and the goal marker (lower
left); PIL on the rendered image."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..simulation.trace import Trace
from .views import PART_COLOURS, PART_LABELS, piece_kinds

#: The goal marker's colour (a disc on the floor and a pole above it), one no path has.
GOAL_RGBA = (1.0, 0.75, 0.0, 1.0)

#: How the overlay names the plan's parts (Fig. 3).
PART_NAMES = {
    "trivial_start": "trivial roll to the south pole",
    "heading": "heading",
    "position": "position",
    "trivial_end": "trivial roll to the goal",
    "pole_roll": "roll back to the south pole",
    "optimal": "minimum-time motion",
    "cruise": "minimum-time motion: cruise",
    "hold": "holding the goal",
}


def overlay_lines(trace: Trace, i: int, timelapse: float | None = None) -> tuple[str, str]:
    """The two overlay lines of trace sample ``i``: the simulated time (with the video's speed
    when ``timelapse`` is given), and the manoeuvre part with the steering iteration (1-based,
    of the part's count) and the circle of a figure eight.

    >>> # e.g. ("t = 52.0 s (6x speed)", "position iteration 3/12, circle b")
    """
    t = float(trace.t[i])
    head = f"t = {t:.1f} s" + ("" if timelapse is None else f" ({timelapse:.2g}x speed)")
    parts = np.asarray(trace.segment_part).astype(str)
    if not len(parts):
        return head, ""
    seg = int(np.clip(trace.segment[i], 0, len(parts) - 1))
    part = str(parts[seg])
    name = PART_NAMES.get(part, part)
    if part == "optimal":  # the minimum-time motion's launch (iteration 0) and landing
        it = int(np.asarray(trace.segment_iteration)[seg])
        name = f"{name}: {'launch' if it == 0 else 'landing'}"
    if part in ("heading", "position"):
        total = int((parts == part).sum())
        it = int(np.asarray(trace.segment_iteration)[seg]) + 1
        name = f"{name} iteration {it}/{total}"
        if part == "position":
            name += ", circle " + ("a" if int(trace.piece[i]) == 0 else "b")
    return head, name


_FONTS: dict[int, object] = {}


def _font(size: int):
    from PIL import ImageFont

    if size not in _FONTS:
        try:
            _FONTS[size] = ImageFont.load_default(size=size)  # Pillow's bundled FreeType font
        except (TypeError, OSError):  # no FreeType: the bitmap font
            _FONTS[size] = ImageFont.load_default()
    return _FONTS[size]


#: The legend's entries: the path colours of Fig. 6 (one entry for the three grey rolls).
LEGEND_KINDS = ("heading", "position_a", "position_b", "optimal", "cruise", "trivial_start")
LEGEND_LABELS = {**PART_LABELS, "trivial_start": "trivial rolls"}


def legend_entries(trace: Trace) -> list[tuple[str, tuple[int, int, int]]]:
    """(label, RGB) of the path colours the trace shows, then the faint planned path and the
    goal marker."""
    kinds = set(piece_kinds(trace).tolist()) if len(trace) else set()
    grey = {"trivial_start", "trivial_end", "pole_roll"}
    shown = [k for k in LEGEND_KINDS if k in kinds or (k == "trivial_start" and kinds & grey)]
    out = [(LEGEND_LABELS[k], PART_COLOURS[k]) for k in shown]
    out.append(("planned path: the lighter shade", (190, 190, 190)))
    r, g, b = (round(255 * c) for c in GOAL_RGBA[:3])
    out.append(("goal", (r, g, b)))
    return out


def draw_legend(
    frame: NDArray[np.uint8], entries: list[tuple[str, tuple[int, int, int]]]
) -> NDArray[np.uint8]:
    """``frame`` with a legend of ``entries`` (a colour swatch and its label per line) in its
    lower left corner on a dark translucent box."""
    from PIL import Image, ImageDraw

    h = frame.shape[0]
    size = max(8, round(h / 36))
    font = _font(size)
    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img, "RGBA")
    pad, gap, swatch = round(size * 0.5), round(size * 0.25), round(size * 1.6)
    boxes = [draw.textbbox((0, 0), label, font=font) for label, _ in entries]
    line_h = max((b[3] for b in boxes), default=size)
    width = swatch + pad + max((b[2] for b in boxes), default=0)
    height = len(entries) * line_h + gap * max(len(entries) - 1, 0)
    top = h - height - 2 * pad
    draw.rectangle((0, top, width + 2 * pad, h), fill=(0, 0, 0, 140))
    y = top + pad
    for label, rgb in entries:
        mid = y + line_h // 2
        draw.rectangle((pad, mid - 1, pad + swatch, mid + 1), fill=(*rgb, 255))
        draw.text((2 * pad + swatch, y), label, font=font, fill=(255, 255, 255, 255))
        y += line_h + gap
    return np.asarray(img)


def draw_overlay(frame: NDArray[np.uint8], lines: tuple[str, ...]) -> NDArray[np.uint8]:
    """``frame`` with ``lines`` written in its upper left corner on a dark translucent box."""
    from PIL import Image, ImageDraw

    h = frame.shape[0]
    size = max(10, round(h / 28))
    font = _font(size)
    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img, "RGBA")
    pad, gap = round(size * 0.5), round(size * 0.3)
    text = [line for line in lines if line]
    boxes = [draw.textbbox((0, 0), line, font=font) for line in text]
    width = max((b[2] for b in boxes), default=0)
    height = sum(b[3] for b in boxes) + gap * max(len(text) - 1, 0)
    draw.rectangle((0, 0, width + 2 * pad, height + 2 * pad), fill=(0, 0, 0, 140))
    y = pad
    for line, b in zip(text, boxes, strict=True):
        draw.text((pad, y), line, font=font, fill=(255, 255, 255, 255))
        y += b[3] + gap
    return np.asarray(img)
