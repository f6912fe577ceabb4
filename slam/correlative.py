"""The correlative matching core shared by the front end and loop closure.

Both matchers find a scan's pose in a likelihood field (values in [0, 1], cell (0, 0) with its
lower-left corner at a map-frame origin, row 0 the bottom row) in the same three steps:

1. Exhaustive search over a window of rotations and integer cell translations, made fast by
   branch and bound over a pyramid of max grids (Olson, "Real-time correlative scan matching",
   ICRA 2009, sec. IV-B; Hess, Kohler, Rapp, Andor, "Real-Time Loop Closure in 2D LIDAR SLAM",
   ICRA 2016, sec. V-C/D, Algorithm 3): level h cell x holds C_h[x] = max_{0<=e<2^h} F[x+e], so
   a 2^h x 2^h block of translations scored on C_h bounds every translation inside it and the
   search stays exact.
2. Sub-cell refinement by Gauss-Newton on an interpolated field (Kohlbrecher et al. 2011 sec.
   IV; Hess et al. 2016 sec. IV-C): bicubic with a quadratic prior (``refine_bicubic``, the front
   end) or bilinear, Levenberg damped (``refine_bilinear``, loop closure on a coarser submap).
3. Covariance from the Gauss-Newton normal matrix, sigma^2 (J'J)^-1 inflated for correlated
   beams (``normal_covariance``), and the one covariance floor (``floor_covariance``) so that
   no direction is claimed perfect.

Poses are (x m, y m, theta rad) of the robot in the map frame; points (N, 2) are in the robot
frame (m). Everything here is numerics: the matchers own their windows, thresholds and fields.
"""

from __future__ import annotations

import numba
import numpy as np

from fleetslam.slam import se2


def sliding_max_pyramid(base: np.ndarray, n_levels: int) -> np.ndarray:
    """(n_levels, H, W) grids of ``base``'s dtype: level 0 is ``base`` (H, W), level h cell
    (y, x) the maximum of base[y : y + 2^h, x : x + 2^h] (clipped at the far edges), built as
    C_h[x] = max(C_{h-1}[x], C_{h-1}[x + 2^(h-1)]) in x, then the same in y (Hess et al. 2016
    sec. V-C). Max is exact in any dtype, so quantised and float fields share this."""
    out = np.empty((n_levels,) + base.shape, base.dtype)
    out[0] = base
    for h in range(1, n_levels):
        s = 1 << (h - 1)
        prev, cur = out[h - 1], out[h]
        # written in place, without the temporaries of the plain form (same numbers)
        np.maximum(prev[:, :-s], prev[:, s:], out=cur[:, :-s])
        cur[:, -s:] = prev[:, -s:]
        cur[:-s] = np.maximum(cur[:-s], cur[s:])
    return out


@numba.njit(cache=True, nogil=True)
def cell_likelihood(ix, iy, h, w, sigma_cells, radius):  # pragma: no cover - compiled
    """(h, w) float32 field exp(-d^2 / 2 sigma^2), d the distance (cells) from each cell to the
    nearest of the cells (``ix``, ``iy``), out to ``radius`` cells (0 beyond): the field of an
    exact distance transform, computed only where it is not negligible (a few thousand
    endpoint cells times (2 radius + 1)^2 instead of every cell of the grid)."""
    field = np.zeros((h, w), np.float32)
    n = 2 * radius + 1
    kernel = np.empty((n, n), np.float32)
    for b in range(n):
        for a in range(n):
            d2 = (a - radius) ** 2 + (b - radius) ** 2
            kernel[b, a] = np.exp(-0.5 * d2 / (sigma_cells * sigma_cells))
    for k in range(ix.shape[0]):
        cx, cy = ix[k], iy[k]
        if field[cy, cx] == 1.0:
            continue  # a cell already holding an endpoint: its neighbourhood is done
        for b in range(n):
            yy = cy - radius + b
            if yy < 0 or yy >= h:
                continue
            for a in range(n):
                xx = cx - radius + a
                if 0 <= xx < w and kernel[b, a] > field[yy, xx]:
                    field[yy, xx] = kernel[b, a]
    return field


