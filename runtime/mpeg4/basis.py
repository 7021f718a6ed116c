"""MPEG-4 Face Animation through a conformation package: FDPs, FAPUs, and FAP <-> alpha.

A package carries MPEG-4 feature points (``package.fdp``: FDP name such as ``"2.1"`` -> vertex
index) and the FAPUs of its neutral face (``package.fapu``). FAPs are displacements of feature
points along one axis in FAPU units (:mod:`runtime.mpeg4.fap_files`), and the package's basis A says
how far each feature point moves per unit alpha, so

    fap_j(alpha) = sign_j * sum_k alpha_k A[k, v_j, axis_j] / FAPU_j  =  (F @ alpha)_j

with F of shape (n_faps, P): alpha tracks become FAP streams by ``F @ alpha``, and FAP streams
become alpha tracks by regularised least squares over the FAPs each frame sets (its mask):

    alpha = argmin ||F_m alpha - f_m||^2 + lambda ||alpha||^2,

``lambda = regularization * mean squared column norm of F`` (scale-free), which keeps the
parameters no FAP observes (larynx) at 0 instead of letting them drift.
alpha = 0 (the package mean) is taken as the MPEG-4 neutral face.

FAPUs (ISO/IEC 14496-2, Table C.2), from the neutral positions of the feature points:

===========  ================================  =====================
FAPU         neutral distance X0               feature points
===========  ================================  =====================
IRISD        iris diameter (eyelid to eyelid)  3.1.y - 3.3.y
ES           eye separation (pupils)           3.5.x - 3.6.x
ENS          eye-nose separation               3.5.y - 9.15.y
MNS          mouth-nose separation             9.15.y - 2.2.y
MW           mouth width                       8.3.x - 8.4.x
AU           angle unit                        1e-5 rad
===========  ================================  =====================

each unit being X0 / 1024 (millimetres for a package). ``package.fapu`` holds the units keyed
``IRISD, ES, ENS, MNS, MW, AU``; :func:`fapu_distances` gives the X0 values.

High-level FAPs and head rotation
---------------------------------
FAP 1 (viseme) plays through the package's viseme targets (:func:`runtime.lipsync.phonemes.viseme_table`:
the defaults, or the package's own viseme frames): ``alpha = b T(select1) + (1 - b) T(select2)``
with ``b = blend / 63`` (a one-value FAP 1, as Greta writes it, is ``select1`` alone). FAP 2
(expression) plays the six basic expressions of Table C.3 through the package's FAP basis: each
is a profile of jaw and lip FAPs at full intensity (:data:`EXPRESSION_FAPS`, from the table's
descriptions: joy opens the mouth and pulls the corners back and up, anger presses the lips
together, disgust raises the upper lip, surprise opens the jaw, ...), fitted by least squares,
scaled by ``intensity / 63`` and summed over the two selected expressions. This is an
approximation: the brows, eyelids and cheeks that carry much of an expression are not among the
articulation parameters and are left out, and a package without lip FDP points shows none.
Viseme and expression together are the prior of the frame's fit, so the low-level FAPs a frame
sets take precedence over them. The ``def`` fields (defining a viseme or expression from the
frame's own FAPs) and ``init_face`` are read and not used.

FAPs 48-50 (head pitch, yaw, roll; AU, positive head down, turned toward the subject's left,
tilted toward the subject's right) become the track's ``head_pitch``, ``head_yaw``, ``head_roll``
channels in degrees, and back. MPEG-4 has no head translation: ``head_x/y/z`` have no FAP.
FAPs 19-26 (eyelids and eyeballs) become the eye channels ``blink``, ``gaze_yaw``,
``gaze_pitch`` and back (:mod:`runtime.mpeg4.eyes`).

Writing for the peers: :func:`track_to_faps` rounds to integers (Greta's reader parses integers)
and clamps the unidirectional FAPs of :data:`runtime.mpeg4.fap_files.UNIDIRECTIONAL_FAPS` at 0, with a
:class:`FapClampWarning` giving the count.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from runtime.errors import InputError
from runtime.mpeg4.fap_files import (FAP_COUNT, FAP_GEOMETRY, FAP_NAMES, UNIDIRECTIONAL_FAPS, FapFormatError, FapStream,
                        read_fap, write_fap)
from runtime.mpeg4.eyes import eye_channels_of, eye_fap_columns
from runtime.pose import EYE_CHANNELS, HEAD_CHANNELS
from runtime.lipsync.phonemes import MPEG4_VISEMES, viseme_table
from runtime.tracks.timeline import Track, resample

__all__ = [
    "ANGLE_UNIT",
    "EXPRESSIBLE_FAPS",
    "EXPRESSION_FAPS",
    "EXPRESSIONS",
    "FapClampWarning",
    "HEAD_FAPS",
    "FAPU_DEFINITIONS",
    "FAPU_NAMES",
    "FapBasis",
    "FapFormatError",
    "FapStream",
    "Mpeg4Error",
    "alpha_to_faps",
    "fap_basis",
    "fapu_distances",
    "fapu_from_distances",
    "faps_to_alpha",
    "expression_alpha",
    "faps_to_track",
    "fdp_positions",
    "head_channels",
    "package_fapu",
    "read_fap",
    "track_to_faps",
    "viseme_alpha",
    "write_fap",
]

ANGLE_UNIT = 1e-5  # radians per AU
FAPU_NAMES = ("IRISD", "ES", "ENS", "MNS", "MW", "AU")
# FAPU -> (point a, point b, axis): X0 = a[axis] - b[axis].
FAPU_DEFINITIONS = {
    "IRISD": ("3.1", "3.3", 1),
    "ES": ("3.5", "3.6", 0),
    "ENS": ("3.5", "9.15", 1),
    "MNS": ("9.15", "2.2", 1),
    "MW": ("8.3", "8.4", 0),
}
#: The FAPs of the jaw, lips and chin: what the six articulation parameters can express.
EXPRESSIBLE_FAPS = tuple(sorted(FAP_GEOMETRY))
DEFAULT_REGULARIZATION = 1e-3
# The expression profiles are sketches: a firmer pull toward the neutral face keeps parameters
# that barely move the lips (larynx) from absorbing what the five lip DOFs cannot reproduce.
EXPRESSION_REGULARIZATION = 1e-2
#: FAP numbers of head pitch, yaw and roll, and the track channels they become (degrees).
HEAD_FAPS = {48: "head_pitch", 49: "head_yaw", 50: "head_roll"}
_DEGREES_PER_AU = math.degrees(1e-5)
#: Expression numbers of FAP 2 (Table C.3).
EXPRESSIONS = {1: "joy", 2: "sadness", 3: "anger", 4: "fear", 5: "disgust", 6: "surprise"}


def _both(fields):
    """Expand ``{(left, right): value}`` into one entry per FAP."""
    return {n: v for pair, v in fields.items() for n in (pair if isinstance(pair, tuple) else (pair,))}


#: The jaw and lip part of each basic expression at full intensity (63), FAPU units, from the
#: descriptions of Table C.3. FAPs are displacements of feature points, so where the jaw opens
#: (FAP 3) the lower lip (FAPs 5, 52) goes down with it; FAPs left out are free in the fit.
EXPRESSION_FAPS = {
    # mouth open, corners pulled back toward the ears (and up)
    "joy": _both({3: 150, (4, 51): -60, (5, 52): -200, (6, 7, 53, 54): 120, (12, 13, 59, 60): 100}),
    # mouth relaxed; the corners fall a little, the lower lip pouts
    "sadness": _both({3: 0, (5, 52): 40, (12, 13, 59, 60): -80}),
    # lips pressed against each other, a little narrowed
    "anger": _both({3: 0, (4, 51): 80, (5, 52): 80, (8, 9, 55, 56): 60, (10, 11, 57, 58): 60,
                    (6, 7, 53, 54): -40}),
    # the mouth is not described (brows, eyes): slightly open and stretched, as usually shown
    "fear": _both({3: 100, (5, 52): -150, (6, 7, 53, 54): 80}),
    # upper lip raised and curled
    "disgust": _both({3: 40, (4, 51): -150, (8, 9, 55, 56): -120, (5, 52): -40}),
    # jaw opened, lips relaxed (the lower lip follows the jaw)
    "surprise": _both({3: 400, (4, 51): -40, (5, 52): -450}),
}


class FapClampWarning(UserWarning):
    """Values of unidirectional FAPs were clamped at 0 when writing a stream."""


class Mpeg4Error(InputError):
    """A package lacks what an MPEG-4 operation needs (feature points, FAPUs)."""


def fdp_positions(vertices, fdp):
    """Positions of feature points.

    Parameters
    ----------
    vertices : (V, 3) float array, millimetres
    fdp : dict, FDP name -> vertex index

    Returns
    -------
    dict, FDP name -> (3,) float64 array
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    out = {}
    for name, index in fdp.items():
        if not (isinstance(index, (int, np.integer)) and 0 <= index < len(vertices)):
            raise Mpeg4Error(f"feature point {name!r}: vertex index {index!r} is not in 0..{len(vertices) - 1}")
        out[name] = vertices[int(index)]
    return out


