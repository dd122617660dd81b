"""numba kernels of the channel pipeline: the same float32 operations, in the same order, as the numpy reference.

Every kernel here reproduces its numpy counterpart (and so the toolbox's "exact" build) bit for bit: numba
compiles with ``fastmath`` off, so LLVM neither reassociates sums nor contracts ``a*b+c`` into FMA; the parity
tests check it. The one fused multiply-add the reference does use (LDCF's convolution, spec §C9.2) is written
explicitly as LLVM's ``llvm.fma.f32`` (:func:`_fma32`), which is exact by definition (one rounding) on any CPU.
They are faster because each stage is one pass over memory instead of many numpy temporaries.
All kernels take and return C-contiguous ``(C, H, W)`` float32 plane stacks and are compiled with ``cache=True``.
"""

from __future__ import annotations

import threading
from functools import lru_cache

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

from pdnav_core.acf.options import ChnsOptions
from pdnav_core.acf.resample import RESAMPLE_EPS, axis_coefs
from pdnav_core.acf.tables import ACOS_OFFSET, acos_table, luv_table

_F = np.float32
_JIT = dict(cache=True, nogil=True, error_model="numpy")  # numpy error model: 1/0 = inf, as in C


# ------------------------------------------------------------------------------------------------ rgb -> luv

@numba.njit(**_JIT)
def _luv_kernel(rgb, table, mr, mg, mb, un13, vn13, minu, minv, simd):  # pragma: no cover - jitted
    """rgb2luv on an ``H x W x 3`` array (any real dtype) -> ``(3, H, W)`` float32 planes."""
    h, w, _ = rgb.shape
    out = np.empty((3, h, w), np.float32)
    c1024, c15, c3 = np.float32(1024.0), np.float32(15.0), np.float32(3.0)
    c52, c117, eps, one = np.float32(52.0), np.float32(117.0), np.float32(1e-35), np.float32(1.0)
    rr = np.empty(w, np.float32)
    gg = np.empty(w, np.float32)
    bb = np.empty(w, np.float32)
    idx = np.empty(w, np.int32)
    mr0, mr1, mr2 = mr[0], mr[1], mr[2]
    mg0, mg1, mg2 = mg[0], mg[1], mg[2]
    mb0, mb1, mb2 = mb[0], mb[1], mb[2]
    for i in range(h):
        px = rgb[i].reshape(-1)
        for j in range(w):
            rr[j] = np.float32(px[3 * j])
            gg[j] = np.float32(px[3 * j + 1])
            bb[j] = np.float32(px[3 * j + 2])
        ol, ou, ov = out[0, i], out[1, i], out[2, i]
        if simd:
            for j in range(w):
                r, g, b = rr[j], gg[j], bb[j]
                x = (mr0 * r + mg0 * g) + mb0 * b
                y = (mr1 * r + mg1 * g) + mb1 * b
                z = (mr2 * r + mg2 * g) + mb2 * b
                idx[j] = np.int32(c1024 * y)
                q = one / (x + (eps + (c15 * y + c3 * z)))
                ou[j] = (c52 * x) * q - un13
                ov[j] = (c117 * y) * q - vn13
        else:
            for j in range(w):
                r, g, b = rr[j], gg[j], bb[j]
                x = (mr0 * r + mg0 * g) + mb0 * b
                y = (mr1 * r + mg1 * g) + mb1 * b
                z = (mr2 * r + mg2 * g) + mb2 * b
                idx[j] = np.int32(c1024 * y)
                q = one / (((x + c15 * y) + c3 * z) + eps)
                ou[j] = (c52 * x) * q - un13
                ov[j] = (c117 * y) * q - vn13
        for j in range(w):
            ell = table[idx[j]]
            ol[j] = ell
            ou[j] = ell * ou[j] - minu
            ov[j] = ell * ov[j] - minv
    return out


def rgb_to_luv_planes(rgb: np.ndarray, nrm: np.float32) -> np.ndarray:
    """rgb2luv of an ``H x W x 3`` RGB array (uint8, or float in [0, 1]) -> ``(3, H, W)`` float32 LUV planes."""
    from pdnav_core.acf.color import luv_constants

    k = luv_constants(nrm)
    mr, mg, mb = (np.array(v, np.float32) for v in (k.mr, k.mg, k.mb))
    return _luv_kernel(np.ascontiguousarray(rgb), luv_table(), mr, mg, mb, k.un13, k.vn13, k.minu, k.minv,
                       (rgb.shape[0] * rgb.shape[1]) % 4 == 0)


# ------------------------------------------------------------------------------------------------ convTri

@numba.njit(**_JIT)
def _tri1_rows(xc, t, p, nrm):  # pragma: no cover - jitted
    """Pass 1 of convTri1 on one plane: [1 p 1] along each row with edge replication, times nrm."""
    h, w = xc.shape
    for i in range(h):
        xr, tr = xc[i], t[i]
        tr[0] = nrm * ((xr[0] + p * xr[0]) + xr[1])
        for j in range(1, w - 1):
            tr[j] = nrm * ((xr[j - 1] + p * xr[j]) + xr[j + 1])
        tr[w - 1] = nrm * ((xr[w - 2] + p * xr[w - 1]) + xr[w - 1])