def rotation_step(resolution: float, range_sq: float) -> float:
    """Angular step (rad) that moves a point at squared range ``range_sq`` (m^2) by about one
    cell of ``resolution`` m (Olson 2009 sec. IV-A; Hess et al. 2016 sec. V-A, eq. 7). Callers
    clamp the range (too small gives huge steps, too large a costly search) and square it
    themselves: ``d * d`` and Python's ``d ** 2`` differ in the last bit for about one value in
    a thousand, which moves the candidate angles, so each matcher keeps the form it was tuned
    and benchmarked with."""
    return float(np.arccos(1.0 - resolution**2 / (2.0 * range_sq)))


@numba.njit(cache=True, nogil=True)
def rotated_cells(pts, thetas, tx, ty, x0, y0, res, pad):  # pragma: no cover - compiled
    """Cells (ix, iy), each (R, N) int64, of ``pts`` (N, 2, robot frame) rotated by each of
    ``thetas`` (R,) and moved to (tx, ty) m, on a grid with origin (x0, y0) m and ``res`` m
    per cell, shifted by ``pad`` cells of padding."""
    nr, n = thetas.shape[0], pts.shape[0]
    ix = np.empty((nr, n), np.int64)
    iy = np.empty((nr, n), np.int64)
    for r in range(nr):
        c, s = np.cos(thetas[r]), np.sin(thetas[r])
        for i in range(n):
            x = c * pts[i, 0] - s * pts[i, 1] + tx
            y = s * pts[i, 0] + c * pts[i, 1] + ty
            ix[r, i] = int(np.floor((x - x0) / res)) + pad
            iy[r, i] = int(np.floor((y - y0) / res)) + pad
    return ix, iy


@numba.njit(cache=True, nogil=True)
def gaussian_weights(d, sigma):  # pragma: no cover - compiled
    """exp(-d^2 / 2 sigma^2) of each of ``d`` (R,): prior weights of rotation offsets. Compiled
    (not numpy) because numpy's vectorised exp differs from libm's in the last bit, and the
    weights must rank candidates exactly as they always have."""
    out = np.empty(d.shape[0])
    for r in range(d.shape[0]):
        out[r] = np.exp(-0.5 * d[r] * d[r] / (sigma * sigma))
    return out


@numba.njit(cache=True, nogil=True)
def _score(grid, ix, iy, r, dx, dy, scale):  # pragma: no cover - compiled
    """Sum of ``grid`` at rotation r's cells shifted by (dx, dy) over ``scale``; cells off the
    grid add 0. ``s`` starts as an integer so a quantised (uint8) grid sums in integers, a float
    one in float64 (numba unifies the two). Dividing here, not in the caller, is measurably
    faster (about 8 % of the loop matcher's search)."""
    h, w = grid.shape
    s = 0
    for i in range(ix.shape[1]):
        x = ix[r, i] + dx
        y = iy[r, i] + dy
        if 0 <= x < w and 0 <= y < h:
            s += grid[y, x]
    return s / scale


@numba.njit(cache=True, nogil=True)
def _nearest_sq(lo, size, n, res):  # pragma: no cover - compiled
    """Squared distance (m^2) to zero of the translation in [lo, lo + size - 1] cells (clipped
    to +-n) nearest to it: the largest prior weight of a block on one axis."""
    a, b = max(lo, -n), min(lo + size - 1, n)
    m = 0 if a <= 0 <= b else min(abs(a), abs(b))
    return m * m * res * res


@numba.njit(cache=True, nogil=True, inline="always")
def _translation_weight(ox, oy, size, wx, wy, res, sig_t):  # pragma: no cover - compiled
    """Largest translation prior weight in the block (ox, oy, size): exp(-d^2 / 2 sig_t^2) of
    its translation nearest to zero, so a block's weighted score still bounds its leaves."""
    d2 = _nearest_sq(ox, size, wx, res) + _nearest_sq(oy, size, wy, res)
    return np.exp(-0.5 * d2 / (sig_t * sig_t))