def fapu_distances(points):
    """The neutral distances X0 of the FAPUs that ``points`` allow (Table C.2).

    Parameters
    ----------
    points : dict, FDP name -> (3,) position (millimetres or model units)

    Returns
    -------
    dict, FAPU name (without AU) -> X0; a FAPU whose feature points are missing is left out.

    Raises
    ------
    Mpeg4Error
        A distance that is not positive (points swapped or the face not in the MPEG-4 frame).
    """
    out = {}
    for unit, (a, b, axis) in FAPU_DEFINITIONS.items():
        if a in points and b in points:
            d = float(np.asarray(points[a], dtype=np.float64)[axis] - np.asarray(points[b], dtype=np.float64)[axis])
            if not d > 0:
                raise Mpeg4Error(f"FAPU {unit}0 = {a}[{'xyz'[axis]}] - {b}[{'xyz'[axis]}] must be > 0, found {d:.4g} "
                                 "(is the face in the x-left, y-up, z-forward frame?)")
            out[unit] = d
    return out


def fapu_from_distances(distances):
    """FAPU values (X0 / 1024, plus ``AU`` = 1e-5 rad) from :func:`fapu_distances`."""
    out = {unit: d / 1024.0 for unit, d in distances.items()}
    out["AU"] = ANGLE_UNIT
    return out


