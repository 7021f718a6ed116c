"""MPEG-4 Face Animation Parameters: the FAP table and the ASCII ``.fap`` stream format.

The FAP table
-------------
ISO/IEC 14496-2 Annex C numbers 68 FAPs. FAP 1 (viseme) and 2 (expression) are high-level;
FAPs 3-68 each move one feature point (FDP, named ``group.index`` such as ``"2.1"``) along one
axis, in units of one FAPU (a facial distance / 1024, or 1e-5 rad). :data:`FAP_NAMES` lists all
68 names and :data:`FAP_UNITS` their units (the same assignment as Xface's ``FAPFile``).
:data:`FAP_GEOMETRY` gives, for the FAPs of the jaw, lips and chin (3-18 and 51-60, the ones the
six articulation parameters can express), the feature point, the axis and the sign of a positive
value in this project's frame (x toward the subject's left, y up, z forward, as MPEG-4's).

The ``.fap`` format (version 2.0 / 2.1, as written by Xface, Greta and the MPEG-4 reference players)
------------------------------------------------------------------------------------------------------
::

    # comment lines start with '#'
    2.1 Xface::FapFile 25 13           <- version, stream name, frames per second, frame count
    0 0 1 1 0 ... (68 flags)           <- frame mask: 1 where the frame sets that FAP
    0 10 10 ...                        <- frame number, then the values of the set FAPs
    ...

The dialects the peers write, all read here:

- **Greta** writes its file name, spaces and all, as the stream name
  (``2.1 AU Interpolation_1111.fap 25 1``): the header is read as version first, fps and frame
  count last, and the name is what lies between. Its masks have 69 flags: flag k is FAP k for
  k = 1..68 and the 69th is an unused trailing entry (dropped, with its value when set). Its
  values are integers, one per set flag (FAP 1 and 2 included: the viseme or expression number).
- **Xface 1.0** writes FAP 1 (viseme) as four values, ``select1 select2 blend def``, and FAP 2
  (expression) as six, ``select1 intensity1 select2 intensity2 init_face def``, when their mask
  bits are set, as the standard's Viseme and Expression fields are. Which form a value line uses
  is read from its length (one value more per set flag, plus 3 for a four-value viseme and 5 for
  a six-value expression: the lengths never coincide).

A FAP not set in a frame is absent (``mask`` False, value 0); for FAP 1 and 2 ``values`` holds
the first field (the viseme or expression number) and :attr:`FapStream.viseme` /
:attr:`FapStream.expression` the full fields of frames written in the multi-value form. Every
malformed line raises :class:`FapFormatError` naming the file and the line.

Writing (:func:`write_fap`) gives every value in the shortest form that reads back identically
(integers as integers); ``form="greta"`` writes Greta's 69-flag masks and refuses what Greta's
integer reader cannot load.

Only numpy and the standard library are used here (the runtime's layering rule).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from runtime.atomic import atomic_path
from runtime.errors import InputError
from runtime.text import read_text

__all__ = [
    "EXPRESSION_FIELDS",
    "FAP_COUNT",
    "FAP_FORMS",
    "FAP_GEOMETRY",
    "FAP_NAMES",
    "FAP_UNITS",
    "FAP_VERSIONS",
    "FapFormWarning",
    "FapFormatError",
    "FapGeometry",
    "FapStream",
    "UNIDIRECTIONAL_FAPS",
    "VISEME_FIELDS",
    "fap_number",
    "read_fap",
    "write_fap",
]

FAP_COUNT = 68
FAP_VERSIONS = ("2.0", "2.1")
FAP_FORMS = ("mpeg4", "greta")
#: The fields of FAP 1 and FAP 2 in their multi-value form (ISO/IEC 14496-2 Viseme, Expression).
VISEME_FIELDS = ("select1", "select2", "blend", "def")
EXPRESSION_FIELDS = ("select1", "intensity1", "select2", "intensity2", "init_face", "def")
#: FAPs whose values are non-negative only (Table C.1): open_jaw, thrust_jaw, lift_l/r_cheek,
#: tongue_roll.
UNIDIRECTIONAL_FAPS = (3, 14, 41, 42, 47)

# FAP names by number (index 0 is FAP 1), ISO/IEC 14496-2 Annex C, Table C.1.
FAP_NAMES = (
    "viseme", "expression", "open_jaw", "lower_t_midlip", "raise_b_midlip",
    "stretch_l_cornerlip", "stretch_r_cornerlip", "lower_t_lip_lm", "lower_t_lip_rm",
    "raise_b_lip_lm", "raise_b_lip_rm", "raise_l_cornerlip", "raise_r_cornerlip", "thrust_jaw",
    "shift_jaw", "push_b_lip", "push_t_lip", "depress_chin", "close_t_l_eyelid",
    "close_t_r_eyelid", "close_b_l_eyelid", "close_b_r_eyelid", "yaw_l_eyeball",
    "yaw_r_eyeball", "pitch_l_eyeball", "pitch_r_eyeball", "thrust_l_eyeball",
    "thrust_r_eyeball", "dilate_l_pupil", "dilate_r_pupil", "raise_l_i_eyebrow",
    "raise_r_i_eyebrow", "raise_l_m_eyebrow", "raise_r_m_eyebrow", "raise_l_o_eyebrow",
    "raise_r_o_eyebrow", "squeeze_l_eyebrow", "squeeze_r_eyebrow", "puff_l_cheek",
    "puff_r_cheek", "lift_l_cheek", "lift_r_cheek", "shift_tongue_tip", "raise_tongue_tip",
    "thrust_tongue_tip", "raise_tongue", "tongue_roll", "head_pitch", "head_yaw", "head_roll",
    "lower_t_midlip_o", "raise_b_midlip_o", "stretch_l_cornerlip_o", "stretch_r_cornerlip_o",
    "lower_t_lip_lm_o", "lower_t_lip_rm_o", "raise_b_lip_lm_o", "raise_b_lip_rm_o",
    "raise_l_cornerlip_o", "raise_r_cornerlip_o", "stretch_l_nose", "stretch_r_nose",
    "raise_nose", "bend_nose", "raise_l_ear", "raise_r_ear", "pull_l_ear", "pull_r_ear",
)


def _units():
    units = {1: "", 2: ""}
    groups = {
        "MNS": [3, 4, 5, *range(8, 15), 16, 17, 18, 44, 46, 51, 52, *range(55, 61)],
        "MW": [6, 7, 15, 43, 45, 53, 54],
        "IRISD": [19, 20, 21, 22, 29, 30],
        "AU": [23, 24, 25, 26, 47, 48, 49, 50],
        "ES": [27, 28, 37, 38, 39, 40],
        "ENS": [31, 32, 33, 34, 35, 36, 41, 42, *range(61, 69)],
    }
    for unit, numbers in groups.items():
        for n in numbers:
            units[n] = unit
    return {n: units[n] for n in range(1, FAP_COUNT + 1)}


#: FAP number -> FAPU name (``'MNS'``, ``'MW'``, ``'ENS'``, ``'ES'``, ``'IRISD'``, ``'AU'``;
#: ``''`` for the high-level FAPs 1 and 2).
FAP_UNITS = _units()


@dataclass(frozen=True)
class FapGeometry:
    """How one low-level FAP moves its feature point.

    Attributes
    ----------
    number : int
        FAP number (1-based, as in the standard).
    name : str
    fdp : str
        Feature point, e.g. ``"2.1"``.
    axis : int
        0 = x (subject's left), 1 = y (up), 2 = z (forward).
    sign : int
        +1 or -1: a positive FAP value moves the point toward ``sign`` along ``axis``.
    unit : str
        FAPU name.
    """

    number: int
    name: str
    fdp: str
    axis: int
    sign: int
    unit: str


def _geometry():
    # (number, FDP, axis, sign): Table C.1's "direction of positive motion" (down, up, left,
    # right, forward) in x-left / y-up / z-forward coordinates.
    rows = [
        (3, "2.1", 1, -1),    # open_jaw: down
        (4, "2.2", 1, -1),    # lower_t_midlip: down
        (5, "2.3", 1, +1),    # raise_b_midlip: up
        (6, "2.4", 0, +1),    # stretch_l_cornerlip: left (outward)
        (7, "2.5", 0, -1),    # stretch_r_cornerlip: right (outward)
        (8, "2.6", 1, -1),    # lower_t_lip_lm: down
        (9, "2.7", 1, -1),    # lower_t_lip_rm: down
        (10, "2.8", 1, +1),   # raise_b_lip_lm: up
        (11, "2.9", 1, +1),   # raise_b_lip_rm: up
        (12, "2.4", 1, +1),   # raise_l_cornerlip: up
        (13, "2.5", 1, +1),   # raise_r_cornerlip: up
        (14, "2.1", 2, +1),   # thrust_jaw: forward
        (15, "2.1", 0, -1),   # shift_jaw: right
        (16, "2.3", 2, +1),   # push_b_lip: forward
        (17, "2.2", 2, +1),   # push_t_lip: forward
        (18, "2.10", 1, +1),  # depress_chin: up
        (51, "8.1", 1, -1),   # lower_t_midlip_o: down
        (52, "8.2", 1, +1),   # raise_b_midlip_o: up
        (53, "8.3", 0, +1),   # stretch_l_cornerlip_o: left
        (54, "8.4", 0, -1),   # stretch_r_cornerlip_o: right
        (55, "8.5", 1, -1),   # lower_t_lip_lm_o: down
        (56, "8.6", 1, -1),   # lower_t_lip_rm_o: down
        (57, "8.7", 1, +1),   # raise_b_lip_lm_o: up
        (58, "8.8", 1, +1),   # raise_b_lip_rm_o: up
        (59, "8.3", 1, +1),   # raise_l_cornerlip_o: up
        (60, "8.4", 1, +1),   # raise_r_cornerlip_o: up
    ]
    return {n: FapGeometry(n, FAP_NAMES[n - 1], fdp, axis, sign, FAP_UNITS[n])
            for n, fdp, axis, sign in rows}


#: FAP number -> :class:`FapGeometry` for the jaw, lip and chin FAPs 3-18 and 51-60.
FAP_GEOMETRY = _geometry()


def fap_number(name_or_number):
    """FAP number (1..68) from a name (``"open_jaw"``) or a number; ValueError otherwise."""
    if isinstance(name_or_number, (int, np.integer)) and not isinstance(name_or_number, bool):
        if 1 <= name_or_number <= FAP_COUNT:
            return int(name_or_number)
    elif isinstance(name_or_number, str) and name_or_number in FAP_NAMES:
        return FAP_NAMES.index(name_or_number) + 1
    raise ValueError(f"expected a FAP number 1..{FAP_COUNT} or a FAP name, found {name_or_number!r}")


class FapFormatError(InputError):
    """A ``.fap`` file is malformed; the message names the file and the line."""

    def __init__(self, path, message, *, line=None):
        self.path = str(path)
        self.line = line
        where = self.path if line is None else f"{self.path}, line {line}"
        super().__init__(f"{where}: {message}")


# eq=False: field-wise == on arrays would raise; compare with :meth:`FapStream.same_as`.
@dataclass(frozen=True, eq=False)
class FapStream:
    """A FAP stream: per frame, which FAPs are set and their values (FAPU units).

    Parameters
    ----------
    fps : float
        Frames per second (> 0).
    mask : (N, 68) bool array
        ``mask[i, n - 1]``: frame i sets FAP n.
    values : (N, 68) float64 array
        FAP values in FAPU units; 0 where the mask is False. For FAP 1 and 2 the viseme or
        expression number (``select1``).
    frames : (N,) int array, optional
        Frame numbers, strictly increasing, >= 0; default ``0..N-1``. Frame i plays at
        ``frames[i] / fps`` seconds.
    version : str
        ``"2.0"`` or ``"2.1"``.
    name : str
        The header's stream name (single spaces allowed, as in Greta's file names).
    labels : tuple of str, optional
        Per frame, the comment lines written just before it (``""`` for none).
    header_comments : tuple of str
        Comment lines before the header, without their ``#``.
    viseme : (N, 4) float64 array, optional
        The :data:`VISEME_FIELDS` of the frames that set FAP 1 in the four-value form; rows of
        NaN for the other frames. None: no frame uses that form.
    expression : (N, 6) float64 array, optional
        The :data:`EXPRESSION_FIELDS` of the frames that set FAP 2 in the six-value form, as
        ``viseme``.
    """

    fps: float
    mask: np.ndarray
    values: np.ndarray
    frames: np.ndarray | None = None
    version: str = "2.1"
    name: str = "talkinghead"
    labels: tuple | None = None
    header_comments: tuple = field(default=())
    viseme: np.ndarray | None = None
    expression: np.ndarray | None = None

    def __post_init__(self):
        mask = np.array(self.mask, dtype=bool)
        values = np.array(self.values, dtype=np.float64)
        if mask.ndim != 2 or mask.shape[1] != FAP_COUNT or mask.shape[0] == 0:
            raise ValueError(f"mask must be (N >= 1, {FAP_COUNT}), got {mask.shape}")
        if values.shape != mask.shape:
            raise ValueError(f"values must have the mask's shape {mask.shape}, got {values.shape}")
        if not np.all(np.isfinite(values)):
            raise ValueError("FAP values must be finite (found NaN or infinity)")
        values = np.where(mask, values, 0.0)
        n = mask.shape[0]
        frames = np.arange(n) if self.frames is None else np.array(self.frames)
        if frames.shape != (n,) or not np.issubdtype(frames.dtype, np.integer):
            raise ValueError(f"frames must be ({n},) integers, got {frames.shape} {frames.dtype}")
        frames = frames.astype(np.int64)
        if frames[0] < 0 or (n > 1 and not np.all(np.diff(frames) > 0)):
            raise ValueError("frame numbers must be >= 0 and strictly increasing")
        if not (isinstance(self.fps, (int, float, np.number)) and math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be a positive number, got {self.fps!r}")
        if self.version not in FAP_VERSIONS:
            raise ValueError(f"version must be one of {FAP_VERSIONS}, got {self.version!r}")
        if not self.name or self.name != " ".join(self.name.split()):
            raise ValueError(f"name must be words separated by single spaces, got {self.name!r}")
        for attr, fap, fields in (("viseme", 1, VISEME_FIELDS), ("expression", 2, EXPRESSION_FIELDS)):
            object.__setattr__(self, attr, self._multi(getattr(self, attr), attr, fap, fields, mask, values))
        labels = ("",) * n if self.labels is None else tuple(str(s) for s in self.labels)
        if len(labels) != n:
            raise ValueError(f"labels must have one entry per frame ({n}), got {len(labels)}")
        for a in (mask, values, frames):
            a.setflags(write=False)
        object.__setattr__(self, "mask", mask)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "frames", frames)
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "header_comments", tuple(str(s) for s in self.header_comments))

    @staticmethod
    def _multi(array, attr, fap, fields, mask, values):
        """Check a multi-value field array: finite rows only where FAP ``fap`` is set, and their
        first field equal to the FAP's value."""
        if array is None:
            return None
        array = np.array(array, dtype=np.float64)
        n = mask.shape[0]
        if array.shape != (n, len(fields)):
            raise ValueError(f"{attr} must be ({n}, {len(fields)}), got {array.shape}")
        finite = np.isfinite(array)
        rows = finite.all(axis=1)
        if np.any(finite.any(axis=1) & ~rows):
            raise ValueError(f"{attr}: each row is all numbers or all NaN")
        if np.any(rows & ~mask[:, fap - 1]):
            raise ValueError(f"{attr}: a frame that does not set FAP {fap} has no {attr} fields")
        if np.any(array[rows, 0] != values[rows, fap - 1]):
            raise ValueError(f"{attr}: select1 must equal the value of FAP {fap}")
        array.setflags(write=False)
        return array

    @property
    def n_frames(self):
        return int(self.mask.shape[0])

    @property
    def times(self):
        """(N,) float64 seconds: ``frames / fps``."""
        return self.frames / self.fps

    def column(self, fap):
        """Values of one FAP (number or name) over the frames, (N,) float64 (0 where unset)."""
        return self.values[:, fap_number(fap) - 1]

    def same_as(self, other):
        """True when every field of ``other`` equals this stream's (arrays exactly)."""
        return (isinstance(other, FapStream) and self.fps == other.fps and self.version == other.version
                and self.name == other.name and self.labels == other.labels
                and self.header_comments == other.header_comments
                and np.array_equal(self.frames, other.frames) and np.array_equal(self.mask, other.mask)
                and np.array_equal(self.values, other.values)
                and all((a is None) == (b is None) and (a is None or np.array_equal(a, b, equal_nan=True))
                        for a, b in ((self.viseme, other.viseme), (self.expression, other.expression))))


