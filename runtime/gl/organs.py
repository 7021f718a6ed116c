"""The speech organs as drawables: teeth, gums, tongue, mouth cavity, drawn with the head.

One :class:`OrganDrawable` per organ of the package (:class:`runtime.package.Organ`), depth-tested
against the head and each other, each with its own material (a colour, or its texture sampled
once per fragment). A rigid organ's vertices stay on the GPU as uploaded; per frame only its
model matrix changes, ``head_pose @ T(alpha)`` with ``T`` from :func:`runtime.organs.rigid_transform`
(a few trigonometric calls on the CPU), so the frame's cost barely changes. A linear organ is
articulated as the head is, by its own :class:`runtime.gl.articulation.ArticulationPass`
(positions and exact normals, skipped when alpha did not change). Back faces are always culled:
the mouth cavity faces its inside, and culling is what leaves only its far wall drawn.

:class:`OrganSet` draws a package's organs as one drawable, scissored to the image box of the
mouth (its corners and lip midpoints at alpha, padded): inside a closed head the organs are seen
only through the lips, and their fragments elsewhere, every one of them hidden behind the face,
cost most of what the organs cost a frame on a software rasteriser. Organs that follow a channel
(eyeballs and lids, :data:`runtime.pose.EYE_CHANNELS`) are outside the mouth and drawn unscissored. Organs that move together
are drawn together (:func:`merged_by_motion`).
"""

from __future__ import annotations

import numpy as np

from runtime.gl.articulation import ArticulationPass
from runtime.gl.glsl import set_uniform
from runtime.gl.inputs import RendererError
from runtime.gl.objects import GLObjects
from runtime.gl.surface import set_raster_state, surface_content, surface_program
from runtime.geometry.model import vertex_normals
from runtime.organs import rigid_transform, step_indices
from runtime.package.records import LinearMotion, RigidMotion

__all__ = ["INNER_LIP_FDP", "MOUTH_LANDMARKS", "OrganDrawable", "OrganSet", "check_organ", "merged_by_motion"]

#: Landmarks whose projected box (padded) holds the mouth's opening in any view: organs are
#: only ever seen through it, so their fragments elsewhere (hidden behind the face) are skipped.
MOUTH_LANDMARKS = ("cheilion_l", "cheilion_r", "labrale_superius", "labrale_inferius")
#: The inner lip contour's feature points (corners, midpoints, midway to the corners): the rim of
#: the opening itself, a box a third the height of the outer one, used when the package has them.
INNER_LIP_FDP = ("2.2", "2.3", "2.4", "2.5", "2.6", "2.7", "2.8", "2.9")
#: Padding of that box: this fraction of its larger side, plus a few pixels.
MOUTH_PAD = (0.06, 2)

#: Linear organs up to this many vertices are articulated on the CPU (:class:`_CpuArticulation`).
CPU_ARTICULATION_VERTICES = 4096

# Texture unit of an organ's own texture (the head's albedo unit: one texture per draw).
_TEXTURE_UNIT = 2


