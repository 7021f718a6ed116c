"""Parameter names: which a speaker has, which any speaker may have, and alpha from ``{name: value}``.

A speaker's articulation parameters are its own (``package.parameter_names``): usually the
standard six of :data:`PARAMETER_NAMES`, fewer when its session could not show one (no throat
markers, no ``larynx``), more when a builder extracts extra DOFs. A track or stream names its
channels, and each name is one of three kinds for a given speaker:

- **a parameter of the speaker**: used;
- **absent on this speaker**: a standard parameter (or a head-pose channel where the caller
  plays no head pose) that this speaker lacks. It is left out with one line saying so
  (``larynx: not a parameter of speaker 'facecap-session'; ignored``), or refused when the
  caller asks for strictness;
- **unknown**: a name no speaker has (a typo); always an error that lists the known names.

The head-pose channels of :data:`HEAD_CHANNELS` (degrees and millimetres) belong to every
speaker: they move the head rigidly, not the face (see :mod:`runtime.pose`, which defines them).
The eye channels of :data:`EYE_CHANNELS` belong to the speakers whose organs follow them (eyeballs
and lids); on a speaker without eyes they are absent, as ``larynx`` is where it lacks one.

Only the standard library and numpy are used here (the runtime's layering rule).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError
from .pose import EYE_CHANNELS, HEAD_CHANNELS, HEAD_RANGES, HEAD_UNITS, clamp_head_pose  # noqa: F401  (re-exported)

__all__ = [
    "EYE_CHANNELS",
    "HEAD_CHANNELS",
    "HEAD_RANGES",
    "HEAD_UNITS",
    "PARAMETER_NAMES",
    "ParameterError",
    "ParameterWarning",
    "alpha_vector",
    "clamp_head_pose",
    "ignored_note",
    "known_names",
    "sort_names",
]

#: The standard articulation parameters, in extraction order (docs/ARCHITECTURE.md, "Conventions").
PARAMETER_NAMES = ("jaw_open", "lip_round", "lip_open", "lip_raise", "jaw_advance", "larynx")

class ParameterError(InputError, KeyError):
    """A channel name that cannot be used: unknown to every speaker, or absent on this one (strict).

    It is a ``ValueError`` (through :class:`runtime.errors.InputError`) and a ``KeyError`` (a name
    that is not in a mapping), so callers of either kind catch it.
    """

    def __str__(self):
        # KeyError quotes its message; this is a sentence, not a key.
        return Exception.__str__(self)


class ParameterWarning(UserWarning):
    """Track channels that are not parameters of the speaker were left out."""


def known_names(parameters=()):
    """Every name a track may carry for a speaker with ``parameters``.

    Parameters
    ----------
    parameters : sequence of str
        The speaker's own parameter names (they may go beyond the standard six).

    Returns
    -------
    tuple of str
        ``parameters``, then the standard names they lack, then :data:`HEAD_CHANNELS` and
        :data:`EYE_CHANNELS`.
    """
    names = list(dict.fromkeys(parameters))
    names += [n for n in PARAMETER_NAMES + HEAD_CHANNELS + EYE_CHANNELS if n not in names]
    return tuple(names)


def _speaker(speaker):
    return f"speaker {speaker!r}" if speaker else "this speaker"


def ignored_note(ignored, speaker=None):
    """The one line that says which channels were left out and why."""
    names = ", ".join(ignored)
    what = "not a parameter" if len(ignored) == 1 else "not parameters"
    return f"{names}: {what} of {_speaker(speaker)}; ignored"


def sort_names(names, parameters, *, speaker=None, strict=False, head=True, eyes=(), where=""):
    """Sort channel names into those a speaker uses and those it lacks.

    Parameters
    ----------
    names : iterable of str
        Channel names of a track, a stream line or a ``{name: value}`` mapping.
    parameters : sequence of str
        The speaker's parameter names.
    speaker : str, optional
        The speaker's name, for messages.
    strict : bool
        Refuse a name absent on this speaker instead of returning it among the ignored.
    head : bool
        Whether the caller plays head-pose channels; if not, they count as absent.
    eyes : sequence of str
        The eye channels the speaker follows (:func:`runtime.pose.eye_channels`); the other eye
        channels count as absent.
    where : str
        Prefix for error messages (a file and column, a command-line option).

    Returns
    -------
    used : list of str
        Names among ``parameters`` (and the head channels when ``head``), in input order.
    ignored : list of str
        Known names absent on this speaker, in input order.

    Raises
    ------
    ParameterError
        For a name no speaker has (unknown), or, with ``strict``, one this speaker lacks.
    """
    parameters = tuple(parameters)
    known = known_names(parameters)
    used, ignored = [], []
    prefix = f"{where}: " if where else ""
    for name in names:
        if name in parameters or (head and name in HEAD_CHANNELS) or name in eyes:
            used.append(name)
        elif name in known:
            if strict:
                raise ParameterError(f"{prefix}{name!r} is not a parameter of {_speaker(speaker)} "
                                     f"(it has {', '.join(parameters) or 'none'})")
            ignored.append(name)
        else:
            raise ParameterError(f"{prefix}unknown parameter {name!r}: expected one of {', '.join(known)}")
    return used, ignored


def alpha_vector(values, parameters, *, speaker=None, strict=True, ignored=None, where=""):
    """A ``(P,)`` alpha vector from a mapping ``name -> value``; absent parameters are 0.

    The one conversion of named values into the speaker's parameter order: used by
    :meth:`runtime.package.ConformationPackage.alpha_vector`, the renderer and the stream parser.

    Parameters
    ----------
    values : mapping of str to float
        SD units.
    parameters : sequence of str
        The speaker's parameter names (P of them), the order of the result.
    speaker : str, optional
        For messages.
    strict : bool
        True (default): a known name the speaker lacks is an error, as for an explicit request
        (``render --param``). False: it is left out and added to ``ignored``.
    ignored : set, optional
        Receives the names left out (``strict=False``), so a caller can say so once.
    where : str
        Prefix for error messages.

    Returns
    -------
    (P,) float64 array

    Raises
    ------
    ParameterError
        An unknown name, a known one absent with ``strict``, or a head-pose channel (not
        articulation); a value that is not a finite number.
    """
    parameters = tuple(parameters)
    used, left_out = sort_names(values, parameters, speaker=speaker, strict=strict, head=False, where=where)
    if ignored is not None:
        ignored.update(left_out)
    index = {name: i for i, name in enumerate(parameters)}
    alpha = np.zeros(len(parameters))
    prefix = f"{where}: " if where else ""
    for name in used:
        value = values[name]
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                or not math.isfinite(value):
            raise ParameterError(f"{prefix}{name}: expected a finite number, found {value!r}")
        alpha[index[name]] = float(value)
    return alpha
