"""What both engines share: the task handed to a worker, its outcome, and the dispatch queue.

An engine (:mod:`.pool` or :mod:`.ray_engine`) runs :class:`Task` objects on workers and tells
the driver through two callbacks: ``progress(task, worker, done, total)`` while a job renders
and ``finished(task, outcome)`` once its output files are in place (or it failed). A worker
that dies during a job has that job run once more (:data:`MAX_ATTEMPTS`); dying again fails it.
"""

from __future__ import annotations

import collections
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

#: Attempts a job gets when workers die under it (a job that raises is not retried).
MAX_ATTEMPTS = 2


@dataclass(frozen=True)
class Task:
    """One job as a worker receives it.

    Attributes
    ----------
    job : talkinghead.batch.jobs.Job
    digest : str
        SHA-256 of the package file: the key of the workers' package and renderer caches.
    hash : str
        The job's input hash (for the summary).
    attempt : int
        1, or 2 for the retry after a worker died.
    """

    job: object
    digest: str
    hash: str
    attempt: int = 1

    @property
    def renderer_key(self):
        """Jobs with equal keys can share one renderer."""
        return (self.digest, self.job.size, self.job.camera, self.job.view, self.job.zoom, self.job.orbit,
                self.job.samples)


@dataclass(frozen=True)
class Outcome:
    """What a worker reports for one task.

    Attributes
    ----------
    ok : bool
    frames : int
    seconds : float
        Wall time on the worker, package loading and renderer set-up included.
    error : str or None
        One line, naming the file and the field (``ok`` False).
    warnings : list of str
    files : list of str
        Output files, POSIX paths relative to the staging folder (= to OUTDIR).
    """

    ok: bool
    frames: int = 0
    seconds: float = 0.0
    error: str | None = None
    warnings: list = field(default_factory=list)
    files: list = field(default_factory=list)


class Dispatcher:
    """Pending tasks in jobs-file order, retries first; hands each idle worker the next one.

    A worker is preferably given a job its current renderer can draw (same package, size,
    camera and samples), so interleaved speakers do not rebuild renderers.
    """

    def __init__(self, tasks):
        self._pending = collections.deque(tasks)
        self.running = 0

    @property
    def finished(self):
        return not self._pending and self.running == 0

    @property
    def has_pending(self):
        return bool(self._pending)

    def next_for(self, renderer_key=None):
        """The task for a worker whose last renderer has ``renderer_key``; None when none is pending."""
        if not self._pending:
            return None
        chosen = next((t for t in self._pending if t.renderer_key == renderer_key), self._pending[0])
        self._pending.remove(chosen)
        self.running += 1
        return chosen

    def done(self, task):
        """A task finished (well or not)."""
        self.running -= 1

    def lost(self, task):
        """A worker died running ``task``: the retry to queue first, or None when it has had its attempts."""
        self.running -= 1
        if task.attempt >= MAX_ATTEMPTS:
            return None
        retry = replace(task, attempt=task.attempt + 1)
        self._pending.appendleft(retry)
        return retry


def died_outcome(task, reason):
    """The outcome of a task whose workers died on every attempt."""
    return Outcome(ok=False, error=f"{reason}, on each of {task.attempt} attempts")


def commit_staged(stage, outdir, files):
    """Move a job's finished files from its staging folder into ``outdir`` (each an atomic rename)."""
    for name in files:
        target = Path(outdir) / name
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(Path(stage) / name, target)