def package_fapu(package):
    """The package's FAPUs: ``package.fapu`` if set, else computed from its FDP points on M."""
    if package.fapu:
        return dict(package.fapu)
    return fapu_from_distances(fapu_distances(fdp_positions(package.mean, package.fdp)))


@dataclass(frozen=True, eq=False)
class FapBasis:
    """The FAPs a package can express, per unit alpha.

    Attributes
    ----------
    numbers : tuple of int
        FAP numbers, the rows of ``matrix``.
    matrix : (n, P) float64
        FAP value (FAPU units) per SD of each parameter.
    parameters : tuple of str
        The package's parameter names (columns).
    """

    numbers: tuple
    matrix: np.ndarray
    parameters: tuple


def fap_basis(package, faps=EXPRESSIBLE_FAPS):
    """The matrix F (FAPs per unit alpha) of a package.

    Parameters
    ----------
    package : ConformationPackage
        Needs ``fdp`` for the FAPs' feature points and FAPUs (``fapu``, or FDP points that
        define MNS and MW).
    faps : sequence of int
        FAP numbers among :data:`EXPRESSIBLE_FAPS`; those whose feature point the package lacks
        are left out.

    Returns
    -------
    FapBasis

    Raises
    ------
    Mpeg4Error
        No FAP can be expressed (no FDP points), or a FAPU is missing.
    """
    fapu = package_fapu(package)
    basis = np.asarray(package.basis, dtype=np.float64)
    numbers, rows = [], []
    for n in faps:
        if n not in FAP_GEOMETRY:
            raise Mpeg4Error(f"FAP {n} ({FAP_NAMES[n - 1] if 1 <= n <= FAP_COUNT else '?'}) is not "
                             f"expressible by the articulation parameters: expected one of {EXPRESSIBLE_FAPS}")
        g = FAP_GEOMETRY[n]
        if g.fdp not in package.fdp:
            continue
        if g.unit not in fapu or not fapu[g.unit] > 0:
            raise Mpeg4Error(f"package {package.speaker!r} has no FAPU {g.unit} (needed by FAP {n} {g.name}); "
                             f"it has {sorted(fapu)}")
        v = int(package.fdp[g.fdp])
        # F[j, k] = sign_j * A[k, v_j, axis_j] / FAPU_j
        rows.append(g.sign * basis[:, v, g.axis] / fapu[g.unit])
        numbers.append(n)
    if not numbers:
        raise Mpeg4Error(f"package {package.speaker!r} has none of the feature points of FAPs "
                         f"{list(faps)} (package.fdp is {'empty' if not package.fdp else sorted(package.fdp)})")
    return FapBasis(tuple(numbers), np.array(rows), tuple(package.parameter_names))


