"""Chain the cameras into one rig over the views that saw the board together.

Two views that saw the board in the same frame know their relative pose from the two
board poses: ``C_v C_u⁻¹ = T_vf T_uf⁻¹`` (``T_vf``: board → camera v in frame f). The
view graph has an edge between two views weighted by their shared frames; its maximum
spanning tree, walked from the best-connected view, chains every camera to one frame
with the most-shared (most reliable) links. Each link's relative pose is a robust
average over the shared frames (rotations: chordal mean of the candidates within a few
degrees of their medoid; translation: the median). Each frame's board pose is then the
average of what its views say.

World frame: the board in the **reference frame** (by default the frame the most views
saw; ties go to the earliest): origin at its first inner corner, x along its first row
of corners, y down its columns, z into the board (see :mod:`.board`).

Examples
--------
>>> import numpy as np
>>> Rs = np.array([np.eye(3), np.eye(3)]); ts = np.array([[0, 0, 1.0], [0, 0, 3.0]])
>>> R, t = average_pose(Rs, ts)
>>> R.round(6).tolist() == np.eye(3).tolist(), t.tolist()
(True, [0.0, 0.0, 2.0])
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree

from .intrinsics import CalibrationError, SingleCamera


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle in degrees of ``Ra Rbᵀ`` (broadcast over leading axes)."""
    tr = np.einsum("...ij,...ij->...", Ra, Rb)
    return np.degrees(np.arccos(np.clip((tr - 1) / 2, -1, 1)))


def project_to_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation nearest (Frobenius) to a 3 × 3 matrix."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def average_pose(Rs: np.ndarray, ts: np.ndarray, inlier_deg: float = 2.0):
    """Robust average of candidate poses ``(Rs (n, 3, 3), ts (n, 3))`` → ``(R, t)``.

    The rotation is the chordal mean of the candidates within ``inlier_deg`` (or 3 × the
    median distance, whichever is larger) of their medoid; the translation is the median
    of those candidates' translations.
    """
    Rs, ts = np.asarray(Rs), np.asarray(ts)
    d = rotation_angle_deg(Rs[:, None], Rs[None, :])
    medoid = int(np.argmin(d.sum(1)))
    dm = d[medoid]
    keep = dm <= max(inlier_deg, 3 * np.median(dm))
    return project_to_rotation(Rs[keep].sum(0)), np.median(ts[keep], axis=0)


def view_graph(singles: list[SingleCamera]) -> np.ndarray:
    """(V, V) int: frames where views u and v both saw the board (diagonal: own sightings)."""
    V = len(singles)
    seen = [set(s.frames.tolist()) for s in singles]
    return np.array([[len(seen[u] & seen[v]) for v in range(V)] for u in range(V)])


def check_connected(shared: np.ndarray, names: list[str]) -> None:
    """:class:`CalibrationError` naming the views not linked to the rest by shared frames."""
    off = shared * (1 - np.eye(len(shared), dtype=int))
    n, labels = connected_components(csr_matrix(off > 0), directed=False)
    if n > 1:
        main = np.bincount(labels).argmax()
        groups = [", ".join(names[i] for i in np.flatnonzero(labels == g))
                  for g in range(n) if g != main]
        raise CalibrationError(
            "the board was never seen by these views in the same frame as the others: "
            + "; ".join(groups) + ". Move the board where these views and their neighbours "
            "see it at the same time (each view needs frames shared with the rest of the rig)")


def _relative(single_u: SingleCamera, single_v: SingleCamera):
    """Candidates of ``C_v C_u⁻¹`` from the frames both saw."""
    iu = {int(f): k for k, f in enumerate(single_u.frames)}
    pairs = [(iu[int(f)], k) for k, f in enumerate(single_v.frames) if int(f) in iu]
    Rs, ts = [], []
    for a, b in pairs:
        R = single_v.R[b] @ single_u.R[a].T
        Rs.append(R)
        ts.append(single_v.t[b] - R @ single_u.t[a])
    return average_pose(np.array(Rs), np.array(ts))


def chain_cameras(singles: list[SingleCamera], names: list[str]):
    """World → camera poses of every view, in the frame of the best-connected view.

    Returns
    -------
    R : (V, 3, 3); t : (V, 3); tree : list of ``(parent, child)`` spanning-tree links.
    """
    shared = view_graph(singles)
    check_connected(shared, names)
    off = shared * (1 - np.eye(len(shared), dtype=int))
    weights = np.where(off > 0, off.max() + 1 - off, 0)  # max spanning tree as a min one
    tree = minimum_spanning_tree(csr_matrix(weights))
    tree = tree + tree.T
    root = int(np.argmax(off.sum(1)))
    order, parent = breadth_first_order(tree, root, directed=False)
    V = len(singles)
    R, t = np.zeros((V, 3, 3)), np.zeros((V, 3))
    R[root] = np.eye(3)
    links = []
    for v in order[1:]:
        u = int(parent[v])
        Rr, tr = _relative(singles[u], singles[v])
        R[v], t[v] = Rr @ R[u], Rr @ t[u] + tr
        links.append((u, int(v)))
    return R, t, links


def board_poses(singles: list[SingleCamera], R: np.ndarray, t: np.ndarray):
    """Board → world pose of every frame some view saw, averaged over those views.

    Returns
    -------
    frames : (F,) int, sorted; Rb : (F, 3, 3); tb : (F, 3); views_per_frame : (F,) int.
    """
    cands: dict[int, list] = {}
    for v, s in enumerate(singles):
        for k, f in enumerate(s.frames):
            Rb = R[v].T @ s.R[k]                   # board → world = C_v⁻¹ ∘ T_vf
            cands.setdefault(int(f), []).append((Rb, R[v].T @ (s.t[k] - t[v])))
    frames = np.array(sorted(cands))
    out = [average_pose(np.array([c[0] for c in cands[f]]), np.array([c[1] for c in cands[f]]))
           for f in frames]
    return (frames, np.array([o[0] for o in out]), np.array([o[1] for o in out]),
            np.array([len(cands[f]) for f in frames]))


def reference_frame(frames: np.ndarray, views_per_frame: np.ndarray,
                    requested: int | None = None) -> int:
    """Index into ``frames`` of the world's reference frame (see the module docstring)."""
    if requested is None:
        return int(np.argmax(views_per_frame))
    hit = np.flatnonzero(frames == int(requested))
    if hit.size == 0:
        raise CalibrationError(f"world frame {requested}: no view saw the board in that frame; "
                               f"frames with the board: {frames.min()}..{frames.max()}")
    return int(hit[0])


def to_board_world(R, t, Rb, tb, ref: int):
    """Re-express cameras and boards with board pose ``ref`` as the world frame."""
    R0, t0 = Rb[ref], tb[ref]
    Rn, tn = R @ R0, np.einsum("vij,j->vi", R, t0) + t
    Rbn = np.einsum("ji,fjk->fik", R0, Rb)
    tbn = np.einsum("ji,fj->fi", R0, tb - t0)
    return Rn, tn, Rbn, tbn
