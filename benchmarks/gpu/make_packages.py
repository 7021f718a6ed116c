"""The two packages the GPU benchmark renders, written as ``.cpkg`` files.

Run on the machine that prepares the bundle (it needs the builder's dependencies); the GPU
machine only loads the files (``runtime.package.load_package``: numpy alone)::

    python benchmarks/gpu/make_packages.py OUT_DIR [--texture-size 1024] [--seed 0]

- ``phantom.cpkg``: the phantom head (``conformation.phantom.head.phantom_package``), three uint8 key
  textures in ``convex`` mode.
- ``linear7.cpkg``: the same mesh and motion with a ``linear`` texture model of P + 1 = 7
  float16 textures (T0 and one signed delta per parameter), fitted by the builder's own least
  squares (``conformation.appearance.texture_models.fit_linear``) to synthetic shape-free frame textures:
  at each of N sampled alphas the phantom's convex key blend, times a smooth shading field per
  parameter (skin that brightens or darkens as it stretches, up to a few per cent). Every
  delta is then non-zero over the whole skin, as in a real linear model, so the renderer
  blends all seven layers at every texel: the heavy texture case.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from runtime.geometry import model
from runtime.package import save_package

#: File names of the two packages inside the output folder.
PHANTOM = "phantom.cpkg"
LINEAR7 = "linear7.cpkg"
#: Synthetic frames the linear model is fitted to (more than P + 1 = 7).
N_FRAMES = 16
#: Peak relative brightness change of one parameter's shading field at alpha = 1 SD.
SHADING_AMPLITUDE = 0.03


def shading_fields(n_parameters, size, seed):
    """Smooth per-parameter shading fields over the texture, each in [-1, 1].

    Parameters
    ----------
    n_parameters : int
    size : int
        Texture height and width, texels.
    seed : int

    Returns
    -------
    (P, size, size, 1) float32 array
        Field k is a sum of two random low-frequency sinusoids (1 to 3 periods across the
        texture), normalised to a peak of 1.
    """
    rng = np.random.default_rng(seed)
    v, u = np.meshgrid(np.linspace(0.0, 1.0, size), np.linspace(0.0, 1.0, size), indexing="ij")
    fields = np.empty((n_parameters, size, size, 1), np.float32)
    for k in range(n_parameters):
        total = np.zeros((size, size))
        for _ in range(2):
            fu, fv = rng.uniform(1.0, 3.0, size=2)
            total += np.sin(2.0 * np.pi * (fu * u + fv * v) + rng.uniform(0.0, 2.0 * np.pi))
        fields[k, :, :, 0] = total / np.abs(total).max()
    return fields


def linear7_textures(keys, key_weights, n_parameters, *, seed=0):
    """A 7-texture linear model fitted to synthetic frame textures of the phantom.

    Parameters
    ----------
    keys : (3, H, W, 3) uint8 array
        The phantom's key textures.
    key_weights : (3, P + 1) float array
        Their convex-mode weights.
    n_parameters : int
        P.
    seed : int

    Returns
    -------
    runtime.package.Textures
        mode 'linear', (P + 1, H, W, 3) float16 images, identity weights.
    """
    from conformation.appearance.texture_models import fit_linear

    rng = np.random.default_rng(seed)
    # Frames 0..P: the origin and +1.5 SD along each axis (a full-rank design); the rest random.
    alpha = np.zeros((N_FRAMES, n_parameters))
    alpha[1:n_parameters + 1] = 1.5 * np.eye(n_parameters)
    alpha[n_parameters + 1:] = rng.uniform(-2.0, 2.0, size=(N_FRAMES - n_parameters - 1, n_parameters))
    fields = shading_fields(n_parameters, keys.shape[1], seed)
    frames = np.empty((N_FRAMES,) + keys.shape[1:], np.uint8)
    for i, a in enumerate(alpha):
        weights = model.texture_weights(key_weights, a, "convex")
        blend = model.blend_textures(keys, weights)
        shading = 1.0 + SHADING_AMPLITUDE * np.tensordot(a, fields, axes=1)
        frames[i] = np.round(np.clip(blend * shading, 0.0, 1.0) * 255.0)
    return fit_linear(frames, alpha)


def build_packages(out_dir, *, texture_size=1024, seed=0):
    """Write ``phantom.cpkg`` and ``linear7.cpkg`` into ``out_dir``.

    Returns
    -------
    dict
        ``{"phantom": Path, "linear7": Path}``.
    """
    from conformation.phantom.head import phantom_package

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    package = phantom_package(seed, texture_size=texture_size)
    save_package(package, out_dir / PHANTOM)
    keys = package.textures
    package.textures = linear7_textures(keys.images, keys.weights, package.n_parameters, seed=seed)
    package.speaker = f"{package.speaker}-linear7"
    package.provenance = {**package.provenance, "texture_model": "linear, 7 textures fitted to "
                          f"{N_FRAMES} synthetic frames (key blend x shading fields)"}
    save_package(package, out_dir / LINEAR7)
    return {"phantom": out_dir / PHANTOM, "linear7": out_dir / LINEAR7}


def create_parser():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="folder to write phantom.cpkg and linear7.cpkg into")
    parser.add_argument("--texture-size", type=int, default=1024, help="texture height and width (default 1024)")
    parser.add_argument("--seed", type=int, default=0)
    return parser


def main(argv=None):
    args = create_parser().parse_args(argv)
    for name, path in build_packages(args.out, texture_size=args.texture_size, seed=args.seed).items():
        print(f"{name}: {path} ({path.stat().st_size / 2**20:.1f} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
