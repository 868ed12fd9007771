"""Compiled (numba) kernels of the registration stage, in one file on purpose.

numba's on-disk cache keys a compiled function on the file it lives in only: a kernel cached
with an inlined call into another file's kernel would keep the old callee after that file
changed (stale machine code, wrong answers or a crash). With every kernel here, any edit
invalidates them all. The Python-facing code (input checks, shapes, docs) is in
:mod:`~zeropose.registration.neighbours` (fixed-radius neighbours on a voxel grid) and
:mod:`~zeropose.registration.icp` (the ICP loop); nothing else should call these directly.
Conventions: arrays are C-contiguous float64 / int64 as the callers prepare them; no checks here.
"""

from __future__ import annotations

import math

import numpy as np

from zeropose.registration._jit import njit


# --- fixed-radius neighbours on a uniform voxel grid (zeropose.registration.neighbours) ---


@njit
def bounds(pts):  # pragma: no cover - compiled
    """Per-axis (min (3,), max (3,)) of points (M >= 1, 3); nan anywhere gives nan bounds."""
    lo = pts[0].copy()
    hi = pts[0].copy()
    for p in range(len(pts)):
        for a in range(3):
            v = pts[p, a]
            if v != v:
                lo[a] = np.nan
                hi[a] = np.nan
            elif v < lo[a]:
                lo[a] = v
            elif v > hi[a]:
                hi[a] = v
    return lo, hi


@njit
def bucket(pts, origin, cell, dims):  # pragma: no cover - compiled
    """Counting sort of the points by cell: (order (M,) int64, starts (cells + 1,) int64)."""
    m = len(pts)
    n_cells = dims[0] * dims[1] * dims[2]
    flat = np.empty(m, dtype=np.int64)
    counts = np.zeros(n_cells + 1, dtype=np.int64)
    inv = 1.0 / cell
    for p in range(m):
        i = min(int((pts[p, 0] - origin[0]) * inv), dims[0] - 1)
        j = min(int((pts[p, 1] - origin[1]) * inv), dims[1] - 1)
        k = min(int((pts[p, 2] - origin[2]) * inv), dims[2] - 1)
        flat[p] = (i * dims[1] + j) * dims[2] + k
        counts[flat[p] + 1] += 1
    for c in range(n_cells):
        counts[c + 1] += counts[c]
    order = np.empty(m, dtype=np.int64)
    fill = counts[:n_cells].copy()
    for p in range(m):  # stable: a cell's points keep their input order
        order[fill[flat[p]]] = p
        fill[flat[p]] += 1
    return order, counts


@njit
def _cell_range(qx, qy, qz, origin, inv, dims, rings):  # pragma: no cover - compiled
    """Cells (x0, x1, y0, y1, z0, z1), inclusive, within ``rings`` of a query's cell, clipped to
    the grid; empty (x0 > x1) for a query that is not finite or lies farther out."""
    fx = math.floor((qx - origin[0]) * inv)
    fy = math.floor((qy - origin[1]) * inv)
    fz = math.floor((qz - origin[2]) * inv)
    lo = -rings - 1.0
    if not (lo < fx < dims[0] + rings and lo < fy < dims[1] + rings and lo < fz < dims[2] + rings):
        return 1, 0, 1, 0, 1, 0  # also false for nan
    cx, cy, cz = int(fx), int(fy), int(fz)
    return (max(cx - rings, 0), min(cx + rings, dims[0] - 1), max(cy - rings, 0), min(cy + rings, dims[1] - 1),
            max(cz - rings, 0), min(cz + rings, dims[2] - 1))


@njit
def _row_span(qx, qy, qz, ix, iy, origin, cell, inv, r2, z0, z1):  # pragma: no cover - compiled
    """Cells (za, zb) of row (ix, iy) that can hold points within sqrt(r2) of the query: the
    z range the sphere leaves over the row's xy box (za > zb when it misses the row). Widened by
    a hair against rounding, so that no point within the radius is missed."""
    xl = origin[0] + ix * cell
    yl = origin[1] + iy * cell
    dx = max(xl - qx, qx - (xl + cell), 0.0)
    dy = max(yl - qy, qy - (yl + cell), 0.0)
    rem = r2 * (1.0 + 1e-9) - dx * dx - dy * dy
    if rem < 0.0:
        return 1, 0
    zr = math.sqrt(rem) + 1e-7 * cell
    za = max(z0, int(math.floor((qz - zr - origin[2]) * inv)))
    zb = min(z1, int(math.floor((qz + zr - origin[2]) * inv)))
    return za, zb


