"""The trace of a MuJoCo run: what was commanded and what the physics did, at every control step."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

#: Units of the trace's arrays (per column where they differ), the ``units`` entry of trace.npz.
TRACE_UNITS: dict[str, str] = {
    "t": "s", "state": "rad, rad, rad, m, m (ϑ, ϕ, ψ, x, y)",
    "planned": "rad, rad, rad, m, m (ϑ, ϕ, ψ, x, y)", "quat": "1 (w, x, y, z)",
    "pos": "m (x, y, z)", "rotor_angle": "rad (pair x, pair y)",
    "rotor_speed": "rad/s (pair x, pair y)", "command": "rad/s (pair x, pair y)",
    "segment": "index", "piece": "index", "segment_part": "name", "segment_iteration": "index",
}  # fmt: skip


def units_entry(units: dict[str, str]) -> NDArray[np.str_]:
    """The ``units`` entry of an ``.npz``: rows (name, unit), so that ``dict(z["units"])`` maps
    each array to its unit ("" for labels and indices)."""
    return np.array(sorted(units.items()), dtype=np.str_).reshape(-1, 2)


@dataclass(frozen=True)
class Trace:
    """Samples of one playback, all arrays with the same first dimension N.

    Attributes
    ----------
    t : (N,)
        Simulation time [s].
    state : (N, 5)
        Contact coordinates (ϑ, ϕ, ψ, x, y) read back from MuJoCo (ϑ, ψ unwrapped).
    planned : (N, 5)
        The plan's predicted state at the same times.
    quat : (N, 4)
        Shell orientation, MuJoCo order (w, x, y, z).
    pos : (N, 3)
        Shell centre position [m].
    rotor_angle, rotor_speed : (N, 2)
        Rotor pair angle [rad] and speed [rad/s] relative to the shell (x pair, y pair).
    command : (N, 2)
        Commanded rotor pair speeds [rad/s] (the plan's q̇ at the step).
    segment, piece : (N,) int
        Index of the plan segment and of the piece within it (for colouring by manoeuvre part).
    segment_part : (S,) str
        Part name of each segment (``trivial_start``, ``heading``, ``position``, ``trivial_end``).
    segment_iteration : (S,) int
        Iteration index of each segment within its part.
    """

    t: NDArray[np.float64]
    state: NDArray[np.float64]
    planned: NDArray[np.float64]
    quat: NDArray[np.float64]
    pos: NDArray[np.float64]
    rotor_angle: NDArray[np.float64]
    rotor_speed: NDArray[np.float64]
    command: NDArray[np.float64]
    segment: NDArray[np.intp]
    piece: NDArray[np.intp]
    segment_part: NDArray[np.str_]
    segment_iteration: NDArray[np.intp]

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def save(self, path: str | Path) -> Path:
        """Write the trace as a compressed ``.npz`` at ``path``, with a ``units`` entry
        (:data:`TRACE_UNITS`). Not atomic by itself: the application writes it into a staging
        folder (:class:`~sphere_rotors.io.outputs.OutputFolder`) that becomes the output folder
        in one rename."""
        path = Path(path)
        with open(path, "wb") as fh:
            np.savez_compressed(fh, **{f.name: getattr(self, f.name) for f in fields(self)},
                                units=units_entry(TRACE_UNITS))  # fmt: skip
        return path

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        with np.load(path, allow_pickle=False) as z:
            return cls(**{f.name: z[f.name] for f in fields(cls)})


def concatenate(traces: list[Trace]) -> Trace:
    """The traces of consecutive runs (each starting where the previous ended) as one: the first
    sample of every later trace is dropped, segment indices are renumbered."""
    parts: list[str] = []
    iters: list[int] = []
    seg: list[np.ndarray] = []
    piece: list[np.ndarray] = []
    arrays: dict[str, list[np.ndarray]] = {}
    names = ("t", "state", "planned", "quat", "pos", "rotor_angle", "rotor_speed", "command")
    for i, tr in enumerate(traces):
        sl = slice(None) if i == 0 else slice(1, None)
        for n in names:
            arrays.setdefault(n, []).append(getattr(tr, n)[sl])
        seg.append(tr.segment[sl] + len(parts))
        piece.append(tr.piece[sl])
        parts.extend(tr.segment_part.tolist())
        iters.extend(tr.segment_iteration.tolist())
    return Trace(
        **{n: np.concatenate(v) for n, v in arrays.items()},
        segment=np.concatenate(seg).astype(np.intp), piece=np.concatenate(piece).astype(np.intp),
        segment_part=np.array(parts, dtype=np.str_), segment_iteration=np.array(iters, dtype=np.intp),
    )  # fmt: skip
