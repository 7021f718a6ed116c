"""What the GPU benchmark times: our renderer two ways, and a bare moderngl loop two ways.

Each loop is a :class:`Loop`: ``frame(alpha)`` issues one frame, ``finish()`` waits until the
GPU has executed everything issued, ``release()`` frees the GL objects.

- ``ours_render``: ``Renderer.render(alpha, out=...)`` on the renderer's own EGL context: GPU
  articulation, exact normals, the texture blend, MSAA resolve and read-back into numpy.
- ``ours_draw``: ``Renderer.draw(alpha)`` into a framebuffer that a host owns on its own
  context (``Renderer(package, context=..., framebuffer=...)``): no resolve, no read-back.
- ``bare_render`` / ``bare_draw``: the floor any moderngl program pays for this mesh: one
  static vertex buffer (the mean shape, its normals, the UVs), one mipmapped texture of the
  package's texture size, the same framebuffers, depth test and back-face culling, Lambert
  shading; no articulation, no blending. ``bare_render`` resolves and reads back as
  ``ours_render`` does, ``bare_draw`` only draws.

Context switches are the same on both sides: the ``*_render`` loops make their context current
and release it every frame (``Renderer.render`` does so on its own context), the ``*_draw``
loops keep the host context current for a whole block, as a host application does.

The draw loops have no read-back to wait on, so without a limit the driver queues seconds of
frames and a timed block ends long after its clock says. :class:`InFlight` keeps at most
:data:`FRAMES_IN_FLIGHT` frames queued, as a swap chain does: each frame is bracketed by a
``GL_TIME_ELAPSED`` query, and before a new frame is issued the query of the frame that many
frames back is read, which waits for that frame. Those queries also give each drawn frame's
GPU time. (A render loop cannot bracket its frame with a query: ``Renderer.render`` makes its
context current and releases it inside the call; its read-back waits for the GPU anyway.)
"""

from __future__ import annotations

import contextlib
import time

import numpy as np

from runtime.geometry import model
from runtime.renderer import Renderer

#: Frames a draw loop may have queued on the GPU (a swap chain's depth).
FRAMES_IN_FLIGHT = 3

BARE_VERTEX = """#version 330 core
uniform mat4 u_mvp;
in vec3 in_position; in vec3 in_normal; in vec2 in_uv;
out vec3 v_normal; out vec2 v_uv;
void main() { v_normal = in_normal; v_uv = in_uv; gl_Position = u_mvp * vec4(in_position, 1.0); }
"""
BARE_FRAGMENT = """#version 330 core
uniform sampler2D u_texture;
in vec3 v_normal; in vec2 v_uv;
out vec4 colour;
void main() {
    float lambert = max(dot(normalize(v_normal), vec3(0.0, 0.0, 1.0)), 0.0);
    colour = vec4(texture(u_texture, vec2(v_uv.x, 1.0 - v_uv.y)).rgb * (0.3 + 0.7 * lambert), 1.0);
}
"""


def create_context():
    """A standalone EGL context (OpenGL 3.3 core) on the device glcontext is told to use."""
    import moderngl

    return moderngl.create_context(standalone=True, backend="egl", require=330)


def host_framebuffer(ctx, size, samples):
    """A colour + depth framebuffer of ``size`` with ``samples`` MSAA samples (0: none).

    Returns
    -------
    framebuffer : moderngl.Framebuffer
    attachments : tuple of moderngl.Renderbuffer
        To release after the framebuffer.
    """
    colour = ctx.renderbuffer(size, 3, samples=samples)
    depth = ctx.depth_renderbuffer(size, samples=samples)
    return ctx.framebuffer([colour], depth), (colour, depth)


def first_texture_uint8(package):
    """(H, W, 3) uint8: the package's first texture (T0 or key 0), or a 4 x 4 grey."""
    if package.textures is None:
        return np.full((4, 4, 3), 200, np.uint8)
    image = np.asarray(package.textures.images[0])[..., :3]
    if image.dtype != np.uint8:
        image = np.round(np.clip(image.astype(np.float32), 0.0, 1.0) * 255.0).astype(np.uint8)
    return np.ascontiguousarray(image)


