/* Pixel loops of the detector in C: the same results as the numpy/OpenCV code they replace
 * (detector/native.py says which; the tests compare each pair), without the per-call overhead
 * of numpy on small arrays or the memory traffic of one whole-image pass per step.
 *
 * Arrays come in through the buffer protocol (C-contiguous, checked by the Python wrappers),
 * so no numpy headers are needed to build this. Tables (Zhang-Suen's, the compass masks) are
 * passed in from Python: they are defined once, there.
 *
 * Built with -ffp-contract=off: the foreground score must round as numpy's float32 does. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* 8-neighbourhood, clockwise from north (detector.strands_skeleton.RING): bit k of a code. */
static const int RING_DY[8] = {-1, -1, 0, 1, 1, 1, 0, -1};
static const int RING_DX[8] = {0, 1, 1, 1, 0, -1, -1, -1};

static int check_size(Py_buffer *b, Py_ssize_t n, const char *what)
{
    if (b->len != n) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", what, b->len, n);
        return -1;
    }
    return 0;
}

static inline unsigned code_at(const uint8_t *p, const Py_ssize_t *off)
{
    unsigned c = 0;
    for (int k = 0; k < 8; k++)
        c |= (unsigned)(p[off[k]] != 0) << k;
    return c;
}

/* --- Zhang-Suen thinning ---------------------------------------------------------------------
 * zhang_suen(img, h, w, table1, table2, max_iterations): thin img (h x w uint8 0/1 with a
 * zero frame: its first and last rows and columns are 0) in place. Each subiteration drops
 * the pixels its table marks, all codes read first (the parallel rule). A pixel is looked at
 * again by a table only after a neighbour went, as in strands_skeleton.zhang_suen. */
static PyObject *zhang_suen(PyObject *self, PyObject *args)
{
    Py_buffer img, t1, t2;
    Py_ssize_t h, w;
    int max_iter;
    if (!PyArg_ParseTuple(args, "w*nny*y*i", &img, &h, &w, &t1, &t2, &max_iter))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = h * w;
    Py_ssize_t *list[2] = {NULL, NULL}, *drop = NULL;
    uint8_t *listed = NULL; /* bit t: pixel is on table t's list */
    if (check_size(&img, n, "image") || check_size(&t1, 256, "table 1") || check_size(&t2, 256, "table 2"))
        goto done;
    uint8_t *px = img.buf;
    const uint8_t *tables[2] = {t1.buf, t2.buf};
    Py_ssize_t off[8];
    for (int k = 0; k < 8; k++)
        off[k] = RING_DY[k] * w + RING_DX[k];
    Py_ssize_t count[2] = {0, 0};
    list[0] = malloc(sizeof(Py_ssize_t) * (n ? n : 1));
    list[1] = malloc(sizeof(Py_ssize_t) * (n ? n : 1));
    drop = malloc(sizeof(Py_ssize_t) * (n ? n : 1));
    listed = calloc(n ? n : 1, 1);
    if (!list[0] || !list[1] || !drop || !listed) {
        PyErr_NoMemory();
        goto done;
    }
    /* at first the set pixels with a background neighbour: one with all eight set never goes
     * (a table wants at most six), until a neighbour has gone and listed it */
    for (Py_ssize_t y = 1; y < h - 1; y++)
        for (Py_ssize_t x = 1; x < w - 1; x++) {
            Py_ssize_t i = y * w + x;
            if (px[i] && code_at(px + i, off) != 255) {
                list[0][count[0]++] = i;
                list[1][count[1]++] = i;
                listed[i] = 3;
            }
        }
    for (int it = 0; it < max_iter; it++) {
        int changed = 0;
        for (int t = 0; t < 2; t++) {
            Py_ssize_t nd = 0;
            const uint8_t *table = tables[t];
            uint8_t bit = (uint8_t)(1u << t);
            for (Py_ssize_t j = 0; j < count[t]; j++) {
                Py_ssize_t i = list[t][j];
                listed[i] &= (uint8_t)~bit;
                if (px[i] && table[code_at(px + i, off)])
                    drop[nd++] = i;
            }
            count[t] = 0;
            if (!nd)
                continue;
            changed = 1;
            for (Py_ssize_t j = 0; j < nd; j++)
                px[drop[j]] = 0;
            for (Py_ssize_t j = 0; j < nd; j++)
                for (int k = 0; k < 8; k++) {
                    Py_ssize_t q = drop[j] + off[k];
                    if (!px[q])
                        continue;
                    for (int u = 0; u < 2; u++)
                        if (!(listed[q] & (1u << u))) {
                            listed[q] |= (uint8_t)(1u << u);
                            list[u][count[u]++] = q;
                        }
                }
        }
        if (!changed)
            break;
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    free(list[0]);
    free(list[1]);
    free(drop);
    free(listed);
    PyBuffer_Release(&img);
    PyBuffer_Release(&t1);
    PyBuffer_Release(&t2);
    return ret;
}

/* remove_staircases(img, h, w, drop_table): the pixels whose code drop_table marks, found
 * before any goes, then in raster order each dropped if its code (read now) is still marked.
 * img as for zhang_suen. */
static PyObject *remove_staircases(PyObject *self, PyObject *args)
{
    Py_buffer img, tb;
    Py_ssize_t h, w;
    if (!PyArg_ParseTuple(args, "w*nny*", &img, &h, &w, &tb))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = h * w, nc = 0;
    Py_ssize_t *cand = NULL;
    if (check_size(&img, n, "image") || check_size(&tb, 256, "table"))
        goto done;
    uint8_t *px = img.buf;
    const uint8_t *table = tb.buf;
    Py_ssize_t off[8];
    for (int k = 0; k < 8; k++)
        off[k] = RING_DY[k] * w + RING_DX[k];
    cand = malloc(sizeof(Py_ssize_t) * (n ? n : 1));
    if (!cand) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t y = 1; y < h - 1; y++)
        for (Py_ssize_t x = 1; x < w - 1; x++) {
            Py_ssize_t i = y * w + x;
            if (px[i] && table[code_at(px + i, off)])
                cand[nc++] = i;
        }
    for (Py_ssize_t j = 0; j < nc; j++)
        if (table[code_at(px + cand[j], off)])
            px[cand[j]] = 0;
    ret = Py_None;
    Py_INCREF(ret);
done:
    free(cand);
    PyBuffer_Release(&img);
    PyBuffer_Release(&tb);
    return ret;
}