# --------------------------------------------------------------------------------------------
# Reading


def _number(path, token, line, what):
    try:
        value = float(token)
    except ValueError:
        raise FapFormatError(path, f"{what}: expected a number, found {token!r}", line=line) from None
    if not math.isfinite(value):
        raise FapFormatError(path, f"{what}: expected a finite number, found {token!r}", line=line)
    return value


def _parse_header(path, tokens, line):
    # Version first, fps and frame count last, as Greta's reader does: the name between them
    # may hold spaces (Greta writes its file name there).
    if len(tokens) < 4:
        raise FapFormatError(
            path, f"header: expected 'version name fps nframes' (4 fields or more), found {len(tokens)}: "
            f"{' '.join(tokens)!r}", line=line)
    version, fps_text, count_text = tokens[0], tokens[-2], tokens[-1]
    name = " ".join(tokens[1:-2])
    if version not in FAP_VERSIONS:
        # "2" and "2.10" are the same version written differently.
        v = _number(path, version, line, "header version")
        matches = [x for x in FAP_VERSIONS if float(x) == v]
        if not matches:
            raise FapFormatError(path, f"header version: expected one of {', '.join(FAP_VERSIONS)}, "
                                 f"found {version!r}", line=line)
        version = matches[0]
    fps = _number(path, fps_text, line, "header fps")
    if fps <= 0:
        raise FapFormatError(path, f"header fps: expected a positive number, found {fps_text!r}", line=line)
    try:
        count = int(count_text)
    except ValueError:
        raise FapFormatError(path, f"header nframes: expected an integer, found {count_text!r}",
                             line=line) from None
    if count < 1:
        raise FapFormatError(path, f"header nframes: expected >= 1, found {count}", line=line)
    return version, name, fps, count


