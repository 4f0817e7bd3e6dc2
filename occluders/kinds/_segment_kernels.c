/* Compiled kernels for object segments: warp, threshold, count and blend in one pass.
 *
 * A segment is an RGBA uint8 image (straight alpha) placed in an image by an affine map: its
 * continuous point p maps to the image point q = c + L (p - a), with a the anchor (continuous
 * segment coordinates), c its image position and L = R(angle) diag(+-kx, ky) (a mirror when
 * flipped). Every kernel samples the same function of the image pixel (x, y): the segment's
 * bilinear interpolation at the preimage of the pixel centre, in 16.16 fixed point with 8-bit
 * weights, zero outside the segment. The pixel is *covered* where the rounded alpha is >= 128,
 * so the mask the controller counts and the opacity that is blended never disagree.
 *
 * Why compiled: at augmentation sizes (patches of a few thousand pixels) the cost of calling
 * OpenCV several times per segment and per controller step (warp, threshold, OR, count) is
 * mostly call overhead; one loop that samples, thresholds and counts touches each pixel once.
 *
 * Python interface (all METH_FASTCALL; ``seg`` stands for the nine arguments
 * ``rgba, ax, ay, kx, ky, cx, cy, angle, flip``; rgba is a C-contiguous (h, w, 4) uint8 buffer;
 * a canvas is a 2-D uint8 plane whose rows are contiguous, e.g. a window of a larger one):
 *   geometry(*seg) -> (x0, y0, x1, y1) or None
 *   cover(canvas, ox, oy, mode, *seg) -> int
 *   cover_all(canvas, ox, oy, mode, [seg, ...]) -> int
 *   sample(alpha, rgb, x0, y0, bgr, *seg) -> None
 *   paste(image, mask, bgr, *seg) -> None
 *   paste_all(image, mask, bgr, [seg, ...]) -> None
 *   halve(src, dst) -> None (the 2x reduction that makes a segment's smaller levels)
 *   Group([(rgba, ax, ay, factor, cx, cy, flip), ...]) with .cover(canvas, ox, oy, mode, scale)
 *   and .paste(image, mask, bgr, scale): a layout's segments at a common scale, in one call
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

/* The hot loops are compiled twice where GCC can dispatch at load time (x86-64 Linux): for
 * AVX2, and for the baseline the wheel targets. The separable path also has AVX2 intrinsic
 * kernels (HAVE_AVX2 below), chosen at import. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define HOT __attribute__((target_clones("avx2", "default")))
#else
#define HOT
#endif

#define FIX 16                          /* fractional bits of sampling positions */
#define ONE ((int64_t)1 << FIX)
#define HALF_A (1 << 15)                /* rounding of a 16-bit-scaled alpha to 8 bits */
#define COVER_MIN ((128 << 16) - HALF_A) /* weighted alpha whose rounding is >= 128 */

typedef struct {
    const uint8_t *px; /* RGBA rows */
    Py_ssize_t stride; /* bytes per row */
    int64_t w, h;
    int64_t x0, y0, x1, y1;          /* pixel box of the patch (exclusive ends) */
    int64_t u0, v0;                  /* fixed-point position of pixel (x0, y0) */
    int64_t dux, duy, dvx, dvy;      /* fixed-point steps per pixel in x and in y */
} warp_t;

static int64_t floor_div(int64_t a, int64_t b) {
    int64_t q = a / b;
    if ((a % b != 0) && ((a < 0) != (b < 0))) q--;
    return q;
}

static int64_t ceil_div(int64_t a, int64_t b) { return -floor_div(-a, b); }

/* Restrict the steps t in [*t0, *t1) to those with lo <= u + t d < hi. */
static void keep_range(int64_t u, int64_t d, int64_t lo, int64_t hi, int64_t *t0, int64_t *t1) {
    int64_t a, b;
    if (d == 0) {
        if (u < lo || u >= hi) *t1 = *t0;
        return;
    }
    if (d > 0) {
        a = ceil_div(lo - u, d);
        b = ceil_div(hi - u, d);
    } else {
        a = floor_div(hi - u, d) + 1;
        b = floor_div(lo - u, d) + 1;
    }
    if (a > *t0) *t0 = a;
    if (b < *t1) *t1 = b;
    if (*t1 < *t0) *t1 = *t0;
}

/* Set up w for the RGBA rows px (h x wd pixels, 4 bytes each, rows contiguous) placed by the
 * map of the file comment. 1 if the patch is not empty, else 0. */
static int setup_warp(warp_t *w, const uint8_t *px, int64_t h, int64_t wd, double ax, double ay,
                      double kx, double ky, double cx, double cy, double angle, int flip) {
    w->px = px;
    w->h = h;
    w->w = wd;
    w->stride = wd * 4;
    if (!(kx > 0.0) || !(ky > 0.0) || !isfinite(kx) || !isfinite(ky) || !isfinite(cx) ||
        !isfinite(cy) || !isfinite(angle) || w->w == 0 || w->h == 0)
        return 0;
    {
        double sx = flip ? -kx : kx;
        double c = 1.0, s = 0.0;
        double l00, l01, l10, l11, det, i00, i01, i10, i11;
        double qx[4], qy[4], minx, maxx, miny, maxy, u, v, px0, py0;
        double pw = (double)w->w, ph = (double)w->h;
        int k;
        if (angle != 0.0) {
            c = cos(angle);
            s = sin(angle);
        }
        l00 = c * sx;
        l01 = -s * ky;
        l10 = s * sx;
        l11 = c * ky;
        /* Image extent of the segment rectangle [0, w] x [0, h]. */
        for (k = 0; k < 4; k++) {
            double dx = ((k & 1) ? pw : 0.0) - ax, dy = ((k & 2) ? ph : 0.0) - ay;
            qx[k] = cx + l00 * dx + l01 * dy;
            qy[k] = cy + l10 * dx + l11 * dy;
        }
        minx = maxx = qx[0];
        miny = maxy = qy[0];
        for (k = 1; k < 4; k++) {
            if (qx[k] < minx) minx = qx[k];
            if (qx[k] > maxx) maxx = qx[k];
            if (qy[k] < miny) miny = qy[k];
            if (qy[k] > maxy) maxy = qy[k];
        }
        if (!(maxx - minx < 1e8) || !(maxy - miny < 1e8) || fabs(minx) > 1e8 || fabs(miny) > 1e8)
            return 0; /* absurd scales cover nothing that can be stored */
        w->x0 = (int64_t)floor(minx);
        w->x1 = (int64_t)ceil(maxx);
        w->y0 = (int64_t)floor(miny);
        w->y1 = (int64_t)ceil(maxy);
        if (w->x1 <= w->x0 || w->y1 <= w->y0) return 0;
        det = l00 * l11 - l01 * l10;
        i00 = l11 / det;
        i01 = -l01 / det;
        i10 = -l10 / det;
        i11 = l00 / det;
        /* Sampling position (pixel-index coordinates: centre of pixel i is i + 0.5). */
        px0 = (double)w->x0 + 0.5 - cx;
        py0 = (double)w->y0 + 0.5 - cy;
        u = ax + i00 * px0 + i01 * py0 - 0.5;
        v = ay + i10 * px0 + i11 * py0 - 0.5;
        w->u0 = llround(u * (double)ONE);
        w->v0 = llround(v * (double)ONE);
        w->dux = llround(i00 * (double)ONE);
        w->duy = llround(i01 * (double)ONE);
        w->dvx = llround(i10 * (double)ONE);
        w->dvy = llround(i11 * (double)ONE);
    }
    return 1;
}


/* Parse the nine segment arguments at args: view gets the buffer (release it when 1 is returned),
 * w the map. 1 if the patch is not empty, 0 if it is (nothing held), -1 on error. */
