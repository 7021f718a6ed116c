"""The mouth slit on both sides of a build: the generic mesh's lip contour and the session's.

A closed mouth on a scanned head is a seam: the upper lip's skin curls down and back, the lower
lip's up and back, and the two touch along a line from one mouth corner to the other (the
stomion in the middle). That line is the inner lip contour, the one a motion-capture session's
``lip_contour`` markers follow. It is found on the generic mesh as the front edge of the contact
between the two lips (:func:`generic_lip_contour`): vertices of the mouth region whose normal
points down (upper lip) lying within a small gap of a vertex whose normal points up (lower lip)
and faces it, the most anterior such vertex per thin vertical strip, the corners being the
``cheilion_l`` / ``cheilion_r`` landmarks.

The session's contour markers are split by side of the slit (:func:`session_lip_contour`): in the
frame where the markers spread most vertically (the mouth most open), the two outermost markers
are the corners, the others lie above or below the line joining them. :func:`lip_sides` labels
every vertex of the generic as upper or lower lip by which contour it is geodesically nearer,
so markers of one lip are located on that lip only, the slit kept between them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from conformation.registration import weld

__all__ = ["LipContour", "SessionContour", "generic_lip_contour", "lip_sides", "session_lip_contour",
           "welded_normals"]

#: Gap (fraction of the mouth width) under which an upper and a lower lip vertex touch.
CONTACT_GAP = 0.1
#: Width of the vertical strips (fraction of the mouth width) each giving one contour vertex.
STRIP = 1.0 / 40.0


@dataclass
class LipContour:
    """The generic's inner lip contour, right corner to left corner.

    Attributes
    ----------
    upper, lower : (K,) int64 and (J,) int64, vertex indices, each starting at ``cheilion_r``
        and ending at ``cheilion_l``, ordered by x (the subject's right to left)
    """

    upper: np.ndarray
    lower: np.ndarray


@dataclass
class SessionContour:
    """The session's lip-contour markers by side of the slit.

    Attributes
    ----------
    corners : (str, str), the right (-x) and left (+x) corner markers
    upper, lower : list of str, the markers above / below the slit, ordered by x
    frame : int, the frame (mouth most open) the split was read from
    line : (2, 3) float64, the corners' positions in that frame (the slit's chord)
    """

    corners: tuple
    upper: list
    lower: list
    frame: int
    line: np.ndarray

    def side(self, points):
        """+1 above the slit's chord, -1 below, for points (N, 3) of :attr:`frame`."""
        a, b = self.line
        p = np.asarray(points, dtype=np.float64)
        chord = a[1] + (p[:, 0] - a[0]) / (b[0] - a[0]) * (b[1] - a[1])
        return np.where(p[:, 1] > chord, 1, -1).astype(np.int8)


