"""The conformation package, format 1: the one owner of the ``.cpkg`` file format.

A package is a ZIP archive that anyone can open with ``unzip -l``::

    manifest.json   format, format_version [major, minor], generator, speaker, units,
                    parameters, arrays (name -> member, dtype, shape), textures {mode, weights},
                    landmarks, fdp, fapu, fleshpoints, markers (1.1), organs (1.2), provenance
    mean.npy        (V, 3) float32       M, millimetres
    basis.npy       (P, V, 3) float32    A: basis[k] is the displacement for alpha_k = 1
    faces.npy       (F, 3) int32
    uv.npy          (V, 2) float32       vertices are split at UV seams (render-ready)
    textures.npy    (K, H, W, 3|4) uint8 or float16, row 0 = top of the image (optional)
    marker_mean.npy, marker_columns.npy
                    (N, 3), (P, N, 3) float64: the fleshpoint-level model (optional, 1.1)
    organ_<name>_vertices.npy, organ_<name>_faces.npy, [organ_<name>_basis.npy, _uv, _texture]
                    the speech organs (optional, 1.2): teeth, tongue, mouth cavity
    calibration_shapes.npy, _normal, _rhs, _inverse
                    the map to a rig's blend shapes (optional, 1.3; :mod:`.calibration`)

Reading trusts nothing before it is checked: the ZIP structure, the manifest's fields, every
member's name, npy header, shape, dtype and stored size, then the values (finite M and A, face
indices in range). Any violation is a :class:`PackageFormatError` that names the file, the field,
what was expected and what was found. Writing is atomic (temporary file in the same folder,
then ``os.replace``), so a failed write never leaves a half-written package behind.

The JSON schema of the manifest is ``runtime/package/schema/package-1.schema.json``; the tests validate
written manifests against it. A minor version adds optional fields only; this reader refuses a
newer major version and reads any minor version of its own major. Version 1.1 adds the optional
``markers`` member (:class:`MarkerModel`: the guided-PCA model at the fleshpoints, which tracking
of new marker frames uses); version 1.2 the optional ``organs`` (:class:`Organ`: teeth, tongue,
mouth cavity, each moving rigidly with the jaw or linearly as the face); version 1.3 the optional
``calibration`` (:class:`Calibration`: a rig's blend-shape names, each shape on the speaker's
mesh, and the map between alpha and the rig's weights); 1.0 to 1.2 files read as before.

Rooms: :mod:`.records` (the dataclasses and constants), :mod:`.writing`, :mod:`.reading`,
:mod:`.validation` (shared by both, so a package that saves also loads), :mod:`.markers`
(the marker model's manifest form), :mod:`.organs` (the organs' manifest form) and
:mod:`.calibration` (the calibration's).
"""

from runtime.package.reading import load_package, read_manifest
from runtime.package.records import (
    FORMAT_NAME,
    FORMAT_VERSION,
    MANIFEST,
    PARAMETER_DESCRIPTIONS,
    PARAMETER_NAMES,
    Calibration,
    ConformationPackage,
    LinearMotion,
    MarkerModel,
    Organ,
    PackageFormatError,
    Parameter,
    RigidMotion,
    RigidStep,
    Textures,
)
from runtime.package.writing import manifest_of, save_package

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "MANIFEST", "PARAMETER_DESCRIPTIONS", "PARAMETER_NAMES",
           "Calibration", "ConformationPackage", "LinearMotion", "MarkerModel", "Organ", "PackageFormatError", "Parameter",
           "RigidMotion", "RigidStep", "Textures", "load_package",
           "manifest_of", "read_manifest", "save_package"]
