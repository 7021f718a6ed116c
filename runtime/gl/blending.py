"""The texture-blend strategies: the head's material, one class per way of blending.

Every strategy implements :class:`TextureBlending`: ``update(alpha)`` once per frame before the
target is bound, ``draw(...)`` into the bound target, ``blended_texture(alpha)`` for tests,
``release()``. Each owns the head's programs, vertex arrays and index buffer, because the
blend decides them:

- :class:`Untextured` (K = 0): one program, a plain colour;
- :class:`PerTexelBlending`: a UV-space pass blends ``sum_k w_k T_k`` into an RGBA8 albedo
  texture at texture resolution (only the tiles that can change, see
  :func:`runtime.gl.faces.blend_tiles`), the head samples it once per fragment;
- :class:`PerFragmentBlending`: K mipmapped samples per fragment, only on the triangles whose
  footprint differs between layers (:class:`runtime.gl.faces.FaceClassifier`); the others take
  one sample with a second program.

``resolve_blending`` picks one from the renderer's ``texture_blending`` choice.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from runtime.geometry import model
from runtime.gl.faces import FaceClassifier, blend_tiles
from runtime.gl.glsl import program, set_uniform, write_uniform
from runtime.gl.objects import GLObjects
from runtime.gl.surface import surface_content, surface_program

#: Choices of Renderer's ``texture_blending``.
TEXTURE_BLENDING = ("auto", "per_texel", "per_fragment")

# Side of the albedo tiles the per_texel blend pass re-blends (texels).
BLEND_TILE = 32
# Face orders kept for (camera, pose, size); a host drawing many sizes or a moving head
# re-classifies beyond this.
_MAX_ORDERS = 8


def resolve_blending(choice, textures, n_pixels):
    """'none', 'per_texel' or 'per_fragment' for a choice, the package textures and an image size.

    ``auto`` picks per_fragment when the image has fewer than half as many pixels as a texture
    has texels (measured on llvmpipe).
    """
    if textures is None:
        return "none"
    if choice != "auto":
        return choice
    _, height, width, _ = np.asarray(textures.images).shape
    return "per_fragment" if 2 * n_pixels < width * height else "per_texel"


class TextureBlending(Protocol):
    """The head's material (see the module docstring)."""

    name: str

    def update(self, vector) -> None:
        """Texture weights at alpha: uniforms, or a blend pass (binds its own framebuffer)."""

    def draw(self, model_view, projection, clip_matrix, size) -> None:
        """Draw the head: ``u_model_view``/``u_projection`` bytes, ``projection @ model_view``
        (float64, for per-view decisions) and the target size."""

    def blended_texture(self, vector) -> np.ndarray:
        """(H, W, 4) float32 albedo at alpha as the head's blending function gives it."""

    def release(self) -> None:
        """Free the GL objects (idempotent)."""


def _blend_defines(n_textures, per_fragment):
    return {"N_TEXTURES": n_textures, "N_TEXTURES_ARRAY": max(n_textures, 1),
            "BLEND_PER_FRAGMENT": int(per_fragment), "SINGLE_LAYER": 0}


class _Surface:
    """One head program and its vertex array over the articulated vertices, UVs (a buffer, or
    None for an untextured program) and an index buffer."""

    def __init__(self, ctx, objects, defines, vertices, uv, index):
        self.program = objects.keep(surface_program(ctx, defines))
        self.vao = objects.keep(ctx.vertex_array(self.program, surface_content(self.program, vertices, uv),
                                                 index_buffer=index, index_element_size=4))

    def render(self, model_view, projection, count, first=0):
        import moderngl

        self.program["u_model_view"].write(model_view)
        self.program["u_projection"].write(projection)
        self.vao.render(moderngl.TRIANGLES, vertices=count, first=first)


