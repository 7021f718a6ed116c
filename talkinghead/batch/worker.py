"""The worker side of a batch, the same in a pool process and in a Ray actor.

A :class:`WorkerState` owns one OpenGL context for its whole life, a cache of loaded packages
and a few renderers on that context, so a job pays neither context creation nor package loading
when an earlier job on the same worker already did. Each job is played by
:func:`talkinghead.playback.play_on`, the path ``talkinghead play`` takes (a ``text`` job is
first spoken as ``talkinghead say`` speaks), into a staging folder; the engine then moves the
files into the output folder.
"""

from __future__ import annotations

import collections
import os
import tempfile
import time
import warnings
from pathlib import Path

from .engine import Outcome

#: Packages kept loaded per worker (a package is tens of MB with its textures).
PACKAGE_CACHE = 8
#: Renderers kept per worker; each holds its package's textures on the GPU.
RENDERER_CACHE = 2
#: Background of batch renders: ``play``'s default, white.
BACKGROUND = (1.0, 1.0, 1.0)


def share_cores(cores):
    """Let Mesa's software rasteriser (llvmpipe) use ``cores`` threads in this worker process.

    llvmpipe starts one thread per core of the machine for every context; workers that share a
    machine would each start that many and contend. A value the user set in ``LP_NUM_THREADS``
    is kept; GPU drivers ignore it. Call before the worker's context exists.
    """
    os.environ.setdefault("LP_NUM_THREADS", str(max(1, int(cores))))


def describe_error(error):
    """One line for the summary: the CLI's message for user errors, the type too for bugs."""
    from ..cli import one_line
    from ..errors import is_user_error

    text = one_line(error)
    return text if is_user_error(error) else f"{type(error).__name__}: {text}"


def job_error(job, error):
    """:func:`describe_error` in the words of a jobs file: the job's line and field, batch's advice.

    The renderers and eSpeak NG speak of the CLI's options (``--voice``, ``--max-frames``); in a
    batch the same values come from a line of the jobs file, and batch has no ``--max-frames``.
    """
    from runtime.limits import FrameLimitError
    from speech.errors import TextError, VoiceError

    text = describe_error(error)
    if isinstance(error, FrameLimitError):
        text = text.replace("(--max-frames raises it)", "(a batch job's limit: lower its fps or split the job)")
        return f"{job.where}: fps {job.fps:g}: {text}"
    if isinstance(error, VoiceError):
        return f"{job.where}: {text.replace('--voice ', 'voice ').replace('--rate', 'rate')}"
    if isinstance(error, TextError) and job.driver == "text":
        return f"{job.where}: text: {text}"
    return text


def _driver(job, package, mouth, scratch):
    """What a job plays: ``(track, duration or None, audio path or None)``.

    Files are read as ``play`` reads them; ``text`` is spoken by eSpeak NG as ``say`` does (lip
    contacts on ``mouth()``, the package with mouth feature points), its speech written into
    ``scratch`` as the video's audio.
    """
    from ..inputs import phones_track, playable_on, read_play_input

    if job.driver != "text":
        track, duration = read_play_input(
            job.source, package=package, fps=job.fps, phonemes=job.driver == "phonemes", audio=job.audio
        )
        return track, duration, job.audio
    from speech.audio import write_wav
    from speech.espeak import synthesise

    synthesis = synthesise(job.source, voice=job.voice, rate=job.rate)
    track = playable_on(phones_track(synthesis.phones, package, mouth(), job.fps), package)
    if not job.is_video:
        return track, synthesis.duration, None
    audio = scratch / "speech.wav"
    write_wav(audio, synthesis.samples, synthesis.sample_rate)
    return track, synthesis.duration, audio


class _Cache:
    """A small least-recently-used map; ``on_evict(value)`` frees what falls out."""

    def __init__(self, size, on_evict=None):
        self.size = size
        self.on_evict = on_evict
        self._items = collections.OrderedDict()

    def get(self, key, make):
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]
        value = make()
        self._items[key] = value
        while len(self._items) > self.size:
            _, old = self._items.popitem(last=False)
            if self.on_evict is not None:
                self.on_evict(old)
        return value

    def clear(self):
        while self._items:
            _, old = self._items.popitem(last=False)
            if self.on_evict is not None:
                self.on_evict(old)


