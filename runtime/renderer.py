"""Real-time renderer: GPU articulation, exact deforming normals and texture blending (moderngl).

:class:`Renderer` is a thin front over the rooms of :mod:`runtime.gl`: it checks its inputs,
owns the context and composes the passes. M, A, the normal polynomial (:mod:`runtime.geometry.normals`)
and the K textures are uploaded once; per frame only alpha (P floats), the normal polynomial's
monomials of alpha, the K texture weights and the head pose go to the GPU. A frame is:

1. articulation (:mod:`runtime.gl.articulation`, transform feedback): each vertex once,
   ``P(alpha) = M + sum_k alpha_k A_k`` (Eq. 4) and the exact area-weighted normal, into a
   vertex buffer; skipped when alpha did not change;
2. texture blend (:mod:`runtime.gl.blending`, ``per_texel`` only): ``sum_k w_k T_k`` with
   ``runtime.geometry.model.texture_weights``, at texture resolution, into an RGBA8 albedo texture;
   skipped when the weights did not change;
3. draw (:mod:`runtime.gl.surface`): every drawable (the head, its organs, any attached mesh) into
   one target with its own model matrix (the head pose), key light + ambient, MSAA; then
   resolve and read back into preallocated memory (:mod:`runtime.gl.targets`).

With ``per_fragment`` blending the triangles are drawn in up to three groups
(:class:`runtime.gl.faces.FaceClassifier`): where every layer's texture footprint equals layer
0's (or only layer 0 is non-zero) one sample of layer 0 times a weight sum gives the blend
exactly, so only the triangles whose footprint really differs between layers pay for K samples.
On llvmpipe the fragment shader's texture samples are the largest cost of a frame.

Output is deterministic for a given backend, size and input; ``render`` returns image row 0 at
the top. moderngl is imported lazily (inside the constructor), so ``import runtime`` stays light.
"""

from __future__ import annotations

import numpy as np

from runtime.camera import (
    PRESETS, VIEWS, ZOOM_RANGE, Camera, articulation_bounds, orbit_direction, preset_camera, view_bounds,
)
from runtime.pose import bounds_centre, check_eyes, check_pose
from runtime.gl.articulation import ArticulationPass
from runtime.gl.blending import (
    TEXTURE_BLENDING,
    PerFragmentBlending,
    PerTexelBlending,
    Untextured,
    resolve_blending,
)
from runtime.gl.inputs import RendererError, check_colour, check_package
from runtime.gl.objects import ContextScope
from runtime.gl.organs import OrganSet
from runtime.gl.surface import Frame, HeadDrawable, View
from runtime.gl.targets import OffscreenTarget
from runtime.parameters import alpha_vector
from runtime.platforms import current_bindings, get_platform

__all__ = ["TEXTURE_BLENDING", "Renderer"]


