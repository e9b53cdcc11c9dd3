"""The numba kernels of the fused training edge update (:mod:`rf_sb3.policy.fused_edge` describes
the passes and calls them). Compiled at the first call, cached on disk (``cache=True``).
:data:`AVAILABLE` is false where numba cannot be imported (then the eager layer runs)."""

from __future__ import annotations

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency; the eager path runs without it
    njit = None

#: whether the kernels exist (numba importable)
AVAILABLE = njit is not None

if AVAILABLE:

    @njit(cache=True)
    def pre_row(pre, dist, a, b, i, j, tmp):  # pragma: no cover - compiled
        """Row ``(b, i, j)`` of ``A e``: a view of ``pre``, or ``dist[b, i, j] · a`` written to ``tmp``
        when ``pre`` is empty (rank-1)."""
        if pre.shape[0] > 0:
            return pre[b, i, j]
        dj = dist[b, i, j]
        for c in range(tmp.shape[0]):
            tmp[c] = dj * a[c]
        return tmp

    @njit(cache=True)
    def stats(pre, dist, a, bh, ch, mask, shift, s1, s2):  # pragma: no cover - compiled
        """Sums of ``x - shift`` and ``(x - shift)²`` (per channel) over the real edges; returns their
        count. ``x = pre + bh_i + ch_j`` (``pre`` ``(B, N, N, d)``), or ``dist · a + bh_i + ch_j`` when
        ``pre`` is empty (rank-1); ``mask`` ``(B, N, N)`` uint8 or empty (all real). Each row ``i``'s
        sums are taken in the tensors' dtype and added to ``s1``, ``s2`` in float64; ``shift`` (a
        real edge's ``x``) keeps ``Σ(x - shift)² - n·mean²`` from cancelling."""
        nb, n, d = bh.shape
        masked = mask.shape[0] > 0
        tmp = np.empty(d, dtype=bh.dtype)
        p1 = np.empty(d, dtype=bh.dtype)
        p2 = np.empty(d, dtype=bh.dtype)
        count = 0
        for b in range(nb):
            for i in range(n):
                bhi = bh[b, i]
                p1[:] = 0
                p2[:] = 0
                for j in range(n):
                    if masked and mask[b, i, j] == 0:
                        continue
                    count += 1
                    row = pre_row(pre, dist, a, b, i, j, tmp)
                    chj = ch[b, j]
                    for c in range(d):
                        x = row[c] + bhi[c] + chj[c] - shift[c]
                        p1[c] += x
                        p2[c] += x * x
                for c in range(d):
                    s1[c] += p1[c]
                    s2[c] += p2[c]
        return count

    @njit(cache=True)
    def first_real(pre, dist, a, bh, ch, mask, out):  # pragma: no cover - compiled
        """``out = x`` of the first real edge (zeros if none): :func:`stats`'s shift."""
        nb, n, d = bh.shape
        masked = mask.shape[0] > 0
        tmp = np.empty(d, dtype=bh.dtype)
        for b in range(nb):
            for i in range(n):
                for j in range(n):
                    if masked and mask[b, i, j] == 0:
                        continue
                    row = pre_row(pre, dist, a, b, i, j, tmp)
                    for c in range(d):
                        out[c] = row[c] + bh[b, i, c] + ch[b, j, c]
                    return
        out[:] = 0

    @njit(cache=True)
    def apply(pre, dist, a, bh, ch, e, mean, scale, beta, zero, out):  # pragma: no cover - compiled
        """``out = e + ReLU((x - mean) · scale + beta)`` for every edge (``x`` as :func:`stats`)."""
        nb, n, d = bh.shape
        tmp = np.empty(d, dtype=bh.dtype)
        z = zero[0]
        for b in range(nb):
            for i in range(n):
                bhi = bh[b, i]
                for j in range(n):
                    row = pre_row(pre, dist, a, b, i, j, tmp)
                    chj = ch[b, j]
                    eij = e[b, i, j]
                    oij = out[b, i, j]
                    for c in range(d):
                        y = (row[c] + bhi[c] + chj[c] - mean[c]) * scale[c] + beta[c]
                        oij[c] = eij[c] + (y if y > z else z)

    @njit(cache=True)
    def grad_stats(pre, dist, a, bh, ch, g, mean, rstd, scale, beta, zero, sg, sgx):  # pragma: no cover
        """Over every edge, with ``gy = g`` where the ReLU passed and 0 elsewhere and ``xh`` the
        normalized ``x``: ``sg += gy``, ``sgx += gy · xh`` (each row ``i`` summed in the tensors'
        dtype, then added in float64)."""
        nb, n, d = bh.shape
        tmp = np.empty(d, dtype=bh.dtype)
        p1 = np.empty(d, dtype=bh.dtype)
        p2 = np.empty(d, dtype=bh.dtype)
        z = zero[0]
        for b in range(nb):
            for i in range(n):
                bhi = bh[b, i]
                p1[:] = 0
                p2[:] = 0
                for j in range(n):
                    row = pre_row(pre, dist, a, b, i, j, tmp)
                    chj = ch[b, j]
                    gij = g[b, i, j]
                    for c in range(d):
                        xc = row[c] + bhi[c] + chj[c] - mean[c]
                        y = xc * scale[c] + beta[c]
                        gy = gij[c] if y > z else z
                        p1[c] += gy
                        p2[c] += gy * (xc * rstd[c])
                for c in range(d):
                    sg[c] += p1[c]
                    sgx[c] += p2[c]

    @njit(cache=True)
    def grad_apply(
        pre, dist, a, bh, ch, g, mask, mean, rstd, scale, beta, m1, m2, zero, dpre, ga, gdist, gbh, gch
    ):  # pragma: no cover - compiled
        """``dx = scale · gy - [real] (m1 + xh · m2)``: written to ``dpre`` (dense) or summed into
        ``ga += dist · dx`` (float64, row by row) and ``gdist = Σ_c dx · a`` (rank-1, ``gdist`` empty
        when not wanted); ``gbh[b, i] += dx``, ``gch[b, j] += dx`` (the tensors' dtype)."""
        nb, n, d = bh.shape
        rank1 = pre.shape[0] == 0
        masked = mask.shape[0] > 0
        want_dist = gdist.shape[0] > 0
        tmp = np.empty(d, dtype=bh.dtype)
        dx_tmp = np.empty(d, dtype=bh.dtype)
        pa = np.empty(d, dtype=bh.dtype)
        z = zero[0]
        for b in range(nb):
            for i in range(n):
                bhi = bh[b, i]
                gbhi = gbh[b, i]
                pa[:] = 0
                for j in range(n):
                    real = not masked or mask[b, i, j] != 0
                    row = pre_row(pre, dist, a, b, i, j, tmp)
                    chj = ch[b, j]
                    gij = g[b, i, j]
                    gchj = gch[b, j]
                    dx = dx_tmp if rank1 else dpre[b, i, j]
                    if real:
                        for c in range(d):
                            xc = row[c] + bhi[c] + chj[c] - mean[c]
                            y = xc * scale[c] + beta[c]
                            gy = gij[c] if y > z else z
                            v = scale[c] * gy - (m1[c] + (xc * rstd[c]) * m2[c])
                            dx[c] = v
                            gbhi[c] += v
                            gchj[c] += v
                    else:
                        for c in range(d):
                            y = (row[c] + bhi[c] + chj[c] - mean[c]) * scale[c] + beta[c]
                            v = scale[c] * (gij[c] if y > z else z)
                            dx[c] = v
                            gbhi[c] += v
                            gchj[c] += v
                    if rank1:
                        dj = dist[b, i, j]
                        for c in range(d):
                            pa[c] += dj * dx[c]
                        if want_dist:
                            acc = 0.0
                            for c in range(d):
                                acc += np.float64(dx[c] * a[c])
                            gdist[b, i, j] = acc
                if rank1:
                    for c in range(d):
                        ga[c] += pa[c]
