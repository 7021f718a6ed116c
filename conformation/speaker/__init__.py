"""The speaker pipeline: a motion-capture session and a generic mesh into a conformation package.

Rooms, in the order a build meets them:

- input: :mod:`.sessions` (session folders, photo indexes, head-motion removal, gaps),
  :mod:`.mocap` (C3D, TRC and CSV readers, the C3D writer) with :mod:`.c3d` (the strict C3D
  reader), :mod:`.generic` (the generic mesh, its UVs, texture and landmarks) and
  :mod:`.settings` (the build's settings and :class:`~.settings.BuildError`);
- the model: :mod:`.articulation` (guided PCA), :mod:`.neutral` (the generic fitted through the
  neutral frame's fleshpoints; its edge-length-keeping energy is the registration's
  ``StrainField``) with :mod:`.lips` (both sides' lip contours), :mod:`.transfer` (the
  fleshpoints' surface and the regression of meshes on alpha; the places on the mesh and the
  per-frame deformation are :mod:`conformation.registration`'s), :mod:`.fdp` (the MPEG-4 feature points and FAPUs) and
  :mod:`.textures` (the generic's own textures or a texture model fitted to the photos);
- :mod:`.pipeline` (the build that composes them);
- after the build: :mod:`.tracking` (alpha from new marker frames), :mod:`.evaluation`
  (real-data measures of how faithfully a package reproduces its session), :mod:`.report` (the
  HTML build report) with :mod:`.figures` (its pictures).
"""