class Untextured:
    """K = 0: the head in one colour (``SKIN_COLOUR``).

    Parameters
    ----------
    ctx : moderngl.Context
    vertices : moderngl.Buffer
        Articulated ``3f 3f`` positions and normals.
    faces : (F, 3) int array
        Checked.
    """

    name = "none"

    def __init__(self, ctx, vertices, faces):
        self._objects = GLObjects()
        try:
            self._n_indices = int(np.size(faces))
            index = self._objects.keep(ctx.buffer(np.ascontiguousarray(faces, np.int32).tobytes()))
            self._surface = _Surface(ctx, self._objects, _blend_defines(0, False), vertices, None, index)
        except BaseException:
            self._objects.release()
            raise

    def update(self, vector):
        pass

    def draw(self, model_view, projection, clip_matrix, size):
        self._surface.render(model_view, projection, self._n_indices)

    def blended_texture(self, vector):
        raise ValueError("the package has no textures to blend")

    def release(self):
        self._objects.release()


class _Textured:
    """What both blending strategies share: the K source textures, the UVs, the weights at alpha."""

    def __init__(self, ctx, uv, faces, textures):
        import moderngl

        self.ctx = ctx
        self._objects = GLObjects()
        self._passes = []  # AlbedoPass objects, released with the strategy
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)
        # Passed to moderngl as the array itself (buffer protocol): no bytes copy on the way.
        self.images = np.ascontiguousarray(textures.images)
        k, h, w, c = self.images.shape
        self.n_textures, self.texture_size = k, (w, h)
        self._weight_matrix = np.asarray(textures.weights, dtype=np.float64)
        self._mode = textures.mode
        self.weight_bytes = np.zeros(max(k, 1), dtype=np.float32)
        keep = self._objects.keep
        try:
            self.uv = keep(ctx.buffer(np.ascontiguousarray(uv, dtype=np.float32).tobytes()))
            self.index = keep(ctx.buffer(self.faces.tobytes()))
            # Image row y goes to texel row y (row 0, the top, first): no copy to flip; the
            # head samples (u, 1 - v).
            dtype = "f1" if self.images.dtype == np.uint8 else "f2"
            self.texture_array = keep(ctx.texture_array((w, h, k), c, self.images, dtype=dtype))
            self.texture_array.build_mipmaps()
            # Bilinear in the nearest mip level: trilinear costs a sixth of a 512 x 512 frame on
            # llvmpipe (K layers per fragment) for no visible gain on a face.
            self.texture_array.filter = (moderngl.LINEAR_MIPMAP_NEAREST, moderngl.LINEAR)
            self.texture_array.repeat_x = False
            self.texture_array.repeat_y = False
        except BaseException:
            self._objects.release()
            raise

    def albedo_pass(self, **options):
        """A new :class:`AlbedoPass` over these textures, owned (and released) by the strategy."""
        albedo = AlbedoPass(self, **options)
        self._passes.append(albedo)
        return albedo

    def weights(self, vector):
        """The K weights at alpha (:func:`runtime.geometry.model.texture_weights`), also as float32 bytes."""
        weights = model.texture_weights(self._weight_matrix, vector, self._mode)
        self.weight_bytes[:] = weights
        return weights

    def release(self):
        while self._passes:
            self._passes.pop().release()
        self._objects.release()