static int parse_segment(PyObject *const *args, Py_buffer *view, warp_t *w) {
    double ax, ay, kx, ky, cx, cy, angle;
    int flip, ok;
    view->obj = NULL;
    if (PyObject_GetBuffer(args[0], view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    if (view->ndim != 3 || view->shape[2] != 4 || view->itemsize != 1 ||
        (view->format && strcmp(view->format, "B") != 0)) {
        PyErr_SetString(PyExc_TypeError, "rgba must be a C-contiguous (h, w, 4) uint8 array");
        PyBuffer_Release(view);
        return -1;
    }
    ax = PyFloat_AsDouble(args[1]);
    ay = PyFloat_AsDouble(args[2]);
    kx = PyFloat_AsDouble(args[3]);
    ky = PyFloat_AsDouble(args[4]);
    cx = PyFloat_AsDouble(args[5]);
    cy = PyFloat_AsDouble(args[6]);
    angle = PyFloat_AsDouble(args[7]);
    flip = PyObject_IsTrue(args[8]);
    if (PyErr_Occurred() || flip < 0) {
        PyBuffer_Release(view);
        return -1;
    }
    ok = setup_warp(w, (const uint8_t *)view->buf, view->shape[0], view->shape[1], ax, ay, kx, ky,
                    cx, cy, angle, flip);
    if (!ok) PyBuffer_Release(view);
    return ok;
}

/* One row of a patch: pixels x in [xa, xb) of image row y, with the fast interior range
 * [fa, fb) where all four bilinear neighbours lie inside the segment. */
typedef struct {
    int64_t xa, xb, fa, fb, u, v;
} row_t;

static void row_setup(const warp_t *w, int64_t y, int64_t xa, int64_t xb, row_t *r) {
    int64_t t0, t1;
    r->xa = xa;
    r->xb = xb;
    r->u = w->u0 + (xa - w->x0) * w->dux + (y - w->y0) * w->duy;
    r->v = w->v0 + (xa - w->x0) * w->dvx + (y - w->y0) * w->dvy;
    t0 = 0;
    t1 = xb - xa;
    keep_range(r->u, w->dux, 0, (w->w - 1) * ONE, &t0, &t1);
    keep_range(r->v, w->dvx, 0, (w->h - 1) * ONE, &t0, &t1);
    r->fa = xa + t0;
    r->fb = xa + t1;
}

/* Weighted (16-bit-scaled) value of channel ch at fixed-point (u, v); fast: no bounds check. */
static inline int32_t tap_fast(const warp_t *w, int64_t u, int64_t v, int ch) {
    const uint8_t *p = w->px + (v >> FIX) * w->stride + (u >> FIX) * 4 + ch;
    int32_t fx = (int32_t)((u >> (FIX - 8)) & 255), fy = (int32_t)((v >> (FIX - 8)) & 255);
    int32_t top = p[0] * (256 - fx) + p[4] * fx;
    int32_t bot = p[w->stride] * (256 - fx) + p[w->stride + 4] * fx;
    return top * (256 - fy) + bot * fy;
}

static inline int32_t px_at(const warp_t *w, int64_t i, int64_t j, int ch) {
    if (i < 0 || j < 0 || i >= w->w || j >= w->h) return 0;
    return w->px[j * w->stride + i * 4 + ch];
}

static inline int32_t tap_safe(const warp_t *w, int64_t u, int64_t v, int ch) {
    int64_t i = u >> FIX, j = v >> FIX;
    int32_t fx = (int32_t)((u >> (FIX - 8)) & 255), fy = (int32_t)((v >> (FIX - 8)) & 255);
    int32_t top = px_at(w, i, j, ch) * (256 - fx) + px_at(w, i + 1, j, ch) * fx;
    int32_t bot = px_at(w, i, j + 1, ch) * (256 - fx) + px_at(w, i + 1, j + 1, ch) * fx;
    return top * (256 - fy) + bot * fy;
}

static inline int32_t tap(const warp_t *w, const row_t *r, int64_t x, int64_t u, int64_t v,
                          int ch) {
    return (x >= r->fa && x < r->fb) ? tap_fast(w, u, v, ch) : tap_safe(w, u, v, ch);
}

static int64_t as_index(PyObject *o, int *err) {
    long long v = PyLong_AsLongLong(o);
    if (v == -1 && PyErr_Occurred()) *err = 1;
    return (int64_t)v;
}

static int get_plane(PyObject *o, Py_buffer *view, int ndim_lo, int ndim_hi, const char *name) {
    if (PyObject_GetBuffer(o, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0)
        return -1;
    if (view->ndim < ndim_lo || view->ndim > ndim_hi || view->itemsize != 1 ||
        (view->format && strcmp(view->format, "B") != 0)) {
        PyErr_Format(PyExc_TypeError, "%s must be a writable C-contiguous uint8 array", name);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* A canvas may be a window of a larger plane (rows apart by strides[0] bytes, pixels adjacent),
 * such as the box of an image-sized mask. */
static int get_canvas(PyObject *o, Py_buffer *view) {
    if (PyObject_GetBuffer(o, view, PyBUF_STRIDES | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) return -1;
    if (view->ndim != 2 || view->itemsize != 1 || (view->format && strcmp(view->format, "B") != 0) ||
        view->strides[1] != 1 || view->strides[0] < view->shape[1]) {
        PyErr_SetString(PyExc_TypeError,
                        "canvas must be a writable 2-D uint8 array whose rows are contiguous");
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* Separable sampling, used whenever the segment is not tilted (dvx == duy == 0): a pixel's
 * column then fixes its horizontal taps and its row the vertical ones. A horizontal pass
 * interpolates every source row the patch needs at every output column (as a resize does);
 * each output row is then one vertical blend of two such rows, a loop without gathers. The
 * weighted sums are exact integers, so this gives bit for bit what tap_fast/tap_safe give.
 *
 * A held tap h = a0 (256 - f) + a1 f <= 65280 is stored as the int16 h - BIAS, so that the
 * vertical blend r0 (256 - fy) + r1 fy is one signed 16-bit multiply-add (pmaddwd); it is then
 * off by VBIAS. On x86 with AVX2 (checked at import) the passes use intrinsics; elsewhere the
 * portable loops compute the same integers. */
#define BIAS 32768
#define VBIAS (BIAS << 8)
#define PADX 16 /* held columns are rounded up to a multiple of this (the vector width) */

#if defined(__GNUC__) && defined(__x86_64__) && !defined(OCC_PORTABLE)
#define HAVE_AVX2 1
#include <immintrin.h>
#define AVX2 __attribute__((target("avx2,popcnt")))
static int use_avx2; /* set at import */
#endif

/* 16 columns of the AVX2 alpha pass: four blocks of 4 columns, each read with one 16-byte load
 * of the padded alpha row and spread by pshufb into (a[i], a[i + 1]) word pairs. Vector 0
 * holds blocks 0 and 2, vector 1 blocks 1 and 3, so that packing the two gives columns in order. */
typedef struct {
    uint8_t ctrl[2][32]; /* pshufb control */
    int32_t wt[2][8];    /* pmaddwd weights (256 - f) | f << 16 */
    int32_t base[4];     /* first alpha byte of each block */
} agroup_t;

typedef struct {
    int64_t xa, xb;  /* output columns with any tap inside the segment */
    int64_t ja, jb;  /* source rows held, ja .. jb - 1 (rows -1 and h are zero) */
    int nch;         /* channels held per column: 1 (alpha) or 4 (RGBA) */
    int trim;        /* xr is set (else every row spans all columns) */
    int64_t stride;  /* int16 values per held row (columns rounded up to PADX) */
    int16_t *rows;   /* (jb - ja) rows of horizontally interpolated taps, minus BIAS */
    int32_t *xr;     /* per held row: the columns [xr[0], xr[1]) (of 0 .. xb - xa) whose taps
                      * touch its nonzero alphas; all columns when not trimmed */
    void *mem;       /* scratch block (scratch_get) holding rows and the per-call tables */
} hpass_t;

static int64_t row_of(const warp_t *w, int64_t y) { return (w->v0 + (y - w->y0) * w->dvy) >> FIX; }

/* Horizontal taps of one source row. arow: alpha with a zero on each side; prow: RGBA with a
 * zero pixel on each side (and slack for 16-byte loads); col: (offset, f) per output column. */
HOT static void hrow_alpha(int16_t *restrict out, const uint8_t *restrict arow,
                           const int32_t *restrict col, int64_t n) {
    int64_t x;
    for (x = 0; x < n; x++) {
        const uint8_t *q = arow + col[2 * x];
        int32_t f = col[2 * x + 1];
        out[x] = (int16_t)(q[0] * (256 - f) + q[1] * f - BIAS);
    }
}

HOT static void hrow_rgba(int16_t *restrict out, const uint8_t *restrict prow,
                          const int32_t *restrict col, int64_t n, int bgr) {
    int64_t x;
    int s0 = bgr ? 2 : 0, s2 = 2 - s0;
    for (x = 0; x < n; x++) {
        const uint8_t *q = prow + col[2 * x];
        int32_t f = col[2 * x + 1], g = 256 - f;
        int16_t *o = out + 4 * x;
        o[0] = (int16_t)(q[s0] * g + q[s0 + 4] * f - BIAS);
        o[1] = (int16_t)(q[1] * g + q[5] * f - BIAS);
        o[2] = (int16_t)(q[s2] * g + q[s2 + 4] * f - BIAS);
        o[3] = (int16_t)(q[3] * g + q[7] * f - BIAS);
    }
}

#ifdef HAVE_AVX2
/* 32 pixels per step (shift the alpha down, pack twice, put the dwords back in order), then 8;
 * the last step overlaps the previous one, rewriting the same bytes, so no scalar tail. */
AVX2 static void alpha_row_avx2(uint8_t *dst, const uint8_t *src, int64_t w) {
    const __m256i pick = _mm256_setr_epi8(3, 7, 11, 15, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
                                          -1, -1, 3, 7, 11, 15, -1, -1, -1, -1, -1, -1, -1, -1,
                                          -1, -1, -1, -1);
    const __m256i join = _mm256_setr_epi32(0, 4, 0, 0, 0, 0, 0, 0);
    const __m256i order = _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7);
    int64_t i;
    if (w < 8) {
        for (i = 0; i < w; i++) dst[i] = src[4 * i + 3];
        return;
    }
    for (i = 0; i + 32 <= w; i += 32) {
        const __m256i *q = (const __m256i *)(src + 4 * i);
        __m256i ab = _mm256_packus_epi32(_mm256_srli_epi32(_mm256_loadu_si256(q), 24),
                                         _mm256_srli_epi32(_mm256_loadu_si256(q + 1), 24));
        __m256i cd = _mm256_packus_epi32(_mm256_srli_epi32(_mm256_loadu_si256(q + 2), 24),
                                         _mm256_srli_epi32(_mm256_loadu_si256(q + 3), 24));
        _mm256_storeu_si256((__m256i *)(dst + i),
                            _mm256_permutevar8x32_epi32(_mm256_packus_epi16(ab, cd), order));
    }
    for (;; i += 8) {
        __m256i v;
        if (i + 8 > w) {
            if (i == w) break;
            i = w - 8;
        }
        v = _mm256_loadu_si256((const __m256i *)(src + 4 * i));
        v = _mm256_permutevar8x32_epi32(_mm256_shuffle_epi8(v, pick), join);
        _mm_storel_epi64((__m128i *)(dst + i), _mm256_castsi256_si128(v));
        if (i + 8 == w) break;
    }
}

/* alpha_extent: a bitmap of the nonzero alphas, 64 pixels per word, read without branching on
 * the pixels (rows' margins vary, so scans that stop early mispredict). */
AVX2 static inline uint64_t alpha_nz8_avx2(const uint8_t *src) { /* bit i: alpha i != 0 */
    __m256i v = _mm256_and_si256(_mm256_loadu_si256((const __m256i *)src),
                                 _mm256_set1_epi32((int)0xFF000000u));
    return ~(unsigned)_mm256_movemask_ps(_mm256_castsi256_ps(
               _mm256_cmpeq_epi32(v, _mm256_setzero_si256()))) & 0xFFu;
}

AVX2 static int alpha_extent_avx2(const uint8_t *src, int64_t w, int64_t *a, int64_t *b) {
    int64_t i, k, e, lo = -1, hi = -1;
    if (w < 8) {
        for (i = 0; i < w; i++)
            if (src[4 * i + 3]) {
                if (lo < 0) lo = i;
                hi = i;
            }
    } else {
        for (i = 0; i < w; i += 64) {
            uint64_t m = 0;
            e = i + 64 < w ? i + 64 : w;
            for (k = i; k + 8 <= e; k += 8) m |= alpha_nz8_avx2(src + 4 * k) << (k - i);
            if (k < e) { /* the last 8 pixels; those before i were in the previous word */
                uint64_t t = alpha_nz8_avx2(src + 4 * (e - 8));
                m |= e - 8 >= i ? t << (e - 8 - i) : t >> (i - (e - 8));
            }
            if (m) {
                if (lo < 0) lo = i + __builtin_ctzll(m);
                hi = i + 63 - __builtin_clzll(m);
            }
        }
    }
    if (lo < 0) return 0;
    *a = lo;
    *b = hi;
    return 1;
}

AVX2 static void hrow_alpha_avx2(int16_t *out, const uint8_t *arow, const agroup_t *t,
                                 int64_t ng) {
    const __m256i bias = _mm256_set1_epi16((short)0x8000);
    int64_t g;
    for (g = 0; g < ng; g++, t++) {
        __m256i a = _mm256_inserti128_si256(
            _mm256_castsi128_si256(_mm_loadu_si128((const __m128i *)(arow + t->base[0]))),
            _mm_loadu_si128((const __m128i *)(arow + t->base[2])), 1);
        __m256i b = _mm256_inserti128_si256(
            _mm256_castsi128_si256(_mm_loadu_si128((const __m128i *)(arow + t->base[1]))),
            _mm_loadu_si128((const __m128i *)(arow + t->base[3])), 1);
        a = _mm256_madd_epi16(_mm256_shuffle_epi8(a, _mm256_loadu_si256((const __m256i *)t->ctrl[0])),
                              _mm256_loadu_si256((const __m256i *)t->wt[0]));
        b = _mm256_madd_epi16(_mm256_shuffle_epi8(b, _mm256_loadu_si256((const __m256i *)t->ctrl[1])),
                              _mm256_loadu_si256((const __m256i *)t->wt[1]));
        _mm256_storeu_si256((__m256i *)(out + 16 * g),
                            _mm256_xor_si256(_mm256_packus_epi32(a, b), bias));
    }
}

/* Four columns per step; each 128-bit lane reads two RGBA pixels of one column and pairs
 * their channels for pmaddwd (lane order 0, 2 | 1, 3 again packs to column order). */
AVX2 static void hrow_rgba_avx2(int16_t *out, const uint8_t *prow, const int32_t *col,
                                const int32_t *wt, int64_t n4, int bgr) {
    const __m256i bias = _mm256_set1_epi16((short)0x8000);
    const __m256i pair = bgr ? _mm256_setr_epi8(2, -1, 6, -1, 1, -1, 5, -1, 0, -1, 4, -1, 3, -1,
                                                7, -1, 2, -1, 6, -1, 1, -1, 5, -1, 0, -1, 4, -1,
                                                3, -1, 7, -1)
                             : _mm256_setr_epi8(0, -1, 4, -1, 1, -1, 5, -1, 2, -1, 6, -1, 3, -1,
                                                7, -1, 0, -1, 4, -1, 1, -1, 5, -1, 2, -1, 6, -1,
                                                3, -1, 7, -1);
    int64_t q;
    for (q = 0; q < n4; q++, col += 8, wt += 16) {
        __m256i a = _mm256_inserti128_si256(
            _mm256_castsi128_si256(_mm_loadu_si128((const __m128i *)(prow + col[0]))),
            _mm_loadu_si128((const __m128i *)(prow + col[4])), 1);
        __m256i b = _mm256_inserti128_si256(
            _mm256_castsi128_si256(_mm_loadu_si128((const __m128i *)(prow + col[2]))),
            _mm_loadu_si128((const __m128i *)(prow + col[6])), 1);
        a = _mm256_madd_epi16(_mm256_shuffle_epi8(a, pair), _mm256_loadu_si256((const __m256i *)wt));
        b = _mm256_madd_epi16(_mm256_shuffle_epi8(b, pair),
                              _mm256_loadu_si256((const __m256i *)(wt + 8)));
        _mm256_storeu_si256((__m256i *)(out + 16 * q),
                            _mm256_xor_si256(_mm256_packus_epi32(a, b), bias));
    }
}
#endif

#define ALIGN32(s) (((s) + 31) & ~(size_t)31)

/* One spare scratch block, kept between calls (patches are small and calls many, so malloc
 * shows). A caller takes it with an atomic exchange; one that finds none allocates its own. */
#define SPARE_MAX ((size_t)1 << 20) /* bytes; larger blocks are freed after use */
static void *spare;

#if defined(__GNUC__)
#define SWAP_SPARE(p) __atomic_exchange_n(&spare, (p), __ATOMIC_ACQ_REL)
#else /* callers hold the GIL */
static void *swap_spare(void *p) {
    void *old = spare;
    spare = p;
    return old;
}
#define SWAP_SPARE(p) swap_spare(p)
#endif

static void *scratch_get(size_t n) { /* n usable bytes after a 32-byte header */
    size_t *b = (size_t *)SWAP_SPARE(NULL);
    if (b && b[0] >= n) return b;
    PyMem_RawFree(b);
    n += n / 2;
    b = (size_t *)PyMem_RawMalloc(n + 32);
    if (b) b[0] = n;
    return b;
}

static void scratch_put(void *p) {
    if (p && ((size_t *)p)[0] <= SPARE_MAX) p = SWAP_SPARE(p);
    PyMem_RawFree(p);
}

/* The source columns [*a, *b] that hold a row's nonzero alphas; 0 if none. Scanning in from
 * both ends stops early: segments are mostly opaque inside their transparent margins. */
static int alpha_extent(const uint8_t *src, int64_t w, int64_t *a, int64_t *b) {
    int64_t i = 0, k = w - 1;
#ifdef HAVE_AVX2
    if (use_avx2) return alpha_extent_avx2(src, w, a, b);
#endif
    while (i < w && !src[4 * i + 3]) i++;
    if (i == w) return 0;
    while (!src[4 * k + 3]) k--;
    *a = i;
    *b = k;
    return 1;
}

/* Fill h for output columns [xa, xb) and rows [ya, yb); alpha only (nch 1) or all channels
 * (bgr: red and blue swapped). With trim (callers for which zero alpha changes nothing), a
 * row is interpolated only at the columns where it or a neighbour row touches nonzero alpha
 * (hpass_row hands out no others), so transparent margins cost neither pass. */
static int hpass_init(const warp_t *w, int64_t xa, int64_t xb, int64_t ya, int64_t yb, int nch,
                      int bgr, int trim, hpass_t *h) {
    int64_t t0 = 0, t1 = xb - xa, n, np, nr, x, u, jj, y;
    size_t s_rows, s_col, s_tab, s_pad, s_xr, s_first;
    int32_t *col, *wt = NULL, *first;
    uint8_t *base, *pad, *need;
    agroup_t *tab = NULL;
    int simd = 0;
    u = w->u0 + (xa - w->x0) * w->dux;
    keep_range(u, w->dux, -ONE, w->w * ONE, &t0, &t1); /* floor(u) in [-1, w - 1] */
    h->xa = xa + t0;
    h->xb = xa + t1;
    h->ja = row_of(w, ya);
    h->jb = row_of(w, yb - 1) + 2;
    if (h->ja < -1) h->ja = -1;
    if (h->jb > w->h + 1) h->jb = w->h + 1;
    if (h->jb < h->ja) h->jb = h->ja;
    h->nch = nch;
    h->trim = trim;
    n = h->xb - h->xa;
    np = (n + PADX - 1) / PADX * PADX;
    nr = h->jb - h->ja;
    h->stride = np * nch;
    s_rows = ALIGN32(sizeof(int16_t) * (size_t)(nr * h->stride));
    s_col = ALIGN32(sizeof(int32_t) * (size_t)(2 * np));
    s_tab = ALIGN32(nch == 1 ? sizeof(agroup_t) * (size_t)(np / 16) : sizeof(int32_t) * (size_t)(4 * np));
    s_pad = ALIGN32((size_t)(4 * (w->w + 4) + 16));
    s_xr = ALIGN32(sizeof(int32_t) * (size_t)(2 * nr));
    s_first = trim ? ALIGN32(sizeof(int32_t) * (size_t)(w->w + 3)) : 0;
    h->mem = scratch_get(s_rows + s_col + s_tab + s_pad + s_xr + s_first + (size_t)nr);
    if (!h->mem) return -1;
    base = (uint8_t *)h->mem + 32;
    h->rows = (int16_t *)base;
    col = (int32_t *)(base + s_rows);
    pad = base + s_rows + s_col + s_tab;
    h->xr = (int32_t *)(pad + s_pad);
    first = (int32_t *)(pad + s_pad + s_xr);
    need = pad + s_pad + s_xr + s_first;
    /* When shrinking, some source rows weigh in no output row: skip them (zero weight). Else
     * all are needed but maybe the last, which then costs one row but changes nothing. */
    memset(need, w->dvy <= ONE, (size_t)nr);
    for (y = ya; y < yb && w->dvy > ONE; y++) {
        int64_t v = w->v0 + (y - w->y0) * w->dvy, j = v >> FIX;
        if (j >= h->ja && j < h->jb) need[j - h->ja] = 1;
        if (((v >> (FIX - 8)) & 255) && j + 1 >= h->ja && j + 1 < h->jb) need[j + 1 - h->ja] = 1;
    }
    /* Per column: offset of the left tap in the padded row, and f; padding columns repeat the
     * last tap with weight 0. */
    for (x = 0, u = w->u0 + (h->xa - w->x0) * w->dux; x < n; x++, u += w->dux) {
        col[2 * x] = (int32_t)(nch * ((u >> FIX) + 1));
        col[2 * x + 1] = (int32_t)((u >> (FIX - 8)) & 255);
    }
    for (; x < np; x++) {
        col[2 * x] = col[2 * n - 2];
        col[2 * x + 1] = 0;
    }
#ifdef HAVE_AVX2
    simd = use_avx2;
    if (simd && nch == 1) {
        /* Each 4-column block must read within 16 bytes (true down to a scale of ~0.2). The
         * offsets are monotonic, so a block's ends bound it. */
        int64_t g, b, k;
        tab = (agroup_t *)(base + s_rows + s_col);
        for (g = 0; g < np / 16 && simd; g++) {
            for (b = 0; b < 4; b++) {
                const int32_t *c = col + 2 * (16 * g + 4 * b);
                int32_t lo = c[0] < c[6] ? c[0] : c[6], hi = c[0] ^ c[6] ^ lo;
                int v = (int)(b & 1), lane = (int)(b >> 1);
                uint8_t *q = tab[g].ctrl[v] + 16 * lane;
                if (hi + 1 - lo > 15) {
                    simd = 0;
                    break;
                }
                tab[g].base[b] = lo;
                for (k = 0; k < 4; k++) { /* pshufb picks bytes o, o + 1 (0x80: zero) */
                    uint32_t o = (uint32_t)(c[2 * k] - lo);
                    int32_t f = c[2 * k + 1];
                    o = o | 0x80008000u | (o + 1) << 16; /* little-endian, as x86 is */
                    memcpy(q + 4 * k, &o, 4);
                    tab[g].wt[v][4 * lane + k] = (256 - f) | (f << 16);
                }
            }
        }
    } else if (simd) {
        int64_t q, k;
        wt = (int32_t *)(base + s_rows + s_col);
        for (q = 0; q < np / 4; q++)
            for (k = 0; k < 16; k++) {
                int64_t c = 4 * q + (k >> 3) + ((k >> 2) & 1) * 2; /* lane order 0, 2 | 1, 3 */
                int32_t f = col[2 * c + 1];
                wt[16 * q + k] = (256 - f) | (f << 16);
            }
    }
#endif
    /* Columns each row touches with nonzero alpha (empty: [n, 0), so that hulls are min/max).
     * floor(u) is monotonic in the column, so first[i + 2] (i in -2 .. w) is the first column
     * with floor(u) >= i (<= i when dux < 0), and those of source columns [a, b] are an
     * interval, floor(u) in [a - 1, b]. */
    u = w->u0 + (h->xa - w->x0) * w->dux;
    if (trim) {
        int64_t i;
        x = 0;
        if (w->dux >= 0)
            for (i = -2; i <= w->w; i++) {
                while (x < n && (u + x * w->dux) >> FIX < i) x++;
                first[i + 2] = (int32_t)x;
            }
        else
            for (i = w->w; i >= -2; i--) {
                while (x < n && (u + x * w->dux) >> FIX > i) x++;
                first[i + 2] = (int32_t)x;
            }
    }
    for (jj = h->ja; jj < h->jb && trim; jj++) {
        int32_t *r = h->xr + 2 * (jj - h->ja);
        int64_t a, b, s0 = 0, s1 = 0;
        if (jj >= 0 && jj < w->h && need[jj - h->ja] &&
            alpha_extent(w->px + jj * w->stride, w->w, &a, &b)) {
            s0 = first[w->dux >= 0 ? a + 1 : b + 2];
            s1 = first[w->dux >= 0 ? b + 3 : a];
        }
        if (s1 > s0) {
            r[0] = (int32_t)s0;
            r[1] = (int32_t)s1;
        } else {
            r[0] = (int32_t)n;
            r[1] = 0;
        }
    }
    memset(pad, 0, s_pad);
    for (jj = h->ja; jj < h->jb; jj++) {
        int16_t *out = h->rows + (jj - h->ja) * h->stride;
        const uint8_t *src = w->px + jj * w->stride;
        const int32_t *r = h->xr + 2 * (jj - h->ja);
        int64_t lo = 0, hi = np;
        if (jj < 0 || jj >= w->h) { /* the zero rows either side */
            for (x = 0; x < h->stride; x++) out[x] = (int16_t)-BIAS;
            continue;
        }
        if (!need[jj - h->ja]) continue; /* hpass_row never hands it out */
        if (trim) { /* the hull of this row's and its neighbours' columns */
            lo = r[0];
            hi = r[1];
            if (jj > h->ja) {
                if (r[-2] < lo) lo = r[-2];
                if (r[-1] > hi) hi = r[-1];
            }
            if (jj + 1 < h->jb) {
                if (r[2] < lo) lo = r[2];
                if (r[3] > hi) hi = r[3];
            }
            if (hi <= lo) continue;
        }
        if (nch == 1) {
#ifdef HAVE_AVX2
            if (use_avx2) alpha_row_avx2(pad + 1, src, w->w);
            else
#endif
            for (x = 0; x < w->w; x++) pad[x + 1] = src[4 * x + 3];
#ifdef HAVE_AVX2
            if (simd) {
                hrow_alpha_avx2(out + lo / 16 * 16, pad, tab + lo / 16, (hi + 15) / 16 - lo / 16);
                continue;
            }
#endif
            hrow_alpha(out + lo, pad, col + 2 * lo, hi - lo);
        } else {
            const uint8_t *prow = pad;
            memcpy(pad + 4, src, (size_t)(4 * w->w));
#ifdef HAVE_AVX2
            if (simd) {
                hrow_rgba_avx2(out + lo / 4 * 16, prow, col + lo / 4 * 8, wt + lo / 4 * 16,
                               (hi + 3) / 4 - lo / 4, bgr);
                continue;
            }
#endif
            hrow_rgba(out + 4 * lo, prow, col + 2 * lo, hi - lo, bgr);
        }
    }
    (void)simd;
    (void)wt;
    (void)tab;
    return 0;
}

/* The two horizontally interpolated rows and the vertical weight of output row y, and the
 * columns [*lo, *hi) to process; 0 if there are none. When fy is 0 the second row weighs
 * nothing and is the first again, so that rows of weight 0 everywhere are never read. */
static inline int hpass_row(const warp_t *w, const hpass_t *h, int64_t y, const int16_t **r0,
                     const int16_t **r1, int32_t *fy, int64_t *lo, int64_t *hi) {
    int64_t v = w->v0 + (y - w->y0) * w->dvy, j = v >> FIX, k = j - h->ja;
    const int32_t *r = h->xr + 2 * k;
    int32_t a, b, f;
    if (j < -1 || j > w->h - 1 || j < h->ja || j + 1 >= h->jb) return 0;
    *r0 = h->rows + k * h->stride;
    *fy = f = (int32_t)((v >> (FIX - 8)) & 255);
    *r1 = *r0 + (f ? h->stride : 0); /* fy is 0 in no pattern a branch predicts: select */
    if (!h->trim) {
        *lo = 0;
        *hi = h->xb - h->xa;
        return 1;
    }
    a = r[0];
    b = r[1];
    if (f && r[2] < a) a = r[2];
    if (f && r[3] > b) b = r[3];
    *lo = a;
    *hi = b;
    return b > a;
}

static void hpass_free(hpass_t *h) { scratch_put(h->mem); }

static inline uint8_t div255(int32_t x) { /* round(x / 255) for 0 <= x <= 255 * 255 */
    x += 128;
    return (uint8_t)((x + (x >> 8)) >> 8);
}

/* One output row of cover(): returns the covered pixels that were 0 in c; mode 0 sets them. */
HOT static int64_t cover_row(uint8_t *restrict c, const int16_t *restrict r0,
                             const int16_t *restrict r1, int32_t fy, int64_t n, int mode) {
    int32_t gy = 256 - fy;
    uint32_t hits = 0;
    int64_t x;
    if (mode == 0) {
        for (x = 0; x < n; x++) {
            uint8_t hit = (uint8_t)(r0[x] * gy + r1[x] * fy >= COVER_MIN - VBIAS);
            hits += hit & (c[x] == 0);
            c[x] |= hit;
        }
    } else {
        for (x = 0; x < n; x++) hits += (r0[x] * gy + r1[x] * fy >= COVER_MIN - VBIAS) & (c[x] == 0);
    }
    return hits;
}

/* Vertical blend of one output row: v4 gets the rounded RGBA. */
HOT static void vrow_rgba(uint8_t *restrict v4, const int16_t *restrict r0,
                          const int16_t *restrict r1, int32_t fy, int64_t n) {
    int32_t gy = 256 - fy;
    int64_t i;
    for (i = 0; i < 4 * n; i++) v4[i] = (uint8_t)((r0[i] * gy + r1[i] * fy + VBIAS + HALF_A) >> 16);
}

/* Blend the RGBA row v4 (n pixels) into the RGB row d; mark covered pixels in m (if any).
 * The colour and the alpha are first laid out like d (scratch: 6 n bytes), so that the blend
 * is one flat loop in 16-bit lanes: c a + d (255 - a) <= 255 * 255 and div255 fit 16 bits. */
HOT static void blend_row(uint8_t *restrict d, uint8_t *restrict m, const uint8_t *restrict v4,
                          int64_t n, uint8_t *restrict scratch) {
    int64_t lo = 0, hi = n, x, i, k;
    uint8_t *restrict c3 = scratch, *restrict a3 = scratch + 3 * n;
    while (lo < hi && v4[4 * lo + 3] == 0) lo++;
    while (hi > lo && v4[4 * hi - 1] == 0) hi--;
    for (x = lo, i = 0; x < hi; x++, i += 3) {
        uint8_t a = v4[4 * x + 3];
        c3[i] = v4[4 * x];
        c3[i + 1] = v4[4 * x + 1];
        c3[i + 2] = v4[4 * x + 2];
        a3[i] = a3[i + 1] = a3[i + 2] = a;
    }
    d += 3 * lo;
    for (k = 0; k < i; k++) {
        uint16_t t = (uint16_t)(c3[k] * a3[k] + d[k] * (255 - a3[k]) + 128);
        d[k] = (uint8_t)((t + (t >> 8)) >> 8);
    }
    if (m)
        for (x = lo; x < hi; x++) m[x] |= (uint8_t)(v4[4 * x + 3] >= 128);
}

#ifdef HAVE_AVX2
/* 16 pixels of cover_row; pixels whose bit is clear in count are not counted. */
AVX2 static inline int64_t cover16_avx2(uint8_t *c, const int16_t *r0, const int16_t *r1,
                                        __m256i wv, int mode, unsigned count) {
    const __m256i thr = _mm256_set1_epi32(COVER_MIN - VBIAS - 1);
    __m256i a = _mm256_loadu_si256((const __m256i *)r0);
    __m256i b = _mm256_loadu_si256((const __m256i *)r1);
    __m256i lo = _mm256_cmpgt_epi32(_mm256_madd_epi16(_mm256_unpacklo_epi16(a, b), wv), thr);
    __m256i hi = _mm256_cmpgt_epi32(_mm256_madd_epi16(_mm256_unpackhi_epi16(a, b), wv), thr);
    __m256i m16 = _mm256_packs_epi32(lo, hi);
    __m128i hit = _mm_packs_epi16(_mm256_castsi256_si128(m16), _mm256_extracti128_si256(m16, 1));
    __m128i cv = _mm_loadu_si128((const __m128i *)c);
    if (mode == 0) _mm_storeu_si128((__m128i *)c, _mm_or_si128(cv, _mm_and_si128(hit, _mm_set1_epi8(1))));
    return __builtin_popcount(
        count & (unsigned)_mm_movemask_epi8(_mm_and_si128(hit, _mm_cmpeq_epi8(cv, _mm_setzero_si128()))));
}

AVX2 static int64_t cover_row_avx2(uint8_t *c, const int16_t *r0, const int16_t *r1, int32_t fy,
                                   int64_t n, int mode) {
    const __m256i wv = _mm256_set1_epi32((256 - fy) | (fy << 16));
    int64_t x, hits = 0;
    if (n < 16) return cover_row(c, r0, r1, fy, n, mode);
    for (x = 0; x + 16 <= n; x += 16) hits += cover16_avx2(c + x, r0 + x, r1 + x, wv, mode, 0xFFFF);
    if (x < n) /* the last step overlaps the previous one, whose pixels are not counted again */
        hits += cover16_avx2(c + n - 16, r0 + n - 16, r1 + n - 16, wv, mode,
                             0xFFFFu << (16 - (n - x)));
    return hits;
}

/* vrow_rgba and blend_row fused, 8 pixels (24 bytes of d) per step: the vertical blend gives
 * RGBA in 16-bit lanes, the destination's RGB is spread into the same 4-byte slots, and the
 * result packed back. All-transparent steps are skipped (their blend would leave d as it is). */
AVX2 static inline __m256i vert8_avx2(__m256i a, __m256i b, __m256i wv) {
    const __m256i k = _mm256_set1_epi32(VBIAS + HALF_A);
    return _mm256_packus_epi32(
        _mm256_srai_epi32(_mm256_add_epi32(_mm256_madd_epi16(_mm256_unpacklo_epi16(a, b), wv), k), 16),
        _mm256_srai_epi32(_mm256_add_epi32(_mm256_madd_epi16(_mm256_unpackhi_epi16(a, b), wv), k), 16));
}

AVX2 static inline __m256i blend4_avx2(__m256i v, __m256i d) { /* 4 pixels, 16-bit lanes */
    const __m256i abc = _mm256_setr_epi8(6, 7, 6, 7, 6, 7, 6, 7, 14, 15, 14, 15, 14, 15, 14, 15,
                                         6, 7, 6, 7, 6, 7, 6, 7, 14, 15, 14, 15, 14, 15, 14, 15);
    __m256i al = _mm256_shuffle_epi8(v, abc);
    __m256i t = _mm256_add_epi16(
        _mm256_add_epi16(_mm256_mullo_epi16(v, al),
                         _mm256_mullo_epi16(d, _mm256_sub_epi16(_mm256_set1_epi16(255), al))),
        _mm256_set1_epi16(128));
    return _mm256_srli_epi16(_mm256_add_epi16(t, _mm256_srli_epi16(t, 8)), 8);
}

/* Lane masks that clear the first pixels of a step: ZERO_FIRST + 32 - 4 k clears k pixels. */
static const int16_t ZERO_FIRST[64] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                       0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                       -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
                                       -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1};

AVX2 static inline void paste8_avx2(uint8_t *q, uint8_t *m, const int16_t *p0, const int16_t *p1,
                                    __m256i wv, int skip) {
    const __m256i pack3 = _mm256_setr_epi8(0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, -1, -1, -1, -1,
                                           0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, -1, -1, -1, -1);
    const __m128i slot = _mm_setr_epi8(0, 1, 2, -1, 3, 4, 5, -1, 6, 7, 8, -1, 9, 10, 11, -1);
    __m256i v0 = vert8_avx2(_mm256_loadu_si256((const __m256i *)p0),
                            _mm256_loadu_si256((const __m256i *)p1), wv);
    __m256i v1 = vert8_avx2(_mm256_loadu_si256((const __m256i *)(p0 + 16)),
                            _mm256_loadu_si256((const __m256i *)(p1 + 16)), wv);
    __m256i v8, res;
    __m128i dlo, dhi, c0, c1, bit = _mm_set1_epi8(1);
    int opaque;
    if (skip) { /* pixels already pasted: RGBA 0 leaves them as they are */
        v0 = _mm256_and_si256(v0, _mm256_loadu_si256((const __m256i *)(ZERO_FIRST + 32 - 4 * skip)));
        v1 = _mm256_and_si256(v1, _mm256_loadu_si256((const __m256i *)(ZERO_FIRST + 48 - 4 * skip)));
    }
    v8 = _mm256_permute4x64_epi64(_mm256_packus_epi16(v0, v1), 0xD8); /* RGBA, 8 px */
    if (_mm256_testz_si256(v8, _mm256_set1_epi32((int)0xFF000000u))) return;
    opaque = _mm256_testc_si256(v8, _mm256_set1_epi32((int)0xFF000000u));
    if (opaque) { /* the colour */
        res = _mm256_shuffle_epi8(v8, pack3);
    } else {
        dlo = _mm_loadu_si128((const __m128i *)q);
        dhi = _mm_loadl_epi64((const __m128i *)(q + 16));
        v0 = blend4_avx2(v0, _mm256_cvtepu8_epi16(_mm_shuffle_epi8(dlo, slot)));
        v1 = blend4_avx2(v1, _mm256_cvtepu8_epi16(_mm_shuffle_epi8(_mm_alignr_epi8(dhi, dlo, 12), slot)));
        res = _mm256_shuffle_epi8(_mm256_permute4x64_epi64(_mm256_packus_epi16(v0, v1), 0xD8), pack3);
    }
    c0 = _mm256_castsi256_si128(res);
    c1 = _mm256_extracti128_si256(res, 1);
    _mm_storeu_si128((__m128i *)q, _mm_or_si128(c0, _mm_slli_si128(c1, 12)));
    _mm_storel_epi64((__m128i *)(q + 16), _mm_srli_si128(c1, 4));
    if (m && !opaque) { /* m |= alpha >= 128: the alpha bytes' top bits (else all set) */
        const __m256i pick = _mm256_setr_epi8(3, 7, 11, 15, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
                                              -1, -1, 3, 7, 11, 15, -1, -1, -1, -1, -1, -1, -1, -1,
                                              -1, -1, -1, -1);
        __m256i al = _mm256_shuffle_epi8(v8, pick);
        __m128i a8 = _mm_unpacklo_epi32(_mm256_castsi256_si128(al), _mm256_extracti128_si256(al, 1));
        bit = _mm_and_si128(_mm_srli_epi16(a8, 7), bit);
    }
    if (m) _mm_storel_epi64((__m128i *)m, _mm_or_si128(_mm_loadl_epi64((const __m128i *)m), bit));
}

AVX2 static void paste_row_avx2(uint8_t *d, uint8_t *m, const int16_t *r0, const int16_t *r1,
                                int32_t fy, int64_t n) {
    const __m256i wv = _mm256_set1_epi32((256 - fy) | (fy << 16));
    int64_t x;
    if (n < 8) {
        uint8_t v4[80]; /* RGBA and blend_row's scratch: 10 n bytes */
        vrow_rgba(v4, r0, r1, fy, n);
        blend_row(d, m, v4, n, v4 + 4 * n);
        return;
    }
    for (x = 0; x + 8 <= n; x += 8)
        paste8_avx2(d + 3 * x, m ? m + x : NULL, r0 + 4 * x, r1 + 4 * x, wv, 0);
    if (x < n) /* the last step overlaps the previous one */
        paste8_avx2(d + 3 * (n - 8), m ? m + n - 8 : NULL, r0 + 4 * (n - 8), r1 + 4 * (n - 8), wv,
                    (int)(8 - (n - x)));
}
#endif

/* ------------------------------------------------------------------------------------------ */

static PyObject *k_geometry(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer seg;
    warp_t w;
    int ok;
    if (nargs != 9) {
        PyErr_SetString(PyExc_TypeError, "geometry() takes 9 arguments");
        return NULL;
    }
    ok = parse_segment(args, &seg, &w);
    if (ok < 0) return NULL;
    if (!ok) Py_RETURN_NONE; /* nothing held */
    PyBuffer_Release(&seg);
    return Py_BuildValue("(LLLL)", (long long)w.x0, (long long)w.y0, (long long)w.x1,
                         (long long)w.y1);
}

/* Clip the patch box of w to the window [ox, ox + ww) x [oy, oy + hh): *xa.. *yb. */
static void clip_window(const warp_t *w, int64_t ox, int64_t oy, int64_t ww, int64_t hh,
                        int64_t *xa, int64_t *xb, int64_t *ya, int64_t *yb) {
    *xa = w->x0 > ox ? w->x0 : ox;
    *xb = w->x1 < ox + ww ? w->x1 : ox + ww;
    *ya = w->y0 > oy ? w->y0 : oy;
    *yb = w->y1 < oy + hh ? w->y1 : oy + hh;
}

/* Draw (mode 0) or count (mode 1) one segment into the canvas cv, whose pixel [0, 0] is image
 * pixel (ox, oy): mode 0 ORs 1 into covered pixels and returns how many were 0 before; mode 1
 * returns how many covered pixels are 0 in the canvas, writing nothing. -1 on error. */
static int64_t cover_warp(Py_buffer *cv, int64_t ox, int64_t oy, int mode, const warp_t *wp) {
    warp_t w = *wp;
    int64_t cw = cv->shape[1], ch = cv->shape[0], pitch = cv->strides[0], xa, xb, ya, yb, y;
    int64_t count = 0;
    clip_window(&w, ox, oy, cw, ch, &xa, &xb, &ya, &yb);
    if (w.dvx == 0 && w.duy == 0 && xa < xb && ya < yb) {
        hpass_t hp;
        if (hpass_init(&w, xa, xb, ya, yb, 1, 0, 0, &hp) < 0) {
            PyErr_NoMemory();
            return -1;
        }
        Py_BEGIN_ALLOW_THREADS
        for (y = ya; y < yb; y++) {
            uint8_t *c = (uint8_t *)cv->buf + (y - oy) * pitch - ox + hp.xa;
            const int16_t *r0, *r1;
            int32_t fy;
            int64_t lo, hi;
            if (!hpass_row(&w, &hp, y, &r0, &r1, &fy, &lo, &hi)) continue;
#ifdef HAVE_AVX2
            if (use_avx2) {
                count += cover_row_avx2(c + lo, r0 + lo, r1 + lo, fy, hi - lo, mode);
                continue;
            }
#endif
            count += cover_row(c + lo, r0 + lo, r1 + lo, fy, hi - lo, mode);
        }
        Py_END_ALLOW_THREADS
        hpass_free(&hp);
        return count;
    }
    Py_BEGIN_ALLOW_THREADS
    for (y = ya; y < yb && xa < xb; y++) {
        uint8_t *c = (uint8_t *)cv->buf + (y - oy) * pitch - ox;
        row_t r;
        int64_t x, u, v;
        row_setup(&w, y, xa, xb, &r);
        for (x = xa, u = r.u, v = r.v; x < xb; x++, u += w.dux, v += w.dvx) {
            int32_t a = (x >= r.fa && x < r.fb) ? tap_fast(&w, u, v, 3) : tap_safe(&w, u, v, 3);
            if (a >= COVER_MIN) { /* as the separable path: count the free, OR in 1 */
                count += !c[x];
                if (mode == 0) c[x] |= 1;
            }
        }
    }
    Py_END_ALLOW_THREADS
    return count;
}

/* cover_warp for the nine segment arguments at args. */
static int64_t cover_one(Py_buffer *cv, int64_t ox, int64_t oy, int mode, PyObject *const *args) {
    Py_buffer seg;
    warp_t w;
    int64_t count;
    int ok = parse_segment(args, &seg, &w);
    if (ok <= 0) return ok;
    count = cover_warp(cv, ox, oy, mode, &w);
    PyBuffer_Release(&seg);
    return count;
}

static int cover_args(PyObject *const *args, Py_buffer *cv, int64_t *ox, int64_t *oy, int *mode) {
    int err = 0;
    *ox = as_index(args[1], &err);
    *oy = as_index(args[2], &err);
    *mode = (int)as_index(args[3], &err);
    if (err) return -1;
    if (*mode != 0 && *mode != 1) {
        PyErr_SetString(PyExc_ValueError, "mode must be 0 (draw) or 1 (count)");
        return -1;
    }
    return get_canvas(args[0], cv);
}

/* cover(canvas, ox, oy, mode, *seg) -> int: cover_one for one segment. */
static PyObject *k_cover(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer cv;
    int64_t ox, oy, count;
    int mode;
    if (nargs != 13) {
        PyErr_SetString(PyExc_TypeError, "cover() takes 13 arguments");
        return NULL;
    }
    if (cover_args(args, &cv, &ox, &oy, &mode) < 0) return NULL;
    count = cover_one(&cv, ox, oy, mode, args + 4);
    PyBuffer_Release(&cv);
    return count < 0 ? NULL : PyLong_FromLongLong((long long)count);
}

/* cover_all(canvas, ox, oy, mode, segments) -> int: cover_one for each 9-tuple in a list. */
static PyObject *k_cover_all(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer cv;
    int64_t ox, oy, count = 0, c;
    int mode;
    Py_ssize_t i, n;
    if (nargs != 5 || !PyList_Check(args[4])) {
        PyErr_SetString(PyExc_TypeError, "cover_all() takes a canvas, ox, oy, mode and a list");
        return NULL;
    }
    if (cover_args(args, &cv, &ox, &oy, &mode) < 0) return NULL;
    n = PyList_GET_SIZE(args[4]);
    for (i = 0; i < n; i++) {
        PyObject *t = PyList_GET_ITEM(args[4], i);
        if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) != 9) {
            PyErr_SetString(PyExc_TypeError, "each segment must be a 9-tuple");
            PyBuffer_Release(&cv);
            return NULL;
        }
        c = cover_one(&cv, ox, oy, mode, &PyTuple_GET_ITEM(t, 0));
        if (c < 0) {
            PyBuffer_Release(&cv);
            return NULL;
        }
        count += c;
    }
    PyBuffer_Release(&cv);
    return PyLong_FromLongLong((long long)count);
}

/* sample(alpha, rgb, x0, y0, bgr, *seg): the warped alpha (h, w) and colour (h, w, 3) of the
 * image window whose pixel [0, 0] is image pixel (x0, y0); zero outside the patch. */
static PyObject *k_sample(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer al, rgb, seg;
    warp_t w;
    int err = 0, ok, bgr;
    int64_t ox, oy, hh, ww, xa, xb, ya, yb, y;
    if (nargs != 14) {
        PyErr_SetString(PyExc_TypeError, "sample() takes 14 arguments");
        return NULL;
    }
    ox = as_index(args[2], &err);
    oy = as_index(args[3], &err);
    if (err) return NULL;
    bgr = PyObject_IsTrue(args[4]);
    if (bgr < 0) return NULL;
    if (get_plane(args[0], &al, 2, 2, "alpha") < 0) return NULL;
    if (get_plane(args[1], &rgb, 3, 3, "rgb") < 0) {
        PyBuffer_Release(&al);
        return NULL;
    }
    hh = al.shape[0];
    ww = al.shape[1];
    if (rgb.shape[0] != hh || rgb.shape[1] != ww || rgb.shape[2] != 3) {
        PyErr_SetString(PyExc_ValueError, "rgb must have shape (h, w, 3) of alpha's (h, w)");
        PyBuffer_Release(&al);
        PyBuffer_Release(&rgb);
        return NULL;
    }
    memset(al.buf, 0, (size_t)(hh * ww));
    memset(rgb.buf, 0, (size_t)(hh * ww * 3));
    ok = parse_segment(args + 5, &seg, &w);
    if (ok <= 0) {
        PyBuffer_Release(&al);
        PyBuffer_Release(&rgb);
        if (ok < 0) return NULL;
        Py_RETURN_NONE;
    }
    clip_window(&w, ox, oy, ww, hh, &xa, &xb, &ya, &yb);
    if (w.dvx == 0 && w.duy == 0 && xa < xb && ya < yb) {
        hpass_t hp;
        if (hpass_init(&w, xa, xb, ya, yb, 4, bgr, 0, &hp) < 0) {
            PyBuffer_Release(&seg);
            PyBuffer_Release(&al);
            PyBuffer_Release(&rgb);
            return PyErr_NoMemory();
        }
        Py_BEGIN_ALLOW_THREADS
        for (y = ya; y < yb; y++) {
            uint8_t *a = (uint8_t *)al.buf + (y - oy) * ww - ox + hp.xa;
            uint8_t *q = (uint8_t *)rgb.buf + ((y - oy) * ww - ox + hp.xa) * 3;
            const int16_t *r0, *r1;
            int64_t n, x, lo;
            int32_t fy, gy;
            int k;
            if (!hpass_row(&w, &hp, y, &r0, &r1, &fy, &lo, &n)) continue; /* untrimmed: lo 0 */
            gy = 256 - fy;
            for (x = 0; x < n; x++) {
                a[x] = (uint8_t)((r0[4 * x + 3] * gy + r1[4 * x + 3] * fy + VBIAS + HALF_A) >> 16);
                for (k = 0; k < 3; k++)
                    q[3 * x + k] =
                        (uint8_t)((r0[4 * x + k] * gy + r1[4 * x + k] * fy + VBIAS + HALF_A) >> 16);
            }
        }
        Py_END_ALLOW_THREADS
        hpass_free(&hp);
        PyBuffer_Release(&seg);
        PyBuffer_Release(&al);
        PyBuffer_Release(&rgb);
        Py_RETURN_NONE;
    }
    Py_BEGIN_ALLOW_THREADS
    for (y = ya; y < yb && xa < xb; y++) {
        uint8_t *a = (uint8_t *)al.buf + (y - oy) * ww - ox;
        uint8_t *q = (uint8_t *)rgb.buf + ((y - oy) * ww - ox) * 3;
        row_t r;
        int64_t x, u, v;
        int k;
        row_setup(&w, y, xa, xb, &r);
        for (x = xa, u = r.u, v = r.v; x < xb; x++, u += w.dux, v += w.dvx) {
            a[x] = (uint8_t)((tap(&w, &r, x, u, v, 3) + HALF_A) >> 16);
            for (k = 0; k < 3; k++)
                q[3 * x + k] = (uint8_t)((tap(&w, &r, x, u, v, bgr ? 2 - k : k) + HALF_A) >> 16);
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&seg);
    PyBuffer_Release(&al);
    PyBuffer_Release(&rgb);
    Py_RETURN_NONE;
}

/* Blend the segment w into the (H, W, 3) uint8 image im in place;
 * if mk is not NULL (an (H, W) uint8 plane), also OR 1 into it where covered. 0, or -1 on error. */
static int paste_warp(Py_buffer *im, Py_buffer *mk, int bgr, const warp_t *wp) {
    warp_t w = *wp;
    int64_t hh = im->shape[0], ww = im->shape[1], xa, xb, ya, yb, y;
    clip_window(&w, 0, 0, ww, hh, &xa, &xb, &ya, &yb);
    if (w.dvx == 0 && w.duy == 0 && xa < xb && ya < yb) {
        hpass_t hp;
        uint8_t *v4 = NULL;
        int ok4 = hpass_init(&w, xa, xb, ya, yb, 4, bgr, 1, &hp) == 0, simd = 0;
#ifdef HAVE_AVX2
        simd = use_avx2;
#endif
        if (!ok4 || !(simd || (v4 = (uint8_t *)PyMem_RawMalloc((size_t)(10 * (hp.xb - hp.xa) + 4))))) {
            if (ok4) hpass_free(&hp);
            PyErr_NoMemory();
            return -1;
        }
        Py_BEGIN_ALLOW_THREADS
        for (y = ya; y < yb; y++) {
            const int16_t *r0, *r1;
            int64_t lo, hi, n;
            int32_t fy;
            uint8_t *d, *m;
            if (!hpass_row(&w, &hp, y, &r0, &r1, &fy, &lo, &hi)) continue;
            d = (uint8_t *)im->buf + (y * ww + hp.xa + lo) * 3;
            m = (mk != NULL) ? (uint8_t *)mk->buf + y * ww + hp.xa + lo : NULL;
            r0 += 4 * lo;
            r1 += 4 * lo;
            n = hi - lo;
#ifdef HAVE_AVX2
            if (simd) {
                paste_row_avx2(d, m, r0, r1, fy, n);
                continue;
            }
#endif
            vrow_rgba(v4, r0, r1, fy, n);
            blend_row(d, m, v4, n, v4 + 4 * n);
        }
        Py_END_ALLOW_THREADS
        PyMem_RawFree(v4);
        hpass_free(&hp);
        return 0;
    }
    Py_BEGIN_ALLOW_THREADS
    for (y = ya; y < yb && xa < xb; y++) {
        uint8_t *d = (uint8_t *)im->buf + y * ww * 3;
        uint8_t *m = (mk != NULL) ? (uint8_t *)mk->buf + y * ww : NULL;
        row_t r;
        int64_t x, u, v;
        int k;
        row_setup(&w, y, xa, xb, &r);
        for (x = xa, u = r.u, v = r.v; x < xb; x++, u += w.dux, v += w.dvx) {
            int32_t a16 = tap(&w, &r, x, u, v, 3), a = (a16 + HALF_A) >> 16;
            if (a == 0) continue;
            if (m && a16 >= COVER_MIN) m[x] |= 1;
            for (k = 0; k < 3; k++) {
                int32_t col = (tap(&w, &r, x, u, v, bgr ? 2 - k : k) + HALF_A) >> 16;
                uint8_t *p = d + 3 * x + k;
                *p = div255(col * a + *p * (255 - a));
            }
        }
    }
    Py_END_ALLOW_THREADS
    return 0;
}

/* paste_warp for the nine segment arguments at segargs. */
static int paste_one(Py_buffer *im, Py_buffer *mk, int bgr, PyObject *const *segargs) {
    Py_buffer seg;
    warp_t w;
    int rc, ok = parse_segment(segargs, &seg, &w);
    if (ok <= 0) return ok;
    rc = paste_warp(im, mk, bgr, &w);
    PyBuffer_Release(&seg);
    return rc;
}

/* Parse paste()'s image, mask and bgr (args[0..2]); mk->obj is NULL when the mask is None. */
static int paste_args(PyObject *const *args, Py_buffer *im, Py_buffer *mk, int *bgr) {
    mk->obj = NULL;
    *bgr = PyObject_IsTrue(args[2]);
    if (*bgr < 0) return -1;
    if (get_plane(args[0], im, 3, 3, "image") < 0) return -1;
    if (im->shape[2] != 3) {
        PyErr_SetString(PyExc_ValueError, "image must have 3 channels");
        PyBuffer_Release(im);
        return -1;
    }
    if (args[1] != Py_None) {
        if (get_plane(args[1], mk, 2, 2, "mask") < 0) {
            PyBuffer_Release(im);
            return -1;
        }
        if (mk->shape[0] != im->shape[0] || mk->shape[1] != im->shape[1]) {
            PyErr_SetString(PyExc_ValueError, "mask must have the image's (H, W)");
            PyBuffer_Release(mk);
            PyBuffer_Release(im);
            return -1;
        }
    }
    return 0;
}

/* paste(image, mask, bgr, *seg): alpha-blend the segment into an (H, W, 3) uint8 image in
 * place; if mask (an (H, W) uint8 array) is not None, also OR 1 into it where covered. */
static PyObject *k_paste(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer im, mk;
    int bgr, rc;
    if (nargs != 12) {
        PyErr_SetString(PyExc_TypeError, "paste() takes 12 arguments");
        return NULL;
    }
    if (paste_args(args, &im, &mk, &bgr) < 0) return NULL;
    rc = paste_one(&im, mk.obj ? &mk : NULL, bgr, args + 3);
    PyBuffer_Release(&im);
    if (mk.obj) PyBuffer_Release(&mk);
    if (rc < 0) return NULL;
    Py_RETURN_NONE;
}

/* paste_all(image, mask, bgr, segments): paste() for each 9-tuple of a list, in order. */
static PyObject *k_paste_all(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer im, mk;
    int bgr, rc = 0;
    Py_ssize_t i, n;
    if (nargs != 4 || !PyList_Check(args[3])) {
        PyErr_SetString(PyExc_TypeError, "paste_all() takes an image, a mask, bgr and a list");
        return NULL;
    }
    if (paste_args(args, &im, &mk, &bgr) < 0) return NULL;
    n = PyList_GET_SIZE(args[3]);
    for (i = 0; i < n && rc == 0; i++) {
        PyObject *t = PyList_GET_ITEM(args[3], i);
        if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) != 9) {
            PyErr_SetString(PyExc_TypeError, "each segment must be a 9-tuple");
            rc = -1;
        } else {
            rc = paste_one(&im, mk.obj ? &mk : NULL, bgr, &PyTuple_GET_ITEM(t, 0));
        }
    }
    PyBuffer_Release(&im);
    if (mk.obj) PyBuffer_Release(&mk);
    if (rc < 0) return NULL;
    Py_RETURN_NONE;
}

/* One row of halve(): d[x] = rounded mean of the 2 x 2 block at source column 2 x of rows r0
 * and r1 (NULL: the zero row below an odd last row); an odd last column pairs with zero. */
HOT static void halve_row(uint8_t *restrict d, const uint8_t *restrict r0,
                          const uint8_t *restrict r1, int64_t w) {
    int64_t x, k, pairs = w / 2;
    if (r1)
        for (x = 0; x < 4 * pairs; x += 4)
            for (k = 0; k < 4; k++)
                d[x + k] = (uint8_t)((r0[2 * x + k] + r0[2 * x + 4 + k] + r1[2 * x + k] +
                                      r1[2 * x + 4 + k] + 2) >> 2);
    else
        for (x = 0; x < 4 * pairs; x += 4)
            for (k = 0; k < 4; k++) d[x + k] = (uint8_t)((r0[2 * x + k] + r0[2 * x + 4 + k] + 2) >> 2);
    if (w % 2)
        for (k = 0; k < 4; k++) d[x + k] = (uint8_t)((r0[2 * x + k] + (r1 ? r1[2 * x + k] : 0) + 2) >> 2);
}

/* The (h, w) RGBA image src reduced 2x into dst, (ceil(h / 2), ceil(w / 2)) pixels: 2 x 2
 * block means rounded as (a + b + c + d + 2) >> 2 (what OpenCV's INTER_AREA gives for an exact
 * factor 2), odd sides padded with zero pixels. */
static void halve_rgba(uint8_t *dst, const uint8_t *src, int64_t h, int64_t w) {
    int64_t y;
    for (y = 0; y < (h + 1) / 2; y++) {
        const uint8_t *r0 = src + 2 * y * 4 * w;
        halve_row(dst + y * 4 * ((w + 1) / 2), r0, 2 * y + 1 < h ? r0 + 4 * w : NULL, w);
    }
}

/* halve(src, dst): halve_rgba of a C-contiguous (h, w, 4) uint8 array into dst, of shape
 * (ceil(h / 2), ceil(w / 2), 4). */
static PyObject *k_halve(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer s, d;
    int64_t h, w;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "halve() takes 2 arguments");
        return NULL;
    }
    if (PyObject_GetBuffer(args[0], &s, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (s.ndim != 3 || s.shape[2] != 4 || s.itemsize != 1 || (s.format && strcmp(s.format, "B") != 0)) {
        PyErr_SetString(PyExc_TypeError, "src must be a C-contiguous (h, w, 4) uint8 array");
        PyBuffer_Release(&s);
        return NULL;
    }
    if (get_plane(args[1], &d, 3, 3, "dst") < 0) {
        PyBuffer_Release(&s);
        return NULL;
    }
    h = s.shape[0];
    w = s.shape[1];
    if (d.shape[0] != (h + 1) / 2 || d.shape[1] != (w + 1) / 2 || d.shape[2] != 4) {
        PyErr_SetString(PyExc_ValueError, "dst must have shape (ceil(h / 2), ceil(w / 2), 4)");
        PyBuffer_Release(&s);
        PyBuffer_Release(&d);
        return NULL;
    }
    halve_rgba((uint8_t *)d.buf, (const uint8_t *)s.buf, h, w);
    PyBuffer_Release(&s);
    PyBuffer_Release(&d);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------------------------------ */
/* Group: the untilted segments of one layout, parsed once and drawn or pasted at a common
 * scale in one call (the controller renders a layout several times).
 *
 * Group([(rgba, ax, ay, factor, cx, cy, flip), ...]) holds each segment's pixels. At scale s,
 * with k = factor * s, a segment is the nine arguments (rgba, ax, ay, k, k, cx, cy, 0, flip)
 * when k >= 0.5; for a smaller positive k (unless the segment would shrink under a quarter
 * pixel) it is its reduced level m = min(ceil(log2(0.5 / k)), 30), halve() applied m times,
 * with the anchor divided and k multiplied by d = 2**m. This is occluders.kinds.objects.Segment's
 * rule; the levels are made once, when first needed.
 *   group.cover(canvas, ox, oy, mode, scale) -> int  (cover_all() of those arguments)
 *   group.paste(image, mask, bgr, scale) -> None     (paste_all() of them)
 */
#define MAX_LEVEL 30

typedef struct {
    Py_buffer view; /* the stored segment (level 0) */
    double ax, ay, factor, cx, cy;
    int flip;
    uint8_t *level[MAX_LEVEL + 1]; /* level[m], m >= 1, or NULL until needed */
} gseg_t;

typedef struct {
    PyObject_HEAD
    Py_ssize_t n;
    gseg_t *seg;
} group_t;

static void group_clear(group_t *g) {
    Py_ssize_t i;
    int m;
    for (i = 0; i < g->n; i++) {
        if (g->seg[i].view.obj) PyBuffer_Release(&g->seg[i].view);
        for (m = 1; m <= MAX_LEVEL; m++) PyMem_RawFree(g->seg[i].level[m]);
    }
    PyMem_Free(g->seg);
    g->seg = NULL;
    g->n = 0;
}

static void group_dealloc(group_t *g) {
    PyTypeObject *tp = Py_TYPE(g);
    group_clear(g);
    tp->tp_free((PyObject *)g);
    Py_DECREF(tp);
}

static PyObject *group_new(PyTypeObject *type, PyObject *args, PyObject *kwds) {
    PyObject *list;
    group_t *g;
    Py_ssize_t i, n;
    if (kwds && PyDict_GET_SIZE(kwds)) {
        PyErr_SetString(PyExc_TypeError, "Group() takes no keyword arguments");
        return NULL;
    }
    if (!PyArg_ParseTuple(args, "O!:Group", &PyList_Type, &list)) return NULL;
    n = PyList_GET_SIZE(list);
    g = (group_t *)type->tp_alloc(type, 0);
    if (!g) return NULL;
    g->seg = (gseg_t *)PyMem_Calloc(n ? (size_t)n : 1, sizeof(gseg_t));
    if (!g->seg) {
        Py_DECREF(g);
        return PyErr_NoMemory();
    }
    for (i = 0; i < n; i++) {
        PyObject *t = PyList_GET_ITEM(list, i);
        gseg_t *s = &g->seg[i];
        Py_buffer *v = &s->view;
        g->n = i + 1; /* what group_clear releases */
        if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) != 7) {
            PyErr_SetString(PyExc_TypeError,
                            "each segment must be a 7-tuple (rgba, ax, ay, factor, cx, cy, flip)");
            Py_DECREF(g);
            return NULL;
        }
        if (PyObject_GetBuffer(PyTuple_GET_ITEM(t, 0), v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
            v->obj = NULL;
            Py_DECREF(g);
            return NULL;
        }
        if (v->ndim != 3 || v->shape[2] != 4 || v->itemsize != 1 ||
            (v->format && strcmp(v->format, "B") != 0)) {
            PyErr_SetString(PyExc_TypeError, "rgba must be a C-contiguous (h, w, 4) uint8 array");
            Py_DECREF(g);
            return NULL;
        }
        s->ax = PyFloat_AsDouble(PyTuple_GET_ITEM(t, 1));
        s->ay = PyFloat_AsDouble(PyTuple_GET_ITEM(t, 2));
        s->factor = PyFloat_AsDouble(PyTuple_GET_ITEM(t, 3));
        s->cx = PyFloat_AsDouble(PyTuple_GET_ITEM(t, 4));
        s->cy = PyFloat_AsDouble(PyTuple_GET_ITEM(t, 5));
        s->flip = PyObject_IsTrue(PyTuple_GET_ITEM(t, 6));
        if (PyErr_Occurred() || s->flip < 0) {
            Py_DECREF(g);
            return NULL;
        }
    }
    return (PyObject *)g;
}

/* The map of segment i at scale: 1, 0 if it is empty there, -1 on error (no memory). */
static int group_warp(group_t *g, Py_ssize_t i, double scale, warp_t *w) {
    gseg_t *s = &g->seg[i];
    const uint8_t *px = (const uint8_t *)s->view.buf;
    int64_t h = s->view.shape[0], wd = s->view.shape[1];
    double k = s->factor * scale, d;
    int m, j;
    if (k >= 0.5 && k < INFINITY) return setup_warp(w, px, h, wd, s->ax, s->ay, k, k, s->cx, s->cy, 0.0, s->flip);
    if (!(k > 0.0) || k * (double)(h < wd ? h : wd) < 0.25 || !isfinite(k)) return 0;
    m = (int)ceil(log2(0.5 / k));
    if (m > MAX_LEVEL) m = MAX_LEVEL;
    for (j = 1; j <= m; j++) {
        int64_t nh = (h + 1) / 2, nw = (wd + 1) / 2;
        if (!s->level[j]) {
            s->level[j] = (uint8_t *)PyMem_RawMalloc((size_t)(4 * nh * nw));
            if (!s->level[j]) {
                PyErr_NoMemory();
                return -1;
            }
            halve_rgba(s->level[j], px, h, wd);
        }
        px = s->level[j];
        h = nh;
        wd = nw;
    }
    d = (double)((int64_t)1 << m);
    return setup_warp(w, px, h, wd, s->ax / d, s->ay / d, k * d, k * d, s->cx, s->cy, 0.0, s->flip);
}

static PyObject *group_cover(group_t *g, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer cv;
    int64_t ox, oy, count = 0, c;
    int mode, ok;
    double scale;
    warp_t w;
    Py_ssize_t i;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "cover() takes a canvas, ox, oy, mode and a scale");
        return NULL;
    }
    scale = PyFloat_AsDouble(args[4]);
    if (scale == -1.0 && PyErr_Occurred()) return NULL;
    if (cover_args(args, &cv, &ox, &oy, &mode) < 0) return NULL;
    for (i = 0; i < g->n; i++) {
        ok = group_warp(g, i, scale, &w);
        c = ok > 0 ? cover_warp(&cv, ox, oy, mode, &w) : ok;
        if (c < 0) {
            PyBuffer_Release(&cv);
            return NULL;
        }
        count += c;
    }
    PyBuffer_Release(&cv);
    return PyLong_FromLongLong((long long)count);
}

static PyObject *group_paste(group_t *g, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer im, mk;
    int bgr, rc = 0, ok;
    double scale;
    warp_t w;
    Py_ssize_t i;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "paste() takes an image, a mask, bgr and a scale");
        return NULL;
    }
    scale = PyFloat_AsDouble(args[3]);
    if (scale == -1.0 && PyErr_Occurred()) return NULL;
    if (paste_args(args, &im, &mk, &bgr) < 0) return NULL;
    for (i = 0; i < g->n && rc == 0; i++) {
        ok = group_warp(g, i, scale, &w);
        rc = ok > 0 ? paste_warp(&im, mk.obj ? &mk : NULL, bgr, &w) : ok;
    }
    PyBuffer_Release(&im);
    if (mk.obj) PyBuffer_Release(&mk);
    if (rc < 0) return NULL;
    Py_RETURN_NONE;
}

