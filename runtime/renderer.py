"""Real-time renderer: GPU articulation, exact deforming normals and texture blending (moderngl).

M, A, the normal polynomial (:mod:`runtime.normals`) and the K textures are uploaded once; per
frame only alpha (P floats), the normal polynomial's monomials of alpha and the K texture
weights go to the GPU. A frame is three passes:

1. articulation (transform feedback, ``articulation_feedback.vert``): each vertex once,
   ``P(alpha) = M + sum_k alpha_k A_k`` (Eq. 4; M and A are vertex attributes) and the exact
   area-weighted normal, into a vertex buffer;
2. texture blend (``blend_quad.frag``, ``per_texel`` only): ``sum_k w_k T_k`` with
   ``runtime.model.texture_weights``, at texture resolution, into an RGBA8 albedo texture;
3. draw (``head.vert`` / ``head.frag``): that buffer and that texture, key light + ambient,
   MSAA, then resolve and read back into preallocated memory.

Passes 1 and 2 are skipped when alpha (resp. the weights) did not change since the last frame.
With ``per_fragment`` blending the triangles are drawn in up to three groups (see
:meth:`Renderer._classify_faces`): where every layer's texture footprint equals layer 0's (or
only layer 0 is non-zero) one sample of layer 0 times a weight sum gives the blend exactly, so
only the triangles whose footprint really differs between layers pay for K samples. On
llvmpipe the fragment shader's texture samples are the largest cost of a frame.

Output is deterministic for a given backend, size and input. ``render`` returns image row 0 at
the top (OpenGL's row 0 is the bottom: the rows are flipped once on the CPU while copying out
of the read-back buffer, so :meth:`Renderer.draw` into a host framebuffer and
:meth:`Renderer.render` rasterise exactly the same geometry).

moderngl is imported lazily (inside the constructor), so ``import runtime`` stays light.
"""

from __future__ import annotations

import contextlib
import dataclasses
import re
from importlib import resources

import numpy as np

from runtime import model
from runtime.camera import Camera, articulation_bounds, preset_camera
from runtime.normals import n_normal_terms, normal_coefficients, quadratic_pairs
from runtime.platforms import get_platform

#: Colour of an untextured package (K = 0), linear RGB in [0, 1].
SKIN_COLOUR = (0.85, 0.66, 0.56)
#: Key light direction in view space (toward the light): above, left of and in front of the
#: camera.
LIGHT_DIRECTION = (-0.35, 0.45, 0.82)
AMBIENT = 0.3
SPECULAR = 0.08
SHININESS = 32.0  # a power of two: the shader raises to it by repeated squaring
_SHININESS_SQUARINGS = int(round(np.log2(SHININESS)))
if 2.0 ** _SHININESS_SQUARINGS != SHININESS:
    raise ValueError(f"SHININESS must be a power of two, got {SHININESS}")

# Texels per row of the normal-coefficient texture (a power of two: the shader splits an index
# with a mask and a shift). GL 3.3 guarantees 1024 as the largest texture side; the
# constructor checks the row count against the driver's actual limit.
_NORMAL_TEXTURE_SHIFT = 10
_NORMAL_TEXTURE_WIDTH = 1 << _NORMAL_TEXTURE_SHIFT