@numba.njit(**_JIT)
def _tri1_cols(t, o, p, r0, c0):  # pragma: no cover - jitted
    """Pass 2 of convTri1: [1 p 1] down each column of ``t`` into ``o[r0:r0+h, c0:c0+w]``."""
    h, w = t.shape
    p1 = np.float32(1.0) + p
    dst, ta, tb = o[r0, c0:c0 + w], t[0], t[1]
    for j in range(w):
        dst[j] = p1 * ta[j] + tb[j]
    for i in range(1, h - 1):
        dst, ta, tb, tc = o[r0 + i, c0:c0 + w], t[i - 1], t[i], t[i + 1]
        for j in range(w):
            dst[j] = (ta[j] + p * tb[j]) + tc[j]
    dst, ta, tb = o[r0 + h - 1, c0:c0 + w], t[h - 2], t[h - 1]
    for j in range(w):
        dst[j] = ta[j] + p1 * tb[j]


@numba.njit(**_JIT)
def _conv_tri1_kernel(x, p, nrm):  # pragma: no cover - jitted
    nc, h, w = x.shape
    t = np.empty((h, w), np.float32)
    out = np.empty_like(x)
    for ch in range(nc):
        _tri1_rows(x[ch], t, p, nrm)
        _tri1_cols(t, out[ch], p, 0, 0)
    return out


@numba.njit(**_JIT)
def _row_sweep(x, out, big_r, nrm, use_nrm):  # pragma: no cover - jitted
    """Running-sum pass of convTri along axis 0 of the 2-D ``x`` (vectorised along axis 1)."""
    n, m = x.shape
    t = np.empty(m, np.float32)
    u = np.empty(m, np.float32)
    two = np.float32(2.0)
    for j in range(m):
        t[j] = x[0, j]
        u[j] = x[0, j]
    for i in range(1, big_r):
        for j in range(m):
            t[j] = t[j] + x[i, j]
            u[j] = u[j] + t[j]
    for j in range(m):
        v = two * u[j] - t[j]
        u[j] = nrm * v if use_nrm else v
        t[j] = np.float32(0.0)
        out[0, j] = u[j]
    for i in range(1, n):
        il = i - 1 - big_r if i > big_r else big_r - i
        ir = i - 1 + big_r if i <= n - big_r else 2 * n - big_r - i
        xl, xr, xm, dst = x[il], x[ir], x[i - 1], out[i]
        if use_nrm:
            for j in range(m):
                t[j] = t[j] + ((xl[j] + xr[j]) - two * xm[j])
                u[j] = u[j] + nrm * t[j]
                dst[j] = u[j]
        else:
            for j in range(m):
                t[j] = t[j] + ((xl[j] + xr[j]) - two * xm[j])
                u[j] = u[j] + t[j]
                dst[j] = u[j]


@numba.njit(**_JIT)
def _conv_tri_kernel(x, big_r, nrm):  # pragma: no cover - jitted
    """convTri (r > 1): pass 1 sequentially along each row (scalar running sums), pass 2 vectorised across columns."""
    nc, h, w = x.shape
    out = np.empty_like(x)
    u = np.empty((h, w), np.float32)
    two = np.float32(2.0)
    for ch in range(nc):
        for i in range(h):
            row = x[ch, i]
            t = row[0]
            acc = row[0]
            for k in range(1, big_r):
                t = t + row[k]
                acc = acc + t
            acc = nrm * (two * acc - t)
            t = np.float32(0.0)
            u[i, 0] = acc
            for k in range(1, w):
                il = k - 1 - big_r if k > big_r else big_r - k
                ir = k - 1 + big_r if k <= w - big_r else 2 * w - big_r - k
                t = t + ((row[il] + row[ir]) - two * row[k - 1])
                acc = acc + nrm * t
                u[i, k] = acc
        _row_sweep(u, out[ch], big_r, nrm, False)
    return out


def conv_tri_planes(x: np.ndarray, r: float) -> np.ndarray:
    """Fast :func:`pdnav_core.acf.conv.conv_tri_planes` (the tiny-plane fallback stays in numpy)."""
    from pdnav_core.acf import conv

    if x.size == 0 or r == 0:
        return x
    if not conv.uses_mex_path(x.shape[-2], x.shape[-1], r):
        return conv.conv_tri_planes_fallback(x, r)
    x3 = np.ascontiguousarray(x.reshape((-1,) + x.shape[-2:]), dtype=np.float32)
    if r <= 1:
        p = _F(12 / r / (r + 2) - 2)
        out = _conv_tri1_kernel(x3, p, _F(1) / ((p + _F(2)) * (p + _F(2))))
    else:
        big_r = int(r) + 1
        out = _conv_tri_kernel(x3, big_r, _F(1) / _F(big_r * big_r * big_r * big_r))
    return out.reshape(x.shape)


