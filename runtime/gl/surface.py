"""Drawables: what the draw pass draws, the frame and view they are drawn with, and lighting.

A drawable is a mesh with its own vertex data, its own per-frame model transform and its own
material. The renderer draws its drawables in order into one target, depth-tested against each
other; each frame it calls ``prepare(frame)`` on every drawable (GPU work before the target is
bound: articulation, texture blending) and then ``draw(frame, view)``. :class:`HeadDrawable` is
the face; :class:`RigidSurface` is the simplest other one (static vertices, one colour, a
transform computed from the frame), the pattern for meshes such as the speech organs.

Every surface shades with ``head.vert``/``head.frag``: a key light and ambient in view space,
Lambert plus a little Blinn-Phong, the albedo from the material (a colour, or the blended
texture). The model transform reaches the shader as ``u_model_view = view @ model`` (rigid, so
normals rotate with ``mat3`` of it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from runtime.gl.glsl import matrix_bytes, program, set_uniform
from runtime.gl.objects import GLObjects

#: Colour of an untextured package (K = 0), linear RGB in [0, 1].
SKIN_COLOUR = (0.85, 0.66, 0.56)
#: Key light direction in view space (toward the light): above, left of and in front of the
#: camera.
LIGHT_DIRECTION = (-0.35, 0.45, 0.82)
AMBIENT = 0.3
SPECULAR = 0.08
SHININESS = 32.0  # a power of two: the shader raises to it by repeated squaring
SHININESS_SQUARINGS = int(round(np.log2(SHININESS)))
if 2.0 ** SHININESS_SQUARINGS != SHININESS:
    raise ValueError(f"SHININESS must be a power of two, got {SHININESS}")


@dataclass(frozen=True)
class Frame:
    """What one frame is drawn at; checked by the renderer.

    Attributes
    ----------
    alpha : (P,) float64 array
        Articulation parameters, SD units.
    head_pose : (4, 4) float64 array or None
        Rigid model matrix of the whole head, mm (None: identity).
    eyes : dict or None
        Eye channels ``{name: value}`` (:data:`runtime.pose.EYE_CHANNELS`) the organs that
        follow them read (None: at rest).
    """

    alpha: np.ndarray
    head_pose: np.ndarray | None = None
    eyes: dict | None = None


@dataclass(frozen=True)
class View:
    """The camera for one target size, as matrices and as the bytes the shaders take.

    Attributes
    ----------
    size : (int, int)
        Target (width, height), pixels.
    view, projection : (4, 4) float64 arrays
    view_bytes, projection_bytes : bytes
        Column-major float32 (``mat4`` uniforms).
    """

    size: tuple
    view: np.ndarray
    projection: np.ndarray
    view_bytes: bytes
    projection_bytes: bytes

    @classmethod
    def of(cls, camera, size):
        """The view of a :class:`runtime.camera.Camera` at a target size (aspect width/height)."""
        width, height = size
        view, projection = camera.view_matrix(), camera.projection_matrix(width / height)
        return cls(size=tuple(size), view=view, projection=projection, view_bytes=matrix_bytes(view),
                   projection_bytes=matrix_bytes(projection))

    def model_view(self, model):
        """``view @ model`` as matrix and bytes (model None: the view itself, bit for bit)."""
        if model is None:
            return self.view, self.view_bytes
        matrix = self.view @ model
        return matrix, matrix_bytes(matrix)


class Drawable(Protocol):
    """One mesh the renderer draws each frame (see the module docstring)."""

    def prepare(self, frame: Frame) -> None:
        """GPU work before the target is bound (a framebuffer is bound; may bind another)."""

    def draw(self, frame: Frame, view: View) -> None:
        """Draw into the bound target: set raster state, uniforms, textures; issue draws."""

    def release(self) -> None:
        """Free the drawable's GL objects (idempotent)."""


def surface_program(ctx, defines, colour=SKIN_COLOUR):
    """A ``head.vert``/``head.frag`` program with the lighting uniforms set.

    Parameters
    ----------
    ctx : moderngl.Context
    defines : dict
        N_TEXTURES, N_TEXTURES_ARRAY, BLEND_PER_FRAGMENT, SINGLE_LAYER (the material's).
    colour : (3,) float in [0, 1]
        Albedo where N_TEXTURES is 0.

    Returns
    -------
    moderngl.Program
    """
    prog = program(ctx, "head.vert", "head.frag", {**defines, "SHININESS_SQUARINGS": SHININESS_SQUARINGS})
    set_uniform(prog, "u_albedo", 2)
    set_uniform(prog, "u_textures", 1)
    set_uniform(prog, "u_colour", tuple(float(c) for c in colour))
    set_uniform(prog, "u_light_direction", tuple(np.asarray(LIGHT_DIRECTION) / np.linalg.norm(LIGHT_DIRECTION)))
    set_uniform(prog, "u_ambient", AMBIENT)
    set_uniform(prog, "u_specular", SPECULAR)
    return prog