class InFlight:
    """At most ``depth`` frames queued on the GPU, and each frame's GPU time (see module doc).

    Parameters
    ----------
    ctx : moderngl.Context
        Must be current whenever :meth:`frame` or :meth:`drain` runs.
    depth : int
    """

    def __init__(self, ctx, depth=FRAMES_IN_FLIGHT):
        self.queries = [ctx.query(time=True) for _ in range(depth)]  # freed with the context
        self.pending = []  # queries of the frames issued and not yet read, oldest first
        self.gpu_ms = []

    def frame(self):
        """Context bracketing one frame's GL commands; first waits for the oldest frame if full."""
        if len(self.pending) == len(self.queries):
            self.gpu_ms.append(self.pending.pop(0).elapsed / 1e6)
        free = next(q for q in self.queries if all(q is not p for p in self.pending))
        self.pending.append(free)
        return free

    def drain(self):
        """Wait for every queued frame (reading its GPU time)."""
        while self.pending:
            self.gpu_ms.append(self.pending.pop(0).elapsed / 1e6)


class Loop:
    """One timed loop; see the module docstring for the four kinds."""

    name = ""
    #: The loop's InFlight pacer (draw loops), whose ``gpu_ms`` lists frames' GPU times.
    in_flight = None

    def frame(self, alpha):
        raise NotImplementedError

    def finish(self):
        """Block until the GPU has executed every frame issued so far."""

    def block(self):
        """Context for a block of frames (the draw loops keep their context current)."""
        return contextlib.nullcontext()

    def release(self):
        raise NotImplementedError


class OursRender(Loop):
    name = "ours_render"

    def __init__(self, package, size, samples):
        self.renderer = Renderer(package, size=(size, size), samples=samples, backend="egl")
        self.out = np.empty((size, size, self.renderer.components), np.uint8)

    def frame(self, alpha):
        self.renderer.render(alpha, out=self.out)

    def release(self):
        self.renderer.release()


class OursDraw(Loop):
    name = "ours_draw"

    def __init__(self, package, size, samples):
        self.ctx = create_context()
        try:
            with self.ctx:
                self.fbo, self._attachments = host_framebuffer(self.ctx, (size, size), samples)
                self.renderer = Renderer(package, size=(size, size), samples=samples, context=self.ctx,
                                         framebuffer=self.fbo)
                self.in_flight = InFlight(self.ctx)
        except BaseException:
            self.ctx.release()
            raise

    def block(self):
        return self.ctx

    def frame(self, alpha):
        with self.in_flight.frame():
            self.renderer.draw(alpha)

    def finish(self):
        self.in_flight.drain()
        self.ctx.finish()

    def release(self):
        with self.ctx:
            self.renderer.release()
            self.fbo.release()
            for attachment in self._attachments:
                attachment.release()
        self.ctx.release()


class Bare(Loop):
    """The bare moderngl loop; ``read_back`` selects bare_render (True) or bare_draw."""

    def __init__(self, package, size, samples, camera, *, read_back):
        import moderngl

        self.name = "bare_render" if read_back else "bare_draw"
        self.read_back = read_back
        self.samples = samples
        self.ctx = ctx = create_context()
        self._objects = []
        try:
            with ctx:
                self._upload(ctx, package, size, samples, camera)
        except BaseException:
            ctx.release()
            raise
        self.out = np.empty((size, size, 3), np.uint8)
        self._flags = moderngl.DEPTH_TEST | moderngl.CULL_FACE

    def _upload(self, ctx, package, size, samples, camera):
        keep = self._objects.append
        mean = np.asarray(package.mean, np.float64)
        normals = model.vertex_normals(mean, package.faces)
        data = np.hstack([mean, normals, np.asarray(package.uv, np.float64)]).astype(np.float32)
        self.program = ctx.program(vertex_shader=BARE_VERTEX, fragment_shader=BARE_FRAGMENT)
        keep(self.program)
        vbo = ctx.buffer(data.tobytes())
        ibo = ctx.buffer(np.ascontiguousarray(package.faces, np.int32).tobytes())
        keep(vbo)
        keep(ibo)
        self.vao = ctx.vertex_array(self.program, [(vbo, "3f 3f 2f", "in_position", "in_normal", "in_uv")],
                                    index_buffer=ibo, index_element_size=4)
        keep(self.vao)
        image = first_texture_uint8(package)
        self.texture = ctx.texture(image.shape[1::-1], 3, image)
        self.texture.build_mipmaps()
        keep(self.texture)
        # The same matrices as the renderer's camera; moderngl takes column-major data.
        mvp = camera.projection_matrix(1.0) @ camera.view_matrix()
        self.program["u_mvp"].write(mvp.T.astype(np.float32).tobytes())
        self.program["u_texture"].value = 0
        self.fbo, attachments = host_framebuffer(ctx, (size, size), samples)
        self._objects.extend(attachments)
        keep(self.fbo)
        self.resolved = self.fbo
        if samples:
            self.resolved, attachments = host_framebuffer(ctx, (size, size), 0)
            self._objects.extend(attachments)
            keep(self.resolved)
        if not self.read_back:
            self.in_flight = InFlight(ctx)

    def block(self):
        # bare_render makes its context current every frame, as Renderer.render does.
        return contextlib.nullcontext() if self.read_back else self.ctx

    def _draw(self):
        ctx = self.ctx
        self.fbo.use()
        self.fbo.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
        ctx.enable_only(self._flags)
        ctx.cull_face = "back"
        self.texture.use(0)
        self.vao.render()

    def frame(self, alpha):
        if self.read_back:
            with self.ctx:
                self._draw()
                if self.samples:
                    self.ctx.copy_framebuffer(self.resolved, self.fbo)
                self.resolved.read_into(self.out, components=3, alignment=1)
        else:
            with self.in_flight.frame():
                self._draw()

    def finish(self):
        if self.in_flight is not None:
            self.in_flight.drain()
            self.ctx.finish()

    def release(self):
        with self.ctx:
            for obj in reversed(self._objects):
                obj.release()
        self.ctx.release()