@numba.njit(cache=True, nogil=True)
def branch_and_bound(
    pyramid, ix, iy, top, wx, wy, scale, wr, res, sig_t, min_score, wrap, ek, ex, ey, dk, dxy
):  # pragma: no cover - compiled
    """Best (score, rotation index, dx, dy cells) over rotations r of the cells ``ix``, ``iy``
    (R, N) and translations in [-wx, wx] x [-wy, wy] cells, depth first and best child first
    (Hess et al. 2016 Algorithm 3), starting from blocks of 2^top cells on ``pyramid[top]``.

    A score is the grid sum over ``scale`` (N, or 255 N for a uint8 grid), with a prior
    (sig_t > 0) times the rotation weight ``wr[r]`` (R,) and ``_translation_weight`` (sigma
    ``sig_t`` m at ``res`` m/cell; Karto's distance penalty in Gaussian form). Only scores
    above ``min_score`` count; rotation index -1 means none did. With dk >= 0, leaves within dk
    rotations (cyclic when ``wrap``) and dxy cells of (ek, ex, ey) are excluded: the search for
    the best distinct alternative."""
    nr = ix.shape[0]
    size = 1 << top
    nbx = (2 * wx) // size + 1
    nby = (2 * wy) // size + 1
    n_top = nr * nbx * nby
    cap = n_top + 4 * (top + 1) + 8
    # the stack: score, rotation, x offset, y offset (cells), level
    st_s = np.empty(cap)
    st_r = np.empty(cap, np.int64)
    st_x = np.empty(cap, np.int64)
    st_y = np.empty(cap, np.int64)
    st_l = np.empty(cap, np.int64)
    init_s = np.empty(n_top)
    init_i = np.empty((n_top, 3), np.int64)
    m = 0
    for r in range(nr):
        for bx in range(nbx):
            ox = -wx + bx * size
            for by in range(nby):
                oy = -wy + by * size
                sc = _score(pyramid[top], ix, iy, r, ox, oy, scale)
                if sig_t > 0.0:
                    sc = sc * wr[r] * _translation_weight(ox, oy, size, wx, wy, res, sig_t)
                init_s[m] = sc
                init_i[m, 0], init_i[m, 1], init_i[m, 2] = r, ox, oy
                m += 1
    order = np.argsort(init_s)  # ascending: the best ends on top of the stack
    sp = 0
    for q in range(n_top):
        j = order[q]
        st_s[sp] = init_s[j]
        st_r[sp], st_x[sp], st_y[sp], st_l[sp] = init_i[j, 0], init_i[j, 1], init_i[j, 2], top
        sp += 1
    best, br, bdx, bdy = min_score, -1, 0, 0
    cs = np.empty(4)
    ci = np.empty((4, 3), np.int64)
    order4 = np.empty(4, np.int64)
    while sp > 0:
        sp -= 1
        sc = st_s[sp]
        if sc <= best:
            continue
        r, ox, oy, lv = st_r[sp], st_x[sp], st_y[sp], st_l[sp]
        if lv == 0:
            if dk >= 0:
                dd = abs(r - ek)
                if wrap:
                    dd = min(dd, nr - dd)
                if dd <= dk and abs(ox - ex) <= dxy and abs(oy - ey) <= dxy:
                    continue
            best, br, bdx, bdy = sc, r, ox, oy
            continue
        half = 1 << (lv - 1)
        k = 0
        for cx in range(2):
            for cy in range(2):
                px, py = ox + cx * half, oy + cy * half
                if px > wx or py > wy:
                    continue
                sc = _score(pyramid[lv - 1], ix, iy, r, px, py, scale)
                if sig_t > 0.0:
                    sc = sc * wr[r] * _translation_weight(px, py, half, wx, wy, res, sig_t)
                cs[k] = sc
                ci[k, 0], ci[k, 1], ci[k, 2] = r, px, py
                k += 1
        # stable ascending order (an insertion sort, as numpy's argsort does for so few, but
        # without its allocation): ties keep their order, the best child is pushed last and
        # explored first
        for q in range(k):
            p = q
            while p > 0 and cs[order4[p - 1]] > cs[q]:
                order4[p] = order4[p - 1]
                p -= 1
            order4[p] = q
        for q in range(k):
            j = order4[q]
            if cs[j] <= best:
                continue
            st_s[sp] = cs[j]
            st_r[sp], st_x[sp], st_y[sp], st_l[sp] = ci[j, 0], ci[j, 1], ci[j, 2], lv - 1
            sp += 1
    return best, br, bdx, bdy