@njit
def knn_within(q, pts, order, starts, dims, origin, cell, radius, out_d, out_i):  # pragma: no cover - compiled
    """Fill ``out_d`` / ``out_i`` (N, k) with each query's k nearest grid points within radius
    (see :meth:`NeighbourGrid.query`); the grid arrays are a :class:`NeighbourGrid`'s."""
    n, k = out_d.shape
    m = len(pts)
    r2 = radius * radius
    rings = int(math.ceil(radius / cell))
    inv = 1.0 / cell
    for a in range(n):
        for j in range(k):
            out_d[a, j] = np.inf
            out_i[a, j] = m
        qx, qy, qz = q[a, 0], q[a, 1], q[a, 2]
        x0, x1, y0, y1, z0, z1 = _cell_range(qx, qy, qz, origin, inv, dims, rings)
        if x0 > x1:
            continue
        cx = min(max(int(math.floor((qx - origin[0]) * inv)), x0), x1)
        cy = min(max(int(math.floor((qy - origin[1]) * inv)), y0), y1)
        found = 0
        bound = r2  # shrinks to the k-th best once k are found: farther rows are skipped
        # rows nearest the query's first (offsets 0, -1, +1, -2, ...), so the bound shrinks early
        for oxi in range(2 * rings + 1):
            ix = cx + ((oxi + 1) // 2) * (1 if oxi % 2 == 0 else -1)
            if ix < x0 or ix > x1:
                continue
            for oyi in range(2 * rings + 1):
                iy = cy + ((oyi + 1) // 2) * (1 if oyi % 2 == 0 else -1)
                if iy < y0 or iy > y1:
                    continue
                za, zb = _row_span(qx, qy, qz, ix, iy, origin, cell, inv, bound, z0, z1)
                if za > zb:
                    continue
                base = (ix * dims[1] + iy) * dims[2]
                # the cells za..zb of this row are consecutive, so are their points
                for p in range(starts[base + za], starts[base + zb + 1]):
                    dx = pts[p, 0] - qx
                    dy = pts[p, 1] - qy
                    dz = pts[p, 2] - qz
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 >= r2:
                        continue
                    idx = order[p]
                    if found == k and (d2 > out_d[a, k - 1] or (d2 == out_d[a, k - 1] and idx > out_i[a, k - 1])):
                        continue
                    # insertion into the sorted (d2, index) list
                    j = found if found < k else k - 1
                    while j > 0 and (out_d[a, j - 1] > d2 or (out_d[a, j - 1] == d2 and out_i[a, j - 1] > idx)):
                        out_d[a, j] = out_d[a, j - 1]
                        out_i[a, j] = out_i[a, j - 1]
                        j -= 1
                    out_d[a, j] = d2
                    out_i[a, j] = idx
                    if found < k:
                        found += 1
                    if found == k:
                        bound = out_d[a, k - 1]
        for j in range(found):
            out_d[a, j] = math.sqrt(out_d[a, j])


@njit
def count_within(q, pts, starts, dims, origin, cell, radius, out):  # pragma: no cover - compiled
    """Fill ``out`` (N,) with each query's number of grid points within ``radius`` (inclusive)."""
    r2 = radius * radius
    rings = max(int(math.ceil(radius / cell)), 1)
    inv = 1.0 / cell
    for a in range(len(q)):
        qx, qy, qz = q[a, 0], q[a, 1], q[a, 2]
        x0, x1, y0, y1, z0, z1 = _cell_range(qx, qy, qz, origin, inv, dims, rings)
        n = 0
        if z0 <= z1:
            for ix in range(x0, x1 + 1):
                for iy in range(y0, y1 + 1):
                    za, zb = _row_span(qx, qy, qz, ix, iy, origin, cell, inv, r2, z0, z1)
                    if za > zb:
                        continue
                    base = (ix * dims[1] + iy) * dims[2]
                    for p in range(starts[base + za], starts[base + zb + 1]):
                        dx = pts[p, 0] - qx
                        dy = pts[p, 1] - qy
                        dz = pts[p, 2] - qz
                        if dx * dx + dy * dy + dz * dz <= r2:
                            n += 1
        out[a] = n


# --- ICP (zeropose.registration.icp) ---


@njit
def _point_to_plane_step(s, q, n, w, ok, out):  # pragma: no cover - compiled
    """Linearised point-to-plane increment (4, 4) into ``out`` from current sources ``s``,
    targets ``q``, normals ``n`` (rows where ``ok``), weights ``w``."""
    A = np.zeros((6, 6))
    rhs = np.zeros(6)
    a = np.empty(6)
    for i in range(len(s)):
        if not ok[i]:
            continue
        a[0] = s[i, 1] * n[i, 2] - s[i, 2] * n[i, 1]
        a[1] = s[i, 2] * n[i, 0] - s[i, 0] * n[i, 2]
        a[2] = s[i, 0] * n[i, 1] - s[i, 1] * n[i, 0]
        a[3], a[4], a[5] = n[i, 0], n[i, 1], n[i, 2]
        b = -((s[i, 0] - q[i, 0]) * n[i, 0] + (s[i, 1] - q[i, 1]) * n[i, 1] + (s[i, 2] - q[i, 2]) * n[i, 2])
        for r in range(6):
            war = w[i] * a[r]
            rhs[r] += war * b
            for c in range(6):
                A[r, c] += war * a[c]
    tr = 0.0
    for r in range(6):
        tr += A[r, r]
    for r in range(6):
        A[r, r] += 1e-9 * tr + 1e-12
    x = np.linalg.solve(A, rhs)
    wx, wy, wz = x[0], x[1], x[2]
    theta = math.sqrt(wx * wx + wy * wy + wz * wz)
    K = np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])
    R = np.eye(3)
    if theta > 1e-12:
        R += math.sin(theta) / theta * K + (1.0 - math.cos(theta)) / (theta * theta) * (K @ K)
    else:
        R += K
    out[:] = np.eye(4)
    out[:3, :3] = R
    out[:3, 3] = x[3:]


