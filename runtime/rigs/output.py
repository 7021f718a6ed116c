"""A package's frames as an avatar's blend-shape weights: ARKit, Oculus visemes, VRM presets, or
the package's own parameters.

:class:`BlendShapes` turns a frame's alpha (the package's order, SD units) into named weights:

- ``arkit``: the calibration's 52 weights in [0, 1], named as VMC "perfect sync" receivers
  (VSeeFace, VMagicMirror) and Live Link Face spell them (``EyeBlinkLeft`` ... ``TongueOut``),
  in ARKit's order; a shape the rig lacks is 0.
- ``oculus``, ``vrm``: :func:`runtime.rigs.visemes.viseme_weights` of those (or the rig's own
  weights when the package was calibrated against such a rig).
- ``parameters``: alpha itself under the parameter names (what ``serve --vmc`` always sent).
"""

from __future__ import annotations

import numpy as np

from runtime.errors import InputError
from runtime.rigs.names import ARKIT, OCULUS_VISEMES, VRM_PRESETS, arkit_name, canonical_names, livelink_name
from runtime.rigs.solve import weights_from_alpha
from runtime.rigs.visemes import viseme_weights

__all__ = ["BLENDSHAPE_SCHEMES", "BlendShapes", "CalibrationMissing", "arkit_columns"]

BLENDSHAPE_SCHEMES = ("arkit", "vrm", "oculus", "parameters")


class CalibrationMissing(InputError):
    """Rig weights asked of a package that has no calibration, or one against another name set."""


def arkit_columns(calibration):
    """(52,) index into the calibration's names of each ARKit shape, -1 where the rig lacks it."""
    canonical = [arkit_name(n) for n in calibration.names]
    return np.array([canonical.index(a) if a in canonical else -1 for a in ARKIT])


class BlendShapes:
    """Alpha -> named weights for one package and scheme.

    Parameters
    ----------
    package : runtime.package.ConformationPackage
    scheme : one of :data:`BLENDSHAPE_SCHEMES`
    where : str, the package's file (for messages)

    Attributes
    ----------
    names : tuple of str, the weights' names in order

    Raises
    ------
    CalibrationMissing
        ``arkit``/``oculus``/``vrm`` on a package without a calibration, or with one of a rig
        whose names cannot give them.
    """

    def __init__(self, package, scheme, *, where="package"):
        if scheme not in BLENDSHAPE_SCHEMES:
            raise InputError(f"blend shapes: expected one of {', '.join(BLENDSHAPE_SCHEMES)}, found {scheme!r}")
        self.scheme = scheme
        self.package = package
        calibration = package.calibration
        if scheme == "parameters":
            self.names = tuple(package.parameter_names)
            return
        if calibration is None:
            raise CalibrationMissing(f"{where}: calibration: expected a package calibrated against a rig "
                                     f"(talkinghead calibrate) for {scheme} weights, found none")
        self.calibration = calibration
        own = calibration.scheme == scheme
        if not own and calibration.scheme != "arkit":
            raise CalibrationMissing(f"{where}: calibration.scheme: expected arkit (or {scheme}) for {scheme} "
                                     f"weights, found {calibration.scheme}")
        if scheme == "arkit":
            self.names = tuple(livelink_name(n) for n in ARKIT)
            self._columns = arkit_columns(calibration)
        elif own:
            canonical = canonical_names(calibration.names, scheme)
            wanted = OCULUS_VISEMES if scheme == "oculus" else VRM_PRESETS
            self.names = tuple(wanted)
            self._columns = np.array([canonical.index(v) if v in canonical else -1 for v in wanted])
        else:
            self.names = tuple(OCULUS_VISEMES if scheme == "oculus" else VRM_PRESETS)
        self._own = own

    def rig_weights(self, alpha):
        """The calibration's rig weights (N, K) of frames of alpha (N, P).

        Each call starts from the last frame's answer (live frames follow each other: about a
        third of a cold solve's time), which changes nothing but the time.
        """
        w = weights_from_alpha(self.calibration, np.atleast_2d(np.asarray(alpha, dtype=np.float64)),
                               start=getattr(self, "_last", None))
        if len(w):
            self._last = w[-1]
        return w

    def __call__(self, alpha):
        """Weights (N, len(names)) of frames of alpha (N, P); a (P,) alpha gives (len(names),)."""
        a = np.asarray(alpha, dtype=np.float64)
        frames = np.atleast_2d(a)
        if self.scheme == "parameters":
            out = frames.copy()
        elif self.scheme == "arkit" or self._own:
            w = self.rig_weights(frames)
            out = np.where(self._columns[None] >= 0, w[:, np.maximum(self._columns, 0)], 0.0)
        else:
            _, out = viseme_weights(self.calibration, self.rig_weights(frames), self.scheme)
        return out[0] if a.ndim == 1 else out