@numba.njit(cache=True, nogil=True, inline="always")
def _cubic_weights(t):  # pragma: no cover - compiled
    """Cubic convolution (Keys 1981, a = -0.5) weights of samples -1, 0, 1, 2 at t in [0, 1)
    and their derivatives."""
    t2, t3 = t * t, t * t * t
    w = (
        0.5 * (-t3 + 2 * t2 - t),
        0.5 * (3 * t3 - 5 * t2 + 2),
        0.5 * (-3 * t3 + 4 * t2 + t),
        0.5 * (t3 - t2),
    )
    d = (
        0.5 * (-3 * t2 + 4 * t - 1),
        0.5 * (9 * t2 - 10 * t),
        0.5 * (-9 * t2 + 8 * t + 1),
        0.5 * (3 * t2 - 2 * t),
    )
    return w, d


@numba.njit(cache=True, nogil=True)
def _bicubic(field, iu, iv, fu, fv):  # pragma: no cover - compiled
    """Value and (d/du, d/dv) of the bicubic interpolation of ``field`` at (iu + fu, iv + fv)
    cell units. Bilinear interpolation would put every maximum on a cell centre and lock the
    refinement to the grid; the cubic is smooth, so the optimum can fall between cells."""
    wx, dx = _cubic_weights(fu)
    wy, dy = _cubic_weights(fv)
    f = 0.0
    gu = 0.0
    gv = 0.0
    for j in range(4):
        row = iv - 1 + j
        a = 0.0
        b = 0.0
        for i in range(4):
            val = field[row, iu - 1 + i]
            a += wx[i] * val
            b += dx[i] * val
        f += wy[j] * a
        gu += wy[j] * b
        gv += dy[j] * a
    return f, gu, gv


@numba.njit(cache=True, nogil=True)
def refine_bicubic(field, pts, pose, x0, y0, res, prior, prior_w, iters, min_f):  # pragma: no cover
    """Gauss-Newton on sum_i (1 - F(T p_i))^2 + (T - prior)' W (T - prior) over the pose
    T = (x, y, theta), F the bicubic interpolation of ``field`` (origin (x0, y0) m, ``res``
    m/cell), W = diag(``prior_w``); points with F < ``min_f`` (unexplained by the reference)
    leave the normal equations. Returns (pose, J'J of the scan term, sum of r^2, mean F)."""
    h, w = field.shape
    n = pts.shape[0]
    x = pose.copy()
    jtj = np.zeros((3, 3))
    ssr = 0.0
    mean_f = 0.0
    for it in range(iters + 1):
        c, s = np.cos(x[2]), np.sin(x[2])
        H = np.zeros((3, 3))
        g = np.zeros(3)
        ssr = 0.0
        mean_f = 0.0
        for i in range(n):
            px, py = pts[i, 0], pts[i, 1]
            wx = c * px - s * py + x[0]
            wy = s * px + c * py + x[1]
            u = (wx - x0) / res - 0.5
            v = (wy - y0) / res - 0.5
            iu = int(np.floor(u))
            iv = int(np.floor(v))
            if iu < 1 or iv < 1 or iu + 2 >= w or iv + 2 >= h:
                ssr += 1.0
                continue
            f, dfu, dfv = _bicubic(field, iu, iv, u - iu, v - iv)
            dfu /= res
            dfv /= res
            r = 1.0 - f
            mean_f += f
            ssr += r * r
            if f < min_f:
                # unexplained by the reference (new space, or beyond where a reference wall
                # ends): a Gaussian tail would drag it, and the whole scan, along the wall
                continue
            # d r / d (x, y, theta) = -grad F . d(world point)/d(pose)
            j0 = -dfu
            j1 = -dfv
            j2 = -(dfu * (-s * px - c * py) + dfv * (c * px - s * py))
            J = (j0, j1, j2)
            for a in range(3):
                g[a] += J[a] * r
                for b in range(3):
                    H[a, b] += J[a] * J[b]
        jtj = H.copy()
        if it == iters:
            break
        d = x - prior
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
        for a in range(3):
            g[a] += prior_w[a] * d[a]
            H[a, a] += prior_w[a] + 1e-9
        step = np.linalg.solve(H, -g)
        x += step
        if abs(step[0]) < 1e-5 and abs(step[1]) < 1e-5 and abs(step[2]) < 1e-6:
            break
    return x, jtj, ssr, mean_f / n