def welded_normals(vertices, faces):
    """Area-weighted vertex normals (V, 3), the same for coincident UV-seam copies."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    rep = weld(v)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, rep[f[:, k]], fn)
    vn = vn[rep]
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


def _front_per_strip(vertices, idx, x0, width):
    """The most anterior of ``idx`` per strip of x, then only those not behind their neighbours.

    A strip whose front contact was missed (its normal not vertical enough) picks a contact
    deep in the seam; such a vertex is dropped when it lies more than 3 % of the mouth width
    behind the second most anterior of its six neighbours along the contour.
    """
    v = vertices
    strip = np.floor((v[idx, 0] - x0) / (STRIP * width)).astype(np.int64)
    order = np.lexsort((-v[idx, 2], strip))
    first = np.ones(len(order), dtype=bool)
    first[1:] = strip[order][1:] != strip[order][:-1]
    front = idx[order[first]]
    front = front[np.argsort(v[front, 0])]
    z = v[front, 2]
    keep = np.ones(len(front), dtype=bool)
    for i in range(len(front)):
        near = np.sort(z[max(i - 3, 0):i + 4])
        keep[i] = z[i] >= (near[-2] if len(near) > 1 else near[-1]) - 0.03 * width
    return front[keep]


def generic_lip_contour(vertices, faces, landmarks):
    """The inner lip contour of a closed mouth (module docstring), or None when there is none.

    Parameters
    ----------
    vertices : (V, 3) float64, x to the subject's left, y up, z forward
    faces : (F, 3) int
    landmarks : dict, name -> vertex index; needs ``cheilion_l`` and ``cheilion_r``

    Returns
    -------
    LipContour or None
        None when a cheilion is missing or fewer than 3 contact vertices are found on either
        lip (an open mouth, or a mesh whose lips never come close).
    """
    if "cheilion_l" not in landmarks or "cheilion_r" not in landmarks:
        return None
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    cl, cr = int(landmarks["cheilion_l"]), int(landmarks["cheilion_r"])
    width = float(np.linalg.norm(v[cl] - v[cr]))
    if not width > 0:
        return None
    centre = 0.5 * (v[cl] + v[cr])
    normals = welded_normals(v, f)
    rep = weld(v)
    used = np.unique(rep[f])
    box = used[(np.abs(v[used, 0] - centre[0]) < 0.55 * width) & (np.abs(v[used, 1] - centre[1]) < 0.3 * width) &
               (v[used, 2] > min(v[cl, 2], v[cr, 2]) - 0.3 * width)]
    down, up = box[normals[box, 1] < -0.2], box[normals[box, 1] > 0.2]
    if len(down) < 3 or len(up) < 3:
        return None

    def touching(a, b):
        # a's vertices within the gap of the surface of b's faces, where that surface faces them.
        from conformation.matching.distance import ExactSurface

        inside = np.isin(rep[f], b).all(axis=1)
        if not inside.any():
            return a[:0]
        c = ExactSurface(v, f[inside]).query(v[a])
        dist = np.linalg.norm(c.points - v[a], axis=1)
        facing = np.einsum("ij,ij->i", normals[a], c.normals) < -0.3
        return a[facing & (dist < CONTACT_GAP * width)]

    chains = []
    for a, b in ((down, up), (up, down)):
        contact = touching(a, b)
        if len(contact) < 3:
            return None
        front = _front_per_strip(v, contact, centre[0], width)
        front = front[(v[front, 0] > v[cr, 0]) & (v[front, 0] < v[cl, 0])]
        chains.append(np.concatenate([[cr], front, [cl]]).astype(np.int64))
    return LipContour(upper=chains[0], lower=chains[1])


def session_lip_contour(points, labels):
    """Split the lip-contour markers by side of the mouth slit (module docstring).

    Parameters
    ----------
    points : (T, K, 3) float64, the markers over the frames, head motion removed
    labels : list of K str

    Returns
    -------
    SessionContour or None when there are fewer than 4 markers
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[1] < 4:
        return None
    frame = int(np.argmax(np.ptp(p[:, :, 1], axis=1)))
    at = p[frame]
    r, l = int(np.argmin(at[:, 0])), int(np.argmax(at[:, 0]))
    out = SessionContour(corners=(labels[r], labels[l]), upper=[], lower=[], frame=frame, line=at[[r, l]].copy())
    side = out.side(at)
    for i in np.argsort(at[:, 0]):
        if i not in (r, l):
            (out.upper if side[i] > 0 else out.lower).append(labels[i])
    return out


def lip_sides(vertices, faces, contour):
    """+1 for vertices geodesically nearer the upper contour, -1 for the lower, (V,) int8.

    The corners (on both contours) and the vertices as near to both are 0. Distances run along
    the welded mesh's edges, so the two lips, which touch across the slit, are told apart: the
    path between them goes round the corner or through the mouth.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    rep = weld(v)
    fw = rep[f]
    edges = np.concatenate([fw[:, [0, 1]], fw[:, [1, 2]], fw[:, [2, 0]]])
    edges = edges[edges[:, 0] != edges[:, 1]]
    length = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    graph = sp.coo_matrix((length, (edges[:, 0], edges[:, 1])), shape=(len(v), len(v))).tocsr()
    ends = {int(rep[contour.upper[0]]), int(rep[contour.upper[-1]])}
    up = sorted({int(i) for i in rep[contour.upper]} - ends)
    lo = sorted({int(i) for i in rep[contour.lower]} - ends)
    d_up = dijkstra(graph, directed=False, indices=up, min_only=True)
    d_lo = dijkstra(graph, directed=False, indices=lo, min_only=True)
    # Vertices neither contour reaches (an eyeball of its own) are on neither side.
    reached = np.isfinite(d_up) & np.isfinite(d_lo)
    side = np.zeros(len(v), dtype=np.int8)
    side[reached] = np.sign(d_lo[reached] - d_up[reached])
    side[list(ends)] = 0
    return side[rep]