def read_fap(path):
    """Read an ASCII ``.fap`` stream (format in the module docstring).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    FapStream

    Raises
    ------
    FapFormatError
        Malformed header, mask or value line, a frame count that disagrees with the header,
        or frame numbers out of order; the message gives the line number.
    OSError
        The file cannot be read.
    """
    text = read_text(path, FapFormatError)
    header = None
    header_comments, pending = [], []
    masks, rows, frames, labels, visemes, expressions = [], [], [], [], [], []
    mask, mask_line = None, None
    for number, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            (header_comments if header is None else pending).append(stripped[1:].strip())
            continue
        tokens = stripped.split()
        if header is None:
            header = _parse_header(path, tokens, number)
            continue
        if mask is None:
            if len(tokens) not in (FAP_COUNT, FAP_COUNT + 1):
                raise FapFormatError(
                    path, f"mask: expected {FAP_COUNT} flags (or {FAP_COUNT + 1}, Greta's, with an unused "
                    f"69th), found {len(tokens)} fields", line=number)
            if any(t not in ("0", "1") for t in tokens):
                bad = next(t for t in tokens if t not in ("0", "1"))
                raise FapFormatError(path, f"mask: expected flags 0 or 1, found {bad!r}", line=number)
            mask = np.array([t == "1" for t in tokens])
            mask_line = number
            continue
        frame, flags, vals, vis, expr = _value_line(path, tokens, number, mask, mask_line)
        if frame < 0 or (frames and frame <= frames[-1]):
            previous = f" (the previous frame is {frames[-1]})" if frames else ""
            raise FapFormatError(path, f"frame number: expected an increasing number >= 0{previous}, "
                                 f"found {frame}", line=number)
        masks.append(flags)
        rows.append(vals)
        visemes.append(vis)
        expressions.append(expr)
        frames.append(frame)
        labels.append("\n".join(pending))
        pending = []
        mask = None
    if header is None:
        raise FapFormatError(path, "expected a header 'version name fps nframes', found an empty file")
    if mask is not None:
        raise FapFormatError(path, "the last mask line has no value line after it", line=mask_line)
    version, name, fps, count = header
    if len(frames) != count:
        raise FapFormatError(path, f"the header announces {count} frames, found {len(frames)}")
    multi = {}
    for attr, got, fields in (("viseme", visemes, VISEME_FIELDS), ("expression", expressions, EXPRESSION_FIELDS)):
        if any(v is not None for v in got):
            multi[attr] = np.array([np.full(len(fields), np.nan) if v is None else v for v in got])
    return FapStream(fps=fps, mask=np.array(masks), values=np.array(rows), frames=np.array(frames),
                     version=version, name=name, labels=tuple(labels),
                     header_comments=tuple(header_comments), **multi)