@njit
def _rigid_step(s, q, w, ok, out):  # pragma: no cover - compiled
    """Weighted Kabsch increment (4, 4) into ``out`` mapping ``s`` onto ``q`` (rows where ``ok``)."""
    ws = 0.0
    cs = np.zeros(3)
    cd = np.zeros(3)
    for i in range(len(s)):
        if ok[i]:
            ws += w[i]
            for a in range(3):
                cs[a] += w[i] * s[i, a]
                cd[a] += w[i] * q[i, a]
    cs /= ws
    cd /= ws
    H = np.zeros((3, 3))
    for i in range(len(s)):
        if ok[i]:
            wi = w[i] / ws
            for a in range(3):
                for b in range(3):
                    H[a, b] += (s[i, a] - cs[a]) * (q[i, b] - cd[b]) * wi
    U, _, Vt = np.linalg.svd(H)
    D = np.eye(3)
    det = np.linalg.det(U @ Vt)
    D[2, 2] = -1.0 if det < 0 else 1.0
    R = Vt.T @ D @ U.T
    out[:] = np.eye(4)
    out[:3, :3] = R
    out[:3, 3] = cd - R @ cs


@njit
def icp_loop(src, tgt, nrm, fs, ft, g_pts, g_order, g_starts, g_dims, g_origin, g_cell, cuts, T, kk, use_feat,
              sigma, tol):  # pragma: no cover - compiled
    """The ICP iterations; updates ``T`` (4, 4) in place, returns (fitness, rmse, iterations)."""
    n = len(src)
    m = len(tgt)
    dist = np.empty((n, kk))
    idx = np.empty((n, kk), dtype=np.int64)
    cur = np.empty((n, 3))
    q = np.empty((n, 3))
    qn = np.empty((n, 3))
    d = np.empty(n)
    w = np.empty(n)
    ok = np.zeros(n, dtype=np.bool_)
    dT = np.eye(4)
    point_to_plane = len(nrm) == m
    fs2 = np.zeros(len(fs))
    ft2 = np.zeros(len(ft))
    if use_feat:
        for i in range(len(fs)):
            fs2[i] = np.sum(fs[i].astype(np.float64) ** 2)
        for j in range(len(ft)):
            ft2[j] = np.sum(ft[j].astype(np.float64) ** 2)
    inv_s2 = 1.0 / (sigma * sigma)
    have_last = False
    last_fit, last_rmse = 0.0, np.inf
    prev_cut = -1.0
    it = 0
    for step_i in range(len(cuts)):
        cut = cuts[step_i]
        it = step_i + 1
        for i in range(n):
            for a in range(3):
                cur[i, a] = T[a, 0] * src[i, 0] + T[a, 1] * src[i, 1] + T[a, 2] * src[i, 2] + T[a, 3]
        knn_within(cur, g_pts, g_order, g_starts, g_dims, g_origin, g_cell, cut, dist, idx)
        count = 0
        sq = 0.0
        inv_c2 = 1.0 / (cut * cut)
        for i in range(n):
            pick = 0
            if use_feat:
                best = np.inf
                for j in range(kk):
                    if idx[i, j] == m:
                        break
                    t = idx[i, j]
                    dot = 0.0
                    for c in range(fs.shape[1]):
                        dot += np.float64(fs[i, c]) * np.float64(ft[t, c])
                    cost = dist[i, j] * dist[i, j] * inv_c2 + (fs2[i] + ft2[t] - 2.0 * dot) * inv_s2
                    if cost < best:
                        best = cost
                        pick = j
            ok[i] = idx[i, pick] != m
            if ok[i]:
                t = idx[i, pick]
                d[i] = dist[i, pick]
                r = d[i] / cut
                w[i] = (1.0 - r * r) ** 2 + 1e-9
                for a in range(3):
                    q[i, a] = tgt[t, a]
                    if point_to_plane:
                        qn[i, a] = nrm[t, a]
                count += 1
                sq += d[i] * d[i]
        if count < 6:
            break
        have_last = True
        last_fit, last_rmse = count / n, math.sqrt(sq / count)
        if point_to_plane:
            _point_to_plane_step(cur, q, qn, w, ok, dT)
        else:
            _rigid_step(cur, q, w, ok, dT)
        T[:, :] = dT @ T
        c = (dT[0, 0] + dT[1, 1] + dT[2, 2] - 1.0) / 2.0
        c = min(max(c, -1.0), 1.0)
        step = math.sqrt(dT[0, 3] ** 2 + dT[1, 3] ** 2 + dT[2, 3] ** 2) + math.acos(c)
        if prev_cut >= 0 and cut >= prev_cut and step < tol:
            break
        prev_cut = cut
    if not have_last:
        return 0.0, np.inf, it
    return last_fit, last_rmse, it