class Renderer:
    """Render a conformation package at any alpha, headless or into a host's framebuffer.

    Parameters
    ----------
    package : runtime.package.ConformationPackage
        Read once; later changes to its arrays are not seen.
    size : (int, int)
        (width, height) of :meth:`render`'s image, pixels.
    camera : {'front', 'three_quarter', 'profile'} or Camera
        A preset is fitted to the view's region over the mean shape and every mode at +-2 SD
        (see :func:`runtime.camera.preset_camera`); a head pose never moves it (but
        :meth:`frame_poses` fits it to a track's poses). A Camera is used as it is, and then
        ``view``, ``zoom`` and ``orbit`` must keep their defaults.
    view : {'full', 'upper', 'head'}
        What a preset frames: the whole mesh (default), the head and shoulders, or the head
        (chin to the top of the skull, found from the package's landmarks or FDP points; the
        whole mesh without them). See :func:`runtime.camera.view_bounds`.
    zoom : float
        Magnification of the preset's framing (1: as fitted; 2: twice as large), 0.1 to 10.
    orbit : (float, float)
        (yaw, pitch) in degrees added to the preset's direction: yaw toward the subject's left,
        pitch from above (|pitch| <= 80).
    samples : int
        MSAA samples of the offscreen framebuffer (0 or 1: no multisampling).
    background : (3,) or (4,) float in [0, 1], optional
        Colour behind the head (default white, as the command line's). Four values give RGBA
        output with that alpha.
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
        one can look into (the shader lights back faces with the flipped normal). The organs
        always cull theirs (:mod:`runtime.gl.organs`).
    organs : bool
        Draw the package's speech organs (teeth, tongue, mouth cavity ...) with the head
        (default); False draws the face alone.
    backend : {'egl', 'osmesa', 'auto'}
        Headless backend when the renderer makes its own context (see
        :func:`runtime.platforms.get_platform`). The renderer makes its context current only
        inside its own calls: whatever context the caller had current (EGL or OSMesa) is
        current again after construction and after every call.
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
    ``__del__``. A head pose (``head_pose=``, see :func:`runtime.pose.pose_matrix`) is a
    (4, 4) rigid model matrix in mm for the whole head; None is the identity.
    """

    def __init__(self, package, *, size=(512, 512), camera="front", view="full", zoom=1.0, orbit=(0.0, 0.0),
                 samples=4, background=None,
                 transparent=False, cull_back_faces=True, texture_blending="auto", organs=True, backend="auto",
                 context=None, framebuffer=None):
        check_package(package)
        width, height = (int(s) for s in size)
        if width <= 0 or height <= 0:
            raise RendererError(f"size must be two positive integers (width, height), got {size!r}")
        if transparent and background is not None:
            raise RendererError("background and transparent=True are exclusive")
        rgba = (0.0, 0.0, 0.0, 0.0) if transparent else check_colour((1.0, 1.0, 1.0) if background is None else background, "background")
        self.size = (width, height)
        self.cull_back_faces = bool(cull_back_faces)
        if texture_blending not in TEXTURE_BLENDING:
            raise RendererError(f"texture_blending must be one of {TEXTURE_BLENDING}, got {texture_blending!r}")
        self.texture_blending = resolve_blending(texture_blending, package.textures, width * height)
        self.components = len(rgba)
        self.background = rgba if len(rgba) == 4 else rgba + (1.0,)
        self.parameter_names = tuple(package.parameter_names)
        self.n_parameters = int(np.asarray(package.basis).shape[0])
        textures = package.textures
        self.texture_mode = "none" if textures is None else textures.mode
        self.n_textures = 0 if textures is None else int(np.asarray(textures.images).shape[0])
        self._texture_weight_matrix = None if textures is None else np.asarray(textures.weights, dtype=np.float64)
        bounds = articulation_bounds(package.mean, package.basis)
        self.bounds = bounds
        self._framing = self._check_framing(package, camera, view, zoom, orbit)
        self.camera = camera if self._framing is None else self._fit_camera(None)

        self._platform = None
        self._owns_context = context is None
        self._drawables = []  # drawn in order each frame, depth-tested together; the head first
        self._target = None
        self._views = {}  # (camera, target size) -> View
        self._released = False
        self.ctx, self._scope, self._host_framebuffer = None, None, framebuffer
        host = current_bindings() if context is None else None
        try:
            own = None
            if context is None:
                self._platform = get_platform(backend)
                context = self._platform.create_context()
                own = self._platform.created_binding()
            self.ctx, self._scope = context, ContextScope(context, own)
            with self._scope():
                self._samples = self._check_samples(samples)
                self._head = self._make_head(package)
                self._drawables.append(self._head)
                if organs and getattr(package, "organs", None):
                    self._drawables.append(OrganSet(self.ctx, package, self.parameter_names))
                self._target = OffscreenTarget(self.ctx, self.size, self.components, self._samples)
        except BaseException:
            self.release()
            raise
        finally:
            if host is not None:  # creating a context made it current: give the caller's back
                self._scope.give_back(host.without(own)) if self._scope else host.restore()

    def _check_framing(self, package, camera, view, zoom, orbit):
        """What a preset frames (name, region, zoom, orbit); None for an explicit Camera."""
        if isinstance(camera, Camera):
            if view != "full" or zoom != 1.0 or tuple(orbit) != (0.0, 0.0):
                raise RendererError("view, zoom and orbit frame a preset camera; an explicit Camera is used as given")
            return None
        if not isinstance(camera, str) or camera not in PRESETS:
            raise RendererError(f"camera must be one of {PRESETS} or a Camera, got {camera!r}")
        if view not in VIEWS:
            raise RendererError(f"view must be one of {VIEWS}, got {view!r}")
        try:
            orbit = tuple(float(a) for a in orbit)
            if len(orbit) != 2:
                raise ValueError(f"orbit must be (yaw, pitch) degrees, got {orbit!r}")
            orbit_direction(camera, orbit)
            zoom = float(zoom)
        except (TypeError, ValueError) as error:
            raise RendererError(str(error)) from None
        if not ZOOM_RANGE[0] <= zoom <= ZOOM_RANGE[1]:
            raise RendererError(f"zoom must be in [{ZOOM_RANGE[0]:g}, {ZOOM_RANGE[1]:g}], got {zoom!r}")
        region = self.bounds if view == "full" else view_bounds(
            view, package.mean, package.basis, landmarks=package.landmarks, fdp=package.fdp)
        return {"name": camera, "view": view, "region": region, "zoom": zoom, "orbit": orbit}

    def _fit_camera(self, poses):
        framing = self._framing
        width, height = self.size
        return preset_camera(framing["name"], framing["region"], aspect=width / height, orbit=framing["orbit"],
                             zoom=framing["zoom"], poses=poses)

    @property
    def view(self):
        """What the preset camera frames ('head', 'upper', 'full'); None for an explicit Camera."""
        return None if self._framing is None else self._framing["view"]

    @property
    def view_region(self):
        """((3,), (3,)) float64 box, mm, that the preset frames (None for an explicit Camera)."""
        return None if self._framing is None else self._framing["region"]

    def frame_poses(self, poses):
        """Fit the preset camera so the view's region stays in the image through these head poses.

        ``head`` and ``upper`` views frame the union of their region's box moved by every pose
        (a turned or nodding head stays whole in the picture); ``full`` keeps its unposed
        framing (its margin covers the poses a track carries), as does an explicit Camera.
        Playback calls this once per track, so the camera holds still during it.

        Parameters
        ----------
        poses : (N, 4, 4) float array or sequence of (4, 4) or None, optional
            Rigid model matrices, mm (:func:`runtime.pose.pose_matrix`); None entries and None
            (no poses) are the identity.

        Returns
        -------
        Camera
            The camera now used.
        """
        self._check_alive()
        if self._framing is None or self._framing["view"] == "full":
            return self.camera
        matrices = None
        if poses is not None:
            matrices = [np.eye(4) if pose is None else check_pose(pose) for pose in poses]
            matrices = np.stack(matrices) if matrices else None
        self.camera = self._fit_camera(matrices)
        return self.camera

    def _check_samples(self, samples):
        samples = int(samples)
        if samples < 0 or samples > self.ctx.max_samples:
            raise RendererError(f"samples must be in 0..{self.ctx.max_samples} on this driver, got {samples}")
        return 0 if samples == 1 else samples

    def _make_head(self, package):
        """The head drawable: the articulation pass and the texture-blend material it is shaded by."""
        ctx = self.ctx
        articulation = ArticulationPass(ctx, package.mean, package.basis, package.faces)
        try:
            vertices, faces, uv = articulation.output, np.asarray(package.faces), np.asarray(package.uv)
            if self.texture_blending == "none":
                material = Untextured(ctx, vertices, faces)
            elif self.texture_blending == "per_texel":
                material = PerTexelBlending(ctx, vertices, uv, faces, package.textures, self.size[0] * self.size[1])
            else:
                material = PerFragmentBlending(ctx, vertices, uv, faces, package.textures, package.mean)
        except BaseException:
            articulation.release()
            raise
        return HeadDrawable(ctx, articulation, material, self.cull_back_faces)

    def attach(self, make):
        """Draw another mesh with the head, every frame, depth-tested against it.

        Parameters
        ----------
        make : callable
            ``make(ctx) -> drawable`` (see :class:`runtime.gl.surface.Drawable`, e.g.
            :class:`runtime.gl.surface.RigidSurface`), called with the renderer's context
            current. The renderer releases the drawable with itself.

        Returns
        -------
        The drawable.
        """
        self._check_alive()
        with self._scope.bound_restored(self._target.null_framebuffer):
            drawable = make(self.ctx)
        self._drawables.append(drawable)
        return drawable

    @property
    def pose_centre(self):
        """(3,) float64 centre of the articulation bounds, mm: the centre to pose the head about."""
        return bounds_centre(self.bounds)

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
            vector = alpha_vector(alpha, self.parameter_names)
        else:
            vector = np.asarray(alpha, dtype=np.float64)
            if vector.shape != (self.n_parameters,):
                raise RendererError(f"alpha must have shape ({self.n_parameters},), got {vector.shape}")
        if not np.all(np.isfinite(vector)):
            raise RendererError(f"alpha contains NaN or inf: {vector}")
        return vector

    def _frame(self, alpha, head_pose, eyes=None):
        self._check_alive()
        return Frame(alpha=self.alpha_vector(alpha), head_pose=check_pose(head_pose), eyes=check_eyes(eyes))

    def _view(self, size):
        key = (self.camera, size)
        view = self._views.get(key)
        if view is None:
            if len(self._views) >= 8:  # a host drawing into many sizes: keep it bounded
                self._views.clear()
            view = self._views[key] = View.of(self.camera, size)
        return view

    def _draw_into(self, framebuffer, frame, clear):
        framebuffer.use()  # the articulation pass needs a framebuffer bound
        for drawable in self._drawables:
            drawable.prepare(frame)
        framebuffer.use()
        if clear:
            framebuffer.clear(*self.background, depth=1.0)
        view = self._view(tuple(framebuffer.size))
        for drawable in self._drawables:
            drawable.draw(frame, view)

    def draw(self, alpha, *, framebuffer=None, clear=True, head_pose=None, eyes=None):
        """Draw the head at alpha into a framebuffer, without read-back.

        Parameters
        ----------
        alpha : (P,) float array or dict
        framebuffer : moderngl.Framebuffer, optional
            Target; defaults to the constructor's ``framebuffer``, else the renderer's own
            multisampled one. The camera's aspect follows the target's size.
        clear : bool
            Clear colour (to ``background``) and depth first.
        head_pose : (4, 4) float array, optional
            Rigid model matrix of the head, mm (see :func:`runtime.pose.pose_matrix`).
        eyes : dict, optional
            Eye channels (:data:`runtime.pose.EYE_CHANNELS`) ``{name: value}``: ``blink`` 0..1,
            ``gaze_yaw`` / ``gaze_pitch`` in degrees; absent ones are 0. They move the organs
            that follow them (a speaker without eyes draws the same picture).

        Notes
        -----
        Sets the context's enable flags to depth test (and back-face culling, see
        ``cull_back_faces``), ``depth_func '<'``, front face CCW, and binds texture units 0 to
        2; the framebuffer bound before the call is bound again after it (so the host's binding
        is left as it was). A host context must be current on the calling thread.
        """
        frame = self._frame(alpha, head_pose, eyes)
        target = framebuffer or self._host_framebuffer or self._target.framebuffer
        with self._scope.bound_restored(self._target.null_framebuffer):
            self._draw_into(target, frame, clear)

    def render(self, alpha, *, out=None, head_pose=None, eyes=None):
        """Render the head at alpha and read the image back.

        Parameters
        ----------
        alpha : (P,) float array or dict
            SD units; a dict maps names to values (absent names are 0).
        out : (H, W, C) uint8 array, optional
            C-contiguous destination (no allocation per frame).
        head_pose : (4, 4) float array, optional
            Rigid model matrix of the head, mm; the camera stays where it is.
        eyes : dict, optional
            Eye channels, as for :meth:`draw`.

        Returns
        -------
        (H, W, 3) or (H, W, 4) uint8 array
            Row 0 is the top of the image. 4 channels when transparent or when the background
            has an alpha.
        """
        self._check_alive()
        out = self._target.check_out(out)
        frame = self._frame(alpha, head_pose, eyes)
        with self._scope.bound_restored(self._target.null_framebuffer):
            self._draw_into(self._target.framebuffer, frame, clear=True)
            return self._target.read_colour(out)

    def render_depth(self, alpha, *, head_pose=None, eyes=None):
        """Linear depth of the head at alpha, for comparison with an independent renderer.

        Drawn into the renderer's own (multisampled) framebuffer and resolved one sample per
        pixel (see :class:`runtime.gl.targets.DepthReadback`).

        Returns
        -------
        (H, W) float32 array
            Distance along the camera's viewing axis in mm; ``inf`` where no surface is.
            Row 0 is the top.
        """
        frame = self._frame(alpha, head_pose, eyes)
        with self._scope.bound_restored(self._target.null_framebuffer):
            self._draw_into(self._target.framebuffer, frame, clear=True)
            return self._target.read_depth(self.camera.near, self.camera.far)

    def articulate(self, alpha):
        """Read back the GPU's articulated positions and normals (transform feedback).

        This is the vertex buffer the draw pass reads (``shaders/articulation.glsl``, run by
        transform feedback once per frame), before the head pose.

        Parameters
        ----------
        alpha : (P,) float array or dict

        Returns
        -------
        positions : (V, 3) float32 array, mm
        normals : (V, 3) float32 array, unit
        """
        frame = self._frame(alpha, None)
        with self._scope.bound_restored(self._target.null_framebuffer):
            self._target.framebuffer.use()
            self._head.articulation.update(frame.alpha)
            return self._head.articulation.read()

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
        frame = self._frame(alpha, None)
        with self._scope.bound_restored(self._target.null_framebuffer):
            return self._head.material.blended_texture(frame.alpha)

    # ----------------------------------------------------------------------------------------
    # The per-fragment and per-texel internals as tests/gl/test_renderer.py inspects them

    @property
    def _view_cache(self):
        return getattr(self._head.material, "orders", {})

    @property
    def _single_program(self):
        material = self._head.material
        return material._single.program if getattr(material, "single_layer", False) else None

    @_single_program.setter
    def _single_program(self, value):
        if value is not None:
            raise ValueError("only None (draw every triangle with K samples) can be set")
        self._head.material.single_layer = False

    def _classify_faces(self, view_projection, size):
        order = self._head.material.classifier.classify(view_projection, size)
        return order.indices, order.groups

    @property
    def _tile_vao(self):
        return self._head.material.albedo.tile_vao

    @property
    def _n_dirty_tiles(self):
        return self._head.material.albedo.n_dirty_tiles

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
            with self._scope():
                for drawable in reversed(self._drawables):
                    drawable.release()
                if self._target is not None:
                    self._target.release()
            self._drawables.clear()
            if self._owns_context:
                host = self._scope.host()
                try:
                    self._platform.release(self.ctx)
                finally:
                    host.restore()
        self.ctx = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.release()