/* --- compass edge maps ------------------------------------------------------------------------
 * Four 3x3 correlations r_d (masks N, NE, E, SE; int32 coefficients, row-major) of an 8-bit
 * image with its border replicated, as cv2.filter2D(..., BORDER_REPLICATE) computes them.
 * The map of mask d is floor(max(r_d, 0) / 4), that of its opposite floor(max(-r_d, 0) / 4)
 * (compass.edge_maps). Rows are done in bands, so that nothing of a whole image's size but the
 * output is written. */

/* one row of the four responses: rows a (above), b, c (below) of a padded row (w + 2), in
 * int16 (|r| <= 1020), whose multiplications vectorise on every x86-64 (int32's do not) */
static void responses_row(const int16_t *a, const int16_t *b, const int16_t *c, Py_ssize_t w,
                          const int16_t *m, int16_t *r /* 4 x w */)
{
    for (int d = 0; d < 4; d++) {
        const int16_t *k = m + 9 * d;
        const int16_t k0 = k[0], k1 = k[1], k2 = k[2], k3 = k[3], k4 = k[4], k5 = k[5], k6 = k[6], k7 = k[7],
                      k8 = k[8];
        int16_t *restrict out = r + d * w;
        for (Py_ssize_t x = 0; x < w; x++)
            out[x] = (int16_t)(k0 * a[x] + k1 * a[x + 1] + k2 * a[x + 2] + k3 * b[x] + k4 * b[x + 1] +
                               k5 * b[x + 2] + k6 * c[x] + k7 * c[x + 1] + k8 * c[x + 2]);
    }
}

static void pad_row(const uint8_t *src, Py_ssize_t w, int16_t *dst)
{
    dst[0] = src[0];
    for (Py_ssize_t x = 0; x < w; x++)
        dst[x + 1] = src[x];
    dst[w + 1] = src[w - 1];
}

/* Calls fn(ctx, y, r) for every image row y with its four response rows r (4 x w int16). */
typedef void (*row_fn)(void *ctx, Py_ssize_t y, const int16_t *r, Py_ssize_t w);