def alpha_to_faps(alpha, basis):
    """FAP values of parameter vectors: ``F @ alpha``.

    Parameters
    ----------
    alpha : (P,) or (N, P) float array, SD units
    basis : FapBasis

    Returns
    -------
    (n,) or (N, n) float64, FAPU units, columns ``basis.numbers``
    """
    return np.asarray(alpha, dtype=np.float64) @ basis.matrix.T


def faps_to_alpha(values, mask, basis, *, regularization=DEFAULT_REGULARIZATION, prior=None):
    """Parameter vectors that best reproduce FAP values, frame by frame (regularised LS).

    ``alpha = argmin ||F_m alpha - f_m||^2 + lambda ||alpha - alpha_0||^2`` with the prior
    ``alpha_0`` (0, or what the frame's viseme and expression say).

    Parameters
    ----------
    values : (N, 68) float array
        FAP values in FAPU units (index n - 1 for FAP n).
    mask : (N, 68) bool array
        Which FAPs each frame sets; only set FAPs that ``basis`` expresses are fitted.
    basis : FapBasis
    regularization : float
        lambda relative to the mean squared column norm of F (>= 0).
    prior : (N, P) float array, optional
        alpha_0 per frame; default 0.

    Returns
    -------
    (N, P) float64, SD units. A frame that sets none of the basis FAPs gets its prior.
    """
    if not regularization >= 0:
        raise ValueError(f"regularization must be >= 0, got {regularization!r}")
    values = np.asarray(values, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    cols = np.array(basis.numbers) - 1
    F = basis.matrix
    P = F.shape[1]
    lam = regularization * float(np.mean(np.sum(F ** 2, axis=0)))
    prior = np.zeros((values.shape[0], P)) if prior is None else np.asarray(prior, dtype=np.float64)
    out = prior.copy()
    # Frames sharing a mask share one normal matrix: solve them together.
    sub_mask = mask[:, cols]
    patterns, inverse = np.unique(sub_mask, axis=0, return_inverse=True)
    inverse = np.asarray(inverse).reshape(-1)
    for p, pattern in enumerate(patterns):
        if not pattern.any():
            continue
        frames = np.flatnonzero(inverse == p)
        Fm = F[pattern]
        rhs = values[np.ix_(frames, cols[pattern])]
        normal = Fm.T @ Fm + lam * np.eye(P)
        out[frames] = np.linalg.solve(normal, Fm.T @ rhs.T + lam * prior[frames].T).T
    return out


def viseme_alpha(stream, package):
    """Alpha of each frame's FAP 1 (viseme) through the package's viseme targets.

    Parameters
    ----------
    stream : FapStream
    package : ConformationPackage
        Its parameter names and viseme overrides (:func:`runtime.lipsync.phonemes.viseme_table`).

    Returns
    -------
    (N, P) float64, SD units; 0 for frames that do not set FAP 1.

    Raises
    ------
    Mpeg4Error
        A viseme number outside 0..14 or a blend outside 0..63.
    """
    names = tuple(package.parameter_names)
    table = viseme_table(package)
    out = np.zeros((stream.n_frames, len(names)))
    for i in np.flatnonzero(stream.mask[:, 0]):
        multi = stream.viseme is not None and np.isfinite(stream.viseme[i, 0])
        first, second, blend = stream.viseme[i, :3] if multi else (stream.values[i, 0], 0.0, 63.0)
        if not 0 <= blend <= 63:
            raise Mpeg4Error(f"frame {int(stream.frames[i])}: viseme blend {blend:g}: expected 0..63")
        for number, weight in ((first, blend / 63.0), (second, 1.0 - blend / 63.0)):
            if number not in MPEG4_VISEMES:
                raise Mpeg4Error(f"frame {int(stream.frames[i])}: viseme {number:g}: expected an MPEG-4 viseme "
                                 f"number 0..{max(MPEG4_VISEMES)}")
            targets = table[MPEG4_VISEMES[int(number)][1]]["targets"]
            out[i] += weight * np.array([targets.get(name, 0.0) for name in names])
    return out


def expression_alpha(stream, basis, *, regularization=EXPRESSION_REGULARIZATION):
    """Alpha of each frame's FAP 2 (expression): the jaw and lip part of the basic expressions.

    Parameters
    ----------
    stream : FapStream
    basis : FapBasis
        The package's F; each expression's :data:`EXPRESSION_FAPS` profile is fitted through it.
    regularization : float
        See :func:`faps_to_alpha`.

    Returns
    -------
    (N, P) float64, SD units: ``sum (intensity / 63) alpha(expression)`` over the frame's two
    selected expressions (a one-value FAP 2 is ``select1`` at full intensity); 0 elsewhere.

    Raises
    ------
    Mpeg4Error
        An expression number outside 0..6 or an intensity outside 0..63.
    """
    profiles = np.zeros((len(EXPRESSIONS) + 1, FAP_COUNT))
    for number, name in EXPRESSIONS.items():
        for n, value in EXPRESSION_FAPS[name].items():
            profiles[number, n - 1] = value
    # Row 0 (no expression) stays the neutral face.
    per_expression = faps_to_alpha(profiles, profiles != 0, basis, regularization=regularization)
    out = np.zeros((stream.n_frames, basis.matrix.shape[1]))
    for i in np.flatnonzero(stream.mask[:, 1]):
        multi = stream.expression is not None and np.isfinite(stream.expression[i, 0])
        pairs = (stream.expression[i, 0:2], stream.expression[i, 2:4]) if multi else ((stream.values[i, 1], 63.0),)
        for number, intensity in pairs:
            if number not in range(len(EXPRESSIONS) + 1) or not 0 <= intensity <= 63:
                raise Mpeg4Error(f"frame {int(stream.frames[i])}: expression {number:g} at intensity {intensity:g}: "
                                 f"expected an expression 0..{len(EXPRESSIONS)} and an intensity 0..63")
            out[i] += intensity / 63.0 * per_expression[int(number)]
    return out


def head_channels(stream):
    """The head rotation of FAPs 48-50 in degrees, or None when the stream sets none of them.

    Returns
    -------
    dict, channel name (``head_pitch``, ``head_yaw``, ``head_roll``) -> (N,) float64 degrees,
    for the FAPs the stream sets in some frame (0 in frames that do not set them); or None.
    """
    cols = [n for n in HEAD_FAPS if stream.mask[:, n - 1].any()]
    if not cols:
        return None
    return {HEAD_FAPS[n]: stream.values[:, n - 1] * _DEGREES_PER_AU for n in cols}


def faps_to_track(stream, package, *, regularization=DEFAULT_REGULARIZATION):
    """An alpha track from a FAP stream through a package.

    Parameters
    ----------
    stream : FapStream
    package : ConformationPackage
    regularization : float
        See :func:`faps_to_alpha`.

    Returns
    -------
    Track
        One sample per frame at ``frame / fps`` seconds, the package's parameter names, then
        the head channels of FAPs 48-50 and the eye channels of FAPs 19-26 when the stream
        sets them. FAP 1 and 2 (viseme,
        expression) are the prior of each frame's fit (module docstring).
    """
    basis = fap_basis(package)
    prior = None
    if stream.mask[:, :2].any():
        prior = viseme_alpha(stream, package) + expression_alpha(stream, basis)
    alpha = faps_to_alpha(stream.values, stream.mask, basis, regularization=regularization, prior=prior)
    head = head_channels(stream) or {}
    head.update(eye_channels_of(stream))
    columns = basis.parameters + tuple(head)
    values = np.concatenate([alpha] + [v[:, None] for v in head.values()], axis=1)
    return Track(stream.times, values, columns)


def track_to_faps(track, package, *, fps=25.0, decimals=0, name="talkinghead", max_frames=None):
    """A FAP stream (FAPs 3-18, 51-60 the package expresses, 48-50 for head rotation, 19-26 for the eyes).

    Parameters
    ----------
    track : Track
        Parameters among the package's (absent ones are 0), optionally head-pose channels.
    package : ConformationPackage
    fps : float
        Frame rate of the stream; the track is resampled (linearly) onto ``k / fps``.
    decimals : int or None
        FAP values are rounded to this many decimals; the default 0 writes integers, as the
        peers read them (Greta parses integers), and clamps the unidirectional FAPs (3, 14) at 0
        with one :class:`FapClampWarning` giving the count. None keeps the exact values
        ``F @ alpha``, unrounded and unclamped (round trips inside this project).
    name : str
        Stream name written in the header.

    Returns
    -------
    FapStream
    """
    basis = fap_basis(package)
    head = [h for h in track.parameters if h in HEAD_CHANNELS]
    rotations = [n for n, h in HEAD_FAPS.items() if h in head]
    moved = [h for h in head if h not in HEAD_FAPS.values()]
    if moved:
        warnings.warn(f"{', '.join(moved)}: MPEG-4 FAPs have no head translation; left out", FapClampWarning,
                      stacklevel=2)
    eyes = tuple(e for e in EYE_CHANNELS if e in track.parameters)
    columns = basis.parameters + tuple(HEAD_FAPS[n] for n in rotations) + eyes
    sampled = resample(track.with_parameters(columns + tuple(moved)), fps, max_frames=max_frames)
    alpha = sampled.values[:, :len(basis.parameters)]
    n = sampled.n_samples
    values = np.zeros((n, FAP_COUNT))
    mask = np.zeros((n, FAP_COUNT), dtype=bool)
    cols = np.array(basis.numbers) - 1
    values[:, cols] = alpha_to_faps(alpha, basis)
    mask[:, cols] = True
    for number in rotations:
        values[:, number - 1] = sampled.column(HEAD_FAPS[number]) / _DEGREES_PER_AU
        mask[:, number - 1] = True
    for number, column in eye_fap_columns(sampled).items():
        values[:, number - 1] = column
        mask[:, number - 1] = True
    if decimals is not None:
        values = np.round(values, decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
        _clamp_unidirectional(values, mask)
    frames = np.rint(sampled.times * fps).astype(np.int64)
    return FapStream(fps=fps, mask=mask, values=values, frames=frames, name=name)


def _clamp_unidirectional(values, mask):
    """Clamp the set unidirectional FAPs at 0 in place, with one warning giving the count."""
    counts = {}
    for number in UNIDIRECTIONAL_FAPS:
        negative = mask[:, number - 1] & (values[:, number - 1] < 0)
        if negative.any():
            counts[number] = int(negative.sum())
            values[negative, number - 1] = 0.0
    if counts:
        per = ", ".join(f"{FAP_NAMES[n - 1]} (FAP {n}) {c}" for n, c in counts.items())
        warnings.warn(f"clamped {sum(counts.values())} negative values of unidirectional FAPs at 0 ({per})",
                      FapClampWarning, stacklevel=3)