# --- RANSAC (zeropose.registration.rigid, zeropose.registration.hypotheses) ---


@njit
def triangle_frame(p, out):  # pragma: no cover - compiled
    """Orthonormal frame (columns x, y, z) of a triangle p (3, 3) (points on axis 0) into
    ``out`` (3, 3): x along the first edge, z the normal; nan when degenerate."""
    e1 = p[1] - p[0]
    e2 = p[2] - p[0]
    x = e1 / math.sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2])
    z = np.empty(3)
    z[0] = e1[1] * e2[2] - e1[2] * e2[1]
    z[1] = e1[2] * e2[0] - e1[0] * e2[2]
    z[2] = e1[0] * e2[1] - e1[1] * e2[0]
    z /= math.sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2])
    out[0, 0], out[1, 0], out[2, 0] = x[0], x[1], x[2]
    out[0, 1] = z[1] * x[2] - z[2] * x[1]
    out[1, 1] = z[2] * x[0] - z[0] * x[2]
    out[2, 1] = z[0] * x[1] - z[1] * x[0]
    out[0, 2], out[1, 2], out[2, 2] = z[0], z[1], z[2]


@njit
def triplet_poses(src, dst):  # pragma: no cover - compiled
    """Rotations (B, 3, 3) and translations (B, 3) aligning triangle frames (see
    ``rigid_from_triplets``) of ``src`` / ``dst`` (B, 3, 3)."""
    b = len(src)
    R = np.empty((b, 3, 3))
    t = np.empty((b, 3))
    Fs = np.empty((3, 3))
    Fd = np.empty((3, 3))
    for i in range(b):
        triangle_frame(src[i], Fs)
        triangle_frame(dst[i], Fd)
        for r in range(3):
            for c in range(3):
                R[i, r, c] = Fd[r, 0] * Fs[c, 0] + Fd[r, 1] * Fs[c, 1] + Fd[r, 2] * Fs[c, 2]
        for r in range(3):
            ms = (src[i, 0, 0] + src[i, 1, 0] + src[i, 2, 0]) / 3.0 * R[i, r, 0] \
                + (src[i, 0, 1] + src[i, 1, 1] + src[i, 2, 1]) / 3.0 * R[i, r, 1] \
                + (src[i, 0, 2] + src[i, 1, 2] + src[i, 2, 2]) / 3.0 * R[i, r, 2]
            t[i, r] = (dst[i, 0, r] + dst[i, 1, r] + dst[i, 2, r]) / 3.0 - ms
    return R, t