static int for_each_row(const uint8_t *g, Py_ssize_t h, Py_ssize_t w, const int32_t *m32, Py_ssize_t y0,
                        Py_ssize_t y1, Py_ssize_t x0, Py_ssize_t x1, row_fn fn, void *ctx)
{
    int16_t *pad = malloc(sizeof(int16_t) * (size_t)(w + 2) * 3);
    int16_t *r = malloc(sizeof(int16_t) * 4 * (size_t)w);
    if (!pad || !r) {
        free(pad);
        free(r);
        PyErr_NoMemory();
        return -1;
    }
    int16_t m[36];
    for (int i = 0; i < 36; i++)
        m[i] = (int16_t)m32[i];
    Py_ssize_t cw = x1 - x0; /* the columns wanted; their neighbours come from the full row */
    /* three padded rows, reused as the window moves down: slot of image row yy is yy mod 3 */
    Py_ssize_t have[3] = {-1, -1, -1};
    for (Py_ssize_t y = y0; y < y1; y++) {
        Py_ssize_t ys[3] = {y > 0 ? y - 1 : 0, y, y < h - 1 ? y + 1 : h - 1};
        const int16_t *rows[3];
        for (int i = 0; i < 3; i++) {
            int slot = (int)(ys[i] % 3);
            if (have[slot] != ys[i]) {
                pad_row(g + ys[i] * w, w, pad + slot * (w + 2));
                have[slot] = ys[i];
            }
            rows[i] = pad + slot * (w + 2) + x0;
        }
        responses_row(rows[0], rows[1], rows[2], cw, m, r);
        fn(ctx, y, r, cw);
    }
    free(pad);
    free(r);
    return 0;
}

typedef struct {
    int64_t *hist; /* 8 x 256, in compass.DIRECTIONS order: N NE E SE S SW W NW */
} hist_ctx;

static void hist_row(void *vctx, Py_ssize_t y, const int16_t *r, Py_ssize_t w)
{
    int64_t *hist = ((hist_ctx *)vctx)->hist;
    for (int d = 0; d < 4; d++) {
        const int16_t *rd = r + d * w;
        int64_t *pos = hist + 256 * d, *neg = hist + 256 * (d + 4);
        /* most responses are in -3..3 (level 0 of both maps): skip runs of 32 such at once */
        for (Py_ssize_t x0 = 0; x0 < w; x0 += 32) {
            Py_ssize_t x1 = x0 + 32 < w ? x0 + 32 : w;
            int any = 0;
            for (Py_ssize_t x = x0; x < x1; x++)
                any |= (uint16_t)(rd[x] + 3) > 6;
            if (!any)
                continue;
            for (Py_ssize_t x = x0; x < x1; x++) {
                int v = rd[x];
                if (v >= 4)
                    pos[v >> 2]++;
                else if (v <= -4)
                    neg[(-v) >> 2]++;
            }
        }
    }
}

static int parse_masks(Py_buffer *mb)
{
    return check_size(mb, 4 * 9 * (Py_ssize_t)sizeof(int32_t), "masks");
}

/* compass_histograms(gray, h, w, masks, hist): the 256-level histograms of the eight edge maps
 * added to hist (8 x 256 int64), level 0 left out (it is what the other levels leave). */
static PyObject *compass_histograms(PyObject *self, PyObject *args)
{
    Py_buffer g, mb, hb;
    Py_ssize_t h, w;
    if (!PyArg_ParseTuple(args, "y*nny*w*", &g, &h, &w, &mb, &hb))
        return NULL;
    PyObject *ret = NULL;
    if (check_size(&g, h * w, "image") || parse_masks(&mb) || check_size(&hb, 8 * 256 * sizeof(int64_t), "hist"))
        goto done;
    hist_ctx ctx = {hb.buf};
    if (h > 0 && w > 0 && for_each_row(g.buf, h, w, mb.buf, 0, h, 0, w, hist_row, &ctx))
        goto done;
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&g);
    PyBuffer_Release(&mb);
    PyBuffer_Release(&hb);
    return ret;
}

typedef struct {
    uint8_t *out; /* 8 x h x w */
    Py_ssize_t h, w, x0;
    int32_t lo[8]; /* map >= t  <=>  r >= 4 t (positive) or -r >= 4 t (opposite); t > 255: never */
} bin_ctx;

static void bin_row(void *vctx, Py_ssize_t y, const int16_t *r, Py_ssize_t cw)
{
    bin_ctx *c = vctx;
    Py_ssize_t plane = c->h * c->w;
    for (int d = 0; d < 4; d++) {
        const int16_t *restrict rd = r + d * cw;
        uint8_t *restrict pos = c->out + d * plane + y * c->w + c->x0;
        uint8_t *restrict neg = c->out + (d + 4) * plane + y * c->w + c->x0;
        int16_t lp = (int16_t)c->lo[d], ln = (int16_t)-c->lo[d + 4];
        for (Py_ssize_t x = 0; x < cw; x++) {
            pos[x] = rd[x] >= lp;
            neg[x] = rd[x] <= ln;
        }
    }
}