static Py_ssize_t group_len(group_t *g) { return g->n; }

static PyMethodDef group_methods[] = {
    {"cover", (PyCFunction)(void (*)(void))group_cover, METH_FASTCALL,
     "cover(canvas, ox, oy, mode, scale) -> cover_all() of the segments at scale"},
    {"paste", (PyCFunction)(void (*)(void))group_paste, METH_FASTCALL,
     "paste(image, mask, bgr, scale): paste_all() of the segments at scale"},
    {NULL, NULL, 0, NULL},
};

static PyType_Slot group_slots[] = {
    {Py_tp_new, (void *)group_new},
    {Py_tp_dealloc, (void *)group_dealloc},
    {Py_tp_methods, (void *)group_methods},
    {Py_sq_length, (void *)group_len},
    {Py_tp_doc, (void *)"Group([(rgba, ax, ay, factor, cx, cy, flip), ...]): untilted segments "
                        "drawn and pasted at a common scale"},
    {0, NULL},
};

static PyType_Spec group_spec = {
    "occluders.kinds._segment_kernels.Group", sizeof(group_t), 0, Py_TPFLAGS_DEFAULT, group_slots,
};

static PyMethodDef methods[] = {
    {"geometry", (PyCFunction)(void (*)(void))k_geometry, METH_FASTCALL,
     "geometry(rgba, ax, ay, kx, ky, cx, cy, angle, flip) -> (x0, y0, x1, y1) or None"},
    {"cover", (PyCFunction)(void (*)(void))k_cover, METH_FASTCALL,
     "cover(canvas, ox, oy, mode, *segment) -> newly covered (mode 0) or free covered (mode 1)"},
    {"cover_all", (PyCFunction)(void (*)(void))k_cover_all, METH_FASTCALL,
     "cover_all(canvas, ox, oy, mode, segments) -> cover() summed over a list of 9-tuples"},
    {"sample", (PyCFunction)(void (*)(void))k_sample, METH_FASTCALL,
     "sample(alpha, rgb, x0, y0, bgr, *segment): warped alpha and colour of a window"},
    {"paste", (PyCFunction)(void (*)(void))k_paste, METH_FASTCALL,
     "paste(image, mask, bgr, *segment): alpha-blend into an (H, W, 3) uint8 image in place"},
    {"paste_all", (PyCFunction)(void (*)(void))k_paste_all, METH_FASTCALL,
     "paste_all(image, mask, bgr, segments): paste() for each 9-tuple of a list, in order"},
    {"halve", (PyCFunction)(void (*)(void))k_halve, METH_FASTCALL,
     "halve(src, dst): 2x2 block means of an RGBA image (odd sides zero-padded), rounded"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_segment_kernels",
    "Compiled kernels that warp, threshold, count and blend object segments.", -1, methods,
};

PyMODINIT_FUNC PyInit__segment_kernels(void) {
#ifdef HAVE_AVX2
    __builtin_cpu_init();
    use_avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("popcnt");
#endif
    {
        PyObject *mod = PyModule_Create(&module), *type;
        if (!mod) return NULL;
        type = PyType_FromSpec(&group_spec);
        if (!type || PyModule_AddObject(mod, "Group", type) < 0) {
            Py_XDECREF(type);
            Py_DECREF(mod);
            return NULL;
        }
        return mod;
    }
}
