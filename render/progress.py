"""The one progress bar used for long work (video encodes, image sequences, batches)."""

from __future__ import annotations

from tqdm import tqdm

__all__ = ["progress_bar"]


def progress_bar(*, total=None, desc=None, unit="frame", quiet=False):
    """A tqdm bar on stderr.

    Parameters
    ----------
    total : int, optional
        Expected number of steps (None: a counter without percentage).
    desc : str, optional
        Label in front of the bar.
    unit : str
        Name of one step.
    quiet : bool
        True: no bar at all (the CLI's ``--quiet``). False: a bar only when stderr is a
        terminal (tqdm's ``disable=None``), so logs and CI output stay clean.

    Returns
    -------
    tqdm
        Call ``update(n)`` and ``close()``; usable as a context manager.
    """
    return tqdm(
        total=total, desc=desc, unit=unit, disable=True if quiet else None, leave=False, dynamic_ncols=True
    )