class AlbedoPass:
    """Blends the K textures at texture resolution into an RGBA8 albedo texture.

    Parameters
    ----------
    textured : _Textured
        The source textures and weights (see ``_Textured.albedo_pass``).
    per_fragment : bool
        Blend with the head's per-fragment function (``blended_sample`` at texel centres) so
        that reading this pass back tests that function; else ``blended_texel``.
    mipmaps : bool
        Build the albedo's mipmaps after each blend (where the image minifies the texture).
    tiles : runtime.gl.faces.BlendTiles, optional
        Re-blend only the dirty tiles while the clean tiles' sums are unchanged.
    """

    def __init__(self, textured, *, per_fragment, mipmaps, tiles=None):
        ctx = textured.ctx
        self.ctx, self.textured = ctx, textured
        self._objects = GLObjects()
        try:
            self._build(per_fragment, mipmaps, tiles)
        except BaseException:
            self._objects.release()
            raise
        self._blended = None  # the weights the albedo texture holds
        self._full_sums = None  # (sum w, w_0) at the last full blend

    def _build(self, per_fragment, mipmaps, tiles):
        import moderngl

        ctx, keep = self.ctx, self._objects.keep
        w, h = self.textured.texture_size
        defines = _blend_defines(self.textured.n_textures, per_fragment)
        self._program = keep(program(ctx, "blend_quad.vert", "blend_quad.frag", defines))
        set_uniform(self._program, "u_textures", 1)
        set_uniform(self._program, "u_size", (float(w), float(h)))
        self._vao = keep(ctx.vertex_array(self._program, []))
        self.texture = keep(ctx.texture((w, h), 4))
        # Mipmaps cost as much as a third of a 1024 x 1024 frame on llvmpipe: only where the
        # image minifies the texture; bilinear filtering is enough at about one texel per pixel.
        self.mipmaps = bool(mipmaps)
        self.texture.filter = ((moderngl.LINEAR_MIPMAP_LINEAR if self.mipmaps else moderngl.LINEAR), moderngl.LINEAR)
        self.texture.repeat_x = False
        self.texture.repeat_y = False
        self._fbo = keep(ctx.framebuffer([self.texture]))
        self.tiles = tiles if tiles is not None and tiles.worthwhile else None
        self.tile_vao = None
        self.n_dirty_tiles = 0 if tiles is None else len(tiles.dirty)
        if self.tiles is not None:
            self._tile_program = keep(program(ctx, "blend_tiles.vert", "blend_quad.frag", defines))
            set_uniform(self._tile_program, "u_textures", 1)
            set_uniform(self._tile_program, "u_size", (float(w), float(h)))
            set_uniform(self._tile_program, "u_tile", float(BLEND_TILE))
            buffer = keep(ctx.buffer(self.tiles.dirty.tobytes()))
            self.tile_vao = keep(ctx.vertex_array(self._tile_program, [(buffer, "2i/i", "in_tile")]))

    def update(self, vector, *, force=False):
        """Blend at alpha into :attr:`texture`, unless it already holds those weights."""
        import moderngl

        textured = self.textured
        previous = self._blended
        weights = textured.weights(vector)
        if not force and previous is not None and np.array_equal(weights, previous):
            return
        self._fbo.use()
        self.ctx.enable_only(moderngl.NOTHING)
        textured.texture_array.use(location=1)
        tiles = self.tiles
        # Only the tiles that differ between layers, while the sums the others hold are
        # unchanged (to float32 rounding of the uniforms: 1e-6 of a texel value).
        partial = (not force and previous is not None and tiles is not None
                   and not (tiles.need_sum and abs(weights.sum() - self._full_sums[0]) > 1e-6)
                   and not (tiles.need_first and abs(weights[0] - self._full_sums[1]) > 1e-6))
        if partial:
            write_uniform(self._tile_program, "u_texture_weights", textured.weight_bytes)
            self.tile_vao.render(moderngl.TRIANGLES, vertices=6, instances=len(tiles.dirty))
        else:
            write_uniform(self._program, "u_texture_weights", textured.weight_bytes)
            self._vao.render(moderngl.TRIANGLES, vertices=3)
            self._full_sums = (float(weights.sum()), float(weights[0]))
        if self.mipmaps:
            self.texture.build_mipmaps()
        self._blended = weights

    def read(self):
        """Level 0 as (H, W, 4) float32 in [0, 1]; texel row y holds image row y (no flip)."""
        w, h = self.textured.texture_size
        data = np.frombuffer(self.texture.read(), dtype=np.uint8)
        return data.reshape(h, w, 4).astype(np.float32) / 255.0

    def release(self):
        """Free the pass's GL objects (idempotent)."""
        self._objects.release()


