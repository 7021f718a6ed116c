"""What keeps a batch from destroying what it should not: a lock on OUTDIR, and outputs checked against inputs.

Two runs on one output folder would empty each other's staging folder and rewrite each other's
summary, so a run holds an exclusive lock (``flock``) on ``OUTDIR/.batch-lock`` for its whole
life; the file holds the holder's pid for the refusal message and is removed when the run ends.
The kernel drops the lock when the holder exits, however it ends, so a killed run never leaves
OUTDIR locked (the file it leaves is locked afresh by the next run).

A job whose output would replace one of the batch's inputs (its own audio, another job's track,
the jobs file) is refused before anything renders, as ``play`` refuses it.
"""

from __future__ import annotations

import fcntl
import os
import re
from dataclasses import replace
from pathlib import Path

from runtime.atomic import output_error
from runtime.errors import InputError

from .jobs import Rejected, _FRAME_FIELD

LOCK_NAME = ".batch-lock"


class BatchLockedError(InputError):
    """Another batch is writing into the same output folder."""


class OutdirLock:
    """An exclusive lock on a batch output folder, held from ``__enter__`` to ``__exit__``.

    Parameters
    ----------
    outdir : Path
        An existing folder.

    Raises
    ------
    BatchLockedError
        On entry, when another process holds the lock (the message names the folder and its pid).
    runtime.errors.OutputError
        The lock file cannot be made.
    """

    def __init__(self, outdir):
        self.outdir = Path(outdir)
        self.path = self.outdir / LOCK_NAME
        self._fd = None

    def __enter__(self):
        while True:
            try:
                # Not through runtime.atomic: a lock is one inode that every run opens in place.
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as error:
                raise output_error(error, self.path) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
                os.close(fd)
                raise BatchLockedError(
                    f"{self.outdir}: another batch (pid {holder}) is writing into this output folder; "
                    f"wait for it to end or choose another -o"
                ) from None
            # The holder before us removes the file as it ends: a lock on a removed inode is no
            # lock on the folder, so open the path again.
            try:
                if os.stat(self.path).st_ino == os.fstat(fd).st_ino:
                    break
            except FileNotFoundError:
                pass
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def __exit__(self, exc_type, exc, tb):
        if self._fd is not None:
            # Removed while still locked, so no run can lock this inode and take it for the folder's.
            try:
                os.unlink(self.path)
            except OSError:
                pass
            os.close(self._fd)
            self._fd = None
        return False


def _replaced_input(outdir, job, inputs, by_folder):
    """The first of ``inputs`` (resolved paths; ``by_folder`` groups them by folder) that one of
    ``job``'s output files would replace, or None."""
    if job.is_video:
        target = _resolved(Path(outdir) / job.output)
        return target if target in inputs else None
    match = _FRAME_FIELD.search(job.output)
    head, tail = job.output[:match.start()], job.output[match.end():]
    if "/" in tail:  # the frame number names folders: compare whole paths
        pattern = re.compile(re.escape(str(_resolved(outdir))) + re.escape(os.sep + head) + r"\d+"
                             + re.escape(tail) + r"\Z")
        return next((path for path in inputs if pattern.match(str(path))), None)
    folder, _, stem = head.rpartition("/")
    folder = _resolved(Path(outdir) / folder)
    pattern = re.compile(re.escape(stem) + r"\d+" + re.escape(tail) + r"\Z")
    return next((path for path in by_folder.get(folder, ()) if pattern.match(path.name)), None)


def _resolved(path):
    try:
        return Path(path).resolve()
    except (OSError, RuntimeError):
        return Path(os.path.abspath(path))


def refuse_outputs_over_inputs(job_list, outdir, extra_inputs=()):
    """The jobs file with the jobs whose output would replace an input of the batch moved to rejected.

    Parameters
    ----------
    job_list : talkinghead.batch.jobs.JobList
    outdir : Path
    extra_inputs : iterable of Path
        More files no output may replace (the jobs file is always one).

    Returns
    -------
    JobList
    """
    inputs = {_resolved(job_list.path): ("jobs file", None)}
    for path in extra_inputs:
        inputs.setdefault(_resolved(path), ("input", None))
    for job in job_list.jobs:
        fields = [("package", job.package), ("audio", job.audio)]
        if job.driver != "text":
            fields.append((job.driver, job.source))
        for field, path in fields:
            if path is not None:
                inputs.setdefault(_resolved(path), (field, job.line))
    # Image patterns are matched against the inputs of their folder only.
    by_folder = {}
    for path in inputs:
        by_folder.setdefault(path.parent, []).append(path)
    jobs, rejected = [], list(job_list.rejected)
    for job in job_list.jobs:
        path = _replaced_input(outdir, job, inputs, by_folder)
        if path is None:
            jobs.append(job)
            continue
        field, line = inputs[path]
        whose = "" if line is None else " of this job" if line == job.line else f" of the job on line {line}"
        rejected.append(Rejected(job.line, job.output, f"{job_list.path}: line {job.line}: output: {job.output!r} "
                                 f"would replace {path}, the {field}{whose}; choose another output"))
    return replace(job_list, jobs=tuple(jobs), rejected=tuple(rejected))
