"""Real-time renderer: GPU articulation, exact deforming normals and texture blending (moderngl).

M, A, the normal polynomial (:mod:`runtime.normals`) and the K textures are uploaded once; per
frame only alpha (P floats) and the K texture weights go to the GPU. A frame is three passes:

1. articulation (transform feedback, ``articulation_feedback.vert``): each vertex once,
   ``P(alpha) = M + sum_k alpha_k A_k`` (Eq. 4) and the exact area-weighted normal, into a
   vertex buffer;
2. texture blend (``blend_quad.frag``): ``sum_k w_k T_k`` with ``runtime.model.texture_weights``,
   at texture resolution, into a mipmapped RGBA8 albedo texture;
3. draw (``head.vert`` / ``head.frag``): that buffer and that texture, key light + ambient,
   MSAA, then resolve and read back.

Passes 1 and 2 are skipped when alpha (resp. the weights) did not change since the last frame.
Blending once per frame at texture resolution costs less than K filtered samples per fragment
(and per MSAA sample) on llvmpipe, and it gives a single texture that mipmaps properly.

Output is deterministic for a given backend, size and input. ``render`` returns image row 0 at
the top (OpenGL's row 0 is the bottom: the rows are flipped once on the CPU while copying out
of the read-back buffer, so :meth:`Renderer.draw` into a host framebuffer and
:meth:`Renderer.render` rasterise exactly the same geometry).

moderngl is imported lazily (inside the constructor), so ``import runtime`` stays light.
"""

from __future__ import annotations

import contextlib
import re
from importlib import resources

import numpy as np

from runtime import model
from runtime.camera import Camera, articulation_bounds, preset_camera
from runtime.normals import n_normal_terms, normal_coefficients
from runtime.platforms import get_platform

#: Colour of an untextured package (K = 0), linear RGB in [0, 1].
SKIN_COLOUR = (0.85, 0.66, 0.56)
#: Key light direction in view space (toward the light): above, left of and in front of the
#: camera.
LIGHT_DIRECTION = (-0.35, 0.45, 0.82)
AMBIENT = 0.3
SPECULAR = 0.08
SHININESS = 32.0

# Texels per row of the model texture. GL 3.3 guarantees 1024 as the largest texture side;
# the constructor checks the row count against the driver's actual limit.
_MODEL_TEXTURE_WIDTH = 1024

_INCLUDE = re.compile(r'^#include "([\w.]+)"\s*$', re.MULTILINE)


def shader_source(name, defines=None):
    """GLSL source of ``runtime/shaders/<name>`` with its includes expanded.

    Parameters
    ----------
    name : str
        File name, e.g. ``'head.vert'``.
    defines : dict, optional
        ``NAME -> value`` written as ``#define`` lines after ``#version 330 core``.

    Returns
    -------
    str
    """
    shaders = resources.files("runtime") / "shaders"

    def expand(match):
        return (shaders / match.group(1)).read_text()

    body = _INCLUDE.sub(expand, (shaders / name).read_text())
    header = ["#version 330 core"] + [f"#define {k} {v}" for k, v in (defines or {}).items()]
    return "\n".join(header) + "\n" + body


def model_texture_data(mean, basis, faces):
    """Per-vertex data the vertex shader fetches: M, A and the normal polynomial.

    Parameters
    ----------
    mean : (V, 3) float array
    basis : (P, V, 3) float array
    faces : (F, 3) int array

    Returns
    -------
    (V, 1 + P + T, 3) float32 array
        ``[:, 0]`` = M, ``[:, 1 + k]`` = A_k, ``[:, 1 + P:]`` the T normal coefficients of
        :func:`runtime.normals.normal_coefficients` (layout documented in
        ``shaders/articulation.glsl``).
    """
    mean = np.asarray(mean, dtype=np.float64)
    basis = np.asarray(basis, dtype=np.float64)
    coefficients = normal_coefficients(mean, basis, faces)
    return np.concatenate([mean[:, None], basis.transpose(1, 0, 2), coefficients], axis=1).astype(np.float32)


