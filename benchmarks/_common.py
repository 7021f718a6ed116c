"""What the benchmark scripts share: the phantom package, the machine line, the data folder.

Benchmarks are run as scripts (``.venv/bin/python benchmarks/render_fps.py``): Python puts this
folder first on ``sys.path``, so ``import _common`` finds this module, and the project's
packages come from the installed (editable) distribution. No script imports another script or
edits ``sys.path``.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: ``../shared/data`` beside the repository (real scans and captures; CI has it).
DATA = REPO.parent / "shared" / "data"

#: English sentences the speech benchmarks say: every viseme class, bilabials in most.
SENTENCES = (
    "The quick brown fox jumps over the lazy dog.",
    "Getting married is something you do not want to take lightly.",
    "Please bring me a bowl of warm vegetable soup.",
    "My mother baked fresh bread for the whole family.",
    "We will meet at five past nine by the old bridge.",
    "She sells sea shells by the sea shore every summer.",
    "A big map of the world hung above the piano.",
    "Few people have ever seen a purple moose in Maine.",
    "Thank you very much for coming to the meeting today.",
    "Bob bought a bottle of milk and a box of biscuits.",
    "Open the window before the room becomes too warm.",
    "Every morning I drink a cup of black coffee.",
)


def load_package(seed, texture_size):
    """The phantom head's package and a line that says what it is.

    Parameters
    ----------
    seed : int, phantom anatomy seed
    texture_size : int, texels per side of its key textures

    Returns
    -------
    runtime.package.ConformationPackage, str
    """
    from conformation.phantom.head import phantom_package

    return phantom_package(seed, texture_size=texture_size), f"phantom seed {seed}"


def machine_line():
    """GL renderer, CPU count, load average and LP_NUM_THREADS, for every benchmark's header."""
    import moderngl

    ctx = moderngl.create_context(standalone=True, backend="egl", require=330)
    try:
        gl = f"{ctx.info['GL_RENDERER']} ({ctx.info['GL_VERSION']})"
    finally:
        ctx.release()
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    threads = os.environ.get("LP_NUM_THREADS", "unset")
    return f"GL: {gl}; {os.cpu_count()} CPUs; load average {load}; LP_NUM_THREADS {threads}"