# ------------------------------------------------------------------------------------------------ gradients

@numba.njit(**_JIT)
def _grad_row(x, ch, i, gx, gy):  # pragma: no cover - jitted
    """Central differences of row ``i`` of plane ``ch`` (one-sided at the borders), as ``grad1``."""
    _, h, w = x.shape
    half = np.float32(0.5)
    row = x[ch, i]
    gx[0] = row[1] - row[0]
    for j in range(1, w - 1):
        gx[j] = (row[j + 1] - row[j - 1]) * half
    gx[w - 1] = row[w - 1] - row[w - 2]
    if i == 0:
        up, dn = x[ch, 0], x[ch, 1]
        for j in range(w):
            gy[j] = dn[j] - up[j]
    elif i == h - 1:
        up, dn = x[ch, h - 2], x[ch, h - 1]
        for j in range(w):
            gy[j] = dn[j] - up[j]
    else:
        up, dn = x[ch, i - 1], x[ch, i + 1]
        for j in range(w):
            gy[j] = (dn[j] - up[j]) * half


@numba.njit(**_JIT)
def _grad_mag_kernel(x, acos, acos_off):  # pragma: no cover - jitted
    nc, h, w = x.shape
    mag = np.empty((h, w), np.float32)
    orient = np.empty((h, w), np.float32)
    one, big, mult = np.float32(1.0), np.float32(1e10), np.float32(10000.0)
    gx = np.empty(w, np.float32)
    gy = np.empty(w, np.float32)
    bm2 = np.empty(w, np.float32)
    bgx = np.empty(w, np.float32)
    bgy = np.empty(w, np.float32)
    gidx = np.empty(w, np.int32)
    for i in range(h):
        _grad_row(x, 0, i, bgx, bgy)
        for j in range(w):
            bm2[j] = bgx[j] * bgx[j] + bgy[j] * bgy[j]
        for ch in range(1, nc):
            _grad_row(x, ch, i, gx, gy)
            for j in range(w):
                m2 = gx[j] * gx[j] + gy[j] * gy[j]
                win = m2 > bm2[j]
                bm2[j] = m2 if win else bm2[j]
                bgx[j] = gx[j] if win else bgx[j]
                bgy[j] = gy[j] if win else bgy[j]
        mrow, orow = mag[i], orient[i]
        for j in range(w):
            m = one / np.sqrt(bm2[j])
            m = m if m < big else big
            mrow[j] = one / m
            g = (bgx[j] * m) * mult
            g = -g if np.signbit(bgy[j]) else g
            gidx[j] = np.int32(g) + acos_off
        for j in range(w):
            orow[j] = acos[gidx[j]]
    return mag, orient


@numba.njit(**_JIT)
def _normalize_kernel(mag, s, norm_const):  # pragma: no cover - jitted
    h, w = mag.shape
    out = np.empty_like(mag)
    one = np.float32(1.0)
    for i in range(h):
        for j in range(w):
            out[i, j] = mag[i, j] * (one / (s[i, j] + norm_const))
    tail = (h * w) % 4  # the C code divides the last elements (column-major order) instead
    for i in range(h - tail, h):
        out[i, w - 1] = mag[i, w - 1] / (s[i, w - 1] + norm_const)
    return out


@numba.njit(**_JIT)
def _quantize(orient, mag, o_mult, norm, n_orients):  # pragma: no cover - jitted
    """gradQuantize of one pixel: the two orientation bins and the magnitude shares M0, M1 (spec §5.3)."""
    o = orient * o_mult
    o0 = np.int32(o)
    od = o - np.float32(o0)
    if o0 >= n_orients:
        o0 = 0
    o1 = o0 + 1
    if o1 >= n_orients:
        o1 = 0
    mm = mag * norm
    m1 = od * mm
    return o0, o1, mm - m1, m1


@numba.njit(**_JIT)
def _grad_hist_kernel(mag, orient, bin_size, n_orients, o_mult, norm):  # pragma: no cover - jitted
    h, w = mag.shape
    hb, wb = h // bin_size, w // bin_size
    hist = np.zeros((n_orients, hb, wb), np.float32)
    for cy in range(hb):
        for x in range(wb * bin_size):
            cx = x // bin_size
            for dy in range(bin_size):
                y = cy * bin_size + dy
                o0, o1, m0, m1 = _quantize(orient[y, x], mag[y, x], o_mult, norm, n_orients)
                hist[o0, cy, cx] += m0
                hist[o1, cy, cx] += m1
    return hist


