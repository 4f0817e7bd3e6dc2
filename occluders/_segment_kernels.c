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
 * ``rgba, ax, ay, kx, ky, cx, cy, angle, flip``; rgba is a C-contiguous (h, w, 4) uint8 buffer):
 *   geometry(*seg) -> (x0, y0, x1, y1) or None
 *   cover(canvas, ox, oy, mode, *seg) -> int
 *   cover_all(canvas, ox, oy, mode, [seg, ...]) -> int
 *   sample(alpha, rgb, x0, y0, bgr, *seg) -> None
 *   paste(image, mask, bgr, *seg) -> None
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

/* The hot loops are compiled twice where GCC can dispatch at load time (x86-64 Linux): for
 * AVX2, and for the baseline the wheel targets. */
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

/* Parse the nine segment arguments at args[0..8]; fill w (its buffer is held in *view).
 * Returns 1 if the patch is non-empty, 0 if empty, -1 on error (exception set). */
static int parse_segment(PyObject *const *args, Py_buffer *view, warp_t *w) {
    double ax, ay, kx, ky, cx, cy, angle;
    int flip;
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
    w->px = (const uint8_t *)view->buf;
    w->h = view->shape[0];
    w->w = view->shape[1];
    w->stride = view->shape[1] * 4;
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

/* Separable sampling, used whenever the segment is not tilted (dvx == duy == 0): a pixel's
 * column then fixes its horizontal taps and its row the vertical ones. A horizontal pass
 * interpolates every source row the patch needs at every output column (as a resize does);
 * each output row is then one vertical blend of two such rows, a loop without gathers that
 * the compiler vectorises. The weighted sums are exact integers, so this gives bit for bit
 * what tap_fast/tap_safe give. */
typedef struct {
    int64_t xa, xb; /* output columns with any tap inside the segment */
    int64_t ja, jb; /* source rows held, ja .. jb - 1 (rows -1 and h are zero) */
    int nch;        /* channels held per column: 1 (alpha) or 4 (RGBA) */
    uint16_t *rows; /* (jb - ja) rows of (xb - xa) * nch horizontally interpolated taps */
} hpass_t;

static int64_t row_of(const warp_t *w, int64_t y) { return (w->v0 + (y - w->y0) * w->dvy) >> FIX; }

/* Fill h for output columns [xa, xb) and rows [ya, yb); alpha only (nch 1) or all channels. */
HOT static void hrow_alpha(uint16_t *restrict out, const uint8_t *restrict pad,
                           const int32_t *restrict col, int64_t n) {
    int64_t x;
    for (x = 0; x < n; x++) {
        const uint8_t *q = pad + col[2 * x] + 3;
        int32_t f = col[2 * x + 1];
        out[x] = (uint16_t)(q[0] * (256 - f) + q[4] * f);
    }
}

HOT static void hrow_rgba(uint16_t *restrict out, const uint8_t *restrict pad,
                          const int32_t *restrict col, int64_t n) {
    int64_t x;
    for (x = 0; x < n; x++) {
        const uint8_t *q = pad + col[2 * x];
        int32_t f = col[2 * x + 1], g = 256 - f;
        uint16_t *o = out + 4 * x;
        o[0] = (uint16_t)(q[0] * g + q[4] * f);
        o[1] = (uint16_t)(q[1] * g + q[5] * f);
        o[2] = (uint16_t)(q[2] * g + q[6] * f);
        o[3] = (uint16_t)(q[3] * g + q[7] * f);
    }
}

static int hpass_init(const warp_t *w, int64_t xa, int64_t xb, int64_t ya, int64_t yb, int nch,
                      hpass_t *h) {
    int64_t t0 = 0, t1 = xb - xa, n, x, u, jj, y;
    int32_t *col;
    uint8_t *pad, *need;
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
    n = h->xb - h->xa;
    h->rows = (uint16_t *)PyMem_RawMalloc(sizeof(uint16_t) * (size_t)((h->jb - h->ja) * n * nch + 1));
    col = (int32_t *)PyMem_RawMalloc(sizeof(int32_t) * (size_t)(2 * n + 1));
    pad = (uint8_t *)PyMem_RawMalloc((size_t)(4 * (w->w + 2) + (h->jb - h->ja) + 1));
    if (!h->rows || !col || !pad) {
        PyMem_RawFree(h->rows);
        PyMem_RawFree(col);
        PyMem_RawFree(pad);
        h->rows = NULL;
        return -1;
    }
    /* When shrinking, some source rows weigh in no output row: skip them (zero weight). */
    need = pad + 4 * (w->w + 2);
    memset(need, 0, (size_t)(h->jb - h->ja));
    for (y = ya; y < yb; y++) {
        int64_t v = w->v0 + (y - w->y0) * w->dvy, j = v >> FIX;
        if (j >= h->ja && j < h->jb) need[j - h->ja] = 1;
        if (((v >> (FIX - 8)) & 255) && j + 1 >= h->ja && j + 1 < h->jb) need[j + 1 - h->ja] = 1;
    }
    for (x = 0, u = w->u0 + (h->xa - w->x0) * w->dux; x < n; x++, u += w->dux) {
        col[2 * x] = (int32_t)(4 * ((u >> FIX) + 1)); /* index into the padded row */
        col[2 * x + 1] = (int32_t)((u >> (FIX - 8)) & 255);
    }
    memset(pad, 0, 4);
    memset(pad + 4 * (w->w + 1), 0, 4);
    for (jj = h->ja; jj < h->jb; jj++) {
        uint16_t *out = h->rows + (jj - h->ja) * n * nch;
        if (jj < 0 || jj >= w->h || !need[jj - h->ja]) {
            memset(out, 0, sizeof(uint16_t) * (size_t)(n * nch));
            continue;
        }
        memcpy(pad + 4, w->px + jj * w->stride, (size_t)(4 * w->w));
        if (nch == 1)
            hrow_alpha(out, pad, col, n);
        else
            hrow_rgba(out, pad, col, n);
    }
    PyMem_RawFree(col);
    PyMem_RawFree(pad);
    return 0;
}

/* The two horizontally interpolated rows and the vertical weight of output row y, or 0 if the
 * row lies wholly outside the segment. */
static int hpass_row(const warp_t *w, const hpass_t *h, int64_t y, const uint16_t **r0,
                     const uint16_t **r1, int32_t *fy) {
    int64_t v = w->v0 + (y - w->y0) * w->dvy, j = v >> FIX, n = h->xb - h->xa;
    if (j < -1 || j > w->h - 1 || j < h->ja || j + 1 >= h->jb) return 0;
    *r0 = h->rows + (j - h->ja) * n * h->nch;
    *r1 = *r0 + n * h->nch;
    *fy = (int32_t)((v >> (FIX - 8)) & 255);
    return 1;
}

static void hpass_free(hpass_t *h) { PyMem_RawFree(h->rows); }

static inline uint8_t div255(int32_t x) { /* round(x / 255) for 0 <= x <= 255 * 255 */
    x += 128;
    return (uint8_t)((x + (x >> 8)) >> 8);
}

/* One output row of cover(): returns the covered pixels that were 0 in c; mode 0 sets them. */
HOT static int64_t cover_row(uint8_t *restrict c, const uint16_t *restrict r0,
                             const uint16_t *restrict r1, int32_t fy, int64_t n, int mode) {
    int32_t gy = 256 - fy;
    uint32_t hits = 0;
    int64_t x;
    if (mode == 0) {
        for (x = 0; x < n; x++) {
            uint8_t hit = (uint8_t)((int32_t)r0[x] * gy + (int32_t)r1[x] * fy >= COVER_MIN);
            hits += hit & (c[x] == 0);
            c[x] |= hit;
        }
    } else {
        for (x = 0; x < n; x++)
            hits += ((int32_t)r0[x] * gy + (int32_t)r1[x] * fy >= COVER_MIN) & (c[x] == 0);
    }
    return hits;
}

/* Vertical blend of one output row: v4 gets the rounded RGBA (bgr: colour swapped). */
HOT static void vrow_rgba(uint8_t *restrict v4, const uint16_t *restrict r0,
                          const uint16_t *restrict r1, int32_t fy, int64_t n, int bgr) {
    int32_t gy = 256 - fy;
    int64_t i;
    for (i = 0; i < 4 * n; i++)
        v4[i] = (uint8_t)(((int32_t)r0[i] * gy + (int32_t)r1[i] * fy + HALF_A) >> 16);
    if (bgr) {
        for (i = 0; i < n; i++) {
            uint8_t t = v4[4 * i];
            v4[4 * i] = v4[4 * i + 2];
            v4[4 * i + 2] = t;
        }
    }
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
    PyBuffer_Release(&seg);
    if (!ok) Py_RETURN_NONE;
    return Py_BuildValue("(LLLL)", (long long)w.x0, (long long)w.y0, (long long)w.x1,
                         (long long)w.y1);
}

/* Draw (mode 0) or count (mode 1) one segment into the canvas cv, whose pixel [0, 0] is image
 * pixel (ox, oy): mode 0 sets covered pixels to 1 and returns how many were 0 before; mode 1
 * returns how many covered pixels are 0 in the canvas, writing nothing. -1 on error. */
static int64_t cover_one(Py_buffer *cv, int64_t ox, int64_t oy, int mode, PyObject *const *args) {
    Py_buffer seg;
    warp_t w;
    int ok;
    int64_t cw = cv->shape[1], ch = cv->shape[0], xa, xb, ya, yb, y, count = 0;
    ok = parse_segment(args, &seg, &w);
    if (ok <= 0) return ok;
    xa = w.x0 > ox ? w.x0 : ox;
    xb = w.x1 < ox + cw ? w.x1 : ox + cw;
    ya = w.y0 > oy ? w.y0 : oy;
    yb = w.y1 < oy + ch ? w.y1 : oy + ch;
    if (w.dvx == 0 && w.duy == 0 && xa < xb && ya < yb) {
        hpass_t hp;
        if (hpass_init(&w, xa, xb, ya, yb, 1, &hp) < 0) {
            PyBuffer_Release(&seg);
            PyErr_NoMemory();
            return -1;
        }
        Py_BEGIN_ALLOW_THREADS
        for (y = ya; y < yb; y++) {
            uint8_t *restrict c = (uint8_t *)cv->buf + (y - oy) * cw - ox + hp.xa;
            const uint16_t *restrict r0, *restrict r1;
            int32_t fy;
            if (!hpass_row(&w, &hp, y, &r0, &r1, &fy)) continue;
            count += cover_row(c, r0, r1, fy, hp.xb - hp.xa, mode);
        }
        Py_END_ALLOW_THREADS
        hpass_free(&hp);
        PyBuffer_Release(&seg);
        return count;
    }
    Py_BEGIN_ALLOW_THREADS
    for (y = ya; y < yb && xa < xb; y++) {
        uint8_t *c = (uint8_t *)cv->buf + (y - oy) * cw - ox;
        row_t r;
        int64_t x, u, v;
        row_setup(&w, y, xa, xb, &r);
        for (x = xa, u = r.u, v = r.v; x < xb; x++, u += w.dux, v += w.dvx) {
            int32_t a = (x >= r.fa && x < r.fb) ? tap_fast(&w, u, v, 3) : tap_safe(&w, u, v, 3);
            if (a >= COVER_MIN && !c[x]) {
                count++;
                if (mode == 0) c[x] = 1;
            }
        }
    }
    Py_END_ALLOW_THREADS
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
    return get_plane(args[0], cv, 2, 2, "canvas");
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
    xa = w.x0 > ox ? w.x0 : ox;
    xb = w.x1 < ox + ww ? w.x1 : ox + ww;
    ya = w.y0 > oy ? w.y0 : oy;
    yb = w.y1 < oy + hh ? w.y1 : oy + hh;
    if (w.dvx == 0 && w.duy == 0 && xa < xb && ya < yb) {
        hpass_t hp;
        if (hpass_init(&w, xa, xb, ya, yb, 4, &hp) < 0) {
            PyBuffer_Release(&seg);
            PyBuffer_Release(&al);
            PyBuffer_Release(&rgb);
            return PyErr_NoMemory();
        }
        Py_BEGIN_ALLOW_THREADS
        for (y = ya; y < yb; y++) {
            uint8_t *a = (uint8_t *)al.buf + (y - oy) * ww - ox + hp.xa;
            uint8_t *q = (uint8_t *)rgb.buf + ((y - oy) * ww - ox + hp.xa) * 3;
            const uint16_t *r0, *r1;
            int64_t n = hp.xb - hp.xa, x;
            int32_t fy, gy;
            int k;
            if (!hpass_row(&w, &hp, y, &r0, &r1, &fy)) continue;
            gy = 256 - fy;
            for (x = 0; x < n; x++) {
                a[x] = (uint8_t)(((int32_t)r0[4 * x + 3] * gy + (int32_t)r1[4 * x + 3] * fy + HALF_A) >> 16);
                for (k = 0; k < 3; k++) {
                    int c = bgr ? 2 - k : k;
                    q[3 * x + k] =
                        (uint8_t)(((int32_t)r0[4 * x + c] * gy + (int32_t)r1[4 * x + c] * fy + HALF_A) >> 16);
                }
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

/* paste(image, mask, bgr, *seg): alpha-blend the segment into an (H, W, 3) uint8 image in
 * place; if mask (an (H, W) uint8 array) is not None, also set it to 1 where covered. */
static PyObject *k_paste(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer im, mk, seg;
    warp_t w;
    int ok, bgr;
    int64_t hh, ww, xa, xb, ya, yb, y;
    mk.obj = NULL;
    if (nargs != 12) {
        PyErr_SetString(PyExc_TypeError, "paste() takes 12 arguments");
        return NULL;
    }
    bgr = PyObject_IsTrue(args[2]);
    if (bgr < 0) return NULL;
    if (get_plane(args[0], &im, 3, 3, "image") < 0) return NULL;
    if (im.shape[2] != 3) {
        PyErr_SetString(PyExc_ValueError, "image must have 3 channels");
        PyBuffer_Release(&im);
        return NULL;
    }
    hh = im.shape[0];
    ww = im.shape[1];
    if (args[1] != Py_None) {
        if (get_plane(args[1], &mk, 2, 2, "mask") < 0) {
            PyBuffer_Release(&im);
            return NULL;
        }
        if (mk.shape[0] != hh || mk.shape[1] != ww) {
            PyErr_SetString(PyExc_ValueError, "mask must have the image's (H, W)");
            PyBuffer_Release(&mk);
            PyBuffer_Release(&im);
            return NULL;
        }
    }
    ok = parse_segment(args + 3, &seg, &w);
    if (ok <= 0) {
        PyBuffer_Release(&im);
        if (mk.obj) PyBuffer_Release(&mk);
        if (ok < 0) return NULL;
        Py_RETURN_NONE;
    }
    xa = w.x0 > 0 ? w.x0 : 0;
    xb = w.x1 < ww ? w.x1 : ww;
    ya = w.y0 > 0 ? w.y0 : 0;
    yb = w.y1 < hh ? w.y1 : hh;
    if (w.dvx == 0 && w.duy == 0 && xa < xb && ya < yb) {
        hpass_t hp;
        uint8_t *v4 = NULL;
        if (hpass_init(&w, xa, xb, ya, yb, 4, &hp) < 0 ||
            !(v4 = (uint8_t *)PyMem_RawMalloc((size_t)(10 * (hp.xb - hp.xa) + 4)))) {
            if (v4 == NULL && hp.rows) hpass_free(&hp);
            PyBuffer_Release(&seg);
            PyBuffer_Release(&im);
            if (mk.obj) PyBuffer_Release(&mk);
            return PyErr_NoMemory();
        }
        Py_BEGIN_ALLOW_THREADS
        for (y = ya; y < yb; y++) {
            uint8_t *restrict d = (uint8_t *)im.buf + (y * ww + hp.xa) * 3;
            uint8_t *restrict m = mk.obj ? (uint8_t *)mk.buf + y * ww + hp.xa : NULL;
            const uint16_t *restrict r0, *restrict r1;
            int64_t n = hp.xb - hp.xa;
            int32_t fy;
            if (!hpass_row(&w, &hp, y, &r0, &r1, &fy)) continue;
            vrow_rgba(v4, r0, r1, fy, n, bgr);
            blend_row(d, m, v4, n, v4 + 4 * n);
        }
        Py_END_ALLOW_THREADS
        PyMem_RawFree(v4);
        hpass_free(&hp);
        PyBuffer_Release(&seg);
        PyBuffer_Release(&im);
        if (mk.obj) PyBuffer_Release(&mk);
        Py_RETURN_NONE;
    }
    Py_BEGIN_ALLOW_THREADS
    for (y = ya; y < yb && xa < xb; y++) {
        uint8_t *d = (uint8_t *)im.buf + y * ww * 3;
        uint8_t *m = mk.obj ? (uint8_t *)mk.buf + y * ww : NULL;
        row_t r;
        int64_t x, u, v;
        int k;
        row_setup(&w, y, xa, xb, &r);
        for (x = xa, u = r.u, v = r.v; x < xb; x++, u += w.dux, v += w.dvx) {
            int32_t a16 = tap(&w, &r, x, u, v, 3), a = (a16 + HALF_A) >> 16;
            if (a == 0) continue;
            if (m && a16 >= COVER_MIN) m[x] = 1;
            for (k = 0; k < 3; k++) {
                int32_t col = (tap(&w, &r, x, u, v, bgr ? 2 - k : k) + HALF_A) >> 16;
                uint8_t *p = d + 3 * x + k;
                *p = div255(col * a + *p * (255 - a));
            }
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&seg);
    PyBuffer_Release(&im);
    if (mk.obj) PyBuffer_Release(&mk);
    Py_RETURN_NONE;
}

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
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_segment_kernels",
    "Compiled kernels that warp, threshold, count and blend object segments.", -1, methods,
};

PyMODINIT_FUNC PyInit__segment_kernels(void) { return PyModule_Create(&module); }