def bilinear_residuals(
    values: np.ndarray, origin, res: float, pts: np.ndarray, pose
) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear field value L (N,) at the points ``pts`` (N, 2, robot frame) moved to ``pose``
    (0 off the grid; integer cell coordinates are cell centres) and the Jacobian (N, 3) of the
    residuals 1 - L with respect to (x, y, theta); the rotation's lever arm is R p."""
    h, w = values.shape
    c, s = np.cos(pose[2]), np.sin(pose[2])
    rx = c * pts[:, 0] - s * pts[:, 1]
    ry = s * pts[:, 0] + c * pts[:, 1]
    wx, wy = rx + pose[0], ry + pose[1]
    u = (wx - origin[0]) / res - 0.5
    v = (wy - origin[1]) / res - 0.5
    x0 = np.floor(u).astype(int)
    y0 = np.floor(v).astype(int)
    fx, fy = u - x0, v - y0
    inside = (x0 >= 0) & (y0 >= 0) & (x0 < w - 1) & (y0 < h - 1)
    x0c, y0c = np.clip(x0, 0, w - 2), np.clip(y0, 0, h - 2)
    v00 = values[y0c, x0c]
    v10 = values[y0c, x0c + 1]
    v01 = values[y0c + 1, x0c]
    v11 = values[y0c + 1, x0c + 1]
    val = (v00 * (1 - fx) + v10 * fx) * (1 - fy) + (v01 * (1 - fx) + v11 * fx) * fy
    gx = np.where(inside, (v10 - v00) * (1 - fy) + (v11 - v01) * fy, 0.0) / res
    gy = np.where(inside, (v01 - v00) * (1 - fx) + (v11 - v10) * fx, 0.0) / res
    # d L / d theta = grad . dR/dtheta p = grad . (-ry, rx)
    jac = -np.stack([gx, gy, -gx * ry + gy * rx], axis=1)
    return np.where(inside, val, 0.0), jac


@numba.njit(cache=True, nogil=True)
def bilinear_normal(values, x0, y0, res, pts, pose):  # pragma: no cover - compiled
    """``bilinear_residuals`` summed into the Gauss-Newton normal equations in one pass:
    (mean L, J'J (3, 3), J'r (3,)) for the residuals r = 1 - L of ``pts`` (N, 2, robot frame)
    at ``pose`` on the field ``values`` (origin (x0, y0) m, ``res`` m/cell). Compiled: the
    refinement evaluates it about ten times per match, and numpy's temporaries cost more than
    the arithmetic."""
    h, w = values.shape
    c, s = np.cos(pose[2]), np.sin(pose[2])
    hess = np.zeros((3, 3))
    grad = np.zeros(3)
    total = 0.0
    n = pts.shape[0]
    for i in range(n):
        rx = c * pts[i, 0] - s * pts[i, 1]
        ry = s * pts[i, 0] + c * pts[i, 1]
        u = (rx + pose[0] - x0) / res - 0.5
        v = (ry + pose[1] - y0) / res - 0.5
        iu = int(np.floor(u))
        iv = int(np.floor(v))
        if iu < 0 or iv < 0 or iu >= w - 1 or iv >= h - 1:
            continue  # off the grid: L = 0 and no gradient
        fx, fy = u - iu, v - iv
        v00 = values[iv, iu]
        v10 = values[iv, iu + 1]
        v01 = values[iv + 1, iu]
        v11 = values[iv + 1, iu + 1]
        val = (v00 * (1 - fx) + v10 * fx) * (1 - fy) + (v01 * (1 - fx) + v11 * fx) * fy
        gx = ((v10 - v00) * (1 - fy) + (v11 - v01) * fy) / res
        gy = ((v01 - v00) * (1 - fx) + (v11 - v10) * fx) / res
        j = (-gx, -gy, gx * ry - gy * rx)
        r = 1.0 - val
        total += val
        for a in range(3):
            grad[a] += j[a] * r
            for b in range(3):
                hess[a, b] += j[a] * j[b]
    return total / max(n, 1), hess, grad