/* compass_binaries(gray, h, w, masks, thresholds, out, x0, y0, x1, y1): out[p, y, x] = 1 where
 * edge map p is >= thresholds[p] (int32; 1..255, or 256 and above for none), else 0, for the
 * pixels of the box [x0, x1) x [y0, y1); out (8 x h x w uint8) is left as it is elsewhere. */
static PyObject *compass_binaries(PyObject *self, PyObject *args)
{
    Py_buffer g, mb, tb, ob;
    Py_ssize_t h, w, x0, y0, x1, y1;
    if (!PyArg_ParseTuple(args, "y*nny*y*w*nnnn", &g, &h, &w, &mb, &tb, &ob, &x0, &y0, &x1, &y1))
        return NULL;
    PyObject *ret = NULL;
    if (check_size(&g, h * w, "image") || parse_masks(&mb) || check_size(&tb, 8 * sizeof(int32_t), "thresholds") ||
        check_size(&ob, 8 * h * w, "out"))
        goto done;
    if (x0 < 0 || y0 < 0 || x1 > w || y1 > h) {
        PyErr_SetString(PyExc_ValueError, "box outside the image");
        goto done;
    }
    bin_ctx ctx = {ob.buf, h, w, x0, {0}};
    const int32_t *t = tb.buf;
    for (int p = 0; p < 8; p++) {
        if (t[p] < 1) {
            PyErr_SetString(PyExc_ValueError, "thresholds must be at least 1");
            goto done;
        }
        ctx.lo[p] = t[p] > 256 ? 4 * 256 + 4 : 4 * t[p];
    }
    if (x1 > x0 && y1 > y0 && for_each_row(g.buf, h, w, mb.buf, y0, y1, x0, x1, bin_row, &ctx))
        goto done;
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&g);
    PyBuffer_Release(&mb);
    PyBuffer_Release(&tb);
    PyBuffer_Release(&ob);
    return ret;
}

/* --- foreground score --------------------------------------------------------------------------
 * foreground_distance(lab, lab_bg, n, out): out[i] = 2 sqrt((0.7 dL)^2 + da^2 + db^2) in float32,
 * d the difference of the interleaved uint8 Lab pixels, rounded step by step as
 * strands_mask.foreground_score's numpy code rounds it. */
static void distance_loop(const uint8_t *restrict p, const uint8_t *restrict q, Py_ssize_t n, float *restrict out)
{
    /* the squares of the (weighted) differences, -255..255, looked up: each is the float the
     * inline arithmetic gives, so the sums round as before */
    float sq_l[511], sq_ab[511];
    for (int d = -255; d <= 255; d++) {
        float dl = (float)d * 0.7f, dab = (float)d;
        sq_l[d + 255] = dl * dl;
        sq_ab[d + 255] = dab * dab;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        float s = sq_l[p[3 * i] - q[3 * i] + 255];
        s += sq_ab[p[3 * i + 1] - q[3 * i + 1] + 255];
        s += sq_ab[p[3 * i + 2] - q[3 * i + 2] + 255];
        out[i] = s;
    }
    for (Py_ssize_t i = 0; i < n; i++) /* a loop of its own: vectorised (sqrtps rounds as sqrtss) */
        out[i] = sqrtf(out[i]) * 2.0f;
}

static PyObject *foreground_distance(PyObject *self, PyObject *args)
{
    Py_buffer a, b, o;
    Py_ssize_t n;
    if (!PyArg_ParseTuple(args, "y*y*nw*", &a, &b, &n, &o))
        return NULL;
    PyObject *ret = NULL;
    if (check_size(&a, 3 * n, "lab") || check_size(&b, 3 * n, "lab_bg") || check_size(&o, n * (Py_ssize_t)sizeof(float), "out"))
        goto done;
    distance_loop(a.buf, b.buf, n, o.buf);
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&a);
    PyBuffer_Release(&b);
    PyBuffer_Release(&o);
    return ret;
}

static PyMethodDef methods[] = {
    {"zhang_suen", zhang_suen, METH_VARARGS, "Zhang-Suen thinning in place (see strands_skeleton)."},
    {"remove_staircases", remove_staircases, METH_VARARGS, "Staircase corners removed in place."},
    {"compass_histograms", compass_histograms, METH_VARARGS, "Histograms of the eight compass edge maps."},
    {"compass_binaries", compass_binaries, METH_VARARGS, "Thresholded compass edge maps in a box."},
    {"foreground_distance", foreground_distance, METH_VARARGS, "Weighted Lab distance, float32."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "detector._native", NULL, -1, methods};

PyMODINIT_FUNC PyInit__native(void)
{
    return PyModule_Create(&module);
}
