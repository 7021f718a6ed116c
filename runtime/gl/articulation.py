"""The articulation pass: ``P(alpha)`` and its exact normals, once per vertex, by transform feedback.

M and A are vertex attributes of ``articulation_feedback.vert``; the normal polynomial's
coefficients (:func:`runtime.geometry.normals.normal_coefficients`) live in an RGBA32F texture. Per frame
only alpha and the monomials of the normal polynomial go to the GPU, and the pass writes
interleaved positions and normals into :attr:`ArticulationPass.output`, the vertex buffer the
draw pass reads. An alpha equal to the last one is skipped.
"""

from __future__ import annotations

import numpy as np

from runtime.gl.glsl import program, set_uniform, write_uniform
from runtime.gl.inputs import RendererError
from runtime.gl.objects import GLObjects
from runtime.geometry.normals import n_normal_terms, normal_coefficients, quadratic_pairs

# Texels per row of the normal-coefficient texture (a power of two: the shader splits an index
# with a mask and a shift). GL 3.3 guarantees 1024 as the largest texture side; the pass
# checks the row count against the driver's actual limit.
NORMAL_TEXTURE_SHIFT = 10
NORMAL_TEXTURE_WIDTH = 1 << NORMAL_TEXTURE_SHIFT


def model_texture_data(mean, basis, faces):
    """Per-vertex data the articulation pass reads: M, A and the normal polynomial.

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
        :func:`runtime.geometry.normals.normal_coefficients` (its coefficient texture; layout documented
        in ``shaders/articulation.glsl``).
    """
    mean = np.asarray(mean, dtype=np.float64)
    basis = np.asarray(basis, dtype=np.float64)
    coefficients = normal_coefficients(mean, basis, faces)
    return np.concatenate([mean[:, None], basis.transpose(1, 0, 2), coefficients], axis=1).astype(np.float32)


def articulation_defines(n_params):
    """The defines of ``articulation.glsl`` for P parameters."""
    names = [f"in_basis_{k}" for k in range(n_params)]
    return {
        "N_PARAMS": n_params,
        "N_PARAMS_ARRAY": max(n_params, 1),
        "N_NORMAL_TERMS": n_normal_terms(n_params),
        "NORMAL_TEXTURE_SHIFT": NORMAL_TEXTURE_SHIFT,
        "BASIS_ATTRIBUTES": " ".join(f"in vec3 {name};" for name in names),
        "BASIS_SUM": " + ".join(f"u_alpha[{k}] * {name}" for k, name in enumerate(names)) or "vec3(0.0)",
    }


