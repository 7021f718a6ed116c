"""A phantom speaker built the way a real one is: a phantom session through the builder."""

from __future__ import annotations

from pathlib import Path

from conformation.speaker.generic import load_generic
from conformation.speaker.pipeline import build_session
from conformation.speaker.settings import BuildSettings

__all__ = ["build_phantom_speaker"]


def build_phantom_speaker(seed=0, *, quiet=True, n_frames=60, folder=None, settings=None):
    """Write a phantom session (:mod:`conformation.phantom.session`) and build it.

    Parameters
    ----------
    seed : int
    quiet : bool, no progress bar
    n_frames : int
    folder : Path, optional, where the session goes (default: a temporary folder, removed)
    settings : BuildSettings, optional
        Default: rigid neutral match without lattice levels, because the generic mesh is the
        phantom's own neutral mesh (the held-out check needs vertex correspondence, and a
        free-form match to the coarse fleshpoint surface only slides vertices along it).

    Returns
    -------
    runtime.package.ConformationPackage
    """
    import tempfile

    from conformation.phantom.session import write_phantom_session
    from conformation.speaker.sessions import load_session

    def run(where):
        # No photos: the demo stays fast and needs no GL to build (the generic phantom's key
        # textures become the package's).
        write_phantom_session(where, seed, n_frames=n_frames, photos=False)
        session = load_session(where)
        generic = load_generic(session.generic_mesh, session.generic_landmarks)
        return build_session(session, generic, quiet=quiet,
                             settings=settings or BuildSettings(linear=None, levels=0)).package

    if folder is not None:
        return run(Path(folder))
    with tempfile.TemporaryDirectory(prefix="phantom-session-") as tmp:
        return run(Path(tmp))
