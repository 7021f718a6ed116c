"""Batch jobs files: JSON lines or CSV, one rendering job per line, and their input hashes.

A job names a ``package``, exactly one driver (``track``: a ``.csv``/``.json`` parameter track,
``fap``: an MPEG-4 ``.fap`` stream, ``phonemes``: a phoneme timing file, ``text``: words spoken
by eSpeak NG, as ``talkinghead say`` does, with optional ``voice`` and ``rate``), an ``output``
relative to the output folder (``.mp4`` or an image pattern such as ``frames/%05d.png``) and
optionally ``audio`` (not with ``text``: its audio is the speech), ``size`` (``"WxH"`` or
``[W, H]``), ``fps``, ``camera``, ``view``, ``zoom``, ``orbit`` (``"YAW,PITCH"`` or ``[YAW, PITCH]``,
degrees) and ``samples``. JSON lines::

    {"package": "speaker.cpkg", "track": "utt1.csv", "audio": "utt1.wav", "output": "utt1.mp4"}

CSV: a header naming those columns, then one job per row (an empty cell is an absent field).
Relative paths resolve against the folder of the jobs file.

What cannot be used in one job (a malformed JSON line, a missing field, an unknown camera)
makes a :class:`Rejected` entry that the batch records as failed while the other jobs render;
what concerns the whole file (unreadable, no jobs, an unknown CSV column) raises
:class:`JobsFormatError`.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import os
import re
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath

from runtime.errors import InputError
from runtime.tracks import FAP_SUFFIX, PHONEME_SUFFIXES, TRACK_SUFFIXES

#: Driver field -> the file suffixes it accepts (``text`` holds the words themselves).
DRIVERS = {"track": TRACK_SUFFIXES, "fap": (FAP_SUFFIX,), "phonemes": PHONEME_SUFFIXES, "text": ()}
FIELDS = ("package", *DRIVERS, "audio", "output", "size", "fps", "camera", "view", "zoom", "orbit", "samples",
          "voice", "rate")
CAMERAS = ("front", "three_quarter", "profile")
VIEWS = ("head", "upper", "full")
#: What a job's framing is when neither it nor ``batch --view/--zoom/--orbit`` says.
FRAMING = {"view": "full", "zoom": 1.0, "orbit": (0.0, 0.0)}
SAMPLES = (0, 2, 4, 8)
VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov")
# The frame field of an image pattern, as render.images.ImageSequenceWriter takes it.
_FRAME_FIELD = re.compile(r"%0?\d*d")

#: Staging folders of the jobs being rendered, inside OUTDIR (removed when the batch ends): no
#: job's output may lie there.
STAGING = ".batch-staging"

#: Speaking rates ``text`` jobs accept, words per minute (as ``talkinghead say``).
RATES = (80, 450)


class JobsFormatError(InputError):
    """A jobs file that cannot be read as a whole (the message names file, field, expected, found)."""


class _JobError(ValueError):
    """One job's field cannot be used; becomes a :class:`Rejected` entry."""


@dataclass(frozen=True)
class Job:
    """One rendering job, paths resolved.

    Attributes
    ----------
    line : int
        Line of the jobs file it came from (1-based).
    output : str
        POSIX path relative to the output folder: the job's identity in the summary.
    package : Path
    driver : {'track', 'fap', 'phonemes', 'text'}
    source : Path or str
        The driver's file; for ``text``, the words.
    audio : Path or None
    size : (int, int)
        (width, height), pixels.
    fps : float
    camera : str
    view : {'head', 'upper', 'full'}
    zoom : float
    orbit : (float, float)
        (yaw, pitch), degrees.
    samples : int
    voice : str
        eSpeak NG voice of a ``text`` job.
    rate : int
        Words per minute of a ``text`` job.
    jobs_file : str
        The jobs file it came from, for messages (not part of the input hash).
    """

    line: int
    output: str
    package: Path
    driver: str
    source: Path
    audio: Path | None = None
    size: tuple = (512, 512)
    fps: float = 25.0
    camera: str = "front"
    view: str = "full"
    zoom: float = 1.0
    orbit: tuple = (0.0, 0.0)
    samples: int = 4
    voice: str = "en-us"
    rate: int = 175
    jobs_file: str = ""

    @property
    def where(self):
        """``JOBS: line N``, how messages about this job begin."""
        return f"{self.jobs_file}: line {self.line}" if self.jobs_file else f"line {self.line}"

    @property
    def is_video(self):
        return PurePosixPath(self.output).suffix.lower() in VIDEO_SUFFIXES

    def output_files(self, outdir, frames):
        """The files a finished job leaves under ``outdir``: the video, or each of ``frames`` images."""
        if self.is_video:
            return [Path(outdir) / self.output]
        return [Path(outdir) / (self.output % i) for i in range(frames)]

    def settings(self):
        """What besides the input files decides the frames (hashed with the files' contents)."""
        settings = {
            "output": self.output, "driver": self.driver, "size": list(self.size), "fps": self.fps,
            "camera": self.camera, "samples": self.samples, "audio": self.audio is not None,
        }
        # Only a framing other than the default is hashed: jobs written before it existed keep their hash.
        settings.update({k: list(v) if k == "orbit" else v for k in FRAMING
                         if (v := getattr(self, k)) != FRAMING[k]})
        if self.driver == "text":
            settings.update(text=self.source, voice=self.voice, rate=self.rate)
        return settings