@numba.njit(**_JIT)
def _grad_hist_soft_kernel(mag_t, orient_t, bin_size, n_orients, o_mult, norm, y_first, y_d):  # pragma: no cover - jitted
    """softBin 1 (trilinear) histogram as gradHist's C loop: pixel columns in order, each pixel's two orientation
    votes split over the (up to) 4 nearest cells; ``mag_t``/``orient_t`` are transposed ``(w, h)`` planes, the
    per-row cells ``y_first``/``y_d`` come from :func:`pdnav_core.acf.gradient.soft_bin_coords`. Returns
    ``(n_orients, wb, hb)`` (cells column-major, as the C code), before the 8/7 border scaling."""
    w, h = mag_t.shape
    hb, wb = h // bin_size, w // bin_size
    h0, w0 = hb * bin_size, wb * bin_size
    ht = np.zeros((n_orients, wb, hb), np.float32)
    one = np.float32(1.0)
    s_inv = one / np.float32(bin_size)
    xb = (np.float32(0.0) + np.float32(0.5)) * s_inv - np.float32(0.5)
    for x in range(w0):
        x0 = np.int64(xb) if xb >= 0 else -1
        xd = xb - np.float32(x0)
        xb = xb + s_inv
        has_lf, has_rt = x0 >= 0, x0 < wb - 1
        mrow, orow = mag_t[x], orient_t[x]
        for y in range(h0):
            o0, o1, m0, m1 = _quantize(orow[y], mrow[y], o_mult, norm, n_orients)
            y0 = y_first[y]
            yd = y_d[y]
            xyd = xd * yd
            has_top, has_bot = y0 >= 0, y0 < hb - 1
            if has_lf:
                w_t, w_b = ((one - xd) - yd) + xyd, yd - xyd
                if has_top:
                    ht[o0, x0, y0] += w_t * m0
                    ht[o1, x0, y0] += w_t * m1
                if has_bot:
                    ht[o0, x0, y0 + 1] += w_b * m0
                    ht[o1, x0, y0 + 1] += w_b * m1
            if has_rt:
                w_t, w_b = xd - xyd, xyd
                if has_top:
                    ht[o0, x0 + 1, y0] += w_t * m0
                    ht[o1, x0 + 1, y0] += w_t * m1
                if has_bot:
                    ht[o0, x0 + 1, y0 + 1] += w_b * m0
                    ht[o1, x0 + 1, y0 + 1] += w_b * m1
    return ht


