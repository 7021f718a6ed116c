"""The cluster engine: renderer actors on Ray, a local runtime or a cluster.

Each actor is a :class:`~talkinghead.batch.worker.WorkerState` (one GL context, a package
cache, a few renderers) in its own process, placed by Ray: ``num_gpus`` when the cluster has
GPUs (the actor's EGL context is then made on the GPU Ray gave it), a CPU share otherwise.

Nothing assumes a file system shared with the driver: each package goes into the object store
once (``ray.put`` of its bytes) and an actor fetches it only when its cache lacks it; the
track and audio of a job travel with the job; the actor renders into a scratch folder of its
own and returns the output files' bytes, which the driver writes into OUTDIR atomically.

Actors restart when their process dies (``max_restarts=-1``); the driver resubmits the job the
dead actor held once (:data:`~talkinghead.batch.engine.MAX_ATTEMPTS`), as the local pool does.
Progress comes from a second, one-thread concurrency group that reads what the render thread
has done so far.
"""

from __future__ import annotations

import logging
import os
import shutil
import socket
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import ray
from ray.exceptions import RayActorError, RayError

from runtime.atomic import atomic_path
from runtime.errors import InputError

from .engine import Dispatcher, Outcome, died_outcome
from .worker import WorkerState, describe_error, share_cores

#: Seconds between progress polls of the busy actors.
POLL_INTERVAL = 0.25
#: Seconds to wait for a cluster's port to answer before ray.init (which retries for minutes).
CONNECT_TIMEOUT = 10.0


class ClusterError(InputError):
    """The Ray cluster named cannot be reached (the message names the address and the reason)."""


def _check_reachable(address, timeout=CONNECT_TIMEOUT):
    """Raise ClusterError within ``timeout`` s when nothing answers at HOST:PORT or ray://HOST:PORT.

    ``ray.init`` keeps retrying an address where nothing listens for many minutes; a plain TCP
    connection says at once whether anything is there. ``auto`` (found by Ray itself) is not checked.
    """
    where = address[len("ray://"):] if address.startswith("ray://") else address
    host, _, port = where.rpartition(":")
    if not host or not port.isdigit():
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as error:
        reason = f"no answer within {timeout:g} s" if isinstance(error, TimeoutError) else (error.strerror or str(error))
        raise ClusterError(f"--ray {address}: cannot connect to a Ray cluster ({reason} at {host}:{port})") from None


@dataclass(frozen=True)
class RemoteTask:
    """A task with its inputs, for an actor that may not see the driver's files.

    Attributes
    ----------
    task : Task
    package : list of one ray.ObjectRef
        The package file's bytes in the object store; in a list so Ray hands the actor the
        reference, to fetch only on a cache miss.
    source, audio : bytes
        The driver file (None for a text job: the words are in the job) and the audio (None
        without audio).
    outdir : str
        Where the output goes, for messages.
    """

    task: object
    package: list
    source: bytes
    audio: bytes | None
    outdir: str


def _scratch_folder():
    """This actor's scratch folder, ``TMP/talkinghead-batch/PID``; removes those of dead actors.

    An actor that was killed could not clean up after itself; the next one on the node does.
    """
    root = Path(tempfile.gettempdir()) / "talkinghead-batch"
    root.mkdir(exist_ok=True)
    for folder in root.iterdir():
        if folder.name.isdigit() and not _alive(int(folder.name)):
            shutil.rmtree(folder, ignore_errors=True)
    folder = root / str(os.getpid())
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir()
    return folder


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    return True