def check_organ(organ, parameter_names):
    """Shapes and values an organ drawable relies on; ValueError naming the organ and field."""
    name = f"organ {getattr(organ, 'name', '?')!r}"
    vertices = np.asarray(organ.vertices)
    faces = np.asarray(organ.faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 3:
        raise RendererError(f"{name}: vertices must be (V, 3) with V >= 3, got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0 or faces.dtype.kind not in "iu":
        raise RendererError(f"{name}: faces must be (F, 3) integers with F > 0, got {faces.shape} {faces.dtype}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise RendererError(f"{name}: faces index 0..{len(vertices) - 1}, found {faces.min()}..{faces.max()}")
    if not np.all(np.isfinite(vertices)):
        raise RendererError(f"{name}: vertices contain NaN or inf")
    motion = organ.motion
    if isinstance(motion, LinearMotion):
        basis = np.asarray(motion.basis)
        if basis.shape != (len(parameter_names), len(vertices), 3) or not np.all(np.isfinite(basis)):
            raise RendererError(f"{name}: basis must be finite ({len(parameter_names)}, {len(vertices)}, 3), "
                             f"got {basis.shape}")
    elif isinstance(motion, RigidMotion):
        step_indices(motion, parameter_names)
    else:
        raise RendererError(f"{name}: motion must be RigidMotion or LinearMotion, got {type(motion).__name__}")
    if organ.texture is None:
        colour = np.asarray(organ.colour if organ.colour is not None else (), dtype=np.float64)
        if colour.shape != (3,) or not np.all((colour >= 0) & (colour <= 1)):
            raise RendererError(f"{name}: colour must be 3 floats in [0, 1], got {organ.colour!r}")
    else:
        texture, uv = np.asarray(organ.texture), np.asarray(organ.uv)
        if texture.ndim != 3 or texture.shape[2] not in (3, 4) or texture.dtype != np.uint8:
            raise RendererError(f"{name}: texture must be (H, W, 3|4) uint8, got {texture.shape} {texture.dtype}")
        if uv.shape != (len(vertices), 2):
            raise RendererError(f"{name}: uv must be ({len(vertices)}, 2), got {uv.shape}")


class OrganDrawable:
    """One organ drawn with the head (module docstring).

    Parameters
    ----------
    ctx : moderngl.Context, current
    organ : runtime.package.Organ
    parameter_names : sequence of str, the package's (alpha's order)
    """

    def __init__(self, ctx, organ, parameter_names):
        import moderngl

        check_organ(organ, parameter_names)
        self.ctx = ctx
        self.name = organ.name
        self.parameter_names = tuple(parameter_names)
        self._objects = GLObjects()
        keep = self._objects.keep
        faces = np.ascontiguousarray(organ.faces, dtype=np.int32)
        self._n_indices = int(faces.size)
        self._rigid = organ.motion if isinstance(organ.motion, RigidMotion) else None
        self._articulation = None
        self._texture = None
        self._transform, self._alpha, self._eyes = np.eye(4), None, None
        #: Whether the organ follows a channel (gaze, blink): then it is not inside the mouth.
        self.follows_channel = self._rigid is not None and \
            any(k is None for k in step_indices(self._rigid, self.parameter_names))
        textured = organ.texture is not None
        defines = {"N_TEXTURES": int(textured), "N_TEXTURES_ARRAY": 1, "BLEND_PER_FRAGMENT": 0, "SINGLE_LAYER": 0}
        try:
            self._program = keep(surface_program(ctx, defines, organ.colour if not textured else (1.0, 1.0, 1.0)))
            if self._rigid is None and len(organ.vertices) <= CPU_ARTICULATION_VERTICES:
                self._articulation = _CpuArticulation(ctx, organ.vertices, organ.motion.basis, faces)
                vertices = self._articulation.output
            elif self._rigid is None:
                self._articulation = ArticulationPass(ctx, organ.vertices, organ.motion.basis, faces)
                vertices = self._articulation.output
            else:
                positions = np.asarray(organ.vertices, dtype=np.float64)
                data = np.hstack([positions, vertex_normals(positions, faces)]).astype(np.float32)
                vertices = keep(ctx.buffer(np.ascontiguousarray(data).tobytes()))
            uv = None
            if textured:
                uv = keep(ctx.buffer(np.ascontiguousarray(organ.uv, dtype=np.float32).tobytes()))
                image = np.ascontiguousarray(organ.texture)
                height, width, channels = image.shape
                # Row 0 (the image's top) first, as the head's textures: the shader samples (u, 1 - v).
                self._texture = keep(ctx.texture((width, height), channels, image))
                if height == 1:
                    # A strip of colours (a shade's gradient, the merged parts' atlas): bilinear
                    # reads it exactly; trilinear would fetch twice the texels for nothing.
                    self._texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
                else:
                    self._texture.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
                    self._texture.build_mipmaps()
                set_uniform(self._program, "u_albedo", _TEXTURE_UNIT)
            index = keep(ctx.buffer(faces.tobytes()))
            self._vao = keep(ctx.vertex_array(self._program, surface_content(self._program, vertices, uv),
                                              index_buffer=index, index_element_size=4))
        except BaseException:
            self.release()
            raise

    def transform(self, alpha, eyes=None):
        """The organ's own (4, 4) model matrix at alpha and the eye channels (identity for a linear organ)."""
        if self._rigid is None:
            return np.eye(4)
        if self._alpha is None or not np.array_equal(alpha, self._alpha) or eyes != self._eyes:
            self._transform = rigid_transform(self._rigid, alpha, self.parameter_names, eyes)
            self._alpha, self._eyes = np.array(alpha, dtype=np.float64), None if eyes is None else dict(eyes)
        return self._transform

    def prepare(self, frame):
        if self._articulation is not None:
            self._articulation.update(frame.alpha)

    def draw(self, frame, view):
        import moderngl

        set_raster_state(self.ctx, True)
        model = self.transform(frame.alpha, getattr(frame, "eyes", None))
        if frame.head_pose is not None:
            model = np.asarray(frame.head_pose, dtype=np.float64) @ model
        _, model_view_bytes = view.model_view(None if self._rigid is None and frame.head_pose is None else model)
        self._program["u_model_view"].write(model_view_bytes)
        self._program["u_projection"].write(view.projection_bytes)
        if self._texture is not None:
            self._texture.use(location=_TEXTURE_UNIT)
        self._vao.render(moderngl.TRIANGLES, vertices=self._n_indices)

    def release(self):
        if self._articulation is not None:
            self._articulation.release()
            self._articulation = None
        self._objects.release()


class _CpuArticulation:
    """A small linear organ articulated in numpy (``V + sum_k alpha_k B_k`` and its area-weighted
    vertex normals, as :class:`runtime.gl.articulation.ArticulationPass` computes them on the
    GPU) and written into its vertex buffer: for the mouth cavity's few hundred vertices one
    transform-feedback pass costs a software rasteriser more than the arithmetic."""

    def __init__(self, ctx, vertices, basis, faces):
        self._mean = np.asarray(vertices, dtype=np.float64)
        self._basis = np.asarray(basis, dtype=np.float64)
        self._faces = np.asarray(faces)
        self._alpha = None
        self.output = ctx.buffer(reserve=len(self._mean) * 6 * 4, dynamic=True)

    def update(self, alpha):
        alpha = np.asarray(alpha, dtype=np.float64)
        if self._alpha is not None and np.array_equal(alpha, self._alpha):
            return
        # x[v, c] = V[v, c] + sum_k alpha[k] B[k, v, c]
        positions = self._mean + np.einsum("k,kvc->vc", alpha, self._basis)
        data = np.hstack([positions, vertex_normals(positions, self._faces)]).astype(np.float32)
        self.output.write(np.ascontiguousarray(data).tobytes())
        self._alpha = alpha.copy()

    def read(self):
        """The output buffer as ((V, 3) positions mm, (V, 3) unit normals), float32 copies."""
        data = np.frombuffer(self.output.read(), dtype=np.float32).reshape(len(self._mean), 2, 3)
        return data[:, 0].copy(), data[:, 1].copy()

    def release(self):
        if self.output is not None:
            self.output.release()
            self.output = None


def _motion_key(motion):
    return (tuple(np.asarray(motion.pivot, dtype=np.float64).tolist()),
            tuple((st.parameter, tuple(np.asarray(st.axis, dtype=np.float64).tolist()), float(st.degrees_per_sd),
                   tuple(np.asarray(st.translation_mm_per_sd, dtype=np.float64).tolist()),
                   None if st.range is None else tuple(float(r) for r in st.range)) for st in motion.steps))


def merged_by_motion(organs):
    """The organs to draw: rigid organs with the same motion merged into one.

    A merged organ has the parts' vertices and faces one after the other and samples an atlas
    texture: the parts' strips side by side, each part's UVs mapped into its own strip between
    its first and last texel centres (where linear filtering reads only that strip); a plain
    colour is a strip of one texel. So the upper teeth and gums are one draw, the lower teeth,
    gums and tongue another: fewer draws and state changes per frame, the same image up to 8-bit
    rounding of the colours (a texture shorter than the tallest repeats its rows). Linear organs
    stay as they are.

    Returns
    -------
    list of runtime.package.Organ
    """
    from runtime.package.records import Organ

    groups, out = {}, []
    for organ in organs:
        if isinstance(organ.motion, RigidMotion):
            key = _motion_key(organ.motion)
            if key not in groups:
                groups[key] = []
                out.append(groups[key])
            groups[key].append(organ)
        else:
            out.append(organ)
    merged = []
    for item in out:
        if not isinstance(item, list):
            merged.append(item)
            continue
        if len(item) == 1:
            merged.append(item[0])
            continue
        strips = [_strip(o) for o in item]
        height = max(strip.shape[0] for strip in strips)
        # Rows resampled to the tallest strip (nearest row): a colour's one row, repeated.
        strips = [strip[np.arange(height) * strip.shape[0] // height] for strip in strips]
        widths = np.array([strip.shape[1] for strip in strips])
        start, total = np.cumsum(widths) - widths, float(widths.sum())
        uvs = []
        for k, o in enumerate(item):
            uv = np.tile([0.5, 0.5], (len(o.vertices), 1)) if o.texture is None else np.asarray(o.uv, np.float64)
            u = (start[k] + 0.5 + np.clip(uv[:, 0], 0.0, 1.0) * (widths[k] - 1)) / total
            uvs.append(np.stack([u, uv[:, 1]], axis=1))
        offsets = np.cumsum([0] + [len(o.vertices) for o in item])
        merged.append(Organ(name="+".join(o.name for o in item),
                            vertices=np.concatenate([np.asarray(o.vertices, np.float32) for o in item]),
                            faces=np.concatenate([np.asarray(o.faces, np.int32) + offsets[k]
                                                  for k, o in enumerate(item)]).astype(np.int32),
                            motion=item[0].motion, uv=np.concatenate(uvs).astype(np.float32),
                            texture=np.ascontiguousarray(np.concatenate(strips, axis=1))))
    return merged


def _strip(organ):
    """(H, W, 3) uint8: an organ's texture, or its colour as one texel."""
    if organ.texture is None:
        return np.round(np.clip(np.asarray(organ.colour, np.float64), 0.0, 1.0) * 255.0).astype(np.uint8)[None, None]
    return np.asarray(organ.texture, dtype=np.uint8)[..., :3]


class OrganSet:
    """A package's organs, drawn together inside the mouth's image box (module docstring).

    Parameters
    ----------
    ctx : moderngl.Context, current
    package : runtime.package.ConformationPackage
    parameter_names : sequence of str

    The box is the projected rim of the opening (:data:`INNER_LIP_FDP`), else the lips' outer
    box (:data:`MOUTH_LANDMARKS`); without either the organs are drawn unscissored.
    """

    def __init__(self, ctx, package, parameter_names):
        self.ctx = ctx
        self.organs = []
        landmarks = getattr(package, "landmarks", {})
        fdp = getattr(package, "fdp", None) or {}
        rows = None
        if all(name in fdp for name in INNER_LIP_FDP):
            rows = [fdp[name] for name in INNER_LIP_FDP]
        elif all(name in landmarks for name in MOUTH_LANDMARKS):
            rows = [landmarks[name] for name in MOUTH_LANDMARKS]
        if rows is not None:
            self._mouth_mean = np.asarray(package.mean, dtype=np.float64)[rows]
            self._mouth_basis = np.asarray(package.basis, dtype=np.float64)[:, rows]
        else:
            self._mouth_mean = None
        try:
            for organ in merged_by_motion(package.organs):
                self.organs.append(OrganDrawable(ctx, organ, parameter_names))
        except BaseException:
            self.release()
            raise

    def scissor(self, frame, view):
        """(x, y, width, height) in the target's pixels (origin bottom left), or None."""
        if self._mouth_mean is None:
            return None
        # p[n, c] = M[n, c] + sum_k alpha[k] A[k, n, c] at the mouth's landmarks only.
        points = self._mouth_mean + np.einsum("k,knc->nc", frame.alpha, self._mouth_basis)
        model = np.eye(4) if frame.head_pose is None else np.asarray(frame.head_pose, dtype=np.float64)
        clip = view.projection @ view.view @ model @ np.hstack([points, np.ones((len(points), 1))]).T
        if np.any(clip[3] <= 1e-9):
            return None                                    # a landmark behind the eye: no box
        ndc = clip[:2] / clip[3]
        width, height = view.size
        x, y = (ndc[0] + 1.0) * 0.5 * width, (ndc[1] + 1.0) * 0.5 * height
        pad = MOUTH_PAD[0] * max(np.ptp(x), np.ptp(y)) + MOUTH_PAD[1]
        x0, x1 = int(np.floor(max(x.min() - pad, 0.0))), int(np.ceil(min(x.max() + pad, width)))
        y0, y1 = int(np.floor(max(y.min() - pad, 0.0))), int(np.ceil(min(y.max() + pad, height)))
        return (x0, y0, max(x1 - x0, 0), max(y1 - y0, 0))

    def prepare(self, frame):
        for organ in self.organs:
            organ.prepare(frame)

    def draw(self, frame, view):
        for organ in self.organs:
            if organ.follows_channel:
                organ.draw(frame, view)
        box = self.scissor(frame, view)
        if box is not None and (box[2] == 0 or box[3] == 0):
            return
        self.ctx.scissor = box
        try:
            for organ in self.organs:
                if not organ.follows_channel:
                    organ.draw(frame, view)
        finally:
            self.ctx.scissor = None

    def release(self):
        for organ in self.organs:
            organ.release()
        self.organs = []
