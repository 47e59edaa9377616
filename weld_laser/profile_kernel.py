"""Compiled kernel of the per-profile groove extraction (pure; numba).

The method is documented in :mod:`weld_laser.profile_features`, which wraps
this kernel; the steps here carry the same numbers (1-4). The kernel is plain
numeric Python compiled by numba (``cache=True``: the machine code is kept in
``__pycache__``, so only the first process on a machine pays the compile).
The robust fits are iterative and data-dependent (reweighting, runs,
clusters), which neither numpy nor scipy vectorise per profile; compiled,
one 1280-point profile costs tens of microseconds instead of ~1.4 ms of
numpy call overhead.

Everything is in the levelled frame of one profile: ``u`` across the line,
height ``h = -z`` (mm). A result is one row of ``N_OUT`` float64 values,
indexed by the ``OUT_*`` constants; ``OUT_REASON`` is 0 for a groove or a
``REASON_*`` code (with ``OUT_REASON_VALUE``, the number its message quotes).

Set ``NUMBA_DISABLE_JIT=1`` to run the same code as Python (debugging).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --- output layout -----------------------------------------------------------------
OUT_REASON, OUT_REASON_VALUE, OUT_KIND, OUT_POINTS = 0, 1, 2, 3
OUT_THICKNESS, OUT_BEVEL, OUT_ANGLE, OUT_GAP, OUT_FACE = 4, 5, 6, 7, 8
OUT_OFFSET, OUT_AREA, OUT_FILL, OUT_SEAM_X, OUT_SEAM_Z = 9, 10, 11, 12, 13
OUT_TILT, OUT_MISALIGN, OUT_CONF = 14, 15, 16
#: Per-feature confidences: thickness, angle, gap, face, seam, tilt, root offset.
OUT_FC = 17
#: Key points (6 x [x, z]) in the profiler frame.
OUT_KEY = 24
N_OUT = 36

KIND_EMPTY, KIND_FILLED = 0.0, 1.0
#: A partly filled groove measured by its open area alone (walls too short or the
#: fill uneven): with a reference groove only; the root offset is the reference's
#: fill height for the filled area.
KIND_FILLED_AREA = 2.0

#: Compiled with numpy's error model (a division by zero gives inf/NaN, which the
#: checks reject, instead of raising) and the fast-math flags that keep NaN and
#: inf semantics (reassociation lets LLVM vectorise the sums).
_jit = njit(cache=True, error_model='numpy',
            fastmath={'nsz', 'arcp', 'contract', 'afn', 'reassoc'})

# --- parameter vector ----------------------------------------------------------------
(P_MIN_THICK, P_MAX_THICK, P_MIN_ANGLE, P_MAX_ANGLE, P_ANGLE_MARGIN, P_MAX_GAP,
 P_MIN_DEPTH, P_NOISE, P_MIN_STEP, P_TAPS, P_MIN_POINTS, P_BAND, P_REF_THICK) = range(13)
N_PARAMS = 13

# --- reasons ---------------------------------------------------------------------------
(REASON_FEW_POINTS, REASON_NO_EXTENT, REASON_NO_TOP, REASON_NOT_PARALLEL, REASON_TOP_SHORT,
 REASON_FLAT, REASON_AT_END, REASON_NARROW, REASON_WALL_FEW, REASON_WALL_FIT, REASON_NOT_V,
 REASON_ANGLE, REASON_PARALLEL_WALLS, REASON_NO_CORNERS, REASON_GAP_WIDE,
 REASON_BEVEL) = range(1, 17)


@_jit
def _median3(x, y, w):
    """Median of three values."""
    return max(min(x, y), min(max(x, y), w))


@_jit
def _select(a, k):
    """k-th smallest of ``a`` (0-based), reordering ``a`` in place: afterwards
    ``a[:k] <= a[k] <= a[k + 1:]``.

    Quickselect with a branch-free partition: every element is swapped
    unconditionally and the boundary advances by the comparison, which compiles
    to conditional moves instead of a branch per element that the CPU
    mispredicts on noisy data (about 3x faster). The pivot is the median of
    three (a small range) or of three medians of three (Tukey's ninther) of
    evenly spaced samples: linear also on sorted input (where numba's
    np.median degrades) and on the rising-then-falling depths of a groove. A
    partition that leaves nothing below the pivot splits off the values equal
    to it, so ties cannot stall the search; should an input still defeat the
    pivots, the rest is sorted (bounded work, same result).
    """
    lo, hi = 0, a.size - 1
    budget, m = 8, a.size
    while m > 1:            # about twice the passes a random input needs
        budget += 2
        m //= 2
    while hi - lo > 8:
        budget -= 1
        if budget < 0:
            a[lo:hi + 1].sort()
            return a[k]
        step = (hi - lo) // 8
        if step >= 8:
            pivot = _median3(_median3(a[lo], a[lo + step], a[lo + 2 * step]),
                             _median3(a[lo + 3 * step], a[lo + 4 * step], a[lo + 5 * step]),
                             _median3(a[lo + 6 * step], a[lo + 7 * step], a[hi]))
        else:
            pivot = _median3(a[lo + 2 * step], a[lo + 4 * step], a[hi - 2 * step])
        # a[lo:s] < pivot <= a[s:hi + 1]
        s = lo
        for i in range(lo, hi + 1):
            v = a[i]
            a[i] = a[s]
            a[s] = v
            s += v < pivot
        if k < s:
            hi = s - 1
        elif s > lo:
            lo = s
        else:
            # nothing below the pivot: a[lo:e] == pivot < a[e:hi + 1]
            e = lo
            for i in range(lo, hi + 1):
                v = a[i]
                a[i] = a[e]
                a[e] = v
                e += v <= pivot
            if k < e:
                return pivot
            lo = e
    # a few values left: insertion sort
    for i in range(lo + 1, hi + 1):
        v = a[i]
        j = i - 1
        while j >= lo and a[j] > v:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = v
    return a[k]


@_jit
def _median_inplace(a):
    """Median (the mean of the middle two for an even count), as np.median;
    reorders ``a``."""
    n = a.size
    k = n // 2
    upper = _select(a, k)
    if n % 2:
        return upper
    # the lower middle is the largest value left of k
    return 0.5 * (upper + a[:k].max())


@_jit
def _median_into(v, work):
    """Median of ``v``, using ``work`` (at least ``v.size`` values) as scratch."""
    a = work[:v.size]
    a[:] = v
    return _median_inplace(a)


@_jit
def _median(v):
    """Median of ``v`` (a copy is reordered)."""
    return _median_inplace(v.copy())


@_jit
def _sorted_median(v):
    """Median of an ascending array."""
    n = v.size
    k = n // 2
    return v[k] if n % 2 else 0.5 * (v[k - 1] + v[k])


@_jit
def _percentile(v, q):
    """q-th percentile with linear interpolation, as np.percentile."""
    return _percentile_into(v, q, np.empty(v.size))


@_jit
def _percentile_into(v, q, work):
    """:func:`_percentile`, using ``work`` (at least ``v.size`` values) as scratch."""
    n = v.size
    a = work[:n]
    a[:] = v
    pos = q / 100.0 * (n - 1)
    k = int(math.floor(pos))
    low = _select(a, k)
    if k + 1 >= n:
        return low
    high = a[k + 1:].min()
    return low + (pos - k) * (high - low)


@_jit
def _quality(rms, noise):
    """1 for residuals at the expected noise, falling off above it."""
    e = max(rms - noise, 0.0) / (3.0 * noise)
    return 1.0 / (1.0 + e * e)


@_jit
def _fit_line(u, v, band, work, iterations=6):
    """Orthogonal line with Tukey-biweight reweighting (cutoff = 2 x inlier band).

    Robust start: the line through the medians of the two halves (by ``u``),
    then a wide Tukey window that the iterations narrow to the final cutoff.

    Args:
        u, v: The points (any order).
        band: Inlier band, mm.
        work: Scratch of at least ``3 * u.size`` values (overwritten).
        iterations: Most reweighting iterations.

    Returns:
        ``(ok, cu, cv, du, dv, rms, count)``: centroid, unit direction
        (du >= 0), RMS of the inliers and their count.
    """
    n = u.size
    if n < 3:
        return False, 0.0, 0.0, 0.0, 0.0, math.inf, 0
    cutoff = 2.0 * band
    half = n // 2
    a = work[:n]
    w = work[n:2 * n]
    new_w = work[2 * n:3 * n]
    ascending = True
    for i in range(1, n):
        if u[i] < u[i - 1]:
            ascending = False
            break
    if ascending:      # sensor order is nearly always ascending: no sort needed
        ax, ay = _sorted_median(u[:half]), _median_into(v[:half], a)
        bx, by = _sorted_median(u[half:]), _median_into(v[half:], a)
    else:
        # the halves of a stable sort by u, by selection: the points below the
        # half-th smallest u, then the tied ones in sensor order
        a[:] = u
        t = _select(a, half - 1)
        ax, bx = _median_inplace(a[:half]), _median_inplace(a[half:])
        ties = half
        for i in range(n):
            ties -= u[i] < t
        lo_n, hi_n = 0, half
        for i in range(n):
            if u[i] < t or (u[i] == t and ties > 0):
                ties -= u[i] == t
                a[lo_n] = v[i]
                lo_n += 1
            else:
                a[hi_n] = v[i]
                hi_n += 1
        ay, by = _median_inplace(a[:half]), _median_inplace(a[half:])
    d0x, d0y = bx - ax, by - ay
    norm = math.hypot(d0x, d0y)
    if norm < 1e-9:
        return False, 0.0, 0.0, 0.0, 0.0, math.inf, 0
    d0x /= norm
    d0y /= norm
    r0 = w                  # the start residuals, then their weights in place
    for i in range(n):
        r0[i] = (u[i] - ax) * d0y - (v[i] - ay) * d0x
    centre = _median_into(r0, a)
    # start window: 3 robust sigmas (1.4826 MAD), at least the cutoff. The MAD
    # is only needed when it widens the window: if more than half of the
    # deviations give at most the cutoff, so does their median (the scaling is
    # monotonic), and the selection is skipped
    scale = 3.0 * 1.4826
    within = 0
    for i in range(n):
        a[i] = abs(r0[i] - centre)
        within += scale * a[i] <= cutoff
    if within > n // 2:
        start_cut = cutoff
    else:
        start_cut = max(cutoff, scale * _median_inplace(a))
    for i in range(n):
        if abs(r0[i]) < start_cut:
            q = r0[i] / start_cut
            w[i] = (1.0 - q * q) ** 2
        else:
            w[i] = 0.0
    ok, lcu, lcv, ldu, ldv, lrms, lcount = False, 0.0, 0.0, 0.0, 0.0, math.inf, 0
    for _ in range(iterations):
        # weighted moments in one pass, about the first point (well conditioned)
        total = mu = mv = muu = mvv = muv = 0.0
        u_ref, v_ref = u[0], v[0]
        for i in range(n):
            wi = w[i]
            if wi == 0.0:
                continue
            du, dv = u[i] - u_ref, v[i] - v_ref
            total += wi
            mu += wi * du
            mv += wi * dv
            muu += wi * du * du
            mvv += wi * dv * dv
            muv += wi * du * dv
        if total < 3.0:
            return ok, lcu, lcv, ldu, ldv, lrms, lcount
        mu /= total
        mv /= total
        cu, cv = u_ref + mu, v_ref + mv
        suu = muu - total * mu * mu
        svv = mvv - total * mv * mv
        suv = muv - total * mu * mv
        # principal direction of the weighted scatter matrix
        angle = 0.5 * math.atan2(2.0 * suv, suu - svv)
        dx, dy = math.cos(angle), math.sin(angle)
        if dx < 0:
            dx, dy = -dx, -dy
        change = 0.0
        sq, count = 0.0, 0
        for i in range(n):
            r = (u[i] - cu) * dy - (v[i] - cv) * dx
            if abs(r) < cutoff:
                q = r / cutoff
                new_w[i] = (1.0 - q * q) ** 2
            else:
                new_w[i] = 0.0
            if abs(r) < band:
                sq += r * r
                count += 1
            change = max(change, abs(new_w[i] - w[i]))
        rms = math.sqrt(sq / count) if count else math.inf
        ok, lcu, lcv, ldu, ldv, lrms, lcount = True, cu, cv, dx, dy, rms, count
        if change < 1e-4:
            break
        w, new_w = new_w, w
    return ok, lcu, lcv, ldu, ldv, lrms, lcount


@_jit
def _v_at(cu, cv, du, dv, u):
    if abs(du) < 1e-12:
        return math.nan
    return cv + (u - cu) * dv / du


@_jit
def _u_at_depth(cu, cv, du, dv, depth, fallback):
    """x where a line reaches a depth (levelled frame)."""
    if abs(dv) < 1e-9:
        return fallback
    return cu + (-depth - cv) * du / dv


@_jit
def _first_run(h, level, band, from_start, max_hole=3):
    """Length of the run of ``|h - level| < band`` at the start (or end) of ``h``;
    holes of up to ``max_hole`` samples (spikes) do not end it."""
    n = h.size
    last_true = -1
    hole = 0
    for k in range(n):
        if abs(h[k if from_start else n - 1 - k] - level) < band:
            last_true = k
            hole = 0
        else:
            hole += 1
            # a longer hole ends the run (nothing after it counts)
            if hole > max_hole:
                break
    return last_true + 1


@_jit
def _median_filter(d, taps):
    """Median over ``taps`` samples, edges repeated (scipy's mode='nearest')."""
    n = d.size
    out = np.empty(n)
    half = taps // 2
    if taps == 5 and n >= 5:
        # the interior without index clamps: branch-free, so LLVM vectorises it
        for i in range(2, n - 2):
            out[i] = _median5(d[i - 2], d[i - 1], d[i], d[i + 1], d[i + 2])
        for i in (0, 1, n - 2, n - 1):
            out[i] = _median5(d[max(i - 2, 0)], d[max(i - 1, 0)], d[i],
                              d[min(i + 1, n - 1)], d[min(i + 2, n - 1)])
        return out
    window = np.empty(taps)
    for i in range(n):
        for k in range(taps):
            j = min(max(i - half + k, 0), n - 1)
            window[k] = d[j]
        # insertion sort of a few values
        for a in range(1, taps):
            x = window[a]
            b = a - 1
            while b >= 0 and window[b] > x:
                window[b + 1] = window[b]
                b -= 1
            window[b + 1] = x
        out[i] = window[half]
    return out


@_jit
def _median5(a, b, c, d, e):
    """Median of five values by min/max only (no branches on data order): the
    larger of the two pair minima and the smaller of the two pair maxima are
    the middle two of the first four values, and the median of five is the
    median of those two and ``e``."""
    return _median3(e, max(min(a, b), min(c, d)), min(max(a, b), max(c, d)))


@_jit
def _wall_end(inliers, u, from_left, barrier, max_jump_mm=1.5):
    """Index of a wall's root-face corner: the innermost inlier of the wall's
    largest cluster (-1 if none). Clusters (in sensor order) split where x
    jumps by more than ``max_jump_mm`` (dropouts inside the wall do not end
    it) or where a ``barrier`` point (the bottom) lies between two inliers."""
    n = inliers.size
    crossed = np.cumsum(barrier)
    best_start, best_len = -1, 0
    cur_start, cur_len = -1, 0
    prev = -1
    for i in range(n):
        if not inliers[i]:
            continue
        if prev >= 0 and (abs(u[i] - u[prev]) > max_jump_mm or crossed[i] - crossed[prev] > 0):
            if cur_len > best_len:
                best_start, best_len = cur_start, cur_len
            cur_start, cur_len = i, 0
        if cur_start < 0:
            cur_start = i
        cur_len += 1
        prev = i
    if cur_len > best_len:
        best_start, best_len = cur_start, cur_len
    if best_len == 0:
        return -1
    # the cluster's members: the inliers from best_start on, best_len of them
    best_i, taken = -1, 0
    for i in range(best_start, n):
        if not inliers[i]:
            continue
        if best_i < 0 or (u[i] > u[best_i] if from_left else u[i] < u[best_i]):
            best_i = i
        taken += 1
        if taken == best_len:
            break
    return best_i


@_jit
def _robust_location(values, band):
    """Tukey-biweight location, started at the median."""
    loc = _median(values)
    cutoff = 3.0 * band
    for _ in range(5):
        sw = swv = 0.0
        for v in values:
            r = v - loc
            if abs(r) < cutoff:
                q = r / cutoff
                wi = (1.0 - q * q) ** 2
                sw += wi
                swv += wi * v
        if sw <= 0:
            break
        loc = swv / sw
    return loc


@_jit
def _area_below_level(us, hs, level):
    """Integral of ``max(level - h(u), 0) du`` along a polyline, mm^2 (see
    :func:`weld_core.groove.area_below_level_mm2`)."""
    total = 0.0
    for i in range(us.size - 1):
        dx = us[i + 1] - us[i]
        if dx <= 0.0:
            continue
        d0, d1 = level - hs[i], level - hs[i + 1]
        if d0 >= 0.0 and d1 >= 0.0:
            total += 0.5 * (d0 + d1) * dx
        elif d0 > 0.0 or d1 > 0.0:
            positive = max(d0, d1)
            total += 0.5 * positive * dx * positive / (abs(d0) + abs(d1))
    return total


@_jit
def _groove_area(thickness, angle_deg, gap, face, misalignment):
    """Open area of :class:`weld_core.groove.VGroove` below the lower top, mm^2
    (NaN where VGroove would refuse the values)."""
    if not (thickness > 0.0 and 0.0 < angle_deg < 180.0 and gap >= 0.0
            and 0.0 <= face < thickness and abs(misalignment) < thickness):
        return math.nan
    slope = math.tan(math.radians(angle_deg) / 2.0)
    top = thickness + min(misalignment, 0.0)
    if misalignment == 0.0:
        rise = max(top - face, 0.0)
        return gap * top + rise * rise * slope
    # the polygon of VGroove.groove_polygon, shoelace formula
    levels = np.array([0.0, face, misalignment, misalignment + face, top])
    levels = np.unique(levels[(levels >= 0.0) & (levels <= top)])
    m = levels.size
    px = np.empty(2 * m)
    pz = np.empty(2 * m)
    for k in range(m):
        z = levels[k]
        px[k] = 0.5 * gap + max(z - misalignment - face, 0.0) * slope
        pz[k] = z
        zl = levels[m - 1 - k]
        px[m + k] = -(0.5 * gap + max(zl - face, 0.0) * slope)
        pz[m + k] = zl
    s = 0.0
    for k in range(2 * m):
        j = (k + 1) % (2 * m)
        s += px[k] * pz[j] - pz[k] * px[j]
    return abs(s) / 2.0


@_jit
def _fail(out, reason, value, n_valid):
    out[:] = math.nan
    out[OUT_REASON] = reason
    out[OUT_REASON_VALUE] = value
    out[OUT_POINTS] = n_valid
    out[OUT_CONF:OUT_KEY] = 0.0


@_jit
def _fail_or_fill(out, reason, value, n_valid, p, ul, d, run_l, run_r, top_l, misalignment,
                  c, s, conf_tilt):
    """After the top surfaces were found: with a reference groove (a re-scan of
    the fill), a profile whose groove shape cannot be measured is measured by its
    open area below the lower top surface between the two top surfaces (the
    walls of a nearly full groove are too short to fit, a layer in progress is
    uneven); without one, the profile is invalid for ``reason``."""
    if not math.isfinite(p[P_REF_THICK]):
        _fail(out, reason, value, n_valid)
        return
    n = ul.size
    lower_top_depth = max(0.0, -misalignment)
    lo, hi = run_l - 1, n - run_r + 1
    area = _area_below_level(ul[lo:hi], -d[lo:hi], -lower_top_depth)
    # the open area's centroid across the line: the seam middle (else the middle
    # between the top surfaces)
    su = sw = 0.0
    for i in range(lo, hi - 1):
        depth = 0.5 * (d[i] + d[i + 1]) - lower_top_depth
        if depth > 0.0:
            w = depth * (ul[i + 1] - ul[i])
            sw += w
            su += w * 0.5 * (ul[i] + ul[i + 1])
    u_mid = su / sw if sw > 0.5 else 0.5 * (ul[lo] + ul[hi - 1])
    out[:] = math.nan
    out[OUT_REASON] = 0.0
    out[OUT_REASON_VALUE] = reason          # why the shape was not measured
    out[OUT_KIND] = KIND_FILLED_AREA
    out[OUT_POINTS] = n_valid
    out[OUT_AREA] = area
    out[OUT_MISALIGN] = misalignment
    out[OUT_TILT] = math.degrees(math.atan2(s, c))
    out[OUT_FC:OUT_KEY] = 0.0
    out[OUT_FC + 5] = conf_tilt
    # the fill level and the seam point follow from the reference in the wrapper
    out[OUT_SEAM_X] = u_mid          # levelled frame until then
    out[OUT_SEAM_Z] = top_l
    out[OUT_CONF] = 0.8 * conf_tilt


@_jit
def extract_into(x, z, p, out):
    """Measure the V-groove of one profile into ``out`` (see the module doc).

    Args:
        x: Across the laser line, profiler frame, mm (N,).
        z: Distance from the sensor, profiler frame, mm (N,), NaN/inf invalid.
        p: Parameter vector (``P_*``; ``P_REF_THICK`` NaN without a reference).
        out: Result row (``N_OUT``), overwritten.
    """
    n_all = x.size
    u0 = np.empty(n_all)
    h0 = np.empty(n_all)
    n_valid = 0
    for i in range(n_all):      # compaction without a branch: a point is kept by counting it
        u0[n_valid], h0[n_valid] = x[i], -z[i]
        n_valid += math.isfinite(x[i]) and math.isfinite(z[i])
    if n_valid < p[P_MIN_POINTS]:
        _fail(out, REASON_FEW_POINTS, n_valid, n_valid)
        return
    u0, h0 = u0[:n_valid], h0[:n_valid]
    if u0[-1] < u0[0]:
        u0, h0 = u0[::-1].copy(), h0[::-1].copy()
    band = p[P_BAND]
    noise = p[P_NOISE]
    if u0[-1] - u0[0] <= 0:
        _fail(out, REASON_NO_EXTENT, 0.0, n_valid)
        return
    n = n_valid
    work = np.empty(3 * n)          # scratch of the medians and line fits

    # --- 1. top surfaces at both ends, shared slope -----------------------------------
    edge = max(10, int(0.04 * n))   # ~4 mm of a 100 mm line: top surface even off-centre
    okl, _, _, ldu, ldv, _, _ = _fit_line(u0[:edge], h0[:edge], band, work)
    okr, _, _, rdu, rdv, _, _ = _fit_line(u0[n - edge:], h0[n - edge:], band, work)
    if not (okl and okr):
        _fail(out, REASON_NO_TOP, 0.0, n_valid)
        return
    slope_l, slope_r = ldv / ldu, rdv / rdu
    if abs(math.degrees(math.atan(slope_l) - math.atan(slope_r))) > 3.0:
        _fail(out, REASON_NOT_PARALLEL, 0.0, n_valid)
        return
    # shared slope, two levels, on the points close to either end line
    tilt = 0.5 * (math.atan(slope_l) + math.atan(slope_r))
    seen_l, seen_r = 0, 0
    run_l, run_r = 0, 0
    hl = np.empty(n)
    ul = np.empty(n)
    for _ in range(6):
        c, s = math.cos(tilt), math.sin(tilt)
        for i in range(n):
            hl[i] = -u0[i] * s + h0[i] * c       # rotate by -tilt
        lvl_l = _median_into(hl[:edge], work)
        lvl_r = _median_into(hl[n - edge:], work)
        # only the outer runs: points of the top surfaces, not of a fill level
        run_l = _first_run(hl, lvl_l, band, True)
        run_r = _first_run(hl, lvl_r, band, False)
        if run_l < 8 or run_r < 8:
            _fail(out, REASON_TOP_SHORT, 0.0, n_valid)
            return
        if run_l == seen_l and run_r == seen_r:
            break
        seen_l, seen_r = run_l, run_r
        # only the in-band points of the runs (the spikes a run tolerates stay
        # out); one slope, one level per side: least squares within each side
        sxy = sxx = 0.0
        for side in range(2):
            lo_i = 0 if side == 0 else n - run_r
            hi_i = run_l if side == 0 else n
            lvl = lvl_l if side == 0 else lvl_r
            cnt, mx, my = 0, 0.0, 0.0
            for i in range(lo_i, hi_i):
                if abs(hl[i] - lvl) < band:
                    cnt += 1
                    mx += u0[i]
                    my += h0[i]
            if cnt == 0:
                continue
            mx /= cnt
            my /= cnt
            for i in range(lo_i, hi_i):
                if abs(hl[i] - lvl) < band:
                    sxy += (u0[i] - mx) * (h0[i] - my)
                    sxx += (u0[i] - mx) * (u0[i] - mx)
        tilt = math.atan(sxy / sxx)
    c, s = math.cos(tilt), math.sin(tilt)
    for i in range(n):
        ul[i] = u0[i] * c + h0[i] * s
        hl[i] = -u0[i] * s + h0[i] * c
    top_l = _median_into(hl[:run_l], work)
    top_r = _median_into(hl[n - run_r:], work)
    d = top_l - hl                          # depth below the left top surface, mm
    misalignment = top_r - top_l            # high-low: right top above the left one, mm
    sq, cnt_in, cnt_all = 0.0, 0, run_l + run_r
    for i in range(n):
        if i < run_l:
            r = hl[i] - top_l
        elif i >= n - run_r:
            r = hl[i] - top_r
        else:
            continue
        if abs(r) < band:                   # spikes tolerated inside the runs are not noise
            sq += r * r
            cnt_in += 1
    top_rms = math.sqrt(sq / cnt_in) if cnt_in else math.inf
    conf_tilt = min(1.0, min(run_l, run_r) / 40.0, 2.0 * cnt_in / cnt_all) * \
        _quality(top_rms, noise)

    # --- 2. the groove run (median-filtered depth, below the local top surface) -------
    df = _median_filter(d, int(p[P_TAPS]))
    centre_u = 0.5 * (ul[0] + ul[-1])
    g0, g1, best_w = -1, -1, -math.inf
    start = -1
    for i in range(n + 1):
        inside = False
        if i < n:
            local_top = -misalignment if ul[i] > centre_u else 0.0
            inside = (df[i] > local_top + p[P_MIN_DEPTH]) and (df[i] < p[P_MAX_THICK] + 5.0)
        if inside and start < 0:
            start = i
        elif not inside and start >= 0:
            if i - start >= 5:
                width = ul[i - 1] - ul[start]
                if width > best_w:
                    g0, g1, best_w = start, i, width
            start = -1
    if g0 < 0:
        _fail_or_fill(out, REASON_FLAT, p[P_MIN_DEPTH],
                      n_valid, p, ul, d, run_l, run_r, top_l, misalignment, c, s, conf_tilt)
        return
    if g0 < run_l // 2 or g1 > n - run_r // 2:
        _fail(out, REASON_AT_END, 0.0, n_valid)
        return
    if best_w < 1.0:
        _fail_or_fill(out, REASON_NARROW, best_w,
                      n_valid, p, ul, d, run_l, run_r, top_l, misalignment, c, s, conf_tilt)
        return

    # --- 3. bevel walls ---------------------------------------------------------------
    gu, gd, gdf = ul[g0:g1], d[g0:g1], df[g0:g1]
    m_g = gu.size
    deepest = _percentile_into(gdf, 95.0, work)
    n_deep = 0
    for i in range(m_g):
        if gdf[i] > deepest - 0.5:
            work[n_deep] = gu[i]
            n_deep += 1
    mid = _median_inplace(work[:n_deep]) if n_deep else 0.5 * (gu[0] + gu[-1])
    wall_u = np.empty(m_g)
    wall_v = np.empty(m_g)
    walls = np.empty((2, 6))       # cu, cv, du, dv, rms, count
    for side in range(2):
        # the wall's points: its side of the middle, between 15 and 85 % of the depth
        n_wall = 0
        for i in range(m_g):
            if ((gu[i] < mid) if side == 0 else (gu[i] > mid)) and \
                    gdf[i] > 0.15 * deepest and gdf[i] < 0.85 * deepest:
                wall_u[n_wall] = gu[i]
                wall_v[n_wall] = -gd[i]
                n_wall += 1
        if n_wall < 10:
            _fail_or_fill(out, REASON_WALL_FEW, 0.0,
                      n_valid, p, ul, d, run_l, run_r, top_l, misalignment, c, s, conf_tilt)
            return
        okw, cu, cv, du, dv, rms, count = _fit_line(wall_u[:n_wall], wall_v[:n_wall], band, work)
        if not okw or count < 8:
            _fail_or_fill(out, REASON_WALL_FIT, 0.0,
                      n_valid, p, ul, d, run_l, run_r, top_l, misalignment, c, s, conf_tilt)
            return
        walls[side, 0], walls[side, 1], walls[side, 2] = cu, cv, du
        walls[side, 3], walls[side, 4], walls[side, 5] = dv, rms, count
    lcu, lcv, ldu, ldv = walls[0, 0], walls[0, 1], walls[0, 2], walls[0, 3]
    rcu, rcv, rdu, rdv = walls[1, 0], walls[1, 1], walls[1, 2], walls[1, 3]
    if ldv >= 0 or rdv <= 0:
        _fail_or_fill(out, REASON_NOT_V, 0.0,
                      n_valid, p, ul, d, run_l, run_r, top_l, misalignment, c, s, conf_tilt)
        return
    # half-angles of each wall from the normal of the top surface (levelled frame)
    angle = math.degrees(math.atan2(abs(ldu), abs(ldv))) + \
        math.degrees(math.atan2(abs(rdu), abs(rdv)))
    lo = p[P_MIN_ANGLE] - p[P_ANGLE_MARGIN]
    hi = p[P_MAX_ANGLE] + p[P_ANGLE_MARGIN]
    if not lo <= angle <= hi:
        _fail_or_fill(out, REASON_ANGLE, angle,
                      n_valid, p, ul, d, run_l, run_r, top_l, misalignment, c, s, conf_tilt)
        return
    conf_angle = min(min(1.0, walls[0, 5] / 30.0) * _quality(walls[0, 4], noise),
                     min(1.0, walls[1, 5] / 30.0) * _quality(walls[1, 4], noise))

    # --- 4. bottom: backing (empty groove), fill surface, or the walls meet -------
    det = ldu * (-rdv) - (-rdu) * ldv
    if abs(det) < 1e-9:
        _fail_or_fill(out, REASON_PARALLEL_WALLS, 0.0,
                      n_valid, p, ul, d, run_l, run_r, top_l, misalignment, c, s, conf_tilt)
        return
    bx, by = rcu - lcu, rcv - lcv
    t_l = (bx * (-rdv) - (-rdu) * by) / det
    vertex_u, vertex_v = lcu + t_l * ldu, lcv + t_l * ldv
    vertex_depth = -vertex_v
    # wall points lie above the walls' meeting point; points below it (a backing
    # deeper than the meeting point) belong to the bottom
    on_l = np.empty(m_g, dtype=np.bool_)
    on_r = np.empty(m_g, dtype=np.bool_)
    bottom = np.empty(m_g, dtype=np.bool_)
    for i in range(m_g):
        under = gd[i] > vertex_depth + band
        on_l[i] = abs((gu[i] - lcu) * ldv - (-gd[i] - lcv) * ldu) < band and not under
        on_r[i] = abs((gu[i] - rcu) * rdv - (-gd[i] - rcv) * rdu) < band and not under
        steady = abs(gd[i] - gdf[i]) < 3.0 * band          # not a spike
        bottom[i] = not on_l[i] and not on_r[i] and steady and gdf[i] > 0.5 * deepest
    for i in range(n - 1):
        work[i] = u0[i + 1] - u0[i]
    spacing = _median_inplace(work[:n - 1])
    kind = KIND_EMPTY
    thickness = root_face = fill_depth = root_offset = math.nan
    conf_thick = conf_face = conf_offset = 0.0
    n_bottom = int(bottom.sum())
    floor = _robust_location(gd[bottom], band) if n_bottom >= 3 else math.nan
    if math.isfinite(floor):
        wall_top = gd < floor - 0.5 * p[P_MIN_STEP]
        i_l = _wall_end(on_l & wall_top, gu, True, bottom)
        i_r = _wall_end(on_r & wall_top, gu, False, bottom)
    else:
        i_l = _wall_end(on_l, gu, True, bottom)
        i_r = _wall_end(on_r, gu, False, bottom)
    if i_l < 0 or i_r < 0 or (gu[i_l] >= gu[i_r] + 2.0 * spacing and math.isfinite(floor)):
        _fail_or_fill(out, REASON_NO_CORNERS, 0.0,
                      n_valid, p, ul, d, run_l, run_r, top_l, misalignment, c, s, conf_tilt)
        return
    # a dropout next to a corner leaves it uncertain by the dropout width
    next_l = gu[min(i_l + 1, m_g - 1)] - gu[i_l]
    next_r = gu[i_r] - gu[max(i_r - 1, 0)]
    conf_l = math.exp(-(max(next_l - 1.5 * spacing, 0.0) / 0.2) ** 2)
    conf_r = math.exp(-(max(next_r - 1.5 * spacing, 0.0) / 0.2) ** 2)
    # the corner lies between the last wall point and the next sample
    x_cl = gu[i_l] + 0.5 * min(max(next_l, 0.0), 2.0 * spacing)
    x_cr = gu[i_r] - 0.5 * min(max(next_r, 0.0), 2.0 * spacing)
    # a corner hidden by a dropout or shadow: place it at the depth of the other,
    # clean corner (equal root faces), on its own wall line
    if conf_l < 0.5 <= conf_r:
        x_cl = _u_at_depth(lcu, lcv, ldu, ldv,
                           -_v_at(rcu, rcv, rdu, rdv, x_cr) + misalignment, x_cl)
        conf_l = 0.8 * conf_r
    elif conf_r < 0.5 <= conf_l:
        x_cr = _u_at_depth(rcu, rcv, rdu, rdv,
                           -_v_at(lcu, lcv, ldu, ldv, x_cl) - misalignment, x_cr)
        conf_r = 0.8 * conf_l
    corner_conf = min(conf_l, conf_r)
    if not math.isfinite(floor):
        # no bottom points: the walls meet (zero gap) if both reach the vertex;
        # otherwise the bottom is unseen (shadow, dropout)
        reach = max(-_v_at(lcu, lcv, ldu, ldv, gu[i_l]), -_v_at(rcu, rcv, rdu, rdv, gu[i_r]))
        if -vertex_v - reach < 4.0 * band + 2.0 * spacing:
            x_cl = x_cr = vertex_u
            bevel = -vertex_v
            gap = 0.0
            # a gap narrower than the shadow of its root faces looks the same
            conf_gap = 0.4 * conf_angle
            seam_depth = bevel
            conf_seam = 0.5 * conf_angle
            root_offset, conf_offset = 0.0, conf_angle
        else:
            bevel = 0.5 * (-_v_at(lcu, lcv, ldu, ldv, x_cl) - _v_at(rcu, rcv, rdu, rdv, x_cr)
                           + misalignment)
            gap = max(x_cr - x_cl, 0.0)
            conf_gap = 0.3 * conf_angle * corner_conf
            seam_depth = bevel
            conf_seam = conf_gap
    else:
        # depth of each corner; the right one is higher by the high-low
        bevel = 0.5 * (-_v_at(lcu, lcv, ldu, ldv, x_cl) - _v_at(rcu, rcv, rdu, rdv, x_cr)
                       + misalignment)
        if floor - bevel > p[P_MIN_STEP]:
            gap = x_cr - x_cl
            if gap > p[P_MAX_GAP]:
                _fail_or_fill(out, REASON_GAP_WIDE, gap,
                      n_valid, p, ul, d, run_l, run_r, top_l, misalignment, c, s, conf_tilt)
                return
            conf_gap = conf_angle * corner_conf
            n_on, sum_on = 0, 0.0
            for i in range(m_g):
                if bottom[i] and abs(gd[i] - floor) < band:
                    n_on += 1
                    sum_on += gd[i]
            if n_on:
                mean_on, var_on = sum_on / n_on, 0.0
                for i in range(m_g):
                    if bottom[i] and abs(gd[i] - floor) < band:
                        var_on += (gd[i] - mean_on) ** 2
                spread = math.sqrt(var_on / n_on)
            else:
                spread = 1.0
            thickness = floor
            root_face = thickness - bevel
            conf_thick = min(1.0, n_on / 5.0) * _quality(spread, noise)
            conf_face = min(conf_thick, conf_angle, corner_conf)
            seam_depth = thickness
            conf_seam = min(conf_gap, conf_thick)
            root_offset, conf_offset = 0.0, conf_thick
        else:
            kind = KIND_FILLED
            gap = math.nan
            conf_gap = 0.0
            fill_depth = floor
            # the walls end where they meet the fill surface
            x_cl = _u_at_depth(lcu, lcv, ldu, ldv, floor, x_cl)
            x_cr = _u_at_depth(rcu, rcv, rdu, rdv, floor, x_cr)
            bevel = 0.5 * (-_v_at(lcu, lcv, ldu, ldv, x_cl) - _v_at(rcu, rcv, rdu, rdv, x_cr)
                           + misalignment)
            seam_depth = floor
            n_on = 0
            for i in range(m_g):
                if bottom[i] and abs(gd[i] - floor) < 3.0 * band:
                    n_on += 1
            conf_seam = conf_angle * min(1.0, n_on / 10.0)
            if math.isfinite(p[P_REF_THICK]):
                root_offset = p[P_REF_THICK] - fill_depth
                conf_offset = conf_seam
    if not 0.0 < bevel < p[P_MAX_THICK] + 5.0:
        _fail_or_fill(out, REASON_BEVEL, bevel,
                      n_valid, p, ul, d, run_l, run_r, top_l, misalignment, c, s, conf_tilt)
        return
    if math.isfinite(thickness) and not (
            p[P_MIN_THICK] - 2.0 <= thickness <= p[P_MAX_THICK] + 2.0):
        conf_thick *= 0.2
        conf_face *= 0.2

    # --- remaining open area below the lower top surface ----------------------------
    lower_top_depth = max(0.0, -misalignment)
    if kind == KIND_FILLED:
        # integrate the measured surface between the two top surfaces
        remaining = _area_below_level(ul[run_l - 1:n - run_r + 1], -d[run_l - 1:n - run_r + 1],
                                      -lower_top_depth)
    elif math.isfinite(thickness):
        remaining = _groove_area(thickness, angle, gap, max(root_face, 0.0), misalignment)
    else:   # backing unseen: the open area above the root-face corners
        remaining = _groove_area(bevel, angle, gap, 0.0, 0.0)

    # --- back to the profiler frame ---------------------------------------------------
    out[OUT_REASON] = 0.0
    out[OUT_REASON_VALUE] = 0.0
    out[OUT_KIND] = kind
    out[OUT_POINTS] = n_valid
    out[OUT_THICKNESS] = thickness
    out[OUT_BEVEL] = bevel
    out[OUT_ANGLE] = angle
    out[OUT_GAP] = gap if kind == KIND_EMPTY else math.nan
    out[OUT_FACE] = root_face
    out[OUT_OFFSET] = root_offset
    out[OUT_AREA] = remaining
    out[OUT_FILL] = fill_depth
    out[OUT_TILT] = math.degrees(tilt)
    out[OUT_MISALIGN] = misalignment
    key_u = (ul[run_l - 1], x_cl, x_cl, x_cr, x_cr, ul[n - run_r])
    key_d = (0.0, -_v_at(lcu, lcv, ldu, ldv, x_cl), seam_depth, seam_depth,
             -_v_at(rcu, rcv, rdu, rdv, x_cr), -misalignment)
    for k in range(6):
        h_lv = top_l - key_d[k]
        out[OUT_KEY + 2 * k] = key_u[k] * c - h_lv * s
        out[OUT_KEY + 2 * k + 1] = -(key_u[k] * s + h_lv * c)
    h_seam = top_l - seam_depth
    u_seam = 0.5 * (x_cl + x_cr)
    out[OUT_SEAM_X] = u_seam * c - h_seam * s
    out[OUT_SEAM_Z] = -(u_seam * s + h_seam * c)
    fc = (conf_thick, conf_angle, conf_gap if kind == KIND_EMPTY else 0.0, conf_face,
          conf_seam, conf_tilt, conf_offset)
    for k in range(7):
        out[OUT_FC + k] = fc[k]
    overall = min(conf_angle, conf_seam, conf_tilt)
    if kind == KIND_EMPTY:
        overall = min(overall, conf_gap)
        # without the backing, thickness and root face are unknown: say so
        overall = min(overall, conf_thick) if math.isfinite(thickness) else 0.5 * overall
    out[OUT_CONF] = max(0.0, min(1.0, overall))


@_jit
def extract_batch_into(x, z, p, out):
    """:func:`extract_into` for each row of ``x`` and ``z`` (M, N) into ``out`` (M, N_OUT)."""
    for i in range(x.shape[0]):
        extract_into(x[i], z[i], p, out[i])
