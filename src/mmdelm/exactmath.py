"""Machine-independent arithmetic: the same bits on every CPU, whatever its SIMD dispatch.

IEEE 754 makes ``+ - * /`` and ``sqrt`` correctly rounded, so one of them on the same float
inputs gives the same bits everywhere, and so does a fixed sequence of them (numpy applies one
ufunc per operation, so nothing is fused into an FMA behind our back). Transcendentals are not
correctly rounded: glibc's ``sin``, ``exp``, ``pow``, ... (``math.*``, float64 ``np.*``) pick an
FMA/AVX2 or a plain variant at load time, numpy's float32 and AVX-512 loops have their own, and
they differ in the last bit for about 1 in 1500 arguments. BLAS products (``@``, ``np.dot``,
``np.cov``) sum in a kernel-dependent order, and OpenCV's float filters and warps (and IPP
behind them) have per-CPU SIMD paths. A last bit is enough to flip a rounding, a threshold or
a printed digit.

So the synthetic generator computes with these instead: elementary functions by argument
reduction and a fixed polynomial, small matrix products as explicit sums in a fixed order, and
the image operations it needs (Gaussian blur, cubic / linear resize, bilinear affine warp,
Sobel) as fixed sequences of numpy array operations. They are not correctly rounded (errors of
a few ulp), only reproducible. Reductions (``sum``, ``mean``, ``std``) are safe: numpy sums
pairwise in a fixed order.
"""

from __future__ import annotations

import math

import numpy as np

# pi/2 in three parts of 33 significant bits (fdlibm's): k * part is exact for |k| < 2**20.
_PIO2 = (1.57079632673412561417e00, 6.07710050630396597660e-11, 2.02226624871116645580e-21)
_LN2 = (6.93147180369123816490e-01, 1.90821492927058770002e-10)  # ln 2 = hi + lo, hi of 32 bits
# Taylor coefficients (int / int: one correctly rounded division, no libm pow); with the
# reductions below the truncation error is below 1e-17.
_SIN = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(1, 11))
_COS = tuple((-1) ** k / math.factorial(2 * k) for k in range(1, 11))
_EXP = tuple(1 / math.factorial(k) for k in range(2, 19))
_ATANH = tuple(1 / (2 * k + 1) for k in range(1, 16))  # log(1+f) = 2 atanh(s), s = f/(2+f)
_ATAN = tuple((-1) ** k / (2 * k + 1) for k in range(1, 15))
_SQRT_HALF = math.sqrt(0.5)


def _horner(z: np.ndarray, coefficients: tuple[float, ...]) -> np.ndarray:
    """sum_k c_k z**(k+1) for coefficients c_0.. (fixed evaluation order)."""
    acc = np.zeros_like(z)
    for c in reversed(coefficients):
        acc = (acc + c) * z
    return acc


