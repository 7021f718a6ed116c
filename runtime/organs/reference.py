"""Speech organs in pure numpy: where each organ's vertices are at alpha (the GPU's reference).

A rigid organ (:class:`runtime.package.RigidMotion`) moves as one body::

    x(alpha) = pivot + R_n(a_n) ... R_2(a_2) R_1(a_1) (x - pivot) + sum_k a_k t_k

with one step per parameter that moves it, in the package's parameter order: ``R_k(a)`` the
rotation by ``degrees_per_sd * a`` about the step's unit axis (right-handed), ``t_k`` its
translation in mm per SD, and ``a_k`` the parameter clamped to the step's range. The first
step's rotation is applied first; the translations add after every rotation (so a jaw that
advances and opens turns about its advanced condyles). As a (4, 4) matrix acting on column
vectors ``[x, 1]`` that is :func:`rigid_transform`. A step may name a *channel* instead of a
parameter (:data:`runtime.pose.EYE_CHANNELS`: ``blink``, ``gaze_yaw``, ``gaze_pitch``): its value
comes from the frame's channel values in the channel's own unit (``degrees_per_sd`` is then
degrees per unit, 1 for a gaze angle), 0 when the frame has none; channel steps compose after the
parameter steps, in their own order. So any organ can follow gaze or blink. A linear organ
(:class:`runtime.package.LinearMotion`) is articulated as the face is, ``V + sum_k alpha_k B_k``.
"""

from __future__ import annotations

import numpy as np

from runtime.geometry.model import vertex_normals
from runtime.package.records import LinearMotion, RigidMotion
from runtime.pose import EYE_CHANNELS

__all__ = ["organ_normals", "organ_vertices", "rigid_transform", "rotation_matrix", "step_indices"]


def rotation_matrix(axis, degrees):
    """Rotation by ``degrees`` about the unit ``axis`` (right-handed; Rodrigues' formula).

    Parameters
    ----------
    axis : (3,) float array, unit
    degrees : float

    Returns
    -------
    (3, 3) float64 array
    """
    x, y, z = np.asarray(axis, dtype=np.float64)
    theta = np.deg2rad(float(degrees))
    c, s = np.cos(theta), np.sin(theta)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    # R = I + sin(t) K + (1 - cos(t)) K^2
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def step_indices(motion, parameter_names):
    """Index into alpha of each step's parameter; None for a step that follows a channel.

    Raises
    ------
    KeyError
        A step names neither a parameter of ``parameter_names`` nor a channel.
    """
    index = {name: i for i, name in enumerate(parameter_names)}
    out = []
    for step in motion.steps:
        if step.parameter in index:
            out.append(index[step.parameter])
        elif step.parameter in EYE_CHANNELS:
            out.append(None)
        else:
            raise KeyError(f"organ motion names parameter {step.parameter!r}; the package has "
                           f"{', '.join(parameter_names)} (and the channels {', '.join(EYE_CHANNELS)})")
    return out


def rigid_transform(motion, alpha, parameter_names, channels=None):
    """The (4, 4) model matrix of a rigid organ at ``alpha`` (module docstring).

    Parameters
    ----------
    motion : runtime.package.RigidMotion
    alpha : (P,) float array, SD units
    parameter_names : sequence of str, the package's (alpha's order)
    channels : mapping of str to float, optional
        Values of the channels steps may follow (``blink`` 0..1, gaze in degrees); absent: 0.

    Returns
    -------
    (4, 4) float64 array, millimetres; ``x' = T[:3, :3] @ x + T[:3, 3]``
    """
    alpha = np.asarray(alpha, dtype=np.float64)
    rotation = np.eye(3)
    shift = np.zeros(3)
    for step, k in zip(motion.steps, step_indices(motion, parameter_names)):
        a = float(alpha[k]) if k is not None else float((channels or {}).get(step.parameter, 0.0))
        if step.range is not None:
            a = min(max(a, float(step.range[0])), float(step.range[1]))
        if step.degrees_per_sd:
            rotation = rotation_matrix(step.axis, step.degrees_per_sd * a) @ rotation
        shift += a * np.asarray(step.translation_mm_per_sd, dtype=np.float64)
    pivot = np.asarray(motion.pivot, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = pivot - rotation @ pivot + shift
    return out


def organ_vertices(organ, alpha, parameter_names, channels=None):
    """An organ's vertex positions at ``alpha`` (and the channels' values, see :func:`rigid_transform`).

    Parameters
    ----------
    organ : runtime.package.Organ
    alpha : (P,) float array, SD units
    parameter_names : sequence of str
    channels : mapping of str to float, optional

    Returns
    -------
    (V, 3) float64 array, millimetres
    """
    vertices = np.asarray(organ.vertices, dtype=np.float64)
    motion = organ.motion
    if isinstance(motion, LinearMotion):
        alpha = np.asarray(alpha, dtype=np.float64)
        # x[v, c] = V[v, c] + sum_k alpha[k] B[k, v, c]
        return vertices + np.einsum("k,kvc->vc", alpha, np.asarray(motion.basis, dtype=np.float64))
    if isinstance(motion, RigidMotion):
        t = rigid_transform(motion, alpha, parameter_names, channels)
        return vertices @ t[:3, :3].T + t[:3, 3]
    raise TypeError(f"organ {organ.name!r}: motion must be RigidMotion or LinearMotion, got {type(motion).__name__}")


def organ_normals(organ, alpha, parameter_names, channels=None):
    """Area-weighted unit vertex normals of the organ at ``alpha``, (V, 3) float64."""
    return vertex_normals(organ_vertices(organ, alpha, parameter_names, channels), np.asarray(organ.faces))