class _RenderActor:
    """One renderer actor (made a Ray actor class by :meth:`RayEngine.run`)."""

    def __init__(self, backend):
        gpus = ray.get_gpu_ids()
        if gpus:
            # glcontext's EGL device switch: this process's context goes on the GPU Ray gave it.
            os.environ["GLCONTEXT_DEVICE_INDEX"] = str(int(float(gpus[0])))
        else:
            share_cores(1)  # an actor is given at most one CPU: rasterise on one thread
        self.state = WorkerState(backend=backend)
        self.scratch = _scratch_folder()
        self.current = None

    @ray.method(concurrency_group="poll")
    def progress(self):
        """``(pid, (job, done, total) or None)`` of the job rendering now."""
        return os.getpid(), self.current

    def render(self, remote):
        """Render one RemoteTask; returns ``(Outcome, {relative name: bytes})``."""
        task, job = remote.task, remote.task.job
        folder = Path(tempfile.mkdtemp(dir=self.scratch))
        renames = {}

        def place(kind, original, data):
            path = folder / kind / Path(original).name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
            renames[str(path)] = str(original)
            return path

        def progress(done, total):
            self.current = (job.output, done, total)

        try:
            self.current = (job.output, 0, 0)
            source = job.source if job.driver == "text" else place("source", job.source, remote.source)
            audio = None if job.audio is None else place("audio", job.audio, remote.audio)
            local = replace(task, job=replace(job, source=source, audio=audio))
            stage = folder / "out"
            outcome = self.state.run(
                local, stage=stage, outdir=remote.outdir, progress=progress, renames=renames,
                package_path=lambda: place("package", job.package, ray.get(remote.package[0])),
            )
            files = {name: (stage / name).read_bytes() for name in outcome.files}
            return outcome, files
        finally:
            self.current = None
            shutil.rmtree(folder, ignore_errors=True)

    def close(self):
        self.state.close()
        shutil.rmtree(self.scratch, ignore_errors=True)


