"""The matplotlib backend and figure release, shared by the plotting modules."""

import os
import sys

import matplotlib


def _has_display() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def ensure_backend(files_only: bool = False) -> str:
    """Select Agg unless a backend was forced or a display is available; with
    `files_only`, Agg whatever was chosen (pictures written to files, e.g. from a thread
    other than the main one, where a GUI backend would fail).

    **Returns:** the name of the backend in use.
    """
    forced = os.environ.get("MPLBACKEND") or matplotlib.rcParams._get_backend_or_none()
    if files_only or (not forced and not _has_display()):
        matplotlib.use("Agg")
    return matplotlib.get_backend()


def close_figure(fig) -> None:
    """Release a figure made here (pyplot keeps a reference until it is closed)."""
    import matplotlib.pyplot as plt

    plt.close(fig)
