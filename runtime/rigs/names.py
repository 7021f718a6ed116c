"""The blend-shape name sets avatars are driven by, and which one a rig's names belong to.

- **ARKit** (:data:`ARKIT`): Apple's 52 ``ARFaceAnchor.BlendShapeLocation`` names, in Live Link
  Face's CSV and UDP order (the left eye's seven first, ``TongueOut`` last). Three spellings
  are in use and all are recognised: Apple's and Ready Player Me's (``eyeBlinkLeft``, the
  canonical one here), Live Link Face's (``EyeBlinkLeft``) and Face Cap's / three.js's
  (``eyeBlink_L``).
- **Oculus visemes** (:data:`OCULUS_VISEMES`): the 15 of Oculus Lipsync (``sil PP FF TH DD kk CH
  SS nn RR aa E ih oh ou``); Ready Player Me prefixes them ``viseme_``.
- **VRM 1.0** (:data:`VRM_PRESETS`): the five mouth presets ``aa ih ou ee oh``.
- **custom**: any other names; a calibration fits them from their geometry all the same.
"""

from __future__ import annotations

__all__ = ["ARKIT", "LIVELINK_EXTRA", "OCULUS_VISEMES", "SCHEMES", "VRM_PRESETS", "arkit_name", "facecap_name",
           "livelink_name", "scheme_of", "canonical_names"]

# Live Link Face's order; each name in Apple's spelling.
ARKIT = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft", "eyeSquintLeft",
    "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
    "eyeSquintRight", "eyeWideRight", "jawForward", "jawLeft", "jawRight", "jawOpen", "mouthClose", "mouthFunnel",
    "mouthPucker", "mouthLeft", "mouthRight", "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft",
    "mouthFrownRight", "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthPressLeft", "mouthPressRight",
    "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft", "mouthUpperUpRight", "browDownLeft",
    "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight", "cheekPuff", "cheekSquintLeft",
    "cheekSquintRight", "noseSneerLeft", "noseSneerRight", "tongueOut",
)
# After the 52 weights, Live Link Face's CSV and UDP packet carry the head's and each eye's
# rotation (radians) as nine more curves.
LIVELINK_EXTRA = ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
                  "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
OCULUS_VISEMES = ("sil", "PP", "FF", "TH", "DD", "kk", "CH", "SS", "nn", "RR", "aa", "E", "ih", "oh", "ou")
VRM_PRESETS = ("aa", "ih", "ou", "ee", "oh")
SCHEMES = ("arkit", "oculus", "vrm", "custom")


def livelink_name(name):
    """Live Link Face's spelling of an ARKit name (``eyeBlinkLeft`` -> ``EyeBlinkLeft``)."""
    return name[:1].upper() + name[1:]


def facecap_name(name):
    """Face Cap's / three.js's spelling (``eyeBlinkLeft`` -> ``eyeBlink_L``)."""
    for side, short in (("Left", "_L"), ("Right", "_R")):
        if name.endswith(side):
            return name[: -len(side)] + short
    return name


def arkit_name(name):
    """The canonical ARKit name of ``name`` in any of the three spellings, or None."""
    text = name.strip()
    for side, short in (("Left", "_L"), ("Right", "_R")):
        if text.endswith(short):
            text = text[: -len(short)] + side
    text = text[:1].lower() + text[1:]
    return text if text in _ARKIT_SET else None


_ARKIT_SET = frozenset(ARKIT)
_OCULUS_LOWER = {v.lower(): v for v in OCULUS_VISEMES}


def _viseme(name):
    text = name.strip()
    if text.lower().startswith("viseme_"):
        text = text[len("viseme_"):]
    return _OCULUS_LOWER.get(text.lower())


def scheme_of(names):
    """Which name set a rig's blend-shape names are: ``'arkit'``, ``'oculus'``, ``'vrm'`` or ``'custom'``.

    A rig is ARKit when at least half of ARKit's 52 are among its names (a rig may carry more,
    or lack a few such as ``tongueOut``); Oculus when at least 10 of the 15 visemes are; VRM when
    all five presets are and no other name set matched.
    """
    names = [str(n) for n in names]
    if len({arkit_name(n) for n in names} - {None}) >= len(ARKIT) // 2:
        return "arkit"
    if len({_viseme(n) for n in names} - {None}) >= 10:
        return "oculus"
    if set(VRM_PRESETS) <= {n.strip().lower() for n in names}:
        return "vrm"
    return "custom"


def canonical_names(names, scheme):
    """Each rig name's canonical form in ``scheme`` (the name itself where it has none).

    ARKit names become Apple's spelling, visemes lose a ``viseme_`` prefix, VRM presets are
    lower case; other names, and every name of a ``custom`` rig, stay as they are.
    """
    out = []
    for n in names:
        if scheme == "arkit":
            out.append(arkit_name(n) or n)
        elif scheme == "oculus":
            out.append(_viseme(n) or n)
        elif scheme == "vrm":
            out.append(n.strip().lower() if n.strip().lower() in VRM_PRESETS else n)
        else:
            out.append(n)
    return out