@dataclass(frozen=True)
class Rejected:
    """A job that cannot be run as written: recorded as failed with ``error``."""

    line: int
    output: str
    error: str


@dataclass(frozen=True)
class JobList:
    """What a jobs file holds: the runnable jobs and the rejected ones, in file order."""

    path: Path
    jobs: tuple
    rejected: tuple


def read_jobs(path, *, framing=None):
    """Read a jobs file (JSON lines, or CSV when its suffix is ``.csv``).

    Parameters
    ----------
    path : str or Path
    framing : dict, optional
        ``view``, ``zoom``, ``orbit`` of jobs that do not give them (default :data:`FRAMING`).

    Returns
    -------
    JobList

    Raises
    ------
    FileNotFoundError
    JobsFormatError
        Not text, an unknown CSV column, or no jobs at all.
    """
    path = Path(path)
    try:
        # utf-8-sig: a byte-order mark (Excel's "CSV UTF-8") is read as nothing, as tracks do.
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as error:
        raise JobsFormatError(f"{path}: expected UTF-8 text (JSON lines or CSV), found {error.reason}") from None
    entries = _csv_entries(path, text) if path.suffix.lower() == ".csv" else _json_entries(text)
    base = path.resolve().parent
    jobs, rejected, owners, patterns = [], [], {}, {}
    for line, record in entries:
        name = record.get("output") if isinstance(record, dict) and isinstance(record.get("output"), str) else None
        try:
            if isinstance(record, _JobError):
                raise record
            job = replace(_job(line, record, base, {**FRAMING, **(framing or {})}), jobs_file=str(path))
            if job.output in owners:
                raise _JobError(f"output: {job.output!r} is also the output of the job on line {owners[job.output]}")
            clash = None if job.is_video else patterns.get(_pattern_key(job.output))
            if clash is not None:
                raise _JobError(f"output: {job.output!r} can name the same files as {clash[1]!r}, the output of "
                                f"the job on line {clash[0]}; give the frames another name or folder")
            owners[job.output] = line
            if not job.is_video:
                patterns[_pattern_key(job.output)] = (line, job.output)
            jobs.append(job)
        except _JobError as error:
            rejected.append(Rejected(line, _name(name, line), f"{path}: line {line}: {error}"))
    # A rejected job's record must not take the name of another job's record.
    taken = set(owners)
    for i, entry in enumerate(rejected):
        if entry.output in taken:
            rejected[i] = Rejected(entry.line, f"line {entry.line}", entry.error)
        taken.add(rejected[i].output)
    if not jobs and not rejected:
        raise JobsFormatError(f"{path}: expected at least one job (JSON lines or CSV rows), found none")
    return JobList(path=path, jobs=tuple(jobs), rejected=tuple(rejected))


def _name(output, line):
    """A rejected job's identity: its output when it has a usable one, else its line."""
    try:
        return _output(output)
    except _JobError:
        return f"line {line}"


def _pattern_key(output):
    """What two image patterns share when they can name the same file.

    ``%d``, ``%01d`` and ``%05d`` all write frame 12345 as ``12345``, and ``f%d`` writes frame 10
    as ``f1%d`` writes frame 0: a pattern's name is its text around the frame field with the
    digits next to the field left out, and two patterns of one name can collide.
    """
    match = _FRAME_FIELD.search(output)
    return output[:match.start()].rstrip("0123456789"), output[match.end():].lstrip("0123456789")