def _check_package(package):
    """Shapes and values the renderer relies on; raises ValueError naming the field."""
    mean = np.asarray(package.mean)
    basis = np.asarray(package.basis)
    faces = np.asarray(package.faces)
    uv = np.asarray(package.uv)
    if mean.ndim != 2 or mean.shape[1] != 3 or mean.shape[0] == 0:
        raise ValueError(f"package.mean must be (V, 3) with V > 0, got {mean.shape}")
    n_vertices = mean.shape[0]
    if basis.ndim != 3 or basis.shape[1:] != mean.shape:
        raise ValueError(f"package.basis must be (P, {n_vertices}, 3), got {basis.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] == 0 or faces.dtype.kind not in "iu":
        raise ValueError(f"package.faces must be (F, 3) integers with F > 0, got {faces.shape} {faces.dtype}")
    if faces.min() < 0 or faces.max() >= n_vertices:
        raise ValueError(
            f"package.faces index out of range: expected 0..{n_vertices - 1}, found {faces.min()}..{faces.max()}"
        )
    if uv.shape != (n_vertices, 2):
        raise ValueError(f"package.uv must be ({n_vertices}, 2), got {uv.shape}")
    for name, array in (("mean", mean), ("basis", basis), ("uv", uv)):
        if not np.all(np.isfinite(array)):
            raise ValueError(f"package.{name} contains NaN or inf")
    textures = package.textures
    if textures is not None:
        images = np.asarray(textures.images)
        weights = np.asarray(textures.weights)
        if images.ndim != 4 or images.shape[0] == 0 or images.shape[3] not in (3, 4):
            raise ValueError(f"package.textures.images must be (K, H, W, 3|4) with K > 0, got {images.shape}")
        if images.dtype not in (np.uint8, np.float16):
            raise ValueError(f"package.textures.images must be uint8 or float16, got {images.dtype}")
        if weights.shape != (images.shape[0], basis.shape[0] + 1):
            raise ValueError(
                f"package.textures.weights must be ({images.shape[0]}, {basis.shape[0] + 1}), got {weights.shape}"
            )
        if not np.all(np.isfinite(weights)):
            raise ValueError("package.textures.weights contains NaN or inf")
        if textures.mode not in ("linear", "convex"):
            raise ValueError(f"package.textures.mode must be 'linear' or 'convex', got {textures.mode!r}")


#: Choices of Renderer's ``texture_blending``.
TEXTURE_BLENDING = ("auto", "per_texel", "per_fragment")


def _resolve_blending(choice, textures, n_pixels):
    if textures is None:
        return "none"
    if choice != "auto":
        return choice
    _, height, width, _ = np.asarray(textures.images).shape
    return "per_fragment" if 2 * n_pixels < width * height else "per_texel"


def _set_uniform(program, name, value):
    # The GLSL linker drops unused uniforms (e.g. alpha when P = 0); setting one is a no-op.
    if name in program:
        program[name].value = value


def _write_uniform(program, name, data):
    if name in program:
        program[name].write(data)


def _colour(value, name):
    rgba = tuple(float(x) for x in value)
    if len(rgba) not in (3, 4) or not all(0.0 <= x <= 1.0 for x in rgba):
        raise ValueError(f"{name} must be 3 or 4 floats in [0, 1], got {value!r}")
    return rgba


class Renderer:
    """Render a conformation package at any alpha, headless or into a host's framebuffer.

    Parameters
    ----------
    package : runtime.package.ConformationPackage
        Read once; later changes to its arrays are not seen.
    size : (int, int)
        (width, height) of :meth:`render`'s image, pixels.
    camera : {'front', 'three_quarter', 'profile'} or Camera
        A preset is fitted to the mean shape and every mode at +-2 SD (see
        :func:`runtime.camera.preset_camera`).
    samples : int
        MSAA samples of the offscreen framebuffer (0 or 1: no multisampling).
    background : (3,) or (4,) float in [0, 1], optional
        Colour behind the head (default black). Four values give RGBA output with that alpha.
    transparent : bool
        RGBA output, background (0, 0, 0, 0): edge pixels carry premultiplied (associated)
        colour, as resolving MSAA over a zero background gives. Exclusive with ``background``.
    texture_blending : {'auto', 'per_texel', 'per_fragment'}
        Where the K textures are blended: once per frame at texture resolution into one
        albedo texture (``per_texel``; mipmapped only when the image has fewer pixels than the
        texture has texels), or K mipmapped samples in each fragment (``per_fragment``). ``auto`` picks per_fragment when the image has fewer than half as
        many pixels as a texture has texels (measured on llvmpipe; both give the same colours
        up to filtering and 8-bit rounding).
    cull_back_faces : bool
        Skip triangles facing away from the camera (default). Turn off for meshes with holes
        one can look into (the shader lights back faces with the flipped normal).
    backend : {'egl', 'osmesa', 'auto'}
        Headless backend when the renderer makes its own context (see
        :func:`runtime.platforms.get_platform`).
    context : moderngl.Context, optional
        A host application's context; then ``backend`` is ignored and the context is neither
        made current nor released by the renderer (it must be current when the renderer is
        used).
    framebuffer : moderngl.Framebuffer, optional
        Default target of :meth:`draw` (the host's); :meth:`render` always uses the
        renderer's own offscreen framebuffer.

    Notes
    -----
    Use as a context manager or call :meth:`release`; GL objects are never freed in
    ``__del__``.
    """

    def __init__(self, package, *, size=(512, 512), camera="front", samples=4, background=None,
                 transparent=False, cull_back_faces=True, texture_blending="auto", backend="auto",
                 context=None, framebuffer=None):
        _check_package(package)
        width, height = (int(s) for s in size)
        if width <= 0 or height <= 0:
            raise ValueError(f"size must be two positive integers (width, height), got {size!r}")
        if transparent and background is not None:
            raise ValueError("background and transparent=True are exclusive")
        rgba = (0.0, 0.0, 0.0, 0.0) if transparent else _colour(background or (0.0, 0.0, 0.0), "background")
        self.size = (width, height)
        self.cull_back_faces = bool(cull_back_faces)
        if texture_blending not in TEXTURE_BLENDING:
            raise ValueError(f"texture_blending must be one of {TEXTURE_BLENDING}, got {texture_blending!r}")
        self.texture_blending = _resolve_blending(texture_blending, package.textures, width * height)
        self.components = len(rgba)
        self.background = rgba if len(rgba) == 4 else rgba + (1.0,)
        self.parameter_names = tuple(package.parameter_names)
        self.n_parameters = int(np.asarray(package.basis).shape[0])
        bounds = articulation_bounds(package.mean, package.basis)
        if isinstance(camera, str):
            camera = preset_camera(camera, bounds, aspect=width / height)
        elif not isinstance(camera, Camera):
            raise ValueError(f"camera must be a preset name or a Camera, got {camera!r}")
        self.camera = camera
        self.bounds = bounds

        self._platform = None
        self._owns_context = context is None
        self._objects = []
        self._depth_fbo = None  # made on the first render_depth()
        self._released = False
        if context is None:
            self._platform = get_platform(backend)
            context = self._platform.create_context()
        self.ctx = context
        self._host_framebuffer = framebuffer
        try:
            with self._current():
                self._samples = self._check_samples(samples)
                self._upload(package)
                self._build_framebuffers()
        except BaseException:
            self.release()
            raise

    # ----------------------------------------------------------------------------------------
    # Set-up

    def _current(self):
        """Make our own context current for a block (a host's context is left alone)."""
        if self._owns_context:
            return self.ctx
        return _NullContext()

    @contextlib.contextmanager
    def _bound_restored(self):
        """Our context current, and the framebuffer bound before the block bound again after."""
        with self._current():
            previous = self.ctx.fbo
            try:
                yield
            finally:
                (previous or self._null_fbo).use()

    def _check_samples(self, samples):
        samples = int(samples)
        if samples < 0 or samples > self.ctx.max_samples:
            raise ValueError(f"samples must be in 0..{self.ctx.max_samples} on this driver, got {samples}")
        return 0 if samples == 1 else samples

    def _keep(self, obj):
        self._objects.append(obj)
        return obj

    def _upload(self, package):
        import moderngl

        ctx = self.ctx
        n_params = self.n_parameters
        data = model_texture_data(package.mean, package.basis, package.faces)
        n_vertices, stride, _ = data.shape
        rows = -(-n_vertices * stride // _MODEL_TEXTURE_WIDTH)
        max_size = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
        if rows > max_size:
            raise ValueError(
                f"package too large for this driver: {n_vertices} vertices need a "
                f"{_MODEL_TEXTURE_WIDTH}x{rows} model texture, GL_MAX_TEXTURE_SIZE is {max_size}"
            )
        flat = np.zeros((rows * _MODEL_TEXTURE_WIDTH, 3), dtype=np.float32)
        flat[: n_vertices * stride] = data.reshape(-1, 3)
        self._model_texture = self._keep(ctx.texture((_MODEL_TEXTURE_WIDTH, rows), 3, flat.tobytes(), dtype="f4"))
        # texelFetch only; NEAREST also keeps the texture complete without mipmaps.
        self._model_texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._n_vertices = n_vertices

        textures = package.textures
        self.texture_mode = "none" if textures is None else textures.mode
        self._texture_weight_matrix = None if textures is None else np.asarray(textures.weights, dtype=np.float64)
        n_textures = 0 if textures is None else int(np.asarray(textures.images).shape[0])
        self.n_textures = n_textures
        defines = {
            "N_PARAMS": n_params,
            "N_PARAMS_ARRAY": max(n_params, 1),
            "MODEL_STRIDE": stride,
            "N_TEXTURES": n_textures,
            "N_TEXTURES_ARRAY": max(n_textures, 1),
            "BLEND_PER_FRAGMENT": int(self.texture_blending == "per_fragment"),
        }
        if stride != 1 + n_params + n_normal_terms(n_params):
            raise RuntimeError("model texture layout does not match shaders/articulation.glsl")
        self._program = self._keep(ctx.program(
            vertex_shader=shader_source("head.vert", defines),
            fragment_shader=shader_source("head.frag", defines),
        ))
        self._feedback_program = self._keep(ctx.program(
            vertex_shader=shader_source("articulation_feedback.vert", defines),
            varyings=["out_position", "out_normal"],
        ))
        self._texture_array = None
        self._blend_program = None
        if n_textures:
            self._upload_textures(ctx, textures, defines)
        for program in (self._program, self._feedback_program):
            _set_uniform(program, "u_model", 0)
            _set_uniform(program, "u_model_width", _MODEL_TEXTURE_WIDTH)
        _set_uniform(self._program, "u_albedo", 2)
        _set_uniform(self._program, "u_textures", 1)
        _set_uniform(self._program, "u_skin_colour", SKIN_COLOUR)
        prog = self._program
        _set_uniform(prog, "u_light_direction", tuple(np.asarray(LIGHT_DIRECTION) / np.linalg.norm(LIGHT_DIRECTION)))
        _set_uniform(prog, "u_ambient", AMBIENT)
        _set_uniform(prog, "u_specular", SPECULAR)
        _set_uniform(prog, "u_shininess", SHININESS)

        # Per frame the articulation pass writes positions and normals (interleaved 3f 3f) into
        # _deformed; the draw pass reads them with the UVs as ordinary vertex attributes.
        self._deformed = self._keep(ctx.buffer(reserve=n_vertices * 6 * 4))
        self._uv_buffer = self._keep(ctx.buffer(np.ascontiguousarray(package.uv, dtype=np.float32).tobytes()))
        self._index_buffer = self._keep(ctx.buffer(np.ascontiguousarray(package.faces, dtype=np.int32).tobytes()))
        content = [(self._deformed, "3f 3f", "in_position", "in_normal")]
        # Without textures the UVs are unused and the linker drops in_uv.
        if "in_uv" in self._program:
            content.append((self._uv_buffer, "2f", "in_uv"))
        self._vao = self._keep(ctx.vertex_array(
            self._program, content, index_buffer=self._index_buffer, index_element_size=4,
        ))
        self._n_indices = int(np.asarray(package.faces).size)
        self._feedback_vao = self._keep(ctx.vertex_array(self._feedback_program, []))
        self._articulated_alpha = None  # alpha the _deformed buffer currently holds
        self._alpha_bytes = np.zeros(max(n_params, 1), dtype=np.float32)
        self._weight_bytes = np.zeros(max(n_textures, 1), dtype=np.float32)

    def _upload_textures(self, ctx, textures, defines):
        """The K source textures (uploaded once, mipmapped) and the blended albedo texture.

        ``per_texel`` blending runs once per frame at texture resolution (texelFetch) into an
        RGBA8 albedo texture with mipmaps, which the head samples once per fragment: cheaper
        than K filtered samples per fragment when the image has about as many pixels as the
        texture has texels. The albedo texture also serves :meth:`blended_texture`.
        """
        import moderngl

        images = np.ascontiguousarray(textures.images)
        k, h, w, c = images.shape
        dtype = "f1" if images.dtype == np.uint8 else "f2"
        # Image row y goes to texel row y (row 0, the top, first): no copy to flip; the head
        # samples (u, 1 - v).
        self._texture_array = self._keep(ctx.texture_array((w, h, k), c, images.tobytes(), dtype=dtype))
        self._texture_array.build_mipmaps()
        # Bilinear in the nearest mip level: trilinear costs a sixth of a 512 x 512 frame on
        # llvmpipe (K layers per fragment) for no visible gain on a face.
        self._texture_array.filter = (moderngl.LINEAR_MIPMAP_NEAREST, moderngl.LINEAR)
        self._texture_array.repeat_x = False
        self._texture_array.repeat_y = False
        self._blend_program = self._keep(ctx.program(
            vertex_shader=shader_source("blend_quad.vert", defines),
            fragment_shader=shader_source("blend_quad.frag", defines),
        ))
        _set_uniform(self._blend_program, "u_textures", 1)
        _set_uniform(self._blend_program, "u_size", (float(w), float(h)))
        self._blend_vao = self._keep(ctx.vertex_array(self._blend_program, []))
        self._albedo = self._keep(ctx.texture((w, h), 4))
        # Mipmaps only where the image minifies the texture (fewer pixels than texels): building
        # them costs as much as a third of a 1024 x 1024 frame on llvmpipe, and bilinear
        # filtering is enough at about one texel per pixel.
        width, height = self.size
        self._albedo_mipmaps = width * height < w * h
        self._albedo.filter = ((moderngl.LINEAR_MIPMAP_LINEAR if self._albedo_mipmaps else moderngl.LINEAR),
                               moderngl.LINEAR)
        self._albedo.repeat_x = False
        self._albedo.repeat_y = False
        self._blend_fbo = self._keep(ctx.framebuffer([self._albedo]))
        self._texture_size = (w, h)
        self._blended_weights = None  # weights the albedo texture currently holds

    def _update_textures(self, vector):
        """Texture weights at alpha for the head: a uniform, or the albedo texture re-blended."""
        if self.texture_blending == "per_fragment":
            weights = model.texture_weights(self._texture_weight_matrix, vector, self.texture_mode)
            self._weight_bytes[:] = weights
            _write_uniform(self._program, "u_texture_weights", self._weight_bytes.tobytes())
        else:
            self._update_albedo(vector)

    def _update_albedo(self, vector, force=False):
        """Blend the textures at alpha into the albedo texture, unless it already holds them."""
        import moderngl

        weights = model.texture_weights(self._texture_weight_matrix, vector, self.texture_mode)
        if not force and self._blended_weights is not None and np.array_equal(weights, self._blended_weights):
            return
        self._weight_bytes[:] = weights
        _write_uniform(self._blend_program, "u_texture_weights", self._weight_bytes.tobytes())
        self._blend_fbo.use()
        self.ctx.enable_only(moderngl.NOTHING)
        self._texture_array.use(location=1)
        self._blend_vao.render(moderngl.TRIANGLES, vertices=3)
        if self._albedo_mipmaps:
            self._albedo.build_mipmaps()
        self._blended_weights = weights

    def _build_framebuffers(self):
        ctx = self.ctx
        size, components = self.size, self.components
        colour = self._keep(ctx.renderbuffer(size, components, samples=self._samples))
        depth = self._keep(ctx.depth_renderbuffer(size, samples=self._samples))
        self._draw_fbo = self._keep(ctx.framebuffer([colour], depth))
        if self._samples:
            resolved = self._keep(ctx.renderbuffer(size, components))
            self._resolve_fbo = self._keep(ctx.framebuffer([resolved]))
        else:
            self._resolve_fbo = self._draw_fbo
        # Framebuffer 0 (the window's, or none in a standalone context). moderngl re-binds the
        # previously bound framebuffer after creating one, so a released framebuffer must never
        # stay bound: every pass re-binds what was bound before it (see _bound_restored).
        self._null_fbo = ctx.detect_framebuffer(0)
        width, height = size
        # Read-back staging buffer (GL row order); render() flips it into the output.
        self._staging = np.empty((height, width, components), dtype=np.uint8)

    # ----------------------------------------------------------------------------------------
    # Per frame

    def alpha_vector(self, alpha):
        """Validate alpha and return it as a (P,) float64 vector.

        Parameters
        ----------
        alpha : (P,) float array or dict
            SD units; a dict maps parameter names to values (absent names are 0).

        Returns
        -------
        (P,) float64 array
        """
        if isinstance(alpha, dict):
            index = {name: i for i, name in enumerate(self.parameter_names)}
            vector = np.zeros(self.n_parameters)
            for name, value in alpha.items():
                if name not in index:
                    raise ValueError(f"unknown parameter {name!r}; the package has {', '.join(index)}")
                vector[index[name]] = float(value)
        else:
            vector = np.asarray(alpha, dtype=np.float64)
            if vector.shape != (self.n_parameters,):
                raise ValueError(f"alpha must have shape ({self.n_parameters},), got {vector.shape}")
        if not np.all(np.isfinite(vector)):
            raise ValueError(f"alpha contains NaN or inf: {vector}")
        return vector

    def texture_weights(self, alpha):
        """The K texture weights the fragment shader uses at alpha (empty for K = 0)."""
        vector = self.alpha_vector(alpha)
        if self.n_textures == 0:
            return np.zeros(0)
        return model.texture_weights(self._texture_weight_matrix, vector, self.texture_mode)

    def _update_deformed(self, vector):
        """Run the articulation pass at alpha, unless _deformed already holds it.

        A framebuffer must be bound (rasterisation is discarded, but drawing with none bound in
        a standalone context is GL_INVALID_FRAMEBUFFER_OPERATION).
        """
        import moderngl

        if self._articulated_alpha is not None and np.array_equal(vector, self._articulated_alpha):
            return
        self._alpha_bytes[: self.n_parameters] = vector
        _write_uniform(self._feedback_program, "u_alpha", self._alpha_bytes.tobytes())
        self._model_texture.use(location=0)
        self._feedback_vao.transform(self._deformed, mode=moderngl.POINTS, vertices=self._n_vertices)
        self._articulated_alpha = vector.copy()

    def _bind_textures(self):
        if self.texture_blending == "per_fragment":
            self._texture_array.use(location=1)
        elif self.n_textures:
            self._albedo.use(location=2)

    def _draw_into(self, framebuffer, alpha, clear):
        import moderngl

        self._check_alive()
        ctx = self.ctx
        vector = self.alpha_vector(alpha)
        if self.n_textures:
            self._update_textures(vector)
        framebuffer.use()
        self._update_deformed(vector)
        width, height = framebuffer.size
        camera = self.camera
        # moderngl uniforms take column-major data: write the transpose of the row-major matrix.
        self._program["u_view"].write(camera.view_matrix().T.astype(np.float32).tobytes())
        self._program["u_projection"].write(
            camera.projection_matrix(width / height).T.astype(np.float32).tobytes())
        if clear:
            framebuffer.clear(*self.background, depth=1.0)
        ctx.depth_func = "<"
        ctx.front_face = "ccw"
        if self.cull_back_faces:
            # Halves the triangles llvmpipe sets up and the fragments it shades; right for a
            # closed head (back faces are always hidden), wrong only when looking into an
            # open neck or a mesh hole.
            ctx.enable_only(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
            ctx.cull_face = "back"
        else:
            ctx.enable_only(moderngl.DEPTH_TEST)
        self._bind_textures()
        self._vao.render(moderngl.TRIANGLES, vertices=self._n_indices)

    def draw(self, alpha, *, framebuffer=None, clear=True):
        """Draw the head at alpha into a framebuffer, without read-back.

        Parameters
        ----------
        alpha : (P,) float array or dict
        framebuffer : moderngl.Framebuffer, optional
            Target; defaults to the constructor's ``framebuffer``, else the renderer's own
            multisampled one. The camera's aspect follows the target's size.
        clear : bool
            Clear colour (to ``background``) and depth first.

        Notes
        -----
        Sets the context's enable flags to depth test (and back-face culling, see
        ``cull_back_faces``), ``depth_func '<'``, front face CCW, and binds texture units 0 and 1; the framebuffer bound before the call is bound
        again after it (so the host's binding is left as it was). A host context must be
        current on the calling thread.
        """
        target = framebuffer or self._host_framebuffer or self._draw_fbo
        with self._bound_restored():
            self._draw_into(target, alpha, clear)

    def render(self, alpha, *, out=None):
        """Render the head at alpha and read the image back.

        Parameters
        ----------
        alpha : (P,) float array or dict
            SD units; a dict maps names to values (absent names are 0).
        out : (H, W, C) uint8 array, optional
            C-contiguous destination (no allocation per frame).

        Returns
        -------
        (H, W, 3) or (H, W, 4) uint8 array
            Row 0 is the top of the image. 4 channels when transparent or when the background
            has an alpha.
        """
        self._check_alive()
        width, height = self.size
        shape = (height, width, self.components)
        if out is None:
            out = np.empty(shape, dtype=np.uint8)
        elif out.shape != shape or out.dtype != np.uint8:
            raise ValueError(f"out must be a {shape} uint8 array, got {out.shape} {out.dtype}")
        with self._bound_restored():
            self._draw_into(self._draw_fbo, alpha, clear=True)
            if self._samples:
                self.ctx.copy_framebuffer(self._resolve_fbo, self._draw_fbo)
            self._resolve_fbo.read_into(self._staging, components=self.components, alignment=1)
        # GL's row 0 is the bottom: one flipped copy gives row 0 = top.
        np.copyto(out, self._staging[::-1])
        return out

    def render_depth(self, alpha):
        """Linear depth of the head at alpha, for comparison with an independent renderer.

        Drawn into the renderer's own (multisampled) framebuffer and blitted into a depth
        texture, as glBlitFramebuffer resolves depth: one sample per pixel, no averaging across
        surfaces. That is how pyrender and most tools read depth, so on one driver both see the
        same sample position.

        Returns
        -------
        (H, W) float32 array
            Distance along the camera's viewing axis in mm; ``inf`` where no surface is.
            Row 0 is the top.
        """
        self._check_alive()
        ctx = self.ctx
        with self._bound_restored():
            if self._depth_fbo is None:
                colour = self._keep(ctx.renderbuffer(self.size, 4))
                self._depth_texture = self._keep(ctx.depth_texture(self.size))
                self._depth_fbo = self._keep(ctx.framebuffer([colour], self._depth_texture))
            self._draw_into(self._draw_fbo, alpha, clear=True)
            ctx.copy_framebuffer(self._depth_fbo, self._draw_fbo)
            window = np.frombuffer(self._depth_texture.read(), dtype=np.float32)
        width, height = self.size
        window = window.reshape(height, width)[::-1]
        # Window depth d in [0, 1] -> NDC z = 2d - 1 -> eye-space distance (perspective inverse).
        near, far = self.camera.near, self.camera.far
        z_ndc = 2.0 * window.astype(np.float64) - 1.0
        distance = 2.0 * far * near / ((far + near) - z_ndc * (far - near))
        return np.where(window < 1.0, distance, np.inf).astype(np.float32)

    def articulate(self, alpha):
        """Read back the GPU's articulated positions and normals (transform feedback).

        This is the vertex buffer the draw pass reads (``shaders/articulation.glsl``, run by
        transform feedback once per frame).

        Parameters
        ----------
        alpha : (P,) float array or dict

        Returns
        -------
        positions : (V, 3) float32 array, mm
        normals : (V, 3) float32 array, unit
        """
        self._check_alive()
        vector = self.alpha_vector(alpha)
        with self._bound_restored():
            self._draw_fbo.use()
            self._update_deformed(vector)
            data = np.frombuffer(self._deformed.read(), dtype=np.float32).reshape(self._n_vertices, 2, 3)
        return data[:, 0].copy(), data[:, 1].copy()

    def blended_texture(self, alpha):
        """Read back the albedo texture the head is drawn with at alpha.

        Runs the blend pass (``shaders/blend_quad.frag``) with the blending function the head
        uses (``texture_blend.glsl``: ``blended_texel`` for ``per_texel``, ``blended_sample``
        at texel centres for ``per_fragment``) and returns its output, level 0.

        Parameters
        ----------
        alpha : (P,) float array or dict

        Returns
        -------
        (H, W, 4) float32 array in [0, 1]
            RGBA8 texel values / 255; row 0 is the top, as in the package images. For
            3-channel images the fourth channel is the clipped sum of the weights.

        Raises
        ------
        ValueError
            The package has no textures.
        """
        self._check_alive()
        if self.n_textures == 0:
            raise ValueError("the package has no textures to blend")
        vector = self.alpha_vector(alpha)
        width, height = self._texture_size
        with self._bound_restored():
            self._update_albedo(vector, force=True)
            data = np.frombuffer(self._albedo.read(), dtype=np.uint8)
        # Texel row y holds image row y (see blend_quad.frag): no flip.
        return data.reshape(height, width, 4).astype(np.float32) / 255.0

    # ----------------------------------------------------------------------------------------
    # Lifetime

    def _check_alive(self):
        if self._released:
            raise RuntimeError("this Renderer has been released")

    def release(self):
        """Free every GL object (and the context, if the renderer created it). Idempotent."""
        if self._released:
            return
        self._released = True
        if self.ctx is not None:
            with self._current():
                for obj in reversed(self._objects):
                    obj.release()
            self._objects.clear()
            if self._owns_context:
                self._platform.release(self.ctx)
        self.ctx = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.release()


class _NullContext:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