def make_loops(package, size, samples):
    """The four loops for one package, size and sample count, in timing order."""
    loops = []
    try:
        ours = OursRender(package, size, samples)
        loops.append(ours)
        loops.append(OursDraw(package, size, samples))
        camera = ours.renderer.camera
        loops.append(Bare(package, size, samples, camera, read_back=True))
        loops.append(Bare(package, size, samples, camera, read_back=False))
    except BaseException:
        for loop in loops:
            loop.release()
        raise
    return loops


class Track:
    """A new random alpha for every frame (so no pass is skipped as unchanged), seeded.

    Parameters
    ----------
    n_parameters : int
    seed : int
    length : int
        Distinct alphas before the track repeats (odd, so a cycle of loops does not realign).
    """

    def __init__(self, n_parameters, seed, length=997):
        rng = np.random.default_rng(seed)
        self.alphas = rng.uniform(-2.0, 2.0, size=(length, n_parameters))
        self.index = 0

    def next(self):
        """The next (P,) alpha, SD units."""
        alpha = self.alphas[self.index % len(self.alphas)]
        self.index += 1
        return alpha


def timed_block(loop, track, *, seconds, min_frames):
    """Run ``loop`` for at least ``seconds`` and ``min_frames`` frames.

    The clock stops after ``finish()``, so frames still queued are waited for.

    Returns
    -------
    frames : int
    seconds, cpu_seconds : float
        Wall-clock time, and CPU time of the whole process (every thread: Python's and the
        driver's) over the block.
    """
    with loop.block():
        frames = 0
        start, start_cpu = time.perf_counter(), time.process_time()
        while frames < min_frames or time.perf_counter() - start < seconds:
            loop.frame(track.next())
            frames += 1
        loop.finish()
        elapsed, cpu = time.perf_counter() - start, time.process_time() - start_cpu
    return frames, elapsed, cpu


def measure(loops, track, *, warmup, rounds, seconds, min_frames):
    """Frames per second of each loop, timed in interleaved blocks, and median GPU ms.

    Parameters
    ----------
    loops : list of Loop
    track : Track
    warmup : int
        Untimed frames of each loop first (shader compilation, first uploads).
    rounds : int
        Blocks per loop, interleaved (ours_render, ours_draw, bare_render, bare_draw, ...), so
        that a change of machine load hits all loops alike.
    seconds : float
        Timed seconds per loop in all (split over the rounds).
    min_frames : int
        Timed frames per loop at least (split over the rounds, one per block at least).

    Returns
    -------
    dict
        ``name -> {"fps", "frames", "seconds", "cpu_ms"}`` (``cpu_ms``: the process's CPU time
        per frame), plus ``"gpu_ms"`` (the median of the timed frames' GPU times) for the
        draw loops.
    """
    for loop in loops:
        with loop.block():
            for _ in range(warmup):
                loop.frame(track.next())
            loop.finish()
        if loop.in_flight is not None:
            loop.in_flight.gpu_ms.clear()
    totals = {loop.name: np.zeros(3) for loop in loops}  # frames, seconds, CPU seconds
    per_block = max(1, -(-min_frames // rounds))
    for _ in range(rounds):
        for loop in loops:
            totals[loop.name] += timed_block(loop, track, seconds=seconds / rounds, min_frames=per_block)
    results = {}
    for loop in loops:
        frames, elapsed, cpu = totals[loop.name]
        results[loop.name] = {"fps": frames / elapsed, "frames": int(frames), "seconds": float(elapsed),
                              "cpu_ms": 1000.0 * cpu / frames}
        if loop.in_flight is not None:
            results[loop.name]["gpu_ms"] = float(np.median(loop.in_flight.gpu_ms))
    return results
