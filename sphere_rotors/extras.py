"""Optional dependencies: the pip extras and the error that names the missing one.

``pip install sphere_rotors`` plans, plays in MuJoCo, checks and records a run; the heavier parts
come with extras (``pip install 'sphere_rotors[video,campaign]'``):

- ``video``: mediapy, imageio-ffmpeg, pillow; for ``play`` without ``--no-video``;
- ``campaign``: dask[distributed], bokeh, pyarrow; for ``campaign`` and a parallel ``validate``;
- ``symbolic``: sympy; for ``analyze`` (the Lie brackets);
- ``notebook``: rerun-notebook, ipykernel; for ``examples/*.ipynb``.

Code that uses an extra calls :func:`require` first (before any work), so that a missing one is a
:class:`MissingExtraError` naming the extra (the command line prints it and exits with code 2)
rather than a bare ``ModuleNotFoundError`` halfway through a run.
"""

from __future__ import annotations

import importlib.util

#: Extra → the import names it provides (what :func:`require` checks).
EXTRAS: dict[str, tuple[str, ...]] = {
    "video": ("mediapy", "imageio_ffmpeg", "PIL"),
    "campaign": ("dask", "distributed", "pyarrow"),
    "symbolic": ("sympy",),
    "notebook": ("rerun_notebook", "ipykernel"),
}


class MissingExtraError(ModuleNotFoundError):
    """An optional dependency is not installed; the message names the extra that brings it."""

    def __init__(self, extra: str, module: str, purpose: str | None = None) -> None:
        what = purpose or f"this needs {module}, which"
        super().__init__(
            f"{what} comes with the '{extra}' extra: pip install 'sphere_rotors[{extra}]' "
            f"(missing module: {module})",
            name=module,
        )
        self.extra = extra


def _check_extra(extra: str) -> None:
    if extra not in EXTRAS:
        raise ValueError(f"unknown extra {extra!r}; known: {', '.join(EXTRAS)}")


def _missing(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is None
    except (ImportError, ValueError):  # a parent package is missing, or sys.modules[m] is None
        return True


def require(extra: str, purpose: str | None = None) -> None:
    """Raise :class:`MissingExtraError` unless every module of ``extra`` can be imported.

    Cheap (no import): for checking before any work is done. ``purpose`` starts the message
    (e.g. ``"video.mp4"``).
    """
    _check_extra(extra)
    for module in EXTRAS[extra]:
        if _missing(module):
            raise MissingExtraError(extra, module, purpose)