class WorkerState:
    """One worker's GL context, packages and renderers.

    Parameters
    ----------
    backend : {'auto', 'egl', 'osmesa'}
        Headless OpenGL backend of the worker's context.

    Notes
    -----
    The context is created by the first job, on the thread that renders (EGL and OSMesa
    contexts are current per thread), and stays for the worker's life; :meth:`close` frees it.
    """

    def __init__(self, *, backend="auto"):
        self.backend = backend
        self._platform = self._ctx = None
        self._packages = _Cache(PACKAGE_CACHE)
        self._mouths = _Cache(PACKAGE_CACHE)
        self._renderers = _Cache(RENDERER_CACHE, on_evict=lambda renderer: renderer.release())

    def _context(self):
        if self._ctx is None:
            from runtime.platforms import get_platform

            platform = get_platform(self.backend)
            self._ctx = platform.create_context()
            self._platform = platform
        return self._ctx

    def _package(self, digest, path):
        from runtime.package import load_package

        return self._packages.get(digest, lambda: load_package(path()))

    def _mouth(self, digest, job, package):
        """The package with mouth feature points, for a text job's lip contacts (made once)."""
        from ..inputs import mouth_package

        return self._mouths.get(digest, lambda: mouth_package(package, where=job.package, report=warnings.warn))

    def _renderer(self, task, package):
        from runtime.renderer import Renderer

        job = task.job

        def make():
            return Renderer(
                package, size=job.size, camera=job.camera, view=job.view, zoom=job.zoom, orbit=job.orbit,
                samples=job.samples, background=BACKGROUND,
                backend=self.backend, context=self._ctx,
            )

        return self._renderers.get(task.renderer_key, make)

    def run(self, task, *, stage, outdir, package_path=None, progress=None, renames=None):
        """Render one task into ``stage``.

        Parameters
        ----------
        task : talkinghead.batch.engine.Task
        stage : Path
            Empty folder; the output goes to ``stage / job.output``.
        outdir : Path
            Where the output will go: messages name it instead of ``stage``.
        package_path : callable, optional
            Returns the package file to load when the cache lacks it (default the job's own
            path; a Ray actor materialises the object-store copy).
        progress : callable, optional
            ``progress(done, total)`` after each frame.
        renames : dict, optional
            Local copy -> original path of inputs, for messages (a Ray actor's copies).

        Returns
        -------
        Outcome
            Never raises for a job's failure: the error is in the outcome.
        """
        from ..playback import play_on

        job = task.job
        started = time.perf_counter()
        stage = Path(stage)
        with warnings.catch_warnings(record=True) as caught, tempfile.TemporaryDirectory() as scratch:
            warnings.simplefilter("always")
            try:
                package = self._package(task.digest, package_path or (lambda: job.package))
                track, duration, audio = _driver(job, package, lambda: self._mouth(task.digest, job, package),
                                                 Path(scratch))
                output = stage / job.output
                output.parent.mkdir(parents=True, exist_ok=True)
                with self._context():
                    result = play_on(
                        self._renderer(task, package), package, track, output, fps=job.fps, audio=audio,
                        duration=duration, quiet=True, progress=progress,
                    )
            except Exception as error:  # noqa: BLE001 - one failed job is recorded, the batch goes on
                failure = job_error(job, error)
            else:
                failure = None
        renames = {**(renames or {}), str(stage): str(outdir)}

        def named(text):
            for local, original in renames.items():
                text = text.replace(local, original)
            return text

        seconds = time.perf_counter() - started
        notes = [named(str(w.message)) for w in caught]
        if failure is not None:
            return Outcome(ok=False, seconds=seconds, error=named(failure), warnings=notes)
        files = sorted(p.relative_to(stage).as_posix() for p in stage.rglob("*") if p.is_file())
        return Outcome(ok=True, frames=result.frames, seconds=seconds, warnings=notes, files=files)

    def close(self):
        """Release the renderers and the context."""
        if self._ctx is not None:
            with self._ctx:
                self._renderers.clear()
            self._platform.release(self._ctx)
            self._ctx = self._platform = None
        self._packages.clear()
        self._mouths.clear()
