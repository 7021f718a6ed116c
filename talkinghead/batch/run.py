"""The batch driver: jobs file in, outputs and ``OUTDIR/batch-summary.jsonl`` out.

The driver reads the jobs, hashes each job's inputs, skips the jobs a previous run finished
with the same inputs (their outputs still there), hands the rest to an engine (a local pool
or Ray) and records every job as it finishes. One progress bar counts the frames of all jobs;
its total grows as workers learn each job's frame count.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from render.progress import progress_bar
from runtime.atomic import output_error
from runtime.errors import InputError

from .engine import Task
from .guard import OutdirLock, refuse_outputs_over_inputs
from .jobs import STAGING, FileDigests, input_hash, read_jobs
from .summary import SUMMARY_NAME, JobRecord, SummaryLog, is_current, read_summary
from .worker import describe_error

class BatchOutputError(InputError):
    """The output folder named with -o cannot be one (a file is there)."""


@dataclass(frozen=True)
class ProgressEvent:
    """A worker's progress on one job: ``done`` of ``total`` frames, on process ``worker``."""

    job: str
    worker: int
    done: int
    total: int


@dataclass(frozen=True)
class BatchReport:
    """What a batch did.

    Attributes
    ----------
    records : tuple of JobRecord
        One per job, in jobs-file order.
    summary : Path
    seconds : float
        Wall time of the whole batch.
    engine : str
        Which engine ran it, in words.
    """

    records: tuple
    summary: Path
    seconds: float
    engine: str

    def count(self, status):
        return sum(r.status == status for r in self.records)

    @property
    def failed(self):
        return self.count("failed")

    @property
    def frames(self):
        """Frames rendered by this run (skipped jobs not counted)."""
        return sum(r.frames for r in self.records if r.status == "ok")

    def line(self):
        rate = self.frames / self.seconds if self.seconds > 0 else 0.0
        return (
            f"batch: {len(self.records)} jobs on {self.engine}: {self.count('ok')} rendered, {self.failed} failed, "
            f"{self.count('skipped')} skipped (finished before, inputs unchanged); {self.frames} frames in "
            f"{self.seconds:.1f} s ({rate:.0f} frames/s); summary {self.summary}"
        )


class _Progress:
    """The one bar over all frames of all jobs; per-job counts may go back when a job is retried."""

    def __init__(self, quiet):
        self.bar = progress_bar(total=0, desc="batch", unit="frame", quiet=quiet)
        self.totals, self.shown = {}, {}

    def update(self, job, done, total):
        if self.totals.get(job) != total:
            self.totals[job] = total
            self.bar.total = sum(self.totals.values())
            self.bar.refresh()
        self.bar.update(done - self.shown.get(job, 0))
        self.shown[job] = done

    def close(self):
        self.bar.close()


def run_batch(jobs, outdir, *, engine=None, quiet=False, on_progress=None, framing=None):
    """Render every job of a jobs file into ``outdir``.

    Parameters
    ----------
    jobs : str or Path
        Jobs file (see :mod:`talkinghead.batch.jobs`).
    outdir : str or Path
        Output folder (made if missing); holds the outputs and ``batch-summary.jsonl``.
    engine : LocalPool or RayEngine, optional
        Default: a :class:`~talkinghead.batch.pool.LocalPool` with one worker per CPU.
    quiet : bool
        No progress bar.
    on_progress : callable, optional
        Called with a :class:`ProgressEvent` as workers report frames.
    framing : dict, optional
        ``view``, ``zoom``, ``orbit`` of the jobs that do not give them (``batch --view ...``).

    Returns
    -------
    BatchReport

    Raises
    ------
    FileNotFoundError, JobsFormatError
        The jobs file itself cannot be used (a job that cannot is recorded as failed).
    """
    from runtime import __version__

    from .pool import LocalPool

    job_list = read_jobs(jobs, framing=framing)
    outdir = Path(outdir)
    _make_outdir(outdir)
    with OutdirLock(outdir):
        return _run_locked(refuse_outputs_over_inputs(job_list, outdir), outdir, engine or LocalPool(), quiet,
                           on_progress, __version__)


def _make_outdir(outdir):
    """Make the output folder, or say in one line why it cannot be one."""
    if outdir.exists() and not outdir.is_dir():
        raise BatchOutputError(f"-o {outdir}: expected an output folder, found a file")
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise output_error(error, outdir) from None


def _run_locked(job_list, outdir, engine, quiet, on_progress, version):
    """:func:`run_batch` once it holds OUTDIR's lock."""
    summary_path = outdir / SUMMARY_NAME
    previous = read_summary(summary_path)
    order = [e.output for e in sorted(job_list.jobs + job_list.rejected, key=lambda e: e.line)]
    staging = outdir / STAGING
    shutil.rmtree(staging, ignore_errors=True)  # a killed batch's leftovers: never outputs
    staging.mkdir()
    started = time.perf_counter()
    bar = _Progress(quiet)
    try:
        with SummaryLog(summary_path, previous, order) as log:
            for rejected in job_list.rejected:
                log.add(JobRecord(job=rejected.output, line=rejected.line, status="failed", error=rejected.error))
            tasks = _tasks(job_list.jobs, outdir, previous, log, version=version)

            def progress(task, worker, done, total):
                bar.update(task.job.output, done, total)
                if on_progress is not None:
                    on_progress(ProgressEvent(job=task.job.output, worker=worker, done=done, total=total))

            def finished(task, outcome):
                bar.update(task.job.output, outcome.frames, outcome.frames)
                log.add(JobRecord(
                    job=task.job.output, line=task.job.line, status="ok" if outcome.ok else "failed",
                    seconds=round(outcome.seconds, 3), frames=outcome.frames, error=outcome.error, hash=task.hash,
                    attempts=task.attempt, warnings=list(outcome.warnings),
                ))

            engine.run(tasks, outdir=outdir, staging=staging, progress=progress, finished=finished)
            records = tuple(log.records[job] for job in order if job in log.records)
    finally:
        bar.close()
        shutil.rmtree(staging, ignore_errors=True)
    return BatchReport(records=records, summary=summary_path, seconds=time.perf_counter() - started,
                       engine=engine.describe())


def _tasks(jobs, outdir, previous, log, *, version):
    """The tasks to run; jobs whose inputs cannot be read are recorded failed, current ones skipped."""
    digests = FileDigests()
    tasks = []
    for job in jobs:
        try:
            job_hash = input_hash(job, digests, version=version)
            digest = digests(job.package)
        except OSError as error:
            log.add(JobRecord(job=job.output, line=job.line, status="failed", error=describe_error(error)))
            continue
        before = previous.get(job.output)
        if before is not None and is_current(before, job_hash, job.output_files(outdir, before.frames)):
            log.add(JobRecord(job=job.output, line=job.line, status="skipped", frames=before.frames, hash=job_hash))
            continue
        tasks.append(Task(job=job, digest=digest, hash=job_hash))
    return tasks
