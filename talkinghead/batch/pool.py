"""The embedded engine: a pool of local worker processes, each with one GL context.

Workers are started with ``spawn`` (a fresh interpreter: no GL or encoder state forked from the
driver) and take one job at a time over a pipe, so the driver always knows which job a worker
holds. A worker that dies (killed, out of memory, a crash in a driver library) is noticed
through its process sentinel: its job goes back to the front of the queue once, its staging
folder is removed, and a new worker takes its place.
"""

from __future__ import annotations

import multiprocessing
import os
import shutil
import signal
import tempfile
import time
from multiprocessing.connection import wait
from pathlib import Path

from .engine import Dispatcher, Outcome, commit_staged, died_outcome
from .worker import WorkerState, describe_error, share_cores

#: Seconds between a worker's progress messages (the first and last frame are always sent).
PROGRESS_INTERVAL = 0.2
#: Seconds a worker gets to finish its job and exit when the pool stops.
STOP_TIMEOUT = 5.0


def _exit_on_signal(signum, frame):
    raise SystemExit(128 + signum)


def _serve(conn, backend, cores):
    """A worker process: render tasks from ``conn`` until None or the driver goes away."""
    # Ctrl-C reaches the whole process group: the driver decides, and stops the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # The driver stops a busy worker with SIGTERM: exit through the finally blocks, so the job's
    # temporary folder goes and multiprocessing unregisters its semaphores (no "leaked" warning).
    signal.signal(signal.SIGTERM, _exit_on_signal)
    share_cores(cores)
    state = WorkerState(backend=backend)
    try:
        while True:
            try:
                message = conn.recv()
            except EOFError:
                return
            if message is None:
                return
            task, stage, outdir = message
            sent = [0.0]

            def progress(done, total):
                now = time.monotonic()
                if done == 1 or done == total or now - sent[0] >= PROGRESS_INTERVAL:
                    sent[0] = now
                    conn.send(("progress", done, total))

            outcome = state.run(task, stage=stage, outdir=outdir, progress=progress)
            if outcome.ok:
                try:
                    commit_staged(stage, outdir, outcome.files)
                except OSError as error:
                    outcome = Outcome(ok=False, seconds=outcome.seconds, error=describe_error(error))
            conn.send(("done", outcome))
    except (BrokenPipeError, ConnectionResetError):
        return  # the driver is gone (killed): nobody to report to, and no traceback
    finally:
        state.close()


class _Worker:
    """The driver's handle on one worker process and the task it holds."""

    def __init__(self, mp, backend, cores):
        self.conn, child = mp.Pipe()
        self.process = mp.Process(
            target=_serve, args=(child, backend, cores), daemon=True, name="talkinghead-batch-worker"
        )
        self.process.start()
        child.close()
        self.task = self.stage = self.renderer_key = None

    def give(self, task, stage, outdir):
        self.task, self.stage, self.renderer_key = task, stage, task.renderer_key
        try:
            self.conn.send((task, stage, outdir))
        except OSError:
            pass  # it died meanwhile: its sentinel says so and the task is retried

    def release_stage(self):
        if self.stage is not None:
            shutil.rmtree(self.stage, ignore_errors=True)
        self.task = self.stage = None

    def death(self):
        code = self.process.exitcode
        how = f"signal {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit status {code}"
        return f"worker process {self.process.pid} died ({how})"

    def stop(self):
        if self.task is None and self.process.is_alive():
            try:
                self.conn.send(None)
            except OSError:
                pass
            self.process.join(STOP_TIMEOUT)
        if self.process.is_alive():  # busy (the batch was interrupted): let it clean up, then kill
            self.process.terminate()
            self.process.join(STOP_TIMEOUT)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()
        self.release_stage()


class LocalPool:
    """Run batch tasks on ``workers`` local processes.

    Parameters
    ----------
    workers : int, optional
        Processes; default the CPU count. Never more than there are tasks.
    backend : {'auto', 'egl', 'osmesa'}
    """

    def __init__(self, workers=None, *, backend="auto"):
        if workers is not None and not (isinstance(workers, int) and workers >= 1):
            raise ValueError(f"workers must be a positive integer, got {workers!r}")
        self.workers = workers or os.cpu_count() or 1
        self.backend = backend

    def describe(self):
        return f"{self.workers} local worker{'s' if self.workers != 1 else ''}"

    def run(self, tasks, *, outdir, staging, progress, finished):
        """Run every task; returns when each has finished or failed.

        Parameters
        ----------
        tasks : list of Task
        outdir : Path
        staging : Path
            Folder (inside ``outdir``, same file system) for the jobs' staging folders.
        progress : callable
            ``progress(task, worker_pid, done, total)``.
        finished : callable
            ``finished(task, outcome)``, once per task.
        """
        if not tasks:
            return
        mp = multiprocessing.get_context("spawn")
        dispatcher = Dispatcher(tasks)
        size = min(self.workers, len(tasks))
        cores = (os.cpu_count() or 1) // size  # each worker's share of the machine
        workers = []
        try:
            while not dispatcher.finished:
                while len(workers) < size and dispatcher.has_pending:
                    workers.append(_Worker(mp, self.backend, cores))
                for worker in workers:
                    if worker.task is None and dispatcher.has_pending:
                        task = dispatcher.next_for(worker.renderer_key)
                        stage = Path(tempfile.mkdtemp(dir=staging, prefix=f"line{task.job.line}-"))
                        worker.give(task, stage, outdir)
                waiting = [w.conn for w in workers] + [w.process.sentinel for w in workers]
                ready = set(wait(waiting, timeout=1.0))
                for worker in list(workers):
                    if (worker.conn in ready or worker.process.sentinel in ready) and not self._service(
                        worker, dispatcher, progress, finished
                    ):
                        workers.remove(worker)
        finally:
            for worker in workers:
                worker.stop()

    @staticmethod
    def _service(worker, dispatcher, progress, finished):
        """Read a worker's messages; False when it has died (its task is then retried or failed)."""
        ended, messages = False, []
        try:
            while worker.conn.poll():
                messages.append(worker.conn.recv())
        except (EOFError, OSError):
            ended = True
        # Outside the pipe's try: an error of the callbacks (the summary on a full disk) is the
        # driver's own and stops the batch; it is no sign of a dead worker.
        for message in messages:
            if message[0] == "progress":
                progress(worker.task, worker.process.pid, *message[1:])
            else:
                task = worker.task
                worker.release_stage()
                dispatcher.done(task)
                finished(task, message[1])
        if not ended and worker.process.is_alive():
            return True
        worker.process.join(STOP_TIMEOUT)
        if worker.process.is_alive():  # closed its pipe but did not exit: it is of no more use
            worker.process.kill()
            worker.process.join()
        task = worker.task
        if task is not None:
            worker.release_stage()
            if dispatcher.lost(task) is None:
                finished(task, died_outcome(task, worker.death()))
        worker.conn.close()
        return False