def _value_line(path, tokens, line, mask, mask_line):
    """Parse a value line after ``mask`` (68 or 69 flags).

    Returns
    -------
    frame : int
    flags, values : (68,) bool and float64
    viseme : (4,) float64 or None
        The four viseme fields when FAP 1 is written in that form.
    expression : (6,) float64 or None
    """
    base = int(mask.sum())
    extra = len(tokens) - 1 - base
    # The multi-value forms add 3 (viseme) and 5 (expression) values; 0, 3, 5 and 8 never meet.
    options = {0: (False, False)}
    if mask[0]:
        options[len(VISEME_FIELDS) - 1] = (True, False)
    if mask[1]:
        options[len(EXPRESSION_FIELDS) - 1] = (False, True)
    if mask[0] and mask[1]:
        options[len(VISEME_FIELDS) + len(EXPRESSION_FIELDS) - 2] = (True, True)
    if extra not in options:
        counts = " or ".join(str(base + k) for k in sorted(options))
        multi = " (FAP 1 as 4 values, FAP 2 as 6, in Xface's form)" if len(options) > 1 else ""
        raise FapFormatError(
            path, f"values: expected the frame number and {counts} values{multi} (the mask on line "
            f"{mask_line} sets {base} FAPs), found {len(tokens)} fields", line=line)
    multi_viseme, multi_expression = options[extra]
    try:
        frame = int(tokens[0])
    except ValueError:
        raise FapFormatError(path, f"frame number: expected an integer, found {tokens[0]!r}", line=line) from None
    numbers = [_number(path, t, line, f"value {j + 1}") for j, t in enumerate(tokens[1:])]
    viseme = expression = None
    values = np.zeros(len(mask))
    k = 0
    for n in np.flatnonzero(mask):
        width = 1
        if n == 0 and multi_viseme:
            width = len(VISEME_FIELDS)
            viseme = np.array(numbers[k:k + width])
        elif n == 1 and multi_expression:
            width = len(EXPRESSION_FIELDS)
            expression = np.array(numbers[k:k + width])
        values[n] = numbers[k]
        k += width
    # Greta's 69th flag is an unused trailing entry: drop it (and its value).
    return frame, mask[:FAP_COUNT].copy(), values[:FAP_COUNT], viseme, expression