def surface_content(prog, vertices, uv=None):
    """Vertex-array content of a surface: interleaved ``3f 3f`` positions and normals, UVs.

    The UVs are left out where the linker dropped ``in_uv`` (an untextured program).
    """
    content = [(vertices, "3f 3f", "in_position", "in_normal")]
    if uv is not None and "in_uv" in prog:
        content.append((uv, "2f", "in_uv"))
    return content


def set_raster_state(ctx, cull_back_faces):
    """Depth test (and back-face culling); every drawable sets it before it draws."""
    import moderngl

    ctx.depth_func = "<"
    ctx.front_face = "ccw"
    if cull_back_faces:
        # Halves the triangles llvmpipe sets up and the fragments it shades; right for a
        # closed mesh (back faces are always hidden), wrong only when looking into a hole.
        ctx.enable_only(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.cull_face = "back"
    else:
        ctx.enable_only(moderngl.DEPTH_TEST)


class HeadDrawable:
    """The face: the articulation pass's vertex buffer, shaded by a texture-blend material.

    Parameters
    ----------
    ctx : moderngl.Context
    articulation : runtime.gl.articulation.ArticulationPass
    material : runtime.gl.blending.TextureBlending
        Owns the head's programs, vertex arrays and index buffer.
    cull_back_faces : bool

    The model matrix is the frame's ``head_pose``. The drawable owns its parts: ``release``
    frees both.
    """

    def __init__(self, ctx, articulation, material, cull_back_faces):
        self.ctx = ctx
        self.articulation = articulation
        self.material = material
        self.cull_back_faces = bool(cull_back_faces)

    def prepare(self, frame):
        self.material.update(frame.alpha)
        self.articulation.update(frame.alpha)

    def draw(self, frame, view):
        set_raster_state(self.ctx, self.cull_back_faces)
        model_view, model_view_bytes = view.model_view(frame.head_pose)
        clip = view.projection @ model_view  # for the material's per-view face order
        self.material.draw(model_view_bytes, view.projection_bytes, clip, view.size)

    def release(self):
        self.material.release()
        self.articulation.release()


class RigidSurface:
    """A static mesh with one colour and its own model transform, drawn with the head.

    Parameters
    ----------
    ctx : moderngl.Context
    vertices : (V, 3) float array, mm
    normals : (V, 3) float array, unit
    faces : (F, 3) int array
        Counter-clockwise seen from outside.
    colour : (3,) float in [0, 1]
    transform : callable
        ``transform(frame) -> (4, 4)`` model matrix (mm; rigid), e.g. the head pose times the
        mesh's own motion.
    cull_back_faces : bool
    """

    def __init__(self, ctx, vertices, normals, faces, colour, transform, *, cull_back_faces=True):
        self.ctx = ctx
        self.transform = transform
        self.cull_back_faces = bool(cull_back_faces)
        self._objects = GLObjects()
        keep = self._objects.keep
        data = np.hstack([np.asarray(vertices, np.float32), np.asarray(normals, np.float32)])
        faces = np.ascontiguousarray(faces, dtype=np.int32)
        self._n_indices = int(faces.size)
        try:
            self._program = keep(surface_program(
                ctx, {"N_TEXTURES": 0, "N_TEXTURES_ARRAY": 1, "BLEND_PER_FRAGMENT": 0, "SINGLE_LAYER": 0}, colour))
            buffer = keep(ctx.buffer(np.ascontiguousarray(data).tobytes()))
            index = keep(ctx.buffer(faces.tobytes()))
            self._vao = keep(ctx.vertex_array(self._program, surface_content(self._program, buffer),
                                              index_buffer=index, index_element_size=4))
        except BaseException:
            self._objects.release()
            raise

    def prepare(self, frame):
        pass

    def draw(self, frame, view):
        import moderngl

        set_raster_state(self.ctx, self.cull_back_faces)
        _, model_view_bytes = view.model_view(np.asarray(self.transform(frame), dtype=np.float64))
        self._program["u_model_view"].write(model_view_bytes)
        self._program["u_projection"].write(view.projection_bytes)
        self._vao.render(moderngl.TRIANGLES, vertices=self._n_indices)

    def release(self):
        self._objects.release()
