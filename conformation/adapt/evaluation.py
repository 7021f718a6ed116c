"""How faithfully ``adapt`` moves a head: phantom heads with known articulation.

A phantom's own articulation (:meth:`conformation.phantom.head.Phantom.shape`) is the truth for
its neutral head; another seed's speaker adapted onto that head is compared with it over a sweep
of each parameter to -sd and +sd (the others at 0), vertex by vertex. The baselines are the
still head (no motion) and the *copied columns*: each head vertex takes the speaker's column at
its place as it is, untransferred (:func:`conformation.adapt.transfer.copied_columns`).
"""

from __future__ import annotations

import numpy as np

from conformation.adapt.head import Head

__all__ = ["phantom_head", "phantom_onto_phantom", "sweep_alphas"]


def phantom_head(phantom):
    """A phantom's neutral head as a user would give it (its mesh, UVs, first key texture)."""
    return Head(vertices=np.asarray(phantom.neutral, dtype=np.float64), faces=np.asarray(phantom.faces, np.int64),
                uv=np.asarray(phantom.uv, dtype=np.float64), texture=phantom.key_textures()[0],
                landmarks=dict(phantom.landmarks),
                source={"file": f"phantom seed {phantom.seed}", "mesh": f"phantom-{phantom.seed}", "units": "mm",
                        "vertices": len(phantom.neutral), "faces": len(phantom.faces)})


def sweep_alphas(n_parameters, sd=2.0):
    """(2P, P) float64: each parameter at -sd and +sd, the others at 0."""
    out = np.zeros((2 * n_parameters, n_parameters))
    for k in range(n_parameters):
        out[2 * k, k], out[2 * k + 1, k] = -sd, sd
    return out


def _stats(err):
    return {"mean_mm": float(err.mean()), "p95_mm": float(np.percentile(err, 95))}


def _errors(adapted, copied, still, mask, names):
    return {"adapted": _stats(adapted[:, mask]), "copied": _stats(copied[:, mask]), "still": _stats(still[:, mask]),
            "per_parameter": {n: float(adapted[2 * k:2 * k + 2][:, mask].mean()) for k, n in enumerate(names)}}


def phantom_onto_phantom(speaker, target, *, sd=2.0, organs=False, scale=True):
    """A phantom speaker adapted onto another phantom's neutral head.

    The phantoms come from the caller (``conformation.phantom.head.phantom_package`` and
    ``make_phantom``: the builder's wings never import the phantoms, which sit above them).

    Parameters
    ----------
    speaker : runtime.package.ConformationPackage, a phantom's package
    target : conformation.phantom.head.Phantom, the head and its true articulation
    sd : float, the sweep's reach
    organs : bool, fit the organs too (they do not change the face's motion)
    scale : bool, the transfer's anatomy scale

    Returns
    -------
    dict with ``adapted``, ``copied`` and ``still`` (each ``mean_mm`` and ``p95_mm`` over the
    sweep's poses and the head's vertices) and ``per_parameter`` (the adapted mean per parameter);
    ``moving``, the same over the vertices the truth moves by more than 0.5 mm in some pose;
    ``result`` (the :class:`conformation.adapt.build.Adapted`)
    """
    from conformation.adapt.build import adapt_package
    from conformation.adapt.transfer import copied_columns

    result = adapt_package(speaker, phantom_head(target), organs=organs, scale=scale,
                           where=f"phantom seed {target.seed}")
    pkg = result.package
    alphas = sweep_alphas(pkg.n_parameters, sd)
    truth = target.shape(alphas)                                          # (2P, V, 3)
    adapted = np.linalg.norm(pkg.articulate(alphas) - truth, axis=-1)
    copied = copied_columns(speaker, result.transfer)
    moved = np.asarray(pkg.mean, np.float64)[None] + np.einsum("tp,pvc->tvc", alphas, copied)
    copied_err = np.linalg.norm(moved - truth, axis=-1)
    still = np.linalg.norm(np.asarray(pkg.mean, np.float64)[None] - truth, axis=-1)
    names = pkg.parameter_names
    moving = (np.linalg.norm(truth - np.asarray(target.neutral)[None], axis=-1) > 0.5).any(axis=0)
    return {**_errors(adapted, copied_err, still, np.ones(len(moving), bool), names),
            "moving": _errors(adapted, copied_err, still, moving, names), "result": result}