def _json_entries(text):
    for number, raw in enumerate(text.splitlines(), 1):
        stripped = raw.strip()
        if not stripped or stripped.startswith("#"):
            continue
        try:
            record = json.loads(stripped)
        except json.JSONDecodeError as error:
            yield number, _JobError(f"expected a JSON object, found invalid JSON ({error.msg} at column {error.colno})")
            continue
        yield number, record if isinstance(record, dict) else _JobError(
            f"expected a JSON object, found {type(record).__name__}"
        )


def _csv_entries(path, text):
    rows = csv.reader(text.splitlines())
    header = None
    for row in rows:
        if not row or not any(cell.strip() for cell in row) or row[0].lstrip().startswith("#"):
            continue
        if header is None:
            header = [cell.strip() for cell in row]
            unknown = [c for c in header if c not in FIELDS]
            if unknown:
                raise JobsFormatError(
                    f"{path}: line {rows.line_num}: header: expected columns among {', '.join(FIELDS)}, "
                    f"found {', '.join(map(repr, unknown))}"
                )
            if len(set(header)) != len(header):
                raise JobsFormatError(f"{path}: line {rows.line_num}: header: expected each column once, found {header}")
            continue
        if len(row) != len(header):
            yield rows.line_num, _JobError(f"expected {len(header)} fields ({','.join(header)}), found {len(row)}")
            continue
        yield rows.line_num, {k: v.strip() for k, v in zip(header, row) if v.strip()}


def _job(line, record, base, framing=FRAMING):
    unknown = sorted(set(record) - set(FIELDS))
    if unknown:
        raise _JobError(f"unknown field {unknown[0]!r} (expected {', '.join(FIELDS)})")
    drivers = [name for name in DRIVERS if record.get(name) not in (None, "")]
    if len(drivers) != 1:
        found = ", ".join(drivers) if drivers else "none"
        raise _JobError(f"expected exactly one of {', '.join(DRIVERS)}, found {found}")
    driver = drivers[0]
    speech = {}
    if driver == "text":
        source = record["text"]
        if not isinstance(source, str) or not source.strip():
            raise _JobError(f"text: expected the words to say, found {source!r}")
        if record.get("audio") not in (None, ""):
            raise _JobError("audio: a text job's audio is its synthesised speech; leave audio out")
        speech = {"voice": _voice(record.get("voice", "en-us")), "rate": _rate(record.get("rate", 175))}
    else:
        for field in ("voice", "rate"):
            if record.get(field) not in (None, ""):
                raise _JobError(f"{field}: only text jobs are spoken, this one has a {driver}")
        source = _file(record, driver, base)
        if source.suffix.lower() not in DRIVERS[driver]:
            raise _JobError(f"{driver}: expected a {' or '.join(DRIVERS[driver])} file, found {source.name!r}")
    return Job(
        line=line,
        output=_output(record.get("output")),
        package=_package_file(record, base),
        driver=driver,
        source=source,
        audio=_file(record, "audio", base) if record.get("audio") not in (None, "") else None,
        size=_size(record.get("size", (512, 512))),
        fps=_fps(record.get("fps", 25.0)),
        camera=_choice(record, "camera", CAMERAS, "front"),
        view=_choice(record, "view", VIEWS, framing["view"]),
        zoom=_zoom(record.get("zoom", framing["zoom"])),
        orbit=_orbit(record.get("orbit", framing["orbit"])),
        samples=_samples(record.get("samples", 4)),
        **speech,
    )


def _file(record, field, base):
    value = record.get(field)
    if not isinstance(value, str) or not value:
        raise _JobError(f"{field}: expected a file path, found {value!r}")
    return base / Path(value).expanduser()


def _package_file(record, base):
    """The job's package: a path, or the shipped example for ``"example"`` when no such file is there."""
    from runtime.package import EXAMPLE, package_file

    path = _file(record, "package", base)
    return package_file(EXAMPLE) if record["package"] == EXAMPLE and not path.is_file() else path


def _output(value):
    if not isinstance(value, str) or not value:
        raise _JobError(f"output: expected a path relative to the output folder, found {value!r}")
    path = PurePosixPath(value.replace(os.sep, "/"))
    if path.is_absolute() or ".." in path.parts:
        raise _JobError(f"output: expected a path inside the output folder, found {value!r}")
    if path.parts and path.parts[0] == STAGING:
        raise _JobError(f"output: {STAGING}/ is the batch's own staging folder (emptied when the batch ends), "
                        f"found {value!r}; choose another folder")
    if path.suffix.lower() not in VIDEO_SUFFIXES and (value.count("%") != 1 or not _FRAME_FIELD.search(value)):
        raise _JobError(f"output: expected a video (.mp4) or an image pattern with one frame field such as "
                        f"frames/%05d.png, found {value!r}")
    return path.as_posix()