class PerTexelBlending(_Textured):
    """Blend once per frame at texture resolution, sample the albedo once per fragment.

    Parameters
    ----------
    ctx : moderngl.Context
    vertices : moderngl.Buffer
        Articulated ``3f 3f`` positions and normals.
    uv : (V, 2) float array
    faces : (F, 3) int array
    textures : runtime.package.Textures
        Checked.
    n_pixels : int
        Pixels of the renderer's image (mipmaps only when fewer than the texture's texels).
    """

    name = "per_texel"

    def __init__(self, ctx, vertices, uv, faces, textures, n_pixels):
        super().__init__(ctx, uv, faces, textures)
        try:
            w, h = self.texture_size
            self.albedo = self.albedo_pass(per_fragment=False, mipmaps=n_pixels < w * h,
                                           tiles=blend_tiles(self.images, BLEND_TILE))
            self._surface = _Surface(ctx, self._objects, _blend_defines(self.n_textures, False), vertices, self.uv,
                                     self.index)
        except BaseException:
            self.release()
            raise

    def update(self, vector):
        self.albedo.update(vector)

    def draw(self, model_view, projection, clip_matrix, size):
        self.albedo.texture.use(location=2)
        self._surface.render(model_view, projection, self.faces.size)

    def blended_texture(self, vector):
        self.albedo.update(vector, force=True)
        return self.albedo.read()


class PerFragmentBlending(_Textured):
    """K filtered samples per fragment where the layers differ, one sample elsewhere.

    Parameters as :class:`PerTexelBlending`, but ``rest_positions`` ((V, 3) mm, the shape the
    face groups are estimated at) instead of ``n_pixels``. ``single_layer = False`` draws every
    triangle with K samples (the reference the grouping is tested against).
    """

    name = "per_fragment"

    def __init__(self, ctx, vertices, uv, faces, textures, rest_positions):
        super().__init__(ctx, uv, faces, textures)
        self.single_layer = True
        try:
            self.classifier = FaceClassifier(rest_positions, faces, uv, self.images)
            defines = _blend_defines(self.n_textures, True)
            self._blend = _Surface(ctx, self._objects, defines, vertices, self.uv, self.index)
            self._single = _Surface(ctx, self._objects, {**defines, "SINGLE_LAYER": 1}, vertices, self.uv, self.index)
        except BaseException:
            self.release()
            raise
        self.orders = {}  # (clip matrix bytes, size) -> FaceOrder
        self._written = None  # the FaceOrder the index buffer holds
        self._layer_weights = (1.0, 1.0)
        self._albedo = None  # made on the first blended_texture()

    def update(self, vector):
        weights = self.weights(vector)
        write_uniform(self._blend.program, "u_texture_weights", self.weight_bytes)
        self._layer_weights = (float(weights.sum()), float(weights[0]))

    def order(self, clip_matrix, size):
        """The face order for a clip transform and size, cached (see ``FaceClassifier``)."""
        key = (np.asarray(clip_matrix, np.float64).tobytes(), tuple(size))
        order = self.orders.get(key)
        if order is None:
            if len(self.orders) >= _MAX_ORDERS:
                self.orders.clear()
            order = self.orders[key] = self.classifier.classify(clip_matrix, size)
        return order

    def draw(self, model_view, projection, clip_matrix, size):
        self.texture_array.use(location=1)
        if not self.single_layer:
            self._blend.render(model_view, projection, self.faces.size)
            return
        order = self.order(clip_matrix, size)
        if order is not self._written:
            self.index.write(order.indices)
            self._written = order
        n_same, n_zero, n_blend = order.groups
        weight_sum, first_weight = self._layer_weights
        # Indices: [same-as-layer-0 faces | only-layer-0-non-zero faces | the rest], 3 each.
        for count, first, weight in ((n_same, 0, weight_sum), (n_zero, n_same, first_weight)):
            if count:
                set_uniform(self._single.program, "u_layer_weight", weight)
                self._single.render(model_view, projection, 3 * count, 3 * first)
        if n_blend:
            self._blend.render(model_view, projection, 3 * n_blend, 3 * (n_same + n_zero))

    def blended_texture(self, vector):
        if self._albedo is None:
            self._albedo = self.albedo_pass(per_fragment=True, mipmaps=False)
        self._albedo.update(vector, force=True)
        return self._albedo.read()