class RayEngine:
    """Run batch tasks on Ray actors.

    Parameters
    ----------
    address : str, optional
        None: a local Ray runtime (unless this process is already connected to one, which is
        then used and left running); ``'auto'``: the cluster this machine belongs to;
        ``'ray://HOST:PORT'``: a cluster through Ray Client; ``'HOST:PORT'``: its GCS.
    actors : int, optional
        Renderer actors; default one per GPU when the cluster has GPUs, else one per CPU.
    num_cpus : int, optional
        CPUs of a local runtime this engine starts (default the machine's).
    backend : {'auto', 'egl', 'osmesa'}
    """

    def __init__(self, address=None, *, actors=None, num_cpus=None, backend="auto"):
        if actors is not None and not (isinstance(actors, int) and actors >= 1):
            raise ValueError(f"actors must be a positive integer, got {actors!r}")
        self.address = address
        self.actors = actors
        self.num_cpus = num_cpus
        self.backend = backend
        self._plan = None

    def describe(self):
        where = self.address or "a local Ray runtime"
        if self._plan is None:
            return f"Ray ({where})"
        n, options = self._plan
        share = f"{options['num_gpus']:g} GPU" if "num_gpus" in options else f"{options['num_cpus']:g} CPU"
        return f"{n} Ray actor{'s' if n != 1 else ''} on {where} ({share} each)"

    def _connect(self):
        """Connect (or start a local runtime); True when this engine must shut it down."""
        if ray.is_initialized():
            return False
        options = {"include_dashboard": False, "logging_level": logging.WARNING}
        if self.address is None:
            options["num_cpus"] = self.num_cpus or os.cpu_count() or 1
        if self.address is not None:
            _check_reachable(self.address)
        try:
            ray.init(address=self.address, **options)
        except ConnectionError as error:
            raise ClusterError(f"--ray {self.address}: cannot connect to a Ray cluster ({error})") from None
        return True

    def _actor_plan(self, n_tasks):
        resources = ray.cluster_resources()
        gpus, cpus = resources.get("GPU", 0.0), resources.get("CPU", 1.0)
        n = self.actors or (int(gpus) if gpus >= 1 else max(1, int(cpus)))
        n = max(1, min(n, n_tasks))
        # Shares small enough that every actor can be placed: an actor Ray cannot place would
        # hold its jobs for ever.
        options = {"num_cpus": min(1.0, cpus / n)}
        if gpus >= 1:
            options["num_gpus"] = min(1.0, gpus / n)
        return n, options

    def run(self, tasks, *, outdir, staging, progress, finished):
        """Run every task; the interface of :meth:`talkinghead.batch.pool.LocalPool.run`."""
        if not tasks:
            return
        owned = self._connect()
        actors = []
        completed = False
        try:
            self._plan = n, options = self._actor_plan(len(tasks))
            actor_class = ray.remote(max_restarts=-1, max_task_retries=0, concurrency_groups={"poll": 1})(_RenderActor)
            actors = [actor_class.options(**options).remote(self.backend) for _ in range(n)]
            self._loop(tasks, actors, Path(outdir), progress, finished)
            completed = True
        finally:
            for actor in actors:
                if completed:  # idle actors free their GL objects; busy ones (an error) just go
                    try:
                        ray.get(actor.close.remote(), timeout=10)
                    except (RayError, TimeoutError):
                        pass  # it is being killed anyway
                ray.kill(actor)
            if owned:
                ray.shutdown()

    def _loop(self, tasks, actors, outdir, progress, finished):
        dispatcher = Dispatcher(tasks)
        packages = {}
        running = {}  # ObjectRef of a render -> (actor index, task)
        idle = list(range(len(actors)))
        keys = [None] * len(actors)
        polled = time.monotonic()
        while not dispatcher.finished:
            while idle and dispatcher.has_pending:
                i = idle[0]
                task = dispatcher.next_for(keys[i])
                keys[i] = task.renderer_key
                try:
                    remote = self._remote(task, packages, outdir)
                except OSError as error:
                    dispatcher.done(task)
                    finished(task, Outcome(ok=False, error=describe_error(error)))
                    continue
                running[actors[i].render.remote(remote)] = (i, task)
                idle.pop(0)
            ready, _ = ray.wait(list(running), num_returns=1, timeout=POLL_INTERVAL)
            for ref in ready:
                i, task = running.pop(ref)
                idle.append(i)
                self._collect(ref, task, dispatcher, outdir, finished)
            if time.monotonic() - polled >= POLL_INTERVAL:
                self._poll(actors, running, progress)
                polled = time.monotonic()

    @staticmethod
    def _remote(task, packages, outdir):
        job = task.job
        if task.digest not in packages:
            packages[task.digest] = [ray.put(Path(job.package).read_bytes())]
        return RemoteTask(
            task=task, package=packages[task.digest],
            source=None if job.driver == "text" else Path(job.source).read_bytes(),
            audio=None if job.audio is None else Path(job.audio).read_bytes(), outdir=str(outdir),
        )

    @staticmethod
    def _collect(ref, task, dispatcher, outdir, finished):
        try:
            outcome, files = ray.get(ref)
        except RayActorError as error:  # died, or unreachable while Ray restarts it
            if dispatcher.lost(task) is None:
                finished(task, died_outcome(task, f"Ray actor died ({type(error).__name__})"))
            return
        dispatcher.done(task)
        try:
            for name, data in files.items():
                target = outdir / name
                target.parent.mkdir(parents=True, exist_ok=True)
                with atomic_path(target) as tmp:
                    tmp.write_bytes(data)
        except OSError as error:
            outcome = Outcome(ok=False, seconds=outcome.seconds, error=describe_error(error))
        finished(task, outcome)

    @staticmethod
    def _poll(actors, running, progress):
        polls = {actors[i].progress.remote(): task for i, task in running.values()}
        if not polls:
            return
        ready, _ = ray.wait(list(polls), num_returns=len(polls), timeout=1.0)
        for ref in ready:
            try:
                pid, current = ray.get(ref)
            except RayError:
                continue  # the actor died: its render reports that
            task = polls[ref]
            if current is not None and current[0] == task.job.output and current[2]:
                progress(task, pid, current[1], current[2])