def _as_float64(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _out(result: np.ndarray, x):
    """A Python float for scalar input, else the array."""
    return float(result) if np.ndim(x) == 0 else result


def sincos(x) -> tuple:
    """sin and cos of ``x`` (radians, float64; accurate to a few ulp for |x| < 1e5)."""
    x = _as_float64(x)
    k = np.rint(x * (2.0 / math.pi))
    r = ((x - k * _PIO2[0]) - k * _PIO2[1]) - k * _PIO2[2]
    z = r * r
    s = r + r * _horner(z, _SIN)
    c = 1.0 + _horner(z, _COS)
    q = k.astype(np.int64) % 4
    sin = np.choose(q, [s, c, -s, -c])
    cos = np.choose(q, [c, -s, -c, s])
    return _out(sin, x), _out(cos, x)


def sin(x):
    """sin(x), reproducible (see :func:`sincos`)."""
    return sincos(x)[0]


def cos(x):
    """cos(x), reproducible (see :func:`sincos`)."""
    return sincos(x)[1]


def tan(x):
    """tan(x) = sin / cos, reproducible."""
    s, c = sincos(x)
    return _out(_as_float64(s) / _as_float64(c), x)


def exp(x):
    """e**x (float64), reproducible; |x| < 700."""
    x = _as_float64(x)
    k = np.rint(x * (1.0 / _LN2[0]))
    r = (x - k * _LN2[0]) - k * _LN2[1]
    return _out(np.ldexp(1.0 + r + _horner(r, _EXP) * r, k.astype(np.int32)), x)


def log(x):
    """Natural log of ``x`` > 0 (float64), reproducible."""
    x = _as_float64(x)
    m, e = np.frexp(x)  # x = m 2**e, m in [0.5, 1): exact
    low = m < _SQRT_HALF
    m = np.where(low, 2.0 * m, m)
    e = np.where(low, e - 1, e).astype(np.float64)
    f = m - 1.0
    s = f / (2.0 + f)
    log1p = 2.0 * (s + s * _horner(s * s, _ATANH))
    return _out(e * _LN2[0] + (log1p + e * _LN2[1]), x)


def power(x, p: float):
    """x**p for x >= 0 and p > 0 (0 at x = 0), reproducible."""
    x = _as_float64(x)
    safe = np.where(x > 0, x, 1.0)
    return _out(np.where(x > 0, exp(p * np.asarray(log(safe))), 0.0), x)


def _atan_unit(t: np.ndarray) -> np.ndarray:
    """atan(t) for |t| <= 1: halve the angle twice (|t| < tan(pi/16)), then the series."""
    for _ in range(2):
        t = t / (1.0 + np.sqrt(1.0 + t * t))
    return 4.0 * (t + t * _horner(t * t, _ATAN))


def atan2(y, x):
    """The angle of (x, y) in (-pi, pi], reproducible; 0 for (0, 0)."""
    y, x = _as_float64(y), _as_float64(x)
    ay, ax = np.abs(y), np.abs(x)
    big = np.maximum(ay, ax)
    t = np.minimum(ay, ax) / np.where(big > 0, big, 1.0)
    a = _atan_unit(t)
    a = np.where(ay > ax, math.pi / 2 - a, a)
    a = np.where(x < 0, math.pi - a, a)
    a = np.where(y < 0, -a, a)
    return float(a) if a.ndim == 0 else a


def hypot(x, y):
    """sqrt(x**2 + y**2) (libm's ``hypot`` is not guaranteed correctly rounded; sqrt is)."""
    return np.sqrt(np.square(x) + np.square(y))


def matmul(a, b) -> np.ndarray:
    """``a @ b`` for a short inner dimension, as explicit sums over it in order (no BLAS).

    ``a``: (..., K) or (..., M, K); ``b``: (K,) or (K, N) or (..., K, N), numpy's broadcasting."""
    a, b = _as_float64(a), _as_float64(b)
    if b.ndim == 1:
        terms = [a[..., k] * b[k] for k in range(b.shape[0])]
    elif a.ndim == 1:
        terms = [a[k] * b[..., k, :] for k in range(a.shape[0])]
    else:
        terms = [a[..., :, k, None] * b[..., None, k, :] for k in range(b.shape[-2])]
    out = terms[0]
    for term in terms[1:]:
        out = out + term
    return out


# --------------------------------------------------------------------------------------------
# image operations
# --------------------------------------------------------------------------------------------


def _axis_filter(img: np.ndarray, axis: int, offsets: np.ndarray, weights: np.ndarray,
                 mode: str) -> np.ndarray:
    """sum_k weights[k] * img shifted by offsets[k] along ``axis`` (padded by ``mode``)."""
    r = int(np.abs(offsets).max())
    pad = [(0, 0)] * img.ndim
    pad[axis] = (r, r)
    padded = np.pad(img, pad, mode=mode)
    n = img.shape[axis]
    out = None
    for off, w in zip(offsets, weights):
        window = [slice(None)] * img.ndim
        window[axis] = slice(r + off, r + off + n)
        term = padded[tuple(window)] * img.dtype.type(w)
        out = term if out is None else out + term
    return out


def gaussian_kernel(sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Offsets and normalised weights of a Gaussian of ``sigma`` (cells), radius round(4 sigma)
    as OpenCV's float blur."""
    radius = max(1, int(4 * sigma + 0.5))
    offsets = np.arange(-radius, radius + 1)
    w = np.asarray(exp(-0.5 * np.square(offsets / sigma)))
    return offsets, w / w.sum()


def gaussian_blur(img: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur of the first two axes (rows, cols), mirrored border (OpenCV's
    BORDER_REFLECT_101); the dtype is kept."""
    offsets, w = gaussian_kernel(sigma)
    out = _axis_filter(img, 1, offsets, w, "reflect")
    return _axis_filter(out, 0, offsets, w, "reflect")


def sobel(img: np.ndarray, axis: int) -> np.ndarray:
    """3x3 Sobel derivative of a 2-D image along ``axis`` (1: x, 0: y), mirrored border."""
    d = _axis_filter(img, axis, np.array([-1, 1]), np.array([-1.0, 1.0]), "reflect")
    return _axis_filter(d, 1 - axis, np.array([-1, 0, 1]), np.array([1.0, 2.0, 1.0]), "reflect")


def _resize_taps(n_in: int, n_out: int, cubic: bool) -> tuple[np.ndarray, np.ndarray]:
    """Source indices (taps, n_out) and weights of OpenCV's cubic (a = -0.75) or linear resize
    along one axis (pixel centres aligned, border replicated)."""
    f = (np.arange(n_out) + 0.5) * (n_in / n_out) - 0.5
    i0 = np.floor(f)
    t = f - i0
    if cubic:
        a = -0.75
        t1, u = t + 1.0, 1.0 - t
        w = [((a * t1 - 5 * a) * t1 + 8 * a) * t1 - 4 * a,
             ((a + 2) * t - (a + 3)) * t * t + 1,
             ((a + 2) * u - (a + 3)) * u * u + 1]
        w.append(1.0 - w[0] - w[1] - w[2])
        first = -1
    else:
        w, first = [1.0 - t, t], 0
    idx = np.stack([np.clip(i0 + first + k, 0, n_in - 1) for k in range(len(w))]).astype(np.intp)
    return idx, np.stack(w)


def resize(img: np.ndarray, shape: tuple[int, int], cubic: bool = True) -> np.ndarray:
    """Resize the first two axes of ``img`` to ``shape`` (rows, cols), cubic or linear, in
    float64; the weights and the order of the sums are fixed."""
    out = np.asarray(img, np.float64)
    for axis, n_out in ((1, shape[1]), (0, shape[0])):
        idx, w = _resize_taps(out.shape[axis], n_out, cubic)
        wshape = [1] * out.ndim
        wshape[axis] = n_out
        acc = None
        for k in range(len(w)):
            term = np.take(out, idx[k], axis=axis) * w[k].reshape(wshape)
            acc = term if acc is None else acc + term
        out = acc
    return out


def warp_affine_linear(src: np.ndarray, m: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bilinear lookup ``dst[y, x] = src(m @ (x, y, 1))`` (``m`` (2, 3): destination pixel to
    source pixel, OpenCV's WARP_INVERSE_MAP), 0 outside ``src``; ``shape`` (rows, cols); the
    dtype is kept."""
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    sx = xx * m[0, 0] + yy * m[0, 1] + m[0, 2]
    sy = xx * m[1, 0] + yy * m[1, 1] + m[1, 2]
    x0, y0 = np.floor(sx), np.floor(sy)
    fx, fy = (sx - x0).astype(src.dtype), (sy - y0).astype(src.dtype)
    h, w = src.shape[:2]
    out = None
    for dy, wy in ((0, 1 - fy), (1, fy)):
        for dx, wx in ((0, 1 - fx), (1, fx)):
            xi, yi = x0 + dx, y0 + dy
            ok = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
            v = src[np.clip(yi, 0, h - 1).astype(np.intp), np.clip(xi, 0, w - 1).astype(np.intp)]
            weight = np.where(ok, wy * wx, 0).astype(src.dtype)
            term = v * (weight[..., None] if src.ndim == 3 else weight)
            out = term if out is None else out + term
    return out
