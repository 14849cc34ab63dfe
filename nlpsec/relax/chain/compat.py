"""Compatibility of cells in consecutive slots: which cells a feasible move can join.

Cells C, C' of slots n, m are compatible when their boxes are at most |m - n| v_max dt
apart (every feasible trajectory's moves join compatible cells). The chain's DP needs,
for each cell, the best value over the compatible cells of a neighbouring slot:
:func:`max_compatible`, with a k-d tree over the ranked boxes, compiled with numba.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..slots import REL

__all__ = ["max_compatible", "LEAF_BOXES"]


def max_compatible(A: np.ndarray, FA: np.ndarray, B: np.ndarray, reach2: float,
                   frames=None, floor=None, visits=None) -> tuple[np.ndarray, np.ndarray]:
    """For each box B[j] (rows x0, x1, y0, y1 [m]): the largest FA[i] over the boxes A[i]
    at most sqrt(reach2) from it (-inf if none) and that i (-1 if none; of equal values,
    the first in a stable sort by decreasing FA). The reach is widened by 4e-6 of the
    boxes' scale (see below): never a compatible pair less.

    The same maximum as over every compatible pair, without listing the pairs: the A
    boxes are ranked by decreasing FA, put in a k-d tree (:class:`_Tree`), and for each
    B box :func:`_best_ranks` searches it for the best rank in reach, leaving every
    subtree whose best rank cannot win or whose hull is out of reach: a few hundred
    nodes and tens of box tests per B box where a scan of every pair would touch them all.

    ``frames`` = ((cos, sin) of A's frame, (cos, sin) of B's): the boxes are in frames
    rotated by those angles. The distance between two boxes is then bounded below by
    the distance of their projections on either frame's axes (projection shortens every
    distance), the larger of the two; in one frame that is the exact distance.

    ``floor`` (one value per B box, optional): only the A boxes above floor[j] count for
    B[j] (its result is -inf if none of them is in reach): exact wherever the caller keeps
    the larger of the result and floor[j].

    ``visits`` (an int64 array of one element, optional): the tree nodes the searches
    visit are added to visits[0], the measure of this call's work (it depends on the
    inputs only, and the time on it).
    """
    best = np.full(B.shape[0], -np.inf)
    src = np.full(B.shape[0], -1)
    order = np.argsort(-FA, kind="stable")
    order = order[FA[order] > -np.inf]          # -inf cannot be a maximum
    if not order.size or not B.shape[0]:
        return best, src
    # per view (A's frame, then B's): the boxes' intervals (lo u, hi u, lo v, hi v), A's
    # in rank order, with coordinates centred on B's boxes; the reach is widened by far
    # more than the rounding of any gap (4e-6 of the geometry's scale, against a few ulps)
    two = frames is not None and not (frames[0][0] == frames[1][0] and frames[0][1] == frames[1][1])
    (ca, sa), (cb, sb) = frames if frames is not None else ((1.0, 0.0), (1.0, 0.0))
    a0, b0, a1, b1, scale = _views(np.ascontiguousarray(A, dtype=float), order, np.ascontiguousarray(B, dtype=float),
                                   float(ca), float(sa), float(cb), float(sb), two, 1 + 4 * REL)
    scale = max(scale, math.sqrt(reach2))
    limit = (math.sqrt(reach2) * (1 + 1e3 * REL) + 4e-6 * scale) ** 2
    # only the A boxes above floor[j] count for B[j]: the first cap[j] ranks
    FAs = FA[order]
    cap = np.full(B.shape[0], order.size, dtype=np.int64)
    if floor is not None:
        cap = np.searchsorted(-FAs, -np.asarray(floor, dtype=float), side="left").astype(np.int64)
    tree = _Tree.of(a0, a1)
    out = np.empty(B.shape[0], dtype=np.int64)
    count = np.zeros(1, dtype=np.int64) if visits is None else visits
    _best_ranks(a0, b0, a1, b1, two, limit, tree.items, tree.hull, tree.minrank, tree.leaf0,
                LEAF_BOXES, cap, out, count)
    hit = out < cap
    best[hit], src[hit] = FAs[out[hit]], order[out[hit]]
    return best, src


#: A boxes per leaf of :class:`_Tree`, at most.
LEAF_BOXES = 8


@dataclass(frozen=True)
class _Tree:
    """A k-d tree over the A boxes (rank order): node k's children are 2k + 1 and 2k + 2,
    the nodes from ``leaf0`` on are the leaves; leaf k holds the ranks
    items[(k - leaf0) LEAF_BOXES : ... + LEAF_BOXES] (ascending; n = none). Each inner
    node splits its boxes at the median of their centres along the axis where they
    spread most. ``minrank[k]`` is the smallest rank under node k (n if none),
    ``hull[k]`` the hull of its boxes in both views (lo u, hi u, lo v, hi v in the first,
    then in the second). Any grouping gives the same answers (a hull holds its boxes);
    the spatial split only makes the search short."""

    items: np.ndarray
    hull: np.ndarray
    minrank: np.ndarray
    leaf0: int

    @classmethod
    def of(cls, a0: np.ndarray, a1: np.ndarray) -> "_Tree":
        n = a0.shape[0]
        leaves = 1 << max(0, math.ceil(math.log2(max(n, 1) / LEAF_BOXES)))
        items = np.full(leaves * LEAF_BOXES, n, dtype=np.int64)
        hull = np.empty((2 * leaves - 1, 8))
        minrank = np.empty(2 * leaves - 1, dtype=np.int64)
        _build_tree(np.ascontiguousarray(a0), np.ascontiguousarray(a1), items, hull, minrank, leaves, LEAF_BOXES)
        return cls(items, hull, minrank, leaves - 1)


@njit(nogil=True, cache=True)
def _build_tree(a0, a1, items, hull, minrank, leaves, leaf):
    """Fill :class:`_Tree`'s arrays: the boxes' ranks are split at medians (quickselect)
    down to ``leaves`` runs of at most ``leaf``, each run spread over its leaf's slots."""
    n = a0.shape[0]
    cu = 0.5 * (a0[:, 0] + a0[:, 1])
    cv = 0.5 * (a0[:, 2] + a0[:, 3])
    perm = np.arange(n)
    lo = np.zeros(2 * leaves - 1, dtype=np.int64)
    hi = np.zeros(2 * leaves - 1, dtype=np.int64)
    hi[0] = n
    for k in range(leaves - 1):   # the inner nodes, each before its children
        s, e = lo[k], hi[k]
        m = (s + e) // 2
        if e - s > 2:
            su, sv = -np.inf, -np.inf
            mu, mv = np.inf, np.inf
            for p in range(s, e):   # cu, cv, perm stay aligned: sequential reads
                su, mu = max(su, cu[p]), min(mu, cu[p])
                sv, mv = max(sv, cv[p]), min(mv, cv[p])
            if su - mu >= sv - mv:
                _select(cu, cv, perm, s, e, m)
            else:
                _select(cv, cu, perm, s, e, m)
        lo[2 * k + 1], hi[2 * k + 1] = s, m
        lo[2 * k + 2], hi[2 * k + 2] = m, e
    for k in range(2 * leaves - 2, -1, -1):   # each node after its children
        for t in range(8):
            hull[k, t] = np.inf if t % 2 == 0 else -np.inf
        if k >= leaves - 1:
            base = (k - leaves + 1) * leaf
            c = 0
            for p in range(lo[k], hi[k]):   # insertion sort of the run by rank
                r = perm[p]
                i = base + c
                while i > base and items[i - 1] > r:
                    items[i] = items[i - 1]
                    i -= 1
                items[i] = r
                c += 1
                for t in range(4):
                    if t % 2 == 0:
                        hull[k, t] = min(hull[k, t], a0[r, t])
                        hull[k, 4 + t] = min(hull[k, 4 + t], a1[r, t])
                    else:
                        hull[k, t] = max(hull[k, t], a0[r, t])
                        hull[k, 4 + t] = max(hull[k, 4 + t], a1[r, t])
            minrank[k] = items[base]
        else:
            x, y = 2 * k + 1, 2 * k + 2
            minrank[k] = min(minrank[x], minrank[y])
            for t in range(8):
                hull[k, t] = min(hull[x, t], hull[y, t]) if t % 2 == 0 else max(hull[x, t], hull[y, t])


