"""Rebuild the shipped example speaker, ``runtime/data/example.cpkg``, from ``../shared/data``.

The README's Face Cap build (the Face Cap performance of ``facecap-session`` on the scanned Lee
Perry-Smith head, its colour map with v flipped), made by the project's own builder with its
default settings, the texture resampled to ``--texture-size`` texels (default 1024) so the file
stays small, and the credits of both sources in the package's provenance::

    .venv/bin/python examples/build_example.py                 # writes runtime/data/example.cpkg
    .venv/bin/python examples/build_example.py -o other.cpkg --data /path/to/shared/data

The build is deterministic (no random numbers; the same arrays from the same data), about 30 s
on a 2-core machine. ``tests/unit/test_example_speaker.py`` checks that the committed file loads
with the current format version and matches what this script builds now.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data"
DEFAULT_OUTPUT = ROOT / "runtime" / "data" / "example.cpkg"
#: The committed file's bound (the repository ships it in every installation).
MAX_BYTES = 3 * 2**20
TEXTURE_SIZE = 1024

#: What the package's provenance says about where it comes from (README, "Credits and licences").
CREDITS = {
    "scan": "Infinite, 3D Head Scan by Lee Perry-Smith (Infinite-Realities), based on a work at "
            "www.triplegangers.com; licensed under Creative Commons Attribution 3.0 Unported (CC BY 3.0, "
            "https://creativecommons.org/licenses/by/3.0/); from the three.js examples "
            "(examples/models/gltf/LeePerrySmith); the mesh deformed by the builder, its colour map "
            "resampled to the package's texture size",
    "performance": "the Face Cap performance (Face Cap by Bannaflak) from the three.js examples "
                   "(examples/models/gltf/facecap.glb, MIT-licensed repository), as fleshpoint motion capture",
    "built_by": "examples/build_example.py (talkinghead's builder, default settings)",
}


def inputs(data):
    """The build's inputs under the data folder, as the README's command names them."""
    data = Path(data)
    return {
        "session": data / "facecap-session",
        "generic": data / "leeperrysmith" / "LeePerrySmith.glb",
        "landmarks": data / "leeperrysmith" / "landmarks.json",
        "texture": data / "leeperrysmith" / "Map-COL.jpg",
    }


def build_example(data=DEFAULT_DATA, *, texture_size=TEXTURE_SIZE, quiet=True):
    """The example speaker built from ``data`` (the ``../shared/data`` folder).

    Returns
    -------
    runtime.package.ConformationPackage
        With ``provenance["credits"]`` (:data:`CREDITS`); the inputs' paths in the provenance
        are relative to ``data``'s parent, so the package does not name this machine's folders.
    """
    import os

    from conformation.speaker.generic import load_generic
    from conformation.speaker.pipeline import build_session
    from conformation.speaker.sessions import load_session
    from conformation.speaker.settings import BuildSettings

    data = Path(data).resolve()
    paths = inputs(data)
    missing = [str(p) for p in paths.values() if not p.exists()]
    if missing:
        raise FileNotFoundError(f"the example speaker's data is missing: {', '.join(missing)}")
    # The provenance records the paths as given: relative to data's parent, the same on every machine.
    here = os.getcwd()
    os.chdir(data.parent)
    try:
        rel = {k: Path(os.path.relpath(p, data.parent)) for k, p in paths.items()}
        session = load_session(rel["session"], generic=rel["generic"], landmarks=rel["landmarks"])
        generic = load_generic(session.generic_mesh, session.generic_landmarks, texture=rel["texture"],
                               flip_texture_v=True)
        result = build_session(session, generic, settings=BuildSettings(texture_size=texture_size), quiet=quiet)
    finally:
        os.chdir(here)
    package = result.package
    return replace(package, provenance={**package.provenance, "credits": dict(CREDITS)})


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--output", type=Path, default=DEFAULT_OUTPUT, help="package to write")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the shared data folder")
    parser.add_argument("--texture-size", type=int, default=TEXTURE_SIZE, help="texels (square) of the colour map")
    args = parser.parse_args(argv)
    from runtime.package import save_package

    package = build_example(args.data, texture_size=args.texture_size)
    save_package(package, args.output)
    size = args.output.stat().st_size
    print(f"wrote {args.output}: {size / 2**20:.2f} MiB, {package.n_vertices} vertices, "
          f"{', '.join(package.parameter_names)}")
    if size > MAX_BYTES:
        print(f"{args.output}: over the {MAX_BYTES / 2**20:.0f} MiB bound: rebuild with a smaller --texture-size",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