def refine_bilinear(
    values: np.ndarray, origin, res: float, pts: np.ndarray, pose: np.ndarray, iterations: int
) -> tuple[np.ndarray, float]:
    """Levenberg-damped Gauss-Newton on sum (1 - L(T p))^2 over the bilinear field (see
    ``bilinear_normal``), as Cartographer's Ceres matcher does; a step is taken only if it
    raises the mean likelihood, so the result is never worse than ``pose``. Returns
    (pose, mean likelihood)."""
    p = np.asarray(pose, float).copy()
    pts = np.ascontiguousarray(pts, dtype=float)
    x0, y0 = float(origin[0]), float(origin[1])
    best, hess, g = bilinear_normal(values, x0, y0, res, pts, p)
    lam = 1e-3
    for _ in range(iterations):
        step = np.linalg.solve(hess + lam * np.diag(np.diag(hess) + 1e-9), -g)
        q = p + step
        q[2] = se2.wrap_angle(q[2])
        mean, h2, g2 = bilinear_normal(values, x0, y0, res, pts, q)
        if mean > best:
            p, best, hess, g = q, mean, h2, g2
            lam *= 0.3
            if np.abs(step[:2]).max() < 1e-4 and abs(step[2]) < 1e-5:
                break
        else:
            lam *= 10.0
            if lam > 1e3:
                break
    return p, float(best)


def fuse_prior(
    pose: np.ndarray, information: np.ndarray, prior: np.ndarray, prior_information: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A scan match fused with a prior (the odometry's prediction): the information-weighted
    mean x = pose + (I + I_p)^-1 I_p (prior - pose), the heading difference wrapped, and its
    information I + I_p. Poses (x m, y m, theta rad) and 3x3 informations in one frame. Where
    the match constrains the pose (I >> I_p) it stays; along a direction the scan cannot see
    (a corridor's axis, I ~ 0) the pose follows the prior: a Kalman update, which is the
    soft form of remapping a degenerate solution onto the prior (Zhang, Kaess, Singh, "On
    degeneracy of optimization-based state estimation problems", ICRA 2016)."""
    pose = np.asarray(pose, float)
    info, prior_info = np.asarray(information, float), np.asarray(prior_information, float)
    diff = np.asarray(prior, float) - pose
    diff[2] = se2.wrap_angle(diff[2])
    total = info + prior_info
    fused = pose + np.linalg.solve(total, prior_info @ diff)
    fused[2] = se2.wrap_angle(fused[2])
    return fused, 0.5 * (total + total.T)


UNKNOWN_COVARIANCE = np.diag([1e2, 1e2, 1e1])  # (m^2, m^2, rad^2): a match that tells nothing


def normal_covariance(
    jtj: np.ndarray,
    ssr: float,
    n: int,
    inflation: float,
    ridge: float = 1e-9,
    pseudo_inverse: bool = False,
) -> np.ndarray:
    """3x3 covariance (x m, y m, theta rad) of a Gauss-Newton match: ``inflation`` sigma^2
    (J'J + ridge I)^-1, sigma^2 = ``ssr`` / (n - 3) the residual variance of ``n`` points,
    inflated because neighbouring beams' errors are correlated; symmetric. Directions the scene
    does not constrain (along a corridor) come out large. ``pseudo_inverse`` (the loop
    matcher's historical choice, kept so its closures are unchanged) drops directions below
    numpy's pinv cut-off instead; a singular J'J gives ``UNKNOWN_COVARIANCE``."""
    s2 = ssr / max(n - 3, 1)
    try:
        inv = np.linalg.pinv if pseudo_inverse else np.linalg.inv
        cov = inflation * s2 * inv(jtj + ridge * np.eye(3))
    except np.linalg.LinAlgError:
        cov = UNKNOWN_COVARIANCE.copy()
    return 0.5 * (cov + cov.T)


def clip_eigenvalues(matrix: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The symmetric part of a 3x3 ``matrix`` with its eigenvalues clipped to [lo, hi]."""
    vals, vecs = np.linalg.eigh(0.5 * (matrix + matrix.T))
    vals = np.clip(vals, lo, hi)
    return (vecs * vals) @ vecs.T


def floor_covariance(
    cov: np.ndarray, min_sigma, min_variance: float, max_variance: float = 1e4
) -> np.ndarray:
    """The one covariance floor: eigenvalues of ``cov`` (3x3, x y theta) clipped to
    [min_variance, max_variance], then each diagonal variance raised to ``min_sigma`` (3,)
    squared (m, m, rad), so no direction is claimed perfect (nor hopeless). Take it in the
    frame whose axes ``min_sigma`` is meant for: a rotation changes the x and y variances."""
    cov = clip_eigenvalues(cov, min_variance, max_variance)
    cov[np.diag_indices(3)] = np.maximum(np.diag(cov), np.asarray(min_sigma, float) ** 2)
    return cov