# Side of the albedo tiles the per_texel blend pass re-blends (texels).
_BLEND_TILE = 32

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
        ``[:, 0]`` = M, ``[:, 1 + k]`` = A_k (the articulation pass's vertex attributes),
        ``[:, 1 + P:]`` the T normal coefficients of
        :func:`runtime.normals.normal_coefficients` (its coefficient texture; layout documented
        in ``shaders/articulation.glsl``).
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


def _layer_masks(images):
    """Texels where some layer differs from layer 0, and where some layer but 0 is non-zero.

    Parameters
    ----------
    images : (K, H, W, C) array

    Returns
    -------
    differs, nonzero : (H, W) bool arrays
        Computed one layer at a time, so the temporaries are one layer's size rather than a
        second copy of the texture stack.
    """
    _, h, w, _ = images.shape
    differs = np.zeros((h, w), dtype=bool)
    nonzero = np.zeros((h, w), dtype=bool)
    for layer in images[1:]:
        differs |= np.any(layer != images[0], axis=2)
        nonzero |= np.any(layer != 0, axis=2)
    return differs, nonzero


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
        texture has texels), or K mipmapped samples in each fragment (``per_fragment``; only
        on triangles whose texture footprint differs between layers, the others take one).
        ``auto`` picks per_fragment when the image has fewer than half as many pixels as a
        texture has texels (measured on llvmpipe; both give the same colours up to filtering
        and 8-bit rounding).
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
        n_terms = n_normal_terms(n_params)
        if stride != 1 + n_params + n_terms:
            raise RuntimeError("model data layout does not match shaders/articulation.glsl")
        max_attributes = int(ctx.info["GL_MAX_VERTEX_ATTRIBS"])
        if 1 + n_params > max_attributes:
            raise ValueError(
                f"package has {n_params} parameters: the articulation pass reads M and each A_k as a "
                f"vertex attribute, at most GL_MAX_VERTEX_ATTRIBS = {max_attributes} on this driver"
            )
        rows = -(-n_vertices * n_terms // _NORMAL_TEXTURE_WIDTH)
        max_size = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
        if rows > max_size:
            raise ValueError(
                f"package too large for this driver: {n_vertices} vertices need a "
                f"{_NORMAL_TEXTURE_WIDTH}x{rows} normal-coefficient texture, GL_MAX_TEXTURE_SIZE is {max_size}"
            )
        # RGBA32F (the fourth channel unused): llvmpipe fetches aligned 16-byte texels faster.
        flat = np.zeros((rows * _NORMAL_TEXTURE_WIDTH, 4), dtype=np.float32)
        flat[: n_vertices * n_terms, :3] = data[:, 1 + n_params:].reshape(-1, 3)
        self._normal_texture = self._keep(ctx.texture((_NORMAL_TEXTURE_WIDTH, rows), 4, flat.tobytes(), dtype="f4"))
        # texelFetch only; NEAREST also keeps the texture complete without mipmaps.
        self._normal_texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
        # (V, 1 + P) interleaved vec3 attributes: in_mean, in_basis_0, ...
        self._basis_buffer = self._keep(ctx.buffer(np.ascontiguousarray(data[:, : 1 + n_params]).tobytes()))
        self._n_vertices = n_vertices
        # Monomials of the normal polynomial: [1, alpha_k, alpha_k alpha_l for k <= l].
        pairs = np.array(quadratic_pairs(n_params), dtype=np.intp).reshape(-1, 2)
        self._pair_k, self._pair_l = pairs[:, 0], pairs[:, 1]
        self._monomials = np.zeros(n_terms, dtype=np.float32)
        self._monomials[0] = 1.0

        textures = package.textures
        self.texture_mode = "none" if textures is None else textures.mode
        self._texture_weight_matrix = None if textures is None else np.asarray(textures.weights, dtype=np.float64)
        n_textures = 0 if textures is None else int(np.asarray(textures.images).shape[0])
        self.n_textures = n_textures
        basis_names = [f"in_basis_{k}" for k in range(n_params)]
        defines = {
            "N_PARAMS": n_params,
            "N_PARAMS_ARRAY": max(n_params, 1),
            "N_NORMAL_TERMS": n_terms,
            "NORMAL_TEXTURE_SHIFT": _NORMAL_TEXTURE_SHIFT,
            "BASIS_ATTRIBUTES": " ".join(f"in vec3 {name};" for name in basis_names),
            "BASIS_SUM": " + ".join(f"u_alpha[{k}] * {name}" for k, name in enumerate(basis_names)) or "vec3(0.0)",
            "N_TEXTURES": n_textures,
            "N_TEXTURES_ARRAY": max(n_textures, 1),
            "BLEND_PER_FRAGMENT": int(self.texture_blending == "per_fragment"),
            "SINGLE_LAYER": 0,
            "SHININESS_SQUARINGS": _SHININESS_SQUARINGS,
        }
        self._program = self._keep(ctx.program(
            vertex_shader=shader_source("head.vert", defines),
            fragment_shader=shader_source("head.frag", defines),
        ))
        # per_fragment blending: a second head program for the triangles whose texture
        # footprint is the same in every layer (one sample instead of K, see _classify_faces).
        self._single_program = None
        if self.texture_blending == "per_fragment":
            self._single_program = self._keep(ctx.program(
                vertex_shader=shader_source("head.vert", defines),
                fragment_shader=shader_source("head.frag", {**defines, "SINGLE_LAYER": 1}),
            ))
        self._feedback_program = self._keep(ctx.program(
            vertex_shader=shader_source("articulation_feedback.vert", defines),
            varyings=["out_position", "out_normal"],
        ))
        self._texture_array = None
        self._blend_program = None
        if n_textures:
            self._upload_textures(ctx, textures, defines)
        _set_uniform(self._feedback_program, "u_normal_terms", 0)
        for prog in filter(None, (self._program, self._single_program)):
            _set_uniform(prog, "u_albedo", 2)
            _set_uniform(prog, "u_textures", 1)
            _set_uniform(prog, "u_skin_colour", SKIN_COLOUR)
            _set_uniform(prog, "u_light_direction", tuple(np.asarray(LIGHT_DIRECTION) / np.linalg.norm(LIGHT_DIRECTION)))
            _set_uniform(prog, "u_ambient", AMBIENT)
            _set_uniform(prog, "u_specular", SPECULAR)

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
        self._single_vao = None
        if self._single_program is not None:
            self._single_vao = self._keep(ctx.vertex_array(
                self._single_program, content, index_buffer=self._index_buffer, index_element_size=4,
            ))
        self._faces = np.ascontiguousarray(package.faces, dtype=np.int32)
        self._face_uv = np.asarray(package.uv, dtype=np.float64)[self._faces]  # (F, 3, 2)
        self._rest_positions = np.asarray(package.mean, dtype=np.float64)
        self._n_indices = int(self._faces.size)
        self._view_cache = {}  # (camera, framebuffer size) -> _ViewState
        self._current_groups = None  # the _ViewState whose face order the index buffer holds
        feedback_content = [(self._basis_buffer, " ".join(["3f"] * (1 + n_params)), "in_mean", *basis_names)]
        self._feedback_vao = self._keep(ctx.vertex_array(self._feedback_program, feedback_content))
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

        # Passed to moderngl as the array itself (buffer protocol): no bytes copy on the way.
        images = np.ascontiguousarray(textures.images)
        k, h, w, c = images.shape
        dtype = "f1" if images.dtype == np.uint8 else "f2"
        # Image row y goes to texel row y (row 0, the top, first): no copy to flip; the head
        # samples (u, 1 - v).
        self._texture_array = self._keep(ctx.texture_array((w, h, k), c, images, dtype=dtype))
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
        if self.texture_blending == "per_fragment":
            # Where each layer differs from layer 0 (any channel), and where a layer other than
            # layer 0 is non-zero: summed-area tables, so that _classify_faces can ask whether
            # a texel rectangle holds any such texel in O(1).
            differs, nonzero = _layer_masks(images)
            self._difference_tables = (_summed_area(differs), _summed_area(nonzero))
        self._blended_weights = None  # weights the albedo texture currently holds
        self._tile_vao = None
        if self.texture_blending == "per_texel":
            self._upload_tiles(ctx, images, defines)

    def _upload_tiles(self, ctx, images, defines):
        """Tiles of the albedo texture that a change of weights can change (per_texel).

        A tile whose texels are equal in every layer holds ``clamp(sum_k w_k * T_0)``; one where
        only layer 0 is non-zero holds ``clamp(w_0 * T_0)``. While those two sums stay as they
        were at the last full blend (the weight sum is 1 in 'convex' mode), re-blending only
        the other tiles gives the full blend (the blend pass is per texel: no filtering
        crosses a tile edge).
        """
        _, h, w, _ = images.shape
        tile = _BLEND_TILE
        rows, cols = -(-h // tile), -(-w // tile)

        def per_tile(mask):
            padded = np.zeros((rows * tile, cols * tile), bool)
            padded[:h, :w] = mask
            return padded.reshape(rows, tile, cols, tile).any(axis=(1, 3))

        differs, nonzero = (per_tile(mask) for mask in _layer_masks(images))
        same, zero = ~differs, ~nonzero
        dirty = ~same & ~zero
        self._tiles_need_sum = bool(np.any(same & ~zero))  # hold sum_k w_k * T_0
        self._tiles_need_first = bool(np.any(zero & ~same))  # hold w_0 * T_0
        row, col = np.nonzero(dirty)
        self._n_dirty_tiles = len(row)
        if self._n_dirty_tiles == 0 or self._n_dirty_tiles == rows * cols:
            return  # nothing to gain over the full pass
        program = self._keep(ctx.program(
            vertex_shader=shader_source("blend_tiles.vert", defines),
            fragment_shader=shader_source("blend_quad.frag", defines),
        ))
        _set_uniform(program, "u_textures", 1)
        _set_uniform(program, "u_size", (float(w), float(h)))
        _set_uniform(program, "u_tile", float(tile))
        tiles = self._keep(ctx.buffer(np.stack([col, row], axis=1).astype(np.int32).tobytes()))
        self._tile_program = program
        self._tile_vao = self._keep(ctx.vertex_array(program, [(tiles, "2i/i", "in_tile")]))

    def _update_textures(self, vector):
        """Texture weights at alpha for the head: a uniform, or the albedo texture re-blended."""
        if self.texture_blending == "per_fragment":
            weights = model.texture_weights(self._texture_weight_matrix, vector, self.texture_mode)
            self._weight_bytes[:] = weights
            _write_uniform(self._program, "u_texture_weights", self._weight_bytes)
            self._layer_weights = (float(weights.sum()), float(weights[0]))
        else:
            self._update_albedo(vector)

    def _update_albedo(self, vector, force=False):
        """Blend the textures at alpha into the albedo texture, unless it already holds them."""
        import moderngl

        weights = model.texture_weights(self._texture_weight_matrix, vector, self.texture_mode)
        previous = self._blended_weights
        if not force and previous is not None and np.array_equal(weights, previous):
            return
        self._weight_bytes[:] = weights
        self._blend_fbo.use()
        self.ctx.enable_only(moderngl.NOTHING)
        self._texture_array.use(location=1)
        # Only the tiles that differ between layers, while the sums the others hold are
        # unchanged (to float32 rounding of the uniforms: 1e-6 of a texel value).
        partial = (not force and previous is not None and self._tile_vao is not None
                   and not (self._tiles_need_sum and abs(weights.sum() - self._full_sums[0]) > 1e-6)
                   and not (self._tiles_need_first and abs(weights[0] - self._full_sums[1]) > 1e-6))
        if partial:
            _write_uniform(self._tile_program, "u_texture_weights", self._weight_bytes)
            self._tile_vao.render(moderngl.TRIANGLES, vertices=6, instances=self._n_dirty_tiles)
        else:
            _write_uniform(self._blend_program, "u_texture_weights", self._weight_bytes)
            self._blend_vao.render(moderngl.TRIANGLES, vertices=3)
            self._full_sums = (float(weights.sum()), float(weights[0]))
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
        n_params = self.n_parameters
        self._alpha_bytes[:n_params] = vector
        monomials = self._monomials
        monomials[1 : 1 + n_params] = vector
        monomials[1 + n_params :] = vector[self._pair_k] * vector[self._pair_l]
        _write_uniform(self._feedback_program, "u_alpha", self._alpha_bytes)
        _write_uniform(self._feedback_program, "u_monomials", monomials)
        self._normal_texture.use(location=0)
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
        view = self._view_state(framebuffer.size)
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
        if view.groups is None:
            self._program["u_view"].write(view.view)
            self._program["u_projection"].write(view.projection)
            self._vao.render(moderngl.TRIANGLES, vertices=self._n_indices)
            return
        n_same, n_zero, n_blend = view.groups
        single = self._single_program
        single["u_view"].write(view.view)
        single["u_projection"].write(view.projection)
        weight_sum, first_weight = self._layer_weights
        # Indices: [same-as-layer-0 faces | only-layer-0-non-zero faces | the rest], 3 each.
        for count, first, weight in ((n_same, 0, weight_sum), (n_zero, n_same, first_weight)):
            if count:
                _set_uniform(single, "u_layer_weight", weight)
                self._single_vao.render(moderngl.TRIANGLES, vertices=3 * count, first=3 * first)
        if n_blend:
            self._program["u_view"].write(view.view)
            self._program["u_projection"].write(view.projection)
            self._vao.render(moderngl.TRIANGLES, vertices=3 * n_blend, first=3 * (n_same + n_zero))

    def _view_state(self, size):
        """Matrices (and per_fragment face groups) for the camera and a target size, cached."""
        key = (self.camera, tuple(size))
        state = self._view_cache.get(key)
        if state is None:
            width, height = size
            camera = self.camera
            view = camera.view_matrix()
            projection = camera.projection_matrix(width / height)
            groups = indices = None
            if self._single_program is not None:
                indices, groups = self._classify_faces(projection @ view, size)
            if len(self._view_cache) >= 8:  # a host drawing into many sizes: keep it bounded
                self._view_cache.clear()
            # moderngl uniforms take column-major data: the transpose of the row-major matrix.
            state = _ViewState(view=view.T.astype(np.float32).tobytes(),
                               projection=projection.T.astype(np.float32).tobytes(), groups=groups,
                               indices=indices)
            self._view_cache[key] = state
            self._current_groups = None
        if state.groups is not None and self._current_groups is not state:
            self._index_buffer.write(state.indices)
            self._current_groups = state
        return state

    def _classify_faces(self, view_projection, size):
        """Order the faces by how many texture layers their footprint needs (per_fragment).

        A triangle whose texture footprint, at every mip level it can be sampled at, holds
        the same texels in every layer is drawn with one sample of layer 0 times the sum of
        the weights; one where only layer 0 is non-zero with one sample times w_0; both equal
        ``sum_k w_k T_k`` there exactly (up to float rounding). The rest sample all K layers.

        The footprint is the triangle's UV box padded by what filtering can reach: at mip
        level L a bilinear sample reads level-0 texels up to 2^(L+1) away, plus up to a pixel
        of extrapolation at partly covered pixels. L is bounded by the triangle's texels per
        pixel rho at the rest shape, seen by this camera at this size (GL's LOD is log2 rho),
        with one level of margin for articulation and perspective; triangles seen edge-on
        (rho unbounded) always take K samples.

        Parameters
        ----------
        view_projection : (4, 4) float array
        size : (int, int)
            Target (width, height), pixels.

        Returns
        -------
        indices : bytes
            The faces' int32 indices in draw order.
        groups : (int, int, int)
            Face counts: same as layer 0, only layer 0 non-zero, K samples.
        """
        width, height = size
        tex_w, tex_h = self._texture_size
        faces = self._faces
        # Rest-shape corners in pixels.
        homogeneous = np.c_[self._rest_positions, np.ones(len(self._rest_positions))] @ view_projection.T
        w = homogeneous[:, 3]
        safe_w = np.where(w > 1e-9, w, 1.0)
        pixels = np.stack([(homogeneous[:, 0] / safe_w + 1.0) * 0.5 * width,
                           (homogeneous[:, 1] / safe_w + 1.0) * 0.5 * height], axis=1)[faces]  # (F, 3, 2)
        texels = self._face_uv * (tex_w, tex_h)  # (F, 3, 2); v runs opposite to rows: same lengths
        s1, s2 = pixels[:, 1] - pixels[:, 0], pixels[:, 2] - pixels[:, 0]
        t1, t2 = texels[:, 1] - texels[:, 0], texels[:, 2] - texels[:, 0]
        det = s1[:, 0] * s2[:, 1] - s1[:, 1] * s2[:, 0]
        area = np.abs(det)
        # J = T S^-1 (texels per pixel), S = [s1 s2], T = [t1 t2]; its columns are the
        # derivatives along x and y. S^-1 = [[s2y, -s2x], [-s1y, s1x]] / det.
        with np.errstate(divide="ignore", invalid="ignore"):
            d_dx = (t1 * s2[:, 1:2] - t2 * s1[:, 1:2]) / det[:, None]
            d_dy = (-t1 * s2[:, 0:1] + t2 * s1[:, 0:1]) / det[:, None]
            rho = np.maximum(np.linalg.norm(d_dx, axis=1), np.linalg.norm(d_dy, axis=1))
        in_front = np.all(w[faces] > 1e-9, axis=1)
        bounded = in_front & (area > 1e-6) & np.isfinite(rho)
        rho = np.where(bounded, rho, 1.0)
        level = np.ceil(np.log2(np.maximum(rho, 1.0))) + 1.0
        pad = 2.0 ** (level + 1.0) + 2.0 * rho + 1.0
        # Texel rectangles (columns, rows), inclusive; row = (1 - v) * H.
        x = texels[:, :, 0]
        y = tex_h - texels[:, :, 1]
        x0 = np.clip(np.floor(x.min(axis=1) - pad), 0, tex_w - 1).astype(np.intp)
        x1 = np.clip(np.floor(x.max(axis=1) + pad), 0, tex_w - 1).astype(np.intp)
        y0 = np.clip(np.floor(y.min(axis=1) - pad), 0, tex_h - 1).astype(np.intp)
        y1 = np.clip(np.floor(y.max(axis=1) + pad), 0, tex_h - 1).astype(np.intp)
        differs, nonzero = (_rectangle_count(table, x0, x1, y0, y1) > 0 for table in self._difference_tables)
        same = bounded & ~differs
        zero = bounded & ~same & ~nonzero
        blend = ~(same | zero)
        order = np.concatenate([np.flatnonzero(same), np.flatnonzero(zero), np.flatnonzero(blend)])
        groups = (int(same.sum()), int(zero.sum()), int(blend.sum()))
        return faces[order].tobytes(), groups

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


def _summed_area(mask):
    """(H + 1, W + 1) int32 summed-area table of a (H, W) bool mask (row/column 0 are zero).

    int32 holds any count up to 2**31 texels, and halves the table against int64.
    """
    table = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), dtype=np.int32)
    np.cumsum(mask, axis=0, dtype=np.int32, out=table[1:, 1:])
    np.cumsum(table[1:, 1:], axis=1, out=table[1:, 1:])
    return table


def _rectangle_count(table, x0, x1, y0, y1):
    """Set texels in the inclusive rectangles [x0, x1] x [y0, y1] (arrays) of a summed-area table."""
    return table[y1 + 1, x1 + 1] - table[y0, x1 + 1] - table[y1 + 1, x0] + table[y0, x0]


@dataclasses.dataclass(frozen=True)
class _ViewState:
    """What a (camera, target size) pair needs per frame, computed once."""

    view: bytes  # u_view, column-major float32
    projection: bytes  # u_projection
    groups: tuple | None  # per_fragment face counts (see Renderer._classify_faces)
    indices: bytes | None  # the faces in that order


class _NullContext:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