@njit(nogil=True, cache=True)
def _select(key, other, perm, s, e, m):
    """Reorder key[s:e] so that key[m] has the smaller keys before it and the larger
    after it (Hoare's quickselect), ``other`` and ``perm`` along with it."""
    e -= 1
    while s < e:
        pivot = key[(s + e) // 2]
        i, j = s, e
        while i <= j:
            while key[i] < pivot:
                i += 1
            while key[j] > pivot:
                j -= 1
            if i <= j:
                key[i], key[j] = key[j], key[i]
                other[i], other[j] = other[j], other[i]
                perm[i], perm[j] = perm[j], perm[i]
                i += 1
                j -= 1
        if m <= j:
            e = j
        elif m >= i:
            s = i
        else:
            return


@njit(nogil=True, cache=True)
def _best_ranks(a0, b0, a1, b1, two, limit, items, hull, minrank, leaf0, leaf, cap, out, visits):
    """out[j]: the smallest rank of an A box within sqrt(limit) of B box j in both views
    (a0, b0: A's and B's boxes in the first, rows lo u, hi u, lo v, hi v, A in rank
    order; a1, b1 in the second, used when ``two``), among ranks < cap[j]; cap[j] if none.

    A depth-first search of :class:`_Tree`, the child with the better rank first: a node
    is left when its best rank cannot win or its hull is out of reach of the B box (in
    either view); a node whose hull lies wholly within reach gives its best rank at once
    (every box in it is in reach); a leaf is scanned in rank order up to its first box in
    reach. The gap between two boxes on an axis is max(lo_A - hi_B, lo_B - hi_A, 0); a
    pair is within reach when gap_u² + gap_v² <= limit. visits[0] gains the nodes taken
    from the stack.
    """
    stack = np.empty(2 * int(math.log2(hull.shape[0] + 1)) + 4, dtype=np.int64)
    seen = 0
    for j in range(b0.shape[0]):
        best = cap[j]
        lu, hu, lv, hv = b0[j, 0], b0[j, 1], b0[j, 2], b0[j, 3]
        mu, nu, mv, nv = b1[j, 0], b1[j, 1], b1[j, 2], b1[j, 3]
        stack[0] = 0
        top = 1
        while top:
            top -= 1
            seen += 1
            k = stack[top]
            if minrank[k] >= best:
                continue
            h = hull[k]
            if _gap2(h[0], h[1], h[2], h[3], lu, hu, lv, hv) > limit:
                continue
            whole = _far2(h[0], h[1], h[2], h[3], lu, hu, lv, hv) <= limit
            if two:
                if _gap2(h[4], h[5], h[6], h[7], mu, nu, mv, nv) > limit:
                    continue
                whole = whole and _far2(h[4], h[5], h[6], h[7], mu, nu, mv, nv) <= limit
            if whole:
                best = minrank[k]
                continue
            if k >= leaf0:
                for p in range((k - leaf0) * leaf, (k - leaf0 + 1) * leaf):
                    r = items[p]
                    if r >= best:
                        break
                    if _apart(a0, r, lu, hu, lv, hv, limit):
                        continue
                    if two and _apart(a1, r, mu, nu, mv, nv, limit):
                        continue
                    best = r
                    break
                continue
            x, y = 2 * k + 1, 2 * k + 2
            if minrank[x] > minrank[y]:
                x, y = y, x
            stack[top] = y      # the better child on top: searched first
            stack[top + 1] = x
            top += 2
        out[j] = best
    visits[0] += seen


@njit(nogil=True, cache=True, inline="always")
def _apart(a, r, lu, hu, lv, hv, limit) -> bool:
    """Whether box a[r] is farther than sqrt(limit) from the box (lu, hu, lv, hv)."""
    return _gap2(a[r, 0], a[r, 1], a[r, 2], a[r, 3], lu, hu, lv, hv) > limit


@njit(nogil=True, cache=True, inline="always")
def _gap2(alu, ahu, alv, ahv, lu, hu, lv, hv) -> float:
    """The squared distance between the boxes (alu, ahu, alv, ahv) and (lu, hu, lv, hv)
    (each lo u, hi u, lo v, hi v)."""
    gu = max(alu - hu, lu - ahu, 0.0)
    gv = max(alv - hv, lv - ahv, 0.0)
    return gu * gu + gv * gv


@njit(nogil=True, cache=True, inline="always")
def _far2(alu, ahu, alv, ahv, lu, hu, lv, hv) -> float:
    """The squared distance from the box (lu, hu, lv, hv) to the farthest point of the
    box (alu, ahu, alv, ahv): every point of that box is at most this far from it."""
    fu = max(lu - alu, ahu - hu, 0.0)
    fv = max(lv - alv, ahv - hv, 0.0)
    return fu * fu + fv * fv


@njit(nogil=True, cache=True)
def _views(A, order, B, ca, sa, cb, sb, two, grow):
    """(a0, b0, a1, b1, scale): the boxes A[order] and B (rows x0, x1, y0, y1 in their
    frames, (ca, sa) and (cb, sb)) as intervals (lo u, hi u, lo v, hi v) in A's frame
    (a0, b0) and in B's (a1, b1; the same arrays unless ``two``), each view centred on
    B's boxes; ``scale``, the largest coordinate. A box in the other frame is the
    bounding box of its rotation: half extents hu |cos δ| + hv |sin δ| and
    hu |sin δ| + hv |cos δ|, rounded outward (``grow``, and 1e-9 of the coordinates for
    the rotation's rounding)."""
    n, m = order.shape[0], B.shape[0]
    own_a, own_b = np.empty((n, 4)), np.empty((m, 4))   # centre u, v, half u, v
    for i in range(n):
        r = order[i]
        own_a[i, 0], own_a[i, 1] = 0.5 * (A[r, 0] + A[r, 1]), 0.5 * (A[r, 2] + A[r, 3])
        own_a[i, 2], own_a[i, 3] = 0.5 * (A[r, 1] - A[r, 0]) * grow, 0.5 * (A[r, 3] - A[r, 2]) * grow
    for j in range(m):
        own_b[j, 0], own_b[j, 1] = 0.5 * (B[j, 0] + B[j, 1]), 0.5 * (B[j, 2] + B[j, 3])
        own_b[j, 2], own_b[j, 3] = 0.5 * (B[j, 1] - B[j, 0]) * grow, 0.5 * (B[j, 3] - B[j, 2]) * grow
    if two:
        b_in_a, a_in_b = _rotated(own_b, cb, sb, ca, sa, grow), _rotated(own_a, ca, sa, cb, sb, grow)
        a0, b0, s0 = _intervals(own_a, b_in_a)
        a1, b1, s1 = _intervals(a_in_b, own_b)
        return a0, b0, a1, b1, max(s0, s1)
    a0, b0, s0 = _intervals(own_a, own_b)
    return a0, b0, a0, b0, s0


@njit(nogil=True, cache=True)
def _rotated(box, c_from, s_from, c_to, s_to, grow):
    """Boxes (centre u, v, half u, v) of the frame (c_from, s_from) as bounding boxes in
    the frame (c_to, s_to), rounded outward."""
    out = np.empty_like(box)
    cd = abs(c_from * c_to + s_from * s_to)       # |cos δ|
    sd = abs(s_from * c_to - c_from * s_to)       # |sin δ|
    for i in range(box.shape[0]):
        u, v, hu, hv = box[i, 0], box[i, 1], box[i, 2], box[i, 3]
        x, y = c_from * u - s_from * v, s_from * u + c_from * v          # to global
        pad = 1e-9 * (1.0 + abs(x) + abs(y))                             # the rotation's rounding
        out[i, 0], out[i, 1] = c_to * x + s_to * y, -s_to * x + c_to * y
        out[i, 2], out[i, 3] = (hu * cd + hv * sd) * grow + pad, (hu * sd + hv * cd) * grow + pad
    return out


@njit(nogil=True, cache=True)
def _intervals(a, b):
    """Boxes (centre u, v, half u, v) of one frame as intervals (lo u, hi u, lo v, hi v),
    centred on b's mean centre, and the largest coordinate."""
    ou, ov = 0.0, 0.0
    for j in range(b.shape[0]):
        ou += b[j, 0]
        ov += b[j, 1]
    ou, ov = ou / max(b.shape[0], 1), ov / max(b.shape[0], 1)
    scale = 0.0
    out = []
    for box in (a, b):
        iv = np.empty_like(box)
        for i in range(box.shape[0]):
            u, v = box[i, 0] - ou, box[i, 1] - ov
            iv[i, 0], iv[i, 1], iv[i, 2], iv[i, 3] = u - box[i, 2], u + box[i, 2], v - box[i, 3], v + box[i, 3]
            for t in range(4):
                scale = max(scale, abs(iv[i, t]))
        out.append(iv)
    return out[0], out[1], scale