class ArticulationPass:
    """Articulates one linear mesh ``M + sum_k alpha_k A_k`` on the GPU.

    Parameters
    ----------
    ctx : moderngl.Context
        Current while the pass is made and used.
    mean : (V, 3) float array, mm
    basis : (P, V, 3) float array, mm per SD
    faces : (F, 3) int array
        Checked by the caller (indices in range, finite arrays).

    Raises
    ------
    ValueError
        The mesh exceeds what this driver can hold (vertex attributes, texture size).

    Attributes
    ----------
    output : moderngl.Buffer
        V interleaved ``3f 3f`` (position mm, unit normal), valid after :meth:`update`.
    n_vertices, n_params : int
    """

    def __init__(self, ctx, mean, basis, faces):
        import moderngl

        self._objects = GLObjects()
        keep = self._objects.keep
        n_params = int(np.asarray(basis).shape[0])
        data = model_texture_data(mean, basis, faces)
        n_vertices, stride, _ = data.shape
        n_terms = n_normal_terms(n_params)
        if stride != 1 + n_params + n_terms:
            raise RuntimeError("model data layout does not match shaders/articulation.glsl")
        max_attributes = int(ctx.info["GL_MAX_VERTEX_ATTRIBS"])
        if 1 + n_params > max_attributes:
            raise RendererError(
                f"package has {n_params} parameters: the articulation pass reads M and each A_k as a "
                f"vertex attribute, at most GL_MAX_VERTEX_ATTRIBS = {max_attributes} on this driver"
            )
        rows = -(-n_vertices * n_terms // NORMAL_TEXTURE_WIDTH)
        max_size = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
        if rows > max_size:
            raise RendererError(
                f"package too large for this driver: {n_vertices} vertices need a "
                f"{NORMAL_TEXTURE_WIDTH}x{rows} normal-coefficient texture, GL_MAX_TEXTURE_SIZE is {max_size}"
            )
        self.n_vertices, self.n_params = n_vertices, n_params
        try:
            # RGBA32F (the fourth channel unused): llvmpipe fetches aligned 16-byte texels faster.
            flat = np.zeros((rows * NORMAL_TEXTURE_WIDTH, 4), dtype=np.float32)
            flat[: n_vertices * n_terms, :3] = data[:, 1 + n_params:].reshape(-1, 3)
            self._normal_texture = keep(ctx.texture((NORMAL_TEXTURE_WIDTH, rows), 4, flat.tobytes(), dtype="f4"))
            # texelFetch only; NEAREST also keeps the texture complete without mipmaps.
            self._normal_texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
            # (V, 1 + P) interleaved vec3 attributes: in_mean, in_basis_0, ...
            basis_buffer = keep(ctx.buffer(np.ascontiguousarray(data[:, : 1 + n_params]).tobytes()))
            self._program = keep(program(ctx, "articulation_feedback.vert", defines=articulation_defines(n_params),
                                         varyings=("out_position", "out_normal")))
            set_uniform(self._program, "u_normal_terms", 0)
            names = [f"in_basis_{k}" for k in range(n_params)]
            self._vao = keep(ctx.vertex_array(
                self._program, [(basis_buffer, " ".join(["3f"] * (1 + n_params)), "in_mean", *names)]))
            self.output = keep(ctx.buffer(reserve=n_vertices * 6 * 4))
        except BaseException:
            self._objects.release()
            raise
        # Monomials of the normal polynomial: [1, alpha_k, alpha_k alpha_l for k <= l].
        pairs = np.array(quadratic_pairs(n_params), dtype=np.intp).reshape(-1, 2)
        self._pair_k, self._pair_l = pairs[:, 0], pairs[:, 1]
        self._monomials = np.zeros(n_terms, dtype=np.float32)
        self._monomials[0] = 1.0
        self._alpha_bytes = np.zeros(max(n_params, 1), dtype=np.float32)
        self._alpha = None  # alpha the output buffer holds

    def update(self, vector):
        """Articulate at alpha into :attr:`output`, unless it already holds that alpha.

        Parameters
        ----------
        vector : (P,) float64 array
            Checked alpha (SD units).

        Notes
        -----
        A framebuffer must be bound (rasterisation is discarded, but drawing with none bound in
        a standalone context is GL_INVALID_FRAMEBUFFER_OPERATION). Binds texture unit 0.
        """
        import moderngl

        if self._alpha is not None and np.array_equal(vector, self._alpha):
            return
        n_params = self.n_params
        self._alpha_bytes[:n_params] = vector
        monomials = self._monomials
        monomials[1 : 1 + n_params] = vector
        monomials[1 + n_params :] = vector[self._pair_k] * vector[self._pair_l]
        write_uniform(self._program, "u_alpha", self._alpha_bytes)
        write_uniform(self._program, "u_monomials", monomials)
        self._normal_texture.use(location=0)
        self._vao.transform(self.output, mode=moderngl.POINTS, vertices=self.n_vertices)
        self._alpha = vector.copy()

    def read(self):
        """The output buffer as ((V, 3) positions mm, (V, 3) unit normals), float32 copies."""
        data = np.frombuffer(self.output.read(), dtype=np.float32).reshape(self.n_vertices, 2, 3)
        return data[:, 0].copy(), data[:, 1].copy()

    def release(self):
        """Free the pass's GL objects (idempotent)."""
        self._objects.release()
