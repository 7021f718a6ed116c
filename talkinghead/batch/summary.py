"""``OUTDIR/batch-summary.jsonl``: one JSON line per job, what became of it and with which inputs.

Each record holds ``job`` (its output, relative to OUTDIR), ``line`` (in the jobs file),
``status`` (``ok``, ``failed`` or ``skipped``), ``seconds``, ``frames``, ``error``, ``hash`` (of
the inputs and settings, see :func:`talkinghead.batch.jobs.input_hash`), ``attempts`` and
``warnings``.

While a batch runs, each finished job's record is appended whole and synced at once, so a batch
that is killed keeps what it finished (a line that cannot be written whole, on a full disk, is
cut off again and the run stops with an OutputError naming the summary); at the end the file is rewritten atomically with one
record per job (this run's, then those of jobs this run did not name). Reading takes the last
record of each job and ignores a torn last line.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

from runtime.atomic import atomic_path, output_error

SUMMARY_NAME = "batch-summary.jsonl"
STATUSES = ("ok", "failed", "skipped")


@dataclass(frozen=True)
class JobRecord:
    """One summary line.

    Attributes
    ----------
    job : str
        The job's output path relative to OUTDIR.
    line : int
    status : {'ok', 'failed', 'skipped'}
    seconds : float
        Wall time of the attempt that finished (0 when skipped).
    frames : int
        Frames written (for a skipped job: those of the run that made them).
    error : str or None
    hash : str or None
        Input hash; None when the job could not be read.
    attempts : int
        1, or 2 when a worker died during the first attempt (0 when not run).
    warnings : list of str
    """

    job: str
    line: int
    status: str
    seconds: float = 0.0
    frames: int = 0
    error: str | None = None
    hash: str | None = None
    attempts: int = 0
    warnings: list = field(default_factory=list)

    def to_json(self):
        return json.dumps(asdict(self), separators=(", ", ": "))


def read_summary(path):
    """The last record of each job in a summary file; empty when there is none.

    Returns
    -------
    dict
        job -> JobRecord
    """
    path = Path(path)
    if not path.is_file():
        return {}
    records = {}
    for raw in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            data = json.loads(raw)
            record = JobRecord(**data)
        except (json.JSONDecodeError, TypeError):
            continue  # a torn line from a killed run, or not ours: that job simply runs again
        if record.status in STATUSES and isinstance(record.job, str):
            records[record.job] = record
    return records


def is_current(record, job_hash, files):
    """True when ``record`` finished a job with the same inputs and its output files all exist."""
    return (
        record is not None and record.status in ("ok", "skipped") and record.hash == job_hash
        and record.frames > 0 and all(Path(f).is_file() for f in files)
    )


class SummaryLog:
    """The summary of one run: appended to as jobs finish, rewritten whole by :meth:`close`.

    Parameters
    ----------
    path : Path
    previous : dict
        job -> JobRecord from before this run (kept for jobs this run does not name).
    order : sequence of str
        This run's jobs, in jobs-file order (the order of the final file).
    """

    def __init__(self, path, previous, order):
        self.path = Path(path)
        self.previous = dict(previous)
        self.order = list(order)
        self.records = {}
        torn = False
        if self.path.is_file() and self.path.stat().st_size > 0:
            with open(self.path, "rb") as stream:
                stream.seek(-1, os.SEEK_END)
                torn = stream.read(1) != b"\n"
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            if torn:
                # A run killed mid-line left a torn record: start ours on a line of its own.
                os.write(self._fd, b"\n")
        except OSError as error:
            raise output_error(error, self.path) from None

    def add(self, record):
        """Record a finished job: one whole line, on disk before returning.

        Raises
        ------
        runtime.errors.OutputError
            The line could not be written (a full disk): the file is cut back to its last whole
            record and the error names the summary.
        """
        data = (record.to_json() + "\n").encode("utf-8")
        end = os.lseek(self._fd, 0, os.SEEK_END)
        try:
            written = 0
            while written < len(data):
                written += os.write(self._fd, data[written:])
            os.fsync(self._fd)
        except OSError as error:
            try:
                os.ftruncate(self._fd, end)  # no torn record: the line is whole or absent
            except OSError:
                pass
            raise output_error(error, self.path) from None
        self.records[record.job] = record

    def close(self):
        """Rewrite the file with one record per job, atomically."""
        if self._fd is None:
            return
        os.close(self._fd)
        self._fd = None
        ours = [self.records[job] for job in self.order if job in self.records]
        others = [r for job, r in self.previous.items() if job not in self.records]
        with atomic_path(self.path) as tmp:
            tmp.write_text("".join(r.to_json() + "\n" for r in ours + others), encoding="utf-8")

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
            return False
        try:
            self.close()
        except OSError:
            pass  # the error that stopped the run is the one to report (the appended lines remain)
        return False