# --------------------------------------------------------------------------------------------
# Writing


def _format_value(v):
    # Integers as integers (the standard's FAPs are integers); others in the shortest form that
    # reads back to the same float64.
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e15 else repr(float(v))


def _format_fps(fps):
    return str(int(fps)) if float(fps).is_integer() else repr(float(fps))


class FapFormWarning(UserWarning):
    """Something a stream holds that the chosen ``.fap`` form cannot carry was left out."""


def _frame_values(stream, i):
    """The values written after frame i's number, FAP 1 and 2 in their stored form."""
    out = []
    for n in np.flatnonzero(stream.mask[i]):
        multi = stream.viseme if n == 0 else stream.expression if n == 1 else None
        if multi is not None and np.isfinite(multi[i, 0]):
            out.extend(multi[i])
        else:
            out.append(stream.values[i, n])
    return out


def fap_text(stream, *, form="mpeg4", where="stream"):
    """The ``.fap`` text of a stream (what :func:`write_fap` writes).

    Parameters
    ----------
    stream : FapStream
    form : {'mpeg4', 'greta'}
        ``'mpeg4'``: 68-flag masks, comments and labels, any value. ``'greta'``: Greta's
        69-flag masks (the 69th unused, 0), integer values only, one per flag, no comments.
    where : str
        Named in errors (the output file).

    Raises
    ------
    FapFormatError
        ``form='greta'`` and a value that is not an integer, or FAP 1/2 in the multi-value form
        (Greta reads one integer per flag).
    """
    if form not in FAP_FORMS:
        raise ValueError(f"form must be one of {FAP_FORMS}, got {form!r}")
    greta = form == "greta"
    if greta:
        for attr, fap in (("viseme", 1), ("expression", 2)):
            multi = getattr(stream, attr)
            if multi is not None and np.isfinite(multi[:, 0]).any():
                i = int(np.flatnonzero(np.isfinite(multi[:, 0]))[0])
                raise FapFormatError(where, f"Greta's form holds one integer per FAP: frame {int(stream.frames[i])} "
                                     f"writes FAP {fap} ({FAP_NAMES[fap - 1]}) as {multi.shape[1]} values")
        fraction = (stream.values != np.round(stream.values)) & stream.mask
        if fraction.any():
            i, n = (int(x) for x in np.argwhere(fraction)[0])
            raise FapFormatError(where, f"Greta's form holds integers only (its reader parses integers): FAP "
                                 f"{n + 1} ({FAP_NAMES[n]}) of frame {int(stream.frames[i])} is "
                                 f"{float(stream.values[i, n])!r}; round the values first")
        dropped = len(stream.header_comments) + sum(1 for label in stream.labels if label)
        if dropped:
            warnings.warn(f"{where}: Greta's form has no comment lines: {dropped} comments and frame labels "
                          "left out", FapFormWarning, stacklevel=3)
    lines = [] if greta else [f"# {c}".rstrip() for c in stream.header_comments]
    lines.append(f"{stream.version} {stream.name} {_format_fps(stream.fps)} {stream.n_frames}")
    for i in range(stream.n_frames):
        if stream.labels[i] and not greta:
            lines.extend(f"# {c}".rstrip() for c in stream.labels[i].split("\n"))
        flags = ["1" if f else "0" for f in stream.mask[i]] + (["0"] if greta else [])
        lines.append(" ".join(flags))
        lines.append(" ".join([str(int(stream.frames[i]))] + [_format_value(v) for v in _frame_values(stream, i)]))
    return "\n".join(lines) + "\n"


def write_fap(stream, path, *, form="mpeg4"):
    """Write a stream as an ASCII ``.fap`` file, atomically (temporary file, then rename).

    Parameters
    ----------
    stream : FapStream
    path : str or Path
    form : {'mpeg4', 'greta'}
        See :func:`fap_text`; both read back identically through :func:`read_fap` (Greta's
        without comments).
    """
    path = Path(path)
    text = fap_text(stream, form=form, where=str(path))
    with atomic_path(path, suffix=".tmp") as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