@njit
def field_overlap(R, t, pts, padded, origin, inv, pshape, inv_thr):  # pragma: no cover - compiled
    """Scores (B,): for each pose (R (B, 3, 3), t (B, 3)), ``sum_p max(0, 1 - (d_p * inv_thr)^2)``
    over points (P, 3), d the distance-field value (``DistanceField``'s padded flat grid) at
    the posed point (inf, hence 0, outside the grid)."""
    out = np.zeros(len(R))
    n0, n1, n2 = pshape[0], pshape[1], pshape[2]
    for b in range(len(R)):
        s = 0.0
        for p in range(len(pts)):
            x, y, z = pts[p, 0], pts[p, 1], pts[p, 2]
            i0 = (R[b, 0, 0] * x + R[b, 0, 1] * y + R[b, 0, 2] * z + t[b, 0] - origin[0]) * inv + 1.0
            i1 = (R[b, 1, 0] * x + R[b, 1, 1] * y + R[b, 1, 2] * z + t[b, 1] - origin[1]) * inv + 1.0
            i2 = (R[b, 2, 0] * x + R[b, 2, 1] * y + R[b, 2, 2] * z + t[b, 2] - origin[2]) * inv + 1.0
            if not (i0 >= 1.0 and i1 >= 1.0 and i2 >= 1.0 and i0 < n0 - 1 and i1 < n1 - 1 and i2 < n2 - 1):
                continue  # below the grid, past it, or nan: an inf cell of the padding
            d = padded[(int(i0) * n1 + int(i1)) * n2 + int(i2)]
            v = 1.0 - (d * inv_thr) ** 2
            if v > 0.0:
                s += v
        out[b] = s
    return out


@njit
def compat_graph(src, dst, edge_ratio, threshold):  # pragma: no cover - compiled
    """Pairwise compatibility of matches ``src[i] <-> dst[i]`` (C, 3): i, j compatible when the
    distances |src_i - src_j| and |dst_i - dst_j| agree within ``edge_ratio`` (shorter >= ratio x
    longer) and the shorter exceeds ``threshold``. Returns the (C, C) bool matrix, each match's
    degree (C,) int64 and its compatible matches CSR-style: ptr (C + 1,), idx (sum deg,) int64."""
    c = len(src)
    compat = np.zeros((c, c), dtype=np.bool_)
    deg = np.zeros(c, dtype=np.int64)
    for i in range(c):
        for j in range(i + 1, c):
            a0, a1, a2 = src[i, 0] - src[j, 0], src[i, 1] - src[j, 1], src[i, 2] - src[j, 2]
            b0, b1, b2 = dst[i, 0] - dst[j, 0], dst[i, 1] - dst[j, 1], dst[i, 2] - dst[j, 2]
            ls = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
            ld = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
            lo, hi = min(ls, ld), max(ls, ld)
            if lo >= edge_ratio * hi and lo > threshold:
                compat[i, j] = True
                compat[j, i] = True
                deg[i] += 1
                deg[j] += 1
    ptr = np.zeros(c + 1, dtype=np.int64)
    for i in range(c):
        ptr[i + 1] = ptr[i] + deg[i]
    idx = np.empty(ptr[c], dtype=np.int64)
    for i in range(c):
        n = ptr[i]
        for j in range(c):
            if compat[i, j]:
                idx[n] = j
                n += 1
    return compat, deg, ptr, idx


@njit
def rigid_weighted(src, dst, w):  # pragma: no cover - compiled
    """Weighted Kabsch ``dst_from_src`` (4, 4) of pairs (N, 3), weights (N,) of positive sum."""
    out = np.empty((4, 4))
    _rigid_step(src, dst, w, np.ones(len(src), dtype=np.bool_), out)
    return out


@njit
def distinct_poses(order, R, t, best, n, cos_lim, max_t):  # pragma: no cover - compiled
    """Up to n poses (m, 4, 4), taken in ``order`` from R (S, 3, 3), t (S, 3), each farther than
    the rotation angle whose cosine is ``cos_lim`` or ``max_t`` in translation from ``best``
    (4, 4) and from every pose kept before it."""
    keep_R = np.zeros((n + 1, 3, 3))
    keep_t = np.zeros((n + 1, 3))
    keep_R[0] = best[:3, :3]
    keep_t[0] = best[:3, 3]
    m = 1
    for i in order:
        near = False
        for q in range(m):
            tr = 0.0
            for a in range(3):
                for b in range(3):
                    tr += R[i, a, b] * keep_R[q, a, b]
            d0, d1, d2 = keep_t[q, 0] - t[i, 0], keep_t[q, 1] - t[i, 1], keep_t[q, 2] - t[i, 2]
            if (tr - 1.0) / 2.0 > cos_lim and math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) < max_t:
                near = True
                break
        if near:
            continue
        keep_R[m] = R[i]
        keep_t[m] = t[i]
        m += 1
        if m > n:
            break
    out = np.zeros((m - 1, 4, 4))
    for q in range(1, m):
        out[q - 1, :3, :3] = keep_R[q]
        out[q - 1, :3, 3] = keep_t[q]
        out[q - 1, 3, 3] = 1.0
    return out