def _size(value):
    try:
        if isinstance(value, str):
            width, height = (int(v) for v in value.lower().split("x"))
        elif isinstance(value, (list, tuple)) and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            width, height = value
        else:
            raise ValueError
    except ValueError:
        raise _JobError(f"size: expected WIDTHxHEIGHT such as 512x512, found {value!r}") from None
    if not (16 <= width <= 8192 and 16 <= height <= 8192):
        raise _JobError(f"size: expected sizes between 16 and 8192, found {value!r}")
    return int(width), int(height)


def _number(value, field):
    if isinstance(value, bool):
        raise _JobError(f"{field}: expected a number, found {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise _JobError(f"{field}: expected a number, found {value!r}") from None


def _fps(value):
    fps = _number(value, "fps")
    if not (math.isfinite(fps) and fps > 0):
        raise _JobError(f"fps: expected a positive frame rate, found {value!r}")
    return fps


def _zoom(value):
    from talkinghead.options import zoom

    try:
        return zoom(str(_number(value, "zoom")))
    except argparse.ArgumentTypeError as error:
        raise _JobError(f"zoom: {error}") from None


def _orbit(value):
    from talkinghead.options import orbit

    if isinstance(value, (list, tuple)) and len(value) == 2 and not any(isinstance(v, (bool, str)) for v in value):
        value = f"{value[0]},{value[1]}"
    try:
        return orbit(value) if isinstance(value, str) else orbit("")
    except argparse.ArgumentTypeError as error:
        raise _JobError(f"orbit: {error}") from None


def _samples(value):
    samples = _number(value, "samples")
    if samples not in SAMPLES:
        raise _JobError(f"samples: expected one of {', '.join(map(str, SAMPLES))}, found {value!r}")
    return int(samples)


def _voice(value):
    if not isinstance(value, str) or not value.strip():
        raise _JobError(f"voice: expected an eSpeak NG voice name such as en-us, found {value!r}")
    return value.strip()


def _rate(value):
    rate = _number(value, "rate")
    if not (math.isfinite(rate) and rate == int(rate) and RATES[0] <= rate <= RATES[1]):
        raise _JobError(f"rate: expected whole words per minute in {RATES[0]}..{RATES[1]}, found {value!r}")
    return int(rate)


def _choice(record, field, choices, default):
    value = record.get(field, default)
    if value not in choices:
        raise _JobError(f"{field}: expected one of {', '.join(choices)}, found {value!r}")
    return value


# ---------------------------------------------------------------------------------------------
# Input hashes


class FileDigests:
    """SHA-256 of files, each read once per run (a package shared by many jobs is hashed once)."""

    def __init__(self):
        self._known = {}

    def __call__(self, path):
        """``'sha256:<hex>'`` of the file's bytes.

        Raises
        ------
        FileNotFoundError, IsADirectoryError, PermissionError
        """
        path = Path(path)
        stat = path.stat()
        key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
        if key not in self._known:
            digest = hashlib.sha256()
            with open(path, "rb") as stream:
                for block in iter(lambda: stream.read(1 << 20), b""):
                    digest.update(block)
            self._known[key] = "sha256:" + digest.hexdigest()
        return self._known[key]


def input_hash(job, digests, *, version):
    """The hash that decides whether a finished job is still up to date.

    It covers the contents of the package, the driver file and the audio (not their names or
    times), the settings that shape the frames (a text job's words, voice and rate among them),
    and the program's version.

    Parameters
    ----------
    job : Job
    digests : FileDigests
    version : str

    Returns
    -------
    str
        ``'sha256:<hex>'``.

    Raises
    ------
    FileNotFoundError, IsADirectoryError, PermissionError
        An input file cannot be read.
    """
    inputs = {
        "version": version,
        "settings": job.settings(),
        "package": digests(_existing(job.package, "package")),
        "source": None if job.driver == "text" else digests(_existing(job.source, job.driver)),
        "audio": None if job.audio is None else digests(_existing(job.audio, "audio")),
    }
    text = json.dumps(inputs, sort_keys=True, separators=(",", ":"))
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def _existing(path, field):
    if not Path(path).is_file():
        raise FileNotFoundError(2, f"no such {field} file", str(path))
    return path
