"""FAPs 19-30 (the eyes) and the eye channels (:data:`runtime.pose.EYE_CHANNELS`), both ways.

ISO/IEC 14496-2 Table C.1 moves the eyes with twelve FAPs:

=====  ====================  =====  ==================================================
FAP    name                  FAPU   here
=====  ====================  =====  ==================================================
19-20  close_t_l/r_eyelid    IRISD  ``blink``: a top lid down by the iris diameter
21-22  close_b_l/r_eyelid    IRISD  (1024 IRISD) closes the eye, the lids tangent to the
                                    iris at neutral; blink = (top + bottom) / 1024
23-24  yaw_l/r_eyeball       AU     ``gaze_yaw`` (degrees; + toward the subject's left)
25-26  pitch_l/r_eyeball     AU     ``gaze_pitch`` (degrees; + down)
27-28  thrust_l/r_eyeball    ES     no channel (the eyeballs do not move forward)
29-30  dilate_l/r_pupil      IRISD  no channel (the pupils keep their size)
=====  ====================  =====  ==================================================

Reading averages the two sides (the channels move both eyes alike) and says once that FAPs 27-30
are left out; writing sets both sides of FAPs 19, 20 (top lids) and 23-26, not 21-22, so a
track's eye channels come back as they went (up to the integer rounding peers expect).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

__all__ = ["EYE_FAPS", "IRISD_UNITS", "eye_channels_of", "eye_fap_columns"]

#: Channel -> the FAP numbers that carry it on the left and right (1-based).
EYE_FAPS = {"blink": (19, 20), "gaze_yaw": (23, 24), "gaze_pitch": (25, 26)}
_BOTTOM_LIDS = (21, 22)
_UNMAPPED = (27, 28, 29, 30)
#: IRISD units of a full closure: the lids' opening at neutral is the iris diameter, IRISD0,
#: and IRISD = IRISD0 / 1024.
IRISD_UNITS = 1024.0
_DEGREES_PER_AU = math.degrees(1e-5)


class EyeFapWarning(UserWarning):
    """Eye FAPs that have no eye channel (thrust, dilate) were left out."""


def eye_channels_of(stream):
    """The eye channels of a FAP stream's FAPs 19-26, for those it sets in some frame.

    Parameters
    ----------
    stream : runtime.mpeg4.fap_files.FapStream

    Returns
    -------
    dict, channel -> (N,) float64 (``blink`` 0..1, gaze in degrees); empty when none is set
    """
    mask, values = stream.mask, stream.values
    unmapped = [n for n in _UNMAPPED if mask[:, n - 1].any()]
    if unmapped:
        warnings.warn(f"FAPs {', '.join(map(str, unmapped))} (eyeball thrust, pupil dilation): no eye channel; "
                      "left out", EyeFapWarning, stacklevel=3)
    out = {}
    for channel, numbers in EYE_FAPS.items():
        if not any(mask[:, n - 1].any() for n in numbers + (_BOTTOM_LIDS if channel == "blink" else ())):
            continue
        sides = []
        for k, n in enumerate(numbers):
            value = np.where(mask[:, n - 1], values[:, n - 1], 0.0)
            if channel == "blink":
                bottom = _BOTTOM_LIDS[k] - 1
                value = np.clip((value + np.where(mask[:, bottom], values[:, bottom], 0.0)) / IRISD_UNITS, 0.0, 1.0)
            else:
                value = value * _DEGREES_PER_AU
            sides.append(value)
        out[channel] = np.mean(sides, axis=0)
    return out


def eye_fap_columns(track):
    """FAP values for a track's eye channels: ``{FAP number: (N,) float64}`` (see module docstring).

    Parameters
    ----------
    track : Track, sampled at the stream's frames; its eye channels (absent ones give no FAPs)

    Returns
    -------
    dict, FAP number (1-based) -> values in that FAP's FAPU
    """
    out = {}
    for channel, numbers in EYE_FAPS.items():
        if channel not in track.parameters:
            continue
        column = np.asarray(track.column(channel), dtype=np.float64)
        value = column * IRISD_UNITS if channel == "blink" else column / _DEGREES_PER_AU
        for n in numbers:
            out[n] = value
    return out