@njit
def _pick(cdf, u):  # pragma: no cover - compiled
    """First index whose cdf value exceeds u (``searchsorted(cdf, u, "right")``), clipped."""
    lo, hi = 0, len(cdf)
    while lo < hi:
        mid = (lo + hi) // 2
        if cdf[mid] <= u:
            lo = mid + 1
        else:
            hi = mid
    return min(lo, len(cdf) - 1)


@njit
def overlap_samples(src, dst, compat, deg, ptr, nbr, cdf, max_iterations, seed, pts, padded, origin, inv, pshape,
                    inv_thr):  # pragma: no cover - compiled
    """RANSAC's sampling with the overlap scorer, fused: up to ``max_iterations`` minimal
    samples (first match by ``cdf``, two more among its compatible matches, kept when those two
    are compatible too; at most 4 x max_iterations draws), each posed by the triangle solver
    and scored by :func:`field_overlap`. Seeded (numba's generator, seeded here).
    Returns (R (n, 3, 3), t (n, 3), scores (n,)) of the n finite samples, in draw order."""
    np.random.seed(seed)
    R = np.empty((max_iterations, 3, 3))
    t = np.empty((max_iterations, 3))
    score = np.empty(max_iterations)
    tri_s = np.empty((1, 3, 3))
    tri_d = np.empty((1, 3, 3))
    n = 0
    drawn = 0
    for _ in range(4 * max_iterations):
        if drawn >= max_iterations:
            break
        i = _pick(cdf, np.random.random())
        j = nbr[ptr[i] + int(np.random.random() * deg[i])]
        k = nbr[ptr[i] + int(np.random.random() * deg[i])]
        if j == k or not compat[j, k]:
            continue
        drawn += 1
        for a in range(3):
            tri_s[0, 0, a], tri_s[0, 1, a], tri_s[0, 2, a] = src[i, a], src[j, a], src[k, a]
            tri_d[0, 0, a], tri_d[0, 1, a], tri_d[0, 2, a] = dst[i, a], dst[j, a], dst[k, a]
        Ri, ti = triplet_poses(tri_s, tri_d)
        if not np.isfinite(Ri).all():
            continue
        R[n] = Ri[0]
        t[n] = ti[0]
        n += 1
    if n:
        score[:n] = field_overlap(R[:n], t[:n], pts, padded, origin, inv, pshape, inv_thr)
    return R[:n], t[:n], score[:n]


def warm() -> float:
    """Compile (or load from the disk cache) every kernel, through the public functions that
    call them with the production argument types, on tiny inputs; returns the seconds taken.
    Call it where a service warms up, so the first frame does not pay the compilation."""
    import time

    from zeropose.registration.density import density_inliers
    from zeropose.registration.distance_field import DistanceField
    from zeropose.registration.hypotheses import overlap_scorer, rank_by_overlap
    from zeropose.registration.icp import icp
    from zeropose.registration.ransac import ransac_rigid
    from zeropose.registration.rigid import estimate_rigid_weighted

    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1.0, 1.0, (64, 3))
    nrm = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    feat = rng.random((64, 4)).astype(np.float32)
    density_inliers(pts, 0.5)
    rank_by_overlap(np.eye(4)[None], pts, pts, 0.3)
    icp(pts, pts, np.eye(4), [0.5, 0.3], target_normals=nrm)
    icp(pts, pts, np.eye(4), [0.5, 0.3], source_features=feat, target_features=feat, k=3)
    icp(pts, pts, np.eye(4), [0.5, 0.3])
    estimate_rigid_weighted(pts, pts)
    scorer = overlap_scorer(DistanceField(pts, cell=0.2, margin=0.3), pts, 0.3)
    ransac_rigid(pts, pts + 0.01, 0.2, max_iterations=64, batch=32, num_alternatives=2, scorer=scorer)
    return time.perf_counter() - t0