def grad_hist_planes(mag: np.ndarray, orient: np.ndarray, bin_size: int, n_orients: int,
                     soft_bin: int) -> np.ndarray:
    """Fast :func:`pdnav_core.acf.gradient.grad_hist_planes` -> ``(n_orients, H/bin, W/bin)`` float32."""
    from pdnav_core.acf.gradient import border_normalize, soft_bin_coords

    o_mult, norm = _F(n_orients) / _F(3.14159265), (_F(1) / _F(bin_size)) / _F(bin_size)
    if soft_bin % 2 and bin_size > 1:
        y_first, y_d = soft_bin_coords((mag.shape[0] // bin_size) * bin_size, bin_size, rows=True)
        ht = _grad_hist_soft_kernel(np.ascontiguousarray(mag.T), np.ascontiguousarray(orient.T), bin_size,
                                    n_orients, o_mult, norm, y_first, y_d)
        hist = np.ascontiguousarray(ht.transpose(0, 2, 1))
    else:
        hist = _grad_hist_kernel(mag, orient, bin_size, n_orients, o_mult, norm)
    if soft_bin % 2:
        border_normalize(hist)
    return hist


# ------------------------------------------------------------------------------------------------ resampling

_MODE_SUM, _MODE_DOWN, _MODE_DOWN_ACC, _MODE_UP = 0, 1, 2, 3


@numba.njit(**_JIT)
def _resample_cols_into(a, out, mode, m, src, wts, cnt, border):  # pragma: no cover - jitted
    """Column pass (A -> C) into ``out`` (nc, ha, wb): integer-ratio sums, weighted left-to-right tap sums, or
    bilinear upsampling."""
    nc, ha, wa = a.shape
    wb = out.shape[2]
    one = np.float32(1.0)
    for ch in range(nc):
        for y in range(ha):
            row = a[ch, y]
            dst = out[ch, y]
            if mode == _MODE_SUM and m == 2:
                for xb in range(wb):
                    dst[xb] = row[2 * xb] + row[2 * xb + 1]
            elif mode == _MODE_SUM and m == 4:
                for xb in range(wb):
                    dst[xb] = ((row[4 * xb] + row[4 * xb + 1]) + row[4 * xb + 2]) + row[4 * xb + 3]
            elif mode == _MODE_SUM:
                for xb in range(wb):
                    acc = row[m * xb] + row[m * xb + 1]
                    for k in range(2, m):
                        acc = acc + row[m * xb + k]
                    dst[xb] = acc
            elif mode == _MODE_DOWN and m == 3:
                # at most 3 taps per output: missing taps have weight 0 and add +0, which leaves the sum's
                # bits unchanged (channel values are finite and never -0); this form is branch-free
                for xb in range(wb):
                    s0 = src[xb, 0]
                    s1 = min(s0 + 1, wa - 1)
                    s2 = min(s0 + 2, wa - 1)
                    dst[xb] = (row[s0] * wts[xb, 0] + row[s1] * wts[xb, 1]) + row[s2] * wts[xb, 2]
            elif mode == _MODE_DOWN:
                for xb in range(wb):
                    acc = row[src[xb, 0]] * wts[xb, 0]
                    for k in range(1, cnt[xb]):
                        acc = acc + row[src[xb, k]] * wts[xb, k]
                    dst[xb] = acc
            else:
                for xb in range(wb):
                    xa = src[xb, 0]
                    if border[xb]:
                        dst[xb] = row[xa]
                    else:
                        wt = wts[xb, 0]
                        dst[xb] = row[xa] * wt + row[xa + 1] * (one - wt)
    return out


@numba.njit(**_JIT)
def _resample_cols(a, wb, mode, m, src, wts, cnt, border):  # pragma: no cover - jitted
    """Column pass (A -> C) into a new ``(nc, ha, wb)`` array."""
    out = np.empty((a.shape[0], a.shape[1], wb), np.float32)
    return _resample_cols_into(a, out, mode, m, src, wts, cnt, border)


@numba.njit(**_JIT)
def _resample_rows(c, hb, mode, m, src, wts, cnt, border, rs, bd):  # pragma: no cover - jitted
    """Row pass (C -> B); channel ``ch`` uses the normalisation ``rs[ch]`` (row weights are ``wts * rs[ch]``)."""
    nc, ha, wb = c.shape
    out = np.empty((nc, hb, wb), np.float32)
    zero = np.float32(0.0)
    wk = np.empty(wts.shape[1], np.float32)
    for ch in range(nc):
        r = rs[ch]
        for yb in range(hb):
            dst = out[ch, yb]
            if mode == _MODE_SUM:
                rm = r / np.float32(m)
                c0, c1 = c[ch, m * yb], c[ch, m * yb + 1]
                if m == 2:
                    for x in range(wb):
                        dst[x] = (c0[x] + c1[x]) * rm
                else:
                    for x in range(wb):
                        dst[x] = c0[x] + c1[x]
                    for k in range(2, m):
                        ck = c[ch, m * yb + k]
                        for x in range(wb):
                            dst[x] = dst[x] + ck[x]
                    for x in range(wb):
                        dst[x] = dst[x] * rm
            elif mode == _MODE_DOWN:  # bd <= 4: bd consecutive rows from the first tap; rows past the end are 0
                ya = src[yb, 0]
                for k in range(bd):
                    wk[k] = wts[yb, k] * r
                for x in range(wb):
                    dst[x] = c[ch, ya, x] * wk[0]
                for k in range(1, bd):
                    if ya + k < ha:
                        for x in range(wb):
                            dst[x] = dst[x] + c[ch, ya + k, x] * wk[k]
                    else:
                        for x in range(wb):
                            dst[x] = dst[x] + zero * wk[k]
            elif mode == _MODE_DOWN_ACC:  # bd > 4: every tap accumulated into a zeroed output
                for x in range(wb):
                    dst[x] = zero
                for k in range(cnt[yb]):
                    w = wts[yb, k] * r
                    ya = src[yb, k]
                    for x in range(wb):
                        dst[x] = dst[x] + c[ch, ya, x] * w
            else:
                ya = src[yb, 0]
                w = wts[yb, 0] * r
                if border[yb]:
                    for x in range(wb):
                        dst[x] = c[ch, ya, x] * w
                else:
                    w1 = r - w
                    for x in range(wb):
                        dst[x] = c[ch, ya, x] * w + c[ch, ya + 1, x] * w1
    return out


@lru_cache(maxsize=1024)
def _tap_table(na: int, nb: int, pad: int):
    """Axis taps as ``(nb, K)`` source/weight tables with per-output counts and border flags (cached)."""
    c = axis_coefs(na, nb, pad)
    counts = np.bincount(c.dst, minlength=nb).astype(np.int64)
    k = int(counts.max())
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(c.dst.size) - first[c.dst]
    src = np.zeros((nb, max(k, 4)), np.int64)
    wts = np.zeros((nb, max(k, 4)), np.float32)
    src[c.dst, slot] = c.src
    wts[c.dst, slot] = c.wts
    idx = np.arange(nb)
    border = (idx < c.bd[0]) | (idx >= nb - c.bd[1]) if not c.downsample else np.zeros(nb, bool)
    if not c.downsample:
        mode = _MODE_UP
    elif pad == 4 and c.bd[0] > 4:
        mode = _MODE_DOWN_ACC
    else:
        mode = _MODE_DOWN
    return mode, src, wts, counts, border, c.bd[0]


_NO_I, _NO_F, _NO_B = np.zeros((1, 4), np.int64), np.zeros((1, 4), np.float32), np.zeros(1, bool)


def _column_plan(wa: int, wb: int) -> tuple:
    """``(mode, m, src, wts, cnt, border)`` of the column pass from ``wa`` to ``wb`` columns."""
    col_m = next((m for m in (2, 3, 4) if wa == m * wb), 0)
    if col_m:
        return _MODE_SUM, col_m, _NO_I, _NO_F, _NO_I[0], _NO_B
    mode, src, wts, counts, border, bd = _tap_table(wa, wb, 0)
    return mode, 3 if mode == _MODE_DOWN and bd <= 3 else 0, src, wts, counts, border


def _row_norms(nrm: float | np.ndarray, n_planes: int, wa: int, wb: int) -> np.ndarray:
    """Per-plane row-pass factor ``r``: nrm, divided by the exact column ratio (2/3/4) and by float(1+1e-6)."""
    rs = np.broadcast_to(np.asarray(nrm, np.float64), (n_planes,)).astype(np.float32)
    for m in (2, 3, 4):
        if wa == m * wb:
            rs = rs / _F(m)
    return rs / RESAMPLE_EPS


def _rows_pass(cm: np.ndarray, hb: int, rs: np.ndarray) -> np.ndarray:
    """Row pass (C -> B) of ``(planes, ha, wb)`` column-pass output to ``hb`` rows."""
    ha = cm.shape[1]
    row_m = next((m for m in (2, 3, 4) if ha == m * hb), 0)
    if row_m:
        return _resample_rows(cm, hb, _MODE_SUM, row_m, _NO_I, _NO_F, _NO_I[0], _NO_B, rs, 0)
    mode, src, wts, counts, border, bd = _tap_table(ha, hb, 4)
    return _resample_rows(cm, hb, mode, 0, src, wts, counts, border, rs, bd)


def resample_planes(a: np.ndarray, hb: int, wb: int, nrm: float | np.ndarray = 1.0) -> np.ndarray:
    """Fast :func:`pdnav_core.acf.resample.resample_planes` on ``(..., ha, wa)`` float32 planes.

    ``nrm`` may also be one value per plane (``(C,)``), so the three channel types of an approximated scale,
    which differ only in their power-law ratio, are resampled in one call.
    """
    shape = a.shape
    a3 = np.ascontiguousarray(a.reshape((-1,) + shape[-2:]), dtype=np.float32)
    wa = shape[-1]
    cm = _resample_cols(a3, wb, *_column_plan(wa, wb))
    out = _rows_pass(cm, hb, _row_norms(nrm, a3.shape[0], wa, wb))
    return out.reshape(shape[:-2] + (hb, wb))


# ------------------------------------------------------------------------------------------------ LDCF

@intrinsic
def _fma32(typingctx, a, b, c):  # pragma: no cover - compiled into the kernels
    """``fmaf(a, b, c)``: LLVM's ``llvm.fma.f32``, one rounding (an FMA instruction where the CPU has one)."""
    sig = types.float32(types.float32, types.float32, types.float32)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


@numba.njit(**_JIT)
def _ldcf_rows3(xp, k, plane, wp):  # pragma: no cover - jitted
    """conv2(·, ``k``, 'same') of a 3x3 kernel straight into ``plane`` (h, w), row by row: the nine fused terms of
    :func:`_ldcf_accumulate` in the same order, in one pass (one store per value, no accumulator round trips)."""
    h, w = plane.shape
    k02, k12, k22 = k[0, 2], k[1, 2], k[2, 2]
    k01, k11, k21 = k[0, 1], k[1, 1], k[2, 1]
    k00, k10, k20 = k[0, 0], k[1, 0], k[2, 0]
    zero = np.float32(0.0)
    for r in range(h):
        # output (r, s) reads source (r + 1 - u, s + 1 - v) at b + (2 - u)*wp + 2 - v + s (slices: no index checks)
        b = r * wp
        s02, s12, s22 = xp[b + 2 * wp:b + 2 * wp + w], xp[b + wp:b + wp + w], xp[b:b + w]
        s01, s11, s21 = xp[b + 2 * wp + 1:b + 2 * wp + 1 + w], xp[b + wp + 1:b + wp + 1 + w], xp[b + 1:b + 1 + w]
        s00, s10, s20 = xp[b + 2 * wp + 2:b + 2 * wp + 2 + w], xp[b + wp + 2:b + wp + 2 + w], xp[b + 2:b + 2 + w]
        row = plane[r]
        for i in range(w):
            a = _fma32(k02, s02[i], zero)
            a = _fma32(k12, s12[i], a)
            a = _fma32(k22, s22[i], a)
            a = _fma32(k01, s01[i], a)
            a = _fma32(k11, s11[i], a)
            a = _fma32(k21, s21[i], a)
            a = _fma32(k00, s00[i], a)
            a = _fma32(k10, s10[i], a)
            row[i] = _fma32(k20, s20[i], a)


@numba.njit(**_JIT)
def _ldcf_accumulate(xp, k, acc, wp):  # pragma: no cover - jitted
    """``acc`` = conv2(·, ``k``, 'same') of the zero-padded channel ``xp`` (flat, row length ``wp``), output
    (r, s) at ``r*wp + s``: per output value, fused terms in the reference's order (source column ascending,
    then source row descending), each pass of five source rows one long vectorised loop."""
    kw = k.shape[0]
    o = kw // 2
    n = acc.size
    acc[:] = 0.0
    for v in range(kw - 1, -1, -1):
        u = 0
        while u + 5 <= kw:
            k0, k1, k2, k3, k4 = k[u, v], k[u + 1, v], k[u + 2, v], k[u + 3, v], k[u + 4, v]
            b0 = (2 * o - u) * wp + 2 * o - v
            s0, s1, s2 = xp[b0:b0 + n], xp[b0 - wp:b0 - wp + n], xp[b0 - 2 * wp:b0 - 2 * wp + n]
            s3, s4 = xp[b0 - 3 * wp:b0 - 3 * wp + n], xp[b0 - 4 * wp:b0 - 4 * wp + n]
            for i in range(n):
                a = _fma32(k0, s0[i], acc[i])
                a = _fma32(k1, s1[i], a)
                a = _fma32(k2, s2[i], a)
                a = _fma32(k3, s3[i], a)
                acc[i] = _fma32(k4, s4[i], a)
            u += 5
        while u < kw:
            kk = k[u, v]
            b0 = (2 * o - u) * wp + 2 * o - v
            row = xp[b0:b0 + n]
            for i in range(n):
                acc[i] = _fma32(kk, row[i], acc[i])
            u += 1


@numba.njit(**_JIT)
def _ldcf_buffers(level, kw):  # pragma: no cover - jitted
    """The zero-padded flat channel buffer (row length ``wp = w + kw - 1``), the flat accumulator, and ``wp``."""
    h, w = level.shape[1:]
    wp = w + 2 * (kw // 2)
    return np.zeros((h + kw - 1) * wp + kw - 1, np.float32), np.empty(h * wp, np.float32), wp


@numba.njit(**_JIT)
def _ldcf_pad_channel(level, c, xp, o, wp):  # pragma: no cover - jitted
    """Channel ``c`` of ``level`` into the zero-padded flat buffer ``xp`` (row length ``wp``, ``o`` zeros round)."""
    h, w = level.shape[1:]
    for r in range(h):
        xp[(o + r) * wp + o:(o + r) * wp + o + w] = level[c, r]


@numba.njit(**_JIT)
def _ldcf_conv_kernel(level, kernels, out, mode, m, src, wts, cnt, border):  # pragma: no cover - jitted
    """conv2(·, K, 'same') of every channel with every bank (``kernels`` (n_filters, C, kw, kw) float32), each
    output plane then column-resampled (imResample's first pass) into ``out`` (n_filters*C, h, wb).

    The zero-padded channel (row length ``W = w + kw - 1``) is scanned as one flat array (``_ldcf_accumulate``),
    whatever the level's width; the ``kw - 1`` entries past each row's end are never used. Terms outside the
    level add ``K*0`` (no change to the sum's bits)."""
    n_chn, h, w = level.shape
    n_f, _, kw, _ = kernels.shape
    xp, acc, wp = _ldcf_buffers(level, kw)
    plane = acc.reshape(1, h, wp)[:, :, :w]
    for c in range(n_chn):
        _ldcf_pad_channel(level, c, xp, kw // 2, wp)
        for f in range(n_f):
            _ldcf_accumulate(xp, kernels[f, c], acc, wp)
            _resample_cols_into(plane, out[f * n_chn + c:f * n_chn + c + 1], mode, m, src, wts, cnt, border)
    return out


@numba.njit(**_JIT)
def _ldcf_full_kernel(level, kernels, out):  # pragma: no cover - jitted
    """As :func:`_ldcf_conv_kernel` without the resampling: the filtered planes themselves into ``out``
    (n_filters*C, h, w); 3x3 kernels (pdnav's small LDCF model) in one pass per plane (:func:`_ldcf_rows3`)."""
    n_chn, h, w = level.shape
    n_f, _, kw, _ = kernels.shape
    xp, acc, wp = _ldcf_buffers(level, kw)
    for c in range(n_chn):
        _ldcf_pad_channel(level, c, xp, kw // 2, wp)
        for f in range(n_f):
            j = f * n_chn + c
            if kw == 3:
                _ldcf_rows3(xp, kernels[f, c], out[j], wp)
                continue
            _ldcf_accumulate(xp, kernels[f, c], acc, wp)
            for r in range(h):
                out[j, r, :] = acc[r * wp:r * wp + w]
    return out


_SCRATCH = threading.local()


def _scratch(n: int) -> np.ndarray:
    """A float32 buffer of ``n`` elements, reused by the calling thread (a fresh array of tens of MB costs a page
    fault per 4 KiB at first touch, in every call)."""
    buf = getattr(_SCRATCH, "buf", None)
    if buf is None or buf.size < n:
        buf = np.empty(n, np.float32)
        _SCRATCH.buf = buf
    return buf[:n]


def ldcf_planes(level: np.ndarray, filters: np.ndarray, halve: bool = True) -> np.ndarray:
    """Fast :func:`pdnav_core.acf.ldcf.ldcf_planes`: filtered and column-halved ``(C*n, h, w/2)`` in a reused
    buffer, then the row pass of imResample into a new array (``halve`` False: the filtered planes)."""
    from pdnav_core.acf.ldcf import halved_size

    kernels = np.ascontiguousarray(np.transpose(filters, (3, 2, 0, 1)), dtype=np.float32)
    n_out, (h, w) = kernels.shape[0] * kernels.shape[1], level.shape[1:]
    if not halve:
        return _ldcf_full_kernel(np.ascontiguousarray(level, dtype=np.float32), kernels,
                                 np.empty((n_out, h, w), np.float32))
    hb, wb = halved_size(h, w)
    cm = _scratch(n_out * h * wb).reshape(n_out, h, wb)
    _ldcf_conv_kernel(np.ascontiguousarray(level, dtype=np.float32), kernels, cm, *_column_plan(w, wb))
    return _rows_pass(cm, hb, _row_norms(1.0, n_out, w, wb))


# ------------------------------------------------------------------------------------------------ pyramid level

@numba.njit(**_JIT)
def _smooth_pad_kernel(x, p, nrm, pr, pc, n_replicate):  # pragma: no cover - jitted
    """convTri1 of every plane written into the padded output; then imPad's borders (first ``n_replicate`` planes
    edge-replicated, the others left at 0)."""
    nc, h, w = x.shape
    out = np.zeros((nc, h + 2 * pr, w + 2 * pc), np.float32)
    t = np.empty((h, w), np.float32)
    for ch in range(nc):
        _tri1_rows(x[ch], t, p, nrm)
        o = out[ch]
        _tri1_cols(t, o, p, pr, pc)
        if ch < n_replicate:
            for i in range(pr, pr + h):
                row = o[i]
                for j in range(pc):
                    row[j] = row[pc]
                    row[pc + w + j] = row[pc + w - 1]
            for i in range(pr):
                o[i, :] = o[pr, :]
                o[pr + h + i, :] = o[pr + h - 1, :]
    return out


def smooth_pad_planes(x: np.ndarray, r: float, pr: int, pc: int, n_replicate: int) -> np.ndarray:
    """Final pyramid step: convTri(r) then imPad (colour replicated, the other channels zero-padded)."""
    from pdnav_core.acf import conv
    from pdnav_core.acf.channels import im_pad_planes

    h, w = x.shape[-2:]
    if r > 1 or r == 0 or not conv.uses_mex_path(h, w, r):
        sm = conv_tri_planes(x, r)
        return np.concatenate([im_pad_planes(sm[:n_replicate], pr, pc, True),
                               im_pad_planes(sm[n_replicate:], pr, pc, False)], axis=0)
    p = _F(12 / r / (r + 2) - 2)
    return _smooth_pad_kernel(np.ascontiguousarray(x), p, _F(1) / ((p + _F(2)) * (p + _F(2))), pr, pc, n_replicate)


# ------------------------------------------------------------------------------------------------ chnsCompute

def chns_compute_planes(luv: np.ndarray, opts: ChnsOptions = ChnsOptions()) -> np.ndarray:
    """Fast :func:`pdnav_core.acf.channels.chns_compute_planes`."""
    from pdnav_core.errors import InputError

    s = opts.shrink
    h, w = (luv.shape[1] // s) * s, (luv.shape[2] // s) * s
    if h == 0 or w == 0:
        raise InputError(f"image {luv.shape[1]}x{luv.shape[2]} is smaller than one {s}x{s} cell")
    luv = np.ascontiguousarray(luv[:, :h, :w], dtype=np.float32)
    smooth = conv_tri_planes(luv, opts.color_smooth)
    mag, orient = _grad_mag_kernel(smooth, acos_table(), ACOS_OFFSET)
    if opts.norm_rad:
        mag = _normalize_kernel(mag, conv_tri_planes(mag[None], opts.norm_rad)[0], _F(opts.norm_const))
    hist = grad_hist_planes(mag, orient, opts.bin_size, opts.n_orients, opts.soft_bin)
    out = np.empty((opts.n_channels, h // s, w // s), np.float32)
    out[0:3] = resample_planes(smooth, h // s, w // s, 1.0)
    out[3] = resample_planes(mag[None], h // s, w // s, 1.0)[0]
    if hist.shape[1:] != (h // s, w // s):
        hist = resample_planes(hist, h // s, w // s, 1.0)
    out[4:] = hist
    return out
