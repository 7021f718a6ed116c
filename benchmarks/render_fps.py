"""Frames per second of the runtime renderer vs pyrender and vs a bare moderngl loop.

All three render the same mesh at the same size with 4x MSAA and read the image back to numpy,
in one process, timed in interleaved blocks (ours, bare, pyrender, ours, ...) so that the
ratios share the machine's load:

- ours: ``runtime.renderer.Renderer.render(alpha, out=...)`` -- GPU articulation, exact
  normals, textures blended per frame, a new alpha every frame;
- pyrender, the way a user would do it: every frame articulate on the CPU
  (``package.articulate``), build a new ``trimesh.Trimesh`` -> ``pyrender.Mesh.from_trimesh``
  with the texture (trimesh computes the normals), swap it into the scene and render with an
  EGL ``OffscreenRenderer`` (which multisamples 4x). ``--pyrender-texture blended`` also blends
  the textures on the CPU each frame, as a user must to show the same colours;
- bare moderngl: one static vertex buffer (positions, normals, uv), one texture, the same
  framebuffers and back-face culling, draw + resolve + read: the floor any moderngl renderer
  pays for this mesh and size (no articulation, no blending, Lambert only).

Usage::

    python benchmarks/render_fps.py --frames 60 --sizes 512 1024

llvmpipe rasterises with ``LP_NUM_THREADS`` threads (default: one per CPU). The benchmark
never sets it; run e.g. ``LP_NUM_THREADS=1 python benchmarks/render_fps.py`` to compare.
Targets: ours/pyrender >= 4 and ours/bare >= 0.8 at 512 and 1024.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
from _common import load_package, machine_line

from runtime.geometry import model
from runtime.renderer import Renderer


def create_parser():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=40, help="timed frames per renderer and size (default 40)")
    parser.add_argument("--warmup", type=int, default=3, help="untimed frames first, each renderer (default 3)")
    parser.add_argument("--rounds", type=int, default=5,
                        help="timed blocks per renderer, interleaved ours/bare/pyrender (default 5)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[512, 1024], help="square image sizes (default 512 1024)")
    parser.add_argument("--texture-size", type=int, default=1024, help="phantom texture size (default 1024)")
    parser.add_argument("--pyrender-texture", choices=("static", "blended"), default="static",
                        help="pyrender gets the first texture (static, default) or a CPU blend per frame")
    parser.add_argument("--seed", type=int, default=0)
    return parser


def random_track(n_frames, n_params, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-2.0, 2.0, size=(n_frames, n_params))


def setup_ours(package, size):
    renderer = Renderer(package, size=(size, size), samples=4, backend="egl")
    out = np.empty((size, size, 3), dtype=np.uint8)
    print(f"  {size}: ours blends textures {renderer.texture_blending}")
    return (lambda alpha: renderer.render(alpha, out=out)), renderer.release, renderer.camera


def setup_bare_moderngl(package, size, camera):
    """A minimal moderngl loop: static VBO, one texture, 4x MSAA, resolve, read back."""
    import moderngl

    ctx = moderngl.create_context(standalone=True, backend="egl", require=330)
    with ctx:
        vertices = package.mean.astype(np.float64)
        normals = model.vertex_normals(vertices, package.faces)
        data = np.hstack([vertices, normals, package.uv]).astype(np.float32)
        prog = ctx.program(
            vertex_shader="""#version 330 core
            uniform mat4 mvp; in vec3 in_p; in vec3 in_n; in vec2 in_uv; out vec3 n; out vec2 uv;
            void main() { n = in_n; uv = in_uv; gl_Position = mvp * vec4(in_p, 1.0); }""",
            fragment_shader="""#version 330 core
            uniform sampler2D tex; in vec3 n; in vec2 uv; out vec4 c;
            void main() { float l = max(dot(normalize(n), vec3(0.0, 0.0, 1.0)), 0.0);
                          c = vec4(texture(tex, vec2(uv.x, 1.0 - uv.y)).rgb * (0.3 + 0.7 * l), 1.0); }""",
        )
        vbo = ctx.buffer(data.tobytes())
        ibo = ctx.buffer(package.faces.astype(np.int32).tobytes())
        vao = ctx.vertex_array(prog, [(vbo, "3f 3f 2f", "in_p", "in_n", "in_uv")], index_buffer=ibo, index_element_size=4)
        image = _uint8_texture(package)
        tex = ctx.texture(image.shape[1::-1], image.shape[2], np.ascontiguousarray(image).tobytes())
        tex.build_mipmaps()
        mvp = camera.projection_matrix(1.0) @ camera.view_matrix()
        prog["mvp"].write(mvp.T.astype(np.float32).tobytes())
        msaa = ctx.simple_framebuffer((size, size), components=3, samples=4)
        resolved = ctx.simple_framebuffer((size, size), components=3)
    out = np.empty((size, size, 3), dtype=np.uint8)

    def render_one(alpha):
        with ctx:
            msaa.use()
            msaa.clear()
            ctx.enable_only(moderngl.DEPTH_TEST | moderngl.CULL_FACE)  # as ours and pyrender
            tex.use(0)
            vao.render()
            ctx.copy_framebuffer(resolved, msaa)
            resolved.read_into(out, components=3)

    return render_one, ctx.release


def _uint8_texture(package):
    if package.textures is None:
        return np.full((4, 4, 3), 200, dtype=np.uint8)
    image = package.textures.images[0]
    if image.dtype != np.uint8:
        image = np.round(np.clip(image.astype(np.float32), 0, 1) * 255).astype(np.uint8)
    return image[..., :3]


def setup_pyrender(package, size, camera, texture_mode):
    # pyrender picks its platform from this variable at import time (the benchmark is a
    # script: the runtime itself never reads environment variables).
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import pyrender
    import trimesh
    from PIL import Image

    scene = pyrender.Scene(bg_color=(0, 0, 0, 1), ambient_light=(0.3, 0.3, 0.3))
    pose = np.linalg.inv(camera.view_matrix())
    scene.add(pyrender.PerspectiveCamera(yfov=np.radians(camera.fov_y), znear=camera.near,
                                         zfar=camera.far, aspectRatio=1.0), pose=pose)
    scene.add(pyrender.DirectionalLight(intensity=3.0), pose=pose)
    renderer = pyrender.OffscreenRenderer(size, size)  # 4x MSAA, read back to numpy
    static_image = Image.fromarray(_uint8_texture(package))
    textures = package.textures
    state = {"node": None}

    def render_one(alpha):
        vertices = package.articulate(alpha)
        if texture_mode == "blended" and textures is not None:
            weights = model.texture_weights(textures.weights, alpha, textures.mode)
            blended = model.blend_textures(textures.images, weights)[..., :3]
            image = Image.fromarray(np.round(blended * 255).astype(np.uint8))
        else:
            image = static_image
        visual = trimesh.visual.TextureVisuals(uv=package.uv, image=image)
        mesh = trimesh.Trimesh(vertices, package.faces, visual=visual, process=False)
        node = scene.add(pyrender.Mesh.from_trimesh(mesh))
        if state["node"] is not None:
            scene.remove_node(state["node"])
        state["node"] = node
        colour, _ = renderer.render(scene)
        return colour

    return render_one, renderer.delete


def measure(runners, track, warmup, rounds):
    """Frames/s of each runner, timed in interleaved blocks so load changes hit all alike."""
    for render_one in runners.values():
        for alpha in track[:warmup]:
            render_one(alpha)
    timed = track[warmup:]
    blocks = np.array_split(np.arange(len(timed)), rounds)
    seconds = dict.fromkeys(runners, 0.0)
    cpu = dict.fromkeys(runners, 0.0)
    for block in blocks:
        for name, render_one in runners.items():
            start, start_cpu = time.perf_counter(), time.process_time()
            for i in block:
                render_one(timed[i])
            seconds[name] += time.perf_counter() - start
            cpu[name] += time.process_time() - start_cpu
    fps = {name: len(timed) / seconds[name] for name in runners}
    # CPU seconds of the whole process (all llvmpipe threads) per frame: less sensitive to
    # other processes on a shared machine than wall time.
    cpu_ms = {name: 1000.0 * cpu[name] / len(timed) for name in runners}
    return fps, cpu_ms


def main(argv=None):
    args = create_parser().parse_args(argv)
    print(machine_line() + " (before the run)")
    package, source = load_package(args.seed, args.texture_size)
    n_textures = 0 if package.textures is None else package.textures.images.shape[0]
    mode = "none" if package.textures is None else package.textures.mode
    print(f"mesh: {source}: {package.n_vertices} vertices, {len(package.faces)} faces, "
          f"{package.n_parameters} parameters, {n_textures} textures ({mode})")
    track = random_track(args.warmup + args.frames, package.n_parameters, args.seed)
    rows = []
    for size in args.sizes:
        ours, close_ours, camera = setup_ours(package, size)
        bare, close_bare = setup_bare_moderngl(package, size, camera)
        py, close_py = setup_pyrender(package, size, camera, args.pyrender_texture)
        try:
            fps, cpu_ms = measure({"ours": ours, "bare": bare, "pyrender": py}, track, args.warmup, args.rounds)
        finally:
            close_py()
            close_bare()
            close_ours()
        rows.append((size, fps["ours"], fps["bare"], fps["pyrender"], cpu_ms["ours"], cpu_ms["bare"], cpu_ms["pyrender"]))
    print(machine_line() + " (after the run)")
    print(f"{args.frames} frames each in {args.rounds} interleaved blocks, 4x MSAA, read back to "
          f"numpy; pyrender texture: {args.pyrender_texture}")
    print("frames/s (wall clock)                                       | CPU ms/frame (all threads)")
    print(f"{'size':>6} {'ours':>7} {'bare':>7} {'pyrender':>9} {'ours/pyrender':>14} {'ours/bare':>10} |"
          f" {'ours':>6} {'bare':>6} {'pyrender':>8} {'py/ours':>8} {'bare/ours':>9}")
    for size, ours, bare, py, c_ours, c_bare, c_py in rows:
        print(f"{size:>6} {ours:>7.1f} {bare:>7.1f} {py:>9.1f} {ours / py:>14.2f} {ours / bare:>10.2f} |"
              f" {c_ours:>6.1f} {c_bare:>6.1f} {c_py:>8.1f} {c_py / c_ours:>8.2f} {c_bare / c_ours:>9.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
