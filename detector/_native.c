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

#include "_native.h"

/* 8-neighbourhood, clockwise from north (detector.strands_skeleton.RING): bit k of a code. */
static const int RING_DY[8] = {-1, -1, 0, 1, 1, 1, 0, -1};
static const int RING_DX[8] = {0, 1, 1, 1, 0, -1, -1, -1};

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
    uint8_t *code = NULL;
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
    code = calloc(n ? n : 1, 1);
    if (!list[0] || !list[1] || !drop || !listed || !code) {
        PyErr_NoMemory();
        goto done;
    }
    /* every set pixel's neighbourhood code, kept up to date as pixels go (a pixel's code then
     * costs one read); at first the set pixels with a background neighbour are listed: one with
     * all eight set never goes (a table wants at most six) until a neighbour has gone */
    for (Py_ssize_t y = 1; y < h - 1; y++)
        for (Py_ssize_t x = 1; x < w - 1; x++) {
            Py_ssize_t i = y * w + x;
            if (!px[i])
                continue;
            code[i] = (uint8_t)code_at(px + i, off);
            if (code[i] != 255) {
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
                if (px[i] && table[code[i]])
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
                    code[q] &= (uint8_t)~(1u << ((k + 4) & 7)); /* q sees the dropped pixel opposite */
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
    free(code);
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
static const int16_t ROBINSON[36] = {-1, -2, -1, 0, 0, 0, 1, 2, 1,   /* N */
                                      0, -1, -2, 1, 0, -1, 2, 1, 0,   /* NE */
                                      1, 0, -1, 2, 0, -2, 1, 0, -1,   /* E */
                                      2, 1, 0, 1, 0, -1, 0, -1, -2};  /* SE */

static void responses_row(const int16_t *a, const int16_t *b, const int16_t *c, Py_ssize_t w,
                          const int16_t *m, int16_t *r /* 4 x w */)
{
    if (!memcmp(m, ROBINSON, sizeof ROBINSON)) { /* compass.MASKS: the same sums, zero terms left out */
        int16_t *restrict n = r, *restrict ne = r + w, *restrict e = r + 2 * w, *restrict se = r + 3 * w;
        for (Py_ssize_t x = 0; x < w; x++) {
            n[x] = (int16_t)((c[x] + 2 * c[x + 1] + c[x + 2]) - (a[x] + 2 * a[x + 1] + a[x + 2]));
            ne[x] = (int16_t)((b[x] + 2 * c[x] + c[x + 1]) - (a[x + 1] + 2 * a[x + 2] + b[x + 2]));
            e[x] = (int16_t)((a[x] + 2 * b[x] + c[x]) - (a[x + 2] + 2 * b[x + 2] + c[x + 2]));
            se[x] = (int16_t)((2 * a[x] + a[x + 1] + b[x]) - (b[x + 2] + c[x + 1] + 2 * c[x + 2]));
        }
        return;
    }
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
    uint8_t *edge; /* scratch: a row's marks */
} hist_ctx;

static void hist_row(void *vctx, Py_ssize_t y, const int16_t *r, Py_ssize_t w)
{
    hist_ctx *c = vctx;
    int64_t *hist = c->hist;
    uint8_t *edge = c->edge; /* w + 32 bytes, the tail past w kept 0 */
    for (int d = 0; d < 4; d++) {
        const int16_t *restrict rd = r + d * w;
        int64_t *pos = hist + 256 * d, *neg = hist + 256 * (d + 4);
        /* most responses are in -3..3 (level 0 of both maps): mark the others in one
         * vectorised pass, then count only in runs of 32 that hold a mark */
        for (Py_ssize_t x = 0; x < w; x++)
            edge[x] = (uint16_t)(rd[x] + 3) > 6;
        for (Py_ssize_t x0 = 0; x0 < w; x0 += 32) {
            uint64_t any = 0, word;
            for (int k = 0; k < 4; k++) {
                memcpy(&word, edge + x0 + 8 * k, 8);
                any |= word;
            }
            if (!any)
                continue;
            Py_ssize_t x1 = x0 + 32 < w ? x0 + 32 : w;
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
    if (check_size(mb, 4 * 9 * (Py_ssize_t)sizeof(int32_t), "masks"))
        return -1;
    /* the maps' levels are |r| / 4 <= 255: the weights of either sign may sum to 4 at most */
    const int32_t *m = mb->buf;
    for (int d = 0; d < 4; d++) {
        int32_t pos = 0, neg = 0;
        for (int i = 0; i < 9; i++) {
            if (m[9 * d + i] > 0)
                pos += m[9 * d + i];
            else
                neg += m[9 * d + i];
        }
        if (pos > 4 || neg < -4) {
            PyErr_SetString(PyExc_ValueError, "masks: the weights of each sign must sum to at most 4");
            return -1;
        }
    }
    return 0;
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
    hist_ctx ctx = {hb.buf, calloc((size_t)w + 32, 1)};
    if (!ctx.edge) {
        PyErr_NoMemory();
        goto done;
    }
    int failed = h > 0 && w > 0 && for_each_row(g.buf, h, w, mb.buf, 0, h, 0, w, hist_row, &ctx);
    free(ctx.edge);
    if (failed)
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

/* --- colours by index ------------------------------------------------------------------------
 * A photo has far fewer distinct colours than pixels (a few thousand in 300,000; its smooth
 * background estimate a few hundred), and a colour conversion is a function of the colour
 * alone: converting each distinct colour once and looking it up gives the same values.
 *
 * colour_index(bgr, n, index, colours, max_colours): index[i] (uint16) = which distinct colour
 * pixel i has, colours (max_colours x 3, max_colours <= 65536) = those colours; returns how many, or -1 (index and colours
 * then undefined) when there are more than max_colours, or when every 16th pixel alone shows
 * more than max_colours / 8: soon after the start, on an image too colourful to gain. */
typedef struct {
    uint64_t *slot; /* colour + 1 in the high 32 bits (0: empty), its number in the low 32 */
    unsigned bits;
    size_t count;
} colour_table;

static inline size_t colour_hash(uint32_t key, unsigned bits)
{
    return (size_t)((key * 2654435761u) >> (32 - bits));
}

static int table_grow(colour_table *t)
{
    unsigned nbits = t->bits + 1;
    size_t nsize = (size_t)1 << nbits;
    uint64_t *ns = calloc(nsize, sizeof(uint64_t));
    if (!ns)
        return -1;
    for (size_t j = 0; j < ((size_t)1 << t->bits); j++)
        if (t->slot[j]) {
            size_t g = colour_hash((uint32_t)(t->slot[j] >> 32), nbits);
            while (ns[g])
                g = (g + 1) & (nsize - 1);
            ns[g] = t->slot[j];
        }
    free(t->slot);
    t->slot = ns;
    t->bits = nbits;
    return 0;
}

/* the number of pixel p's colour, added if new; -1: out of memory, -2: more than max */
static inline int64_t table_find(colour_table *t, const uint8_t *p, uint8_t *colours, size_t max_colours)
{
    uint32_t key = ((uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16) + 1;
    size_t mask = ((size_t)1 << t->bits) - 1, h = colour_hash(key, t->bits);
    for (;;) {
        uint64_t e = t->slot[h];
        if (!e)
            break;
        if ((uint32_t)(e >> 32) == key)
            return (int64_t)(uint32_t)e;
        h = (h + 1) & mask;
    }
    if (t->count >= max_colours)
        return -2;
    size_t id = t->count++;
    t->slot[h] = (uint64_t)key << 32 | (uint64_t)id;
    memcpy(colours + 3 * id, p, 3);
    if (2 * t->count > mask + 1 && table_grow(t)) /* at most half full */
        return -1;
    return (int64_t)id;
}

static PyObject *colour_index(PyObject *self, PyObject *args)
{
    Py_buffer ib, xb, cb;
    Py_ssize_t n, max_colours;
    if (!PyArg_ParseTuple(args, "y*nw*w*n", &ib, &n, &xb, &cb, &max_colours))
        return NULL;
    PyObject *ret = NULL;
    colour_table t = {NULL, 12, 0};
    if (check_size(&ib, 3 * n, "image") || check_size(&xb, n * (Py_ssize_t)sizeof(uint16_t), "index") ||
        check_size(&cb, 3 * max_colours, "colours"))
        goto done;
    if (max_colours > 65536) {
        PyErr_SetString(PyExc_ValueError, "max_colours: at most 65536 (16-bit indices)");
        goto done;
    }
    const uint8_t *px = ib.buf;
    uint16_t *index = xb.buf;
    uint8_t *colours = cb.buf;
    t.slot = calloc((size_t)1 << t.bits, sizeof(uint64_t));
    if (!t.slot)
        goto nomem;
    for (Py_ssize_t i = 0; i < n; i += 16) { /* a sample first: give up early on a colourful image */
        int64_t id = table_find(&t, px + 3 * i, colours, (size_t)max_colours);
        if (id == -1)
            goto nomem;
        if (id == -2 || (Py_ssize_t)t.count > max_colours / 8)
            goto too_many;
    }
    uint32_t last_key = 0;
    uint16_t last_id = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        const uint8_t *p = px + 3 * i;
        uint32_t key;
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
        if (i + 1 < n) { /* four bytes at once, the next pixel's first masked off: the same key */
            memcpy(&key, p, 4);
            key = (key & 0xFFFFFFu) + 1;
        } else
#endif
            key = ((uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16) + 1;
        if (key != last_key) { /* runs of one colour: much of a smooth image */
            int64_t id = table_find(&t, p, colours, (size_t)max_colours);
            if (id == -1)
                goto nomem;
            if (id == -2)
                goto too_many;
            last_key = key;
            last_id = (uint16_t)id;
        }
        index[i] = last_id;
    }
    ret = PyLong_FromSsize_t((Py_ssize_t)t.count);
    goto done;
too_many:
    ret = PyLong_FromLong(-1);
    goto done;
nomem:
    PyErr_NoMemory();
done:
    free(t.slot);
    PyBuffer_Release(&ib);
    PyBuffer_Release(&xb);
    PyBuffer_Release(&cb);
    return ret;
}

/* --- foreground score ---------------------------------------------------------------------------
 * foreground_distance_indexed(index_a, lab_a, na, index_b, lab_b, nb, n, out):
 * out[i] = 2 sqrt((0.7 dL)^2 + da^2 + db^2) in float32, d the difference of pixel i's uint8 Lab
 * colours lab_a[index_a[i]] and lab_b[index_b[i]] (uint16 indices into tables of na and nb
 * triples), rounded step
 * by step as strands_mask._distance_numpy rounds it. An empty index stands for 0, 1, ... n-1
 * (a table of every pixel). The squares are looked up (each the
 * float the inline arithmetic gives), the square roots taken in a loop of their own, where
 * they vectorise (sqrtps rounds as sqrtss). */
static inline float weighted_square(const uint8_t *p, const uint8_t *q, const float *sq_l, const float *sq_ab)
{
    float s = sq_l[p[0] - q[0] + 255];
    s += sq_ab[p[1] - q[1] + 255];
    s += sq_ab[p[2] - q[2] + 255];
    return s;
}

static void indexed_loop(const uint16_t *restrict ia, const uint8_t *restrict la, const uint16_t *restrict ib,
                         const uint8_t *restrict lb, Py_ssize_t n, float *restrict out)
{
    float sq_l[511], sq_ab[511];
    for (int d = -255; d <= 255; d++) {
        float dl = (float)d * 0.7f, dab = (float)d;
        sq_l[d + 255] = dl * dl;
        sq_ab[d + 255] = dab * dab;
    }
    /* one loop per kind of index, so that the common one (both tables) has no test inside */
    if (ia && ib)
        for (Py_ssize_t i = 0; i < n; i++)
            out[i] = weighted_square(la + 3 * (Py_ssize_t)ia[i], lb + 3 * (Py_ssize_t)ib[i], sq_l, sq_ab);
    else if (ib)
        for (Py_ssize_t i = 0; i < n; i++)
            out[i] = weighted_square(la + 3 * i, lb + 3 * (Py_ssize_t)ib[i], sq_l, sq_ab);
    else if (ia)
        for (Py_ssize_t i = 0; i < n; i++)
            out[i] = weighted_square(la + 3 * (Py_ssize_t)ia[i], lb + 3 * i, sq_l, sq_ab);
    else
        for (Py_ssize_t i = 0; i < n; i++)
            out[i] = weighted_square(la + 3 * i, lb + 3 * i, sq_l, sq_ab);
    for (Py_ssize_t i = 0; i < n; i++)
        out[i] = sqrtf(out[i]) * 2.0f;
}

static int check_indices(const uint16_t *idx, Py_ssize_t n, Py_ssize_t limit)
{
    uint16_t worst = 0;
    for (Py_ssize_t i = 0; i < n; i++)
        worst = idx[i] > worst ? idx[i] : worst;
    if (n && (Py_ssize_t)worst >= limit) {
        PyErr_SetString(PyExc_ValueError, "colour index out of range");
        return -1;
    }
    return 0;
}

/* area_quarter(src, h, w, channels, out, dh, dw): cv2.resize(src, None, fx=0.25, fy=0.25,
 * interpolation=cv2.INTER_AREA) of a uint8 image, bit for bit (dh, dw = round(h / 4), round(w / 4),
 * halves to even): each output pixel the mean of its 4x4 block, rounded half to even; a block
 * cut by the image's edge the mean of the pixels it has, (float)sum / count rounded so, as
 * OpenCV's integer-scale area path computes them. OpenCV's own takes about 0.8 ms on a 640x480
 * colour image on one core, through a table of offsets per pixel; this about a tenth. */
static PyObject *area_quarter(PyObject *self, PyObject *args)
{
    Py_buffer sb, ob;
    Py_ssize_t h, w, cn, dh, dw;
    if (!PyArg_ParseTuple(args, "y*nnnw*nn", &sb, &h, &w, &cn, &ob, &dh, &dw))
        return NULL;
    PyObject *ret = NULL;
    if (check_size(&sb, h * w * cn, "src") || check_size(&ob, dh * dw * cn, "out"))
        goto done;
    if (h < 1 || w < 1 || cn < 1 || cn > 4 || dh < 1 || dw < 1 || 4 * (dh - 1) >= h || 4 * (dw - 1) >= w) {
        PyErr_SetString(PyExc_ValueError, "sizes: every output pixel needs a pixel of its block");
        goto done;
    }
    const uint8_t *src = sb.buf;
    uint8_t *out = ob.buf;
    Py_ssize_t row = w * cn;
    uint16_t *restrict acc = malloc((size_t)row * sizeof(uint16_t)); /* a block row's column sums */
    if (!acc) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t dy = 0; dy < dh; dy++) {
        Py_ssize_t rows = h - 4 * dy < 4 ? h - 4 * dy : 4;
        const uint8_t *restrict r = src + 4 * dy * row;
        if (rows == 4) {
            for (Py_ssize_t i = 0; i < row; i++)
                acc[i] = (uint16_t)(r[i] + r[row + i] + r[2 * row + i] + r[3 * row + i]);
        } else {
            for (Py_ssize_t i = 0; i < row; i++)
                acc[i] = r[i];
            for (Py_ssize_t y = 1; y < rows; y++)
                for (Py_ssize_t i = 0; i < row; i++)
                    acc[i] += r[y * row + i];
        }
        uint8_t *o = out + dy * dw * cn;
        Py_ssize_t dx = 0;
        if (rows == 4 && cn == 3) /* the common case, unrolled: whole blocks of a colour image */
            for (; dx < dw && 4 * dx + 4 <= w; dx++) {
                const uint16_t *a = acc + 12 * dx;
                for (int c = 0; c < 3; c++) {
                    unsigned sum = (unsigned)a[c] + a[3 + c] + a[6 + c] + a[9 + c];
                    o[3 * dx + c] = (uint8_t)((sum + 7 + ((sum >> 4) & 1)) >> 4);
                }
            }
        for (; dx < dw; dx++) {
            Py_ssize_t cols = w - 4 * dx < 4 ? w - 4 * dx : 4;
            const uint16_t *a = acc + 4 * dx * cn;
            for (Py_ssize_t c = 0; c < cn; c++) {
                unsigned sum = 0, v;
                for (Py_ssize_t x = 0; x < cols; x++)
                    sum += a[x * cn + c];
                if (rows == 4 && cols == 4)
                    v = (sum + 7 + ((sum >> 4) & 1)) >> 4; /* sum / 16, half to even */
                else
                    v = (unsigned)lrintf((float)sum / (float)(rows * cols));
                o[dx * cn + c] = (uint8_t)(v > 255 ? 255 : v);
            }
        }
    }
    free(acc);
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&sb);
    PyBuffer_Release(&ob);
    return ret;
}

static PyObject *foreground_distance_indexed(PyObject *self, PyObject *args)
{
    Py_buffer xa, la, xb, lb, o;
    Py_ssize_t na, nb, n;
    if (!PyArg_ParseTuple(args, "y*y*ny*y*nnw*", &xa, &la, &na, &xb, &lb, &nb, &n, &o))
        return NULL;
    PyObject *ret = NULL;
    const uint16_t *ia = xa.len ? xa.buf : NULL, *ib = xb.len ? xb.buf : NULL;
    if ((ia && check_size(&xa, n * (Py_ssize_t)sizeof(uint16_t), "index_a")) || check_size(&la, 3 * na, "lab_a") ||
        (ib && check_size(&xb, n * (Py_ssize_t)sizeof(uint16_t), "index_b")) || check_size(&lb, 3 * nb, "lab_b") ||
        check_size(&o, n * (Py_ssize_t)sizeof(float), "out") || (ia ? check_indices(ia, n, na) : na != n) ||
        (ib ? check_indices(ib, n, nb) : nb != n)) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "without an index, a table needs a row per pixel");
        goto done;
    }
    indexed_loop(ia, la.buf, ib, lb.buf, n, o.buf);
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&xa);
    PyBuffer_Release(&la);
    PyBuffer_Release(&xb);
    PyBuffer_Release(&lb);
    PyBuffer_Release(&o);
    return ret;
}

/* --- Euler numbers of windows ------------------------------------------------------------------
 * quad_sum_rows(bin, n_pass, h, w, table, rows, n_rows, out): for each of the n_pass images
 * (h x w uint8), the summed-area table of table[code] over its 2x2 quads (code = a + 2b + 4c
 * + 8d of the quad a b / c d, made with saturating adds as patches.component_bound makes it
 * with cv2.add; the table cv2.integral's sum of cv2.LUT's (h-1) x (w-1) image), written only
 * at the rows `rows` (int64, increasing, each < h): out[p][i][x] = the table at (rows[i], x),
 * int32, n_pass x n_rows x w. One pass over each image, one row of column sums kept; the
 * empty quads, most of an edge image, are counted by their number. */
static inline unsigned sat_add(unsigned a, unsigned b)
{
    unsigned s = a + b;
    return s > 255 ? 255 : s;
}

static PyObject *quad_sum_rows(PyObject *self, PyObject *args)
{
    Py_buffer bb, tb, rb, ob;
    Py_ssize_t n_pass, h, w, n_rows;
    if (!PyArg_ParseTuple(args, "y*nnny*y*nw*", &bb, &n_pass, &h, &w, &tb, &rb, &n_rows, &ob))
        return NULL;
    PyObject *ret = NULL;
    int64_t *colsum = NULL;
    if (check_size(&bb, n_pass * h * w, "images") || check_size(&tb, 256, "table") ||
        check_size(&rb, n_rows * (Py_ssize_t)sizeof(int64_t), "rows") ||
        check_size(&ob, n_pass * n_rows * w * (Py_ssize_t)sizeof(int32_t), "out"))
        goto done;
    const int64_t *rows = rb.buf;
    for (Py_ssize_t i = 0; i < n_rows; i++) {
        if (rows[i] < 0 || rows[i] >= h || (i && rows[i] <= rows[i - 1])) {
            PyErr_SetString(PyExc_ValueError, "rows: must increase, each in [0, h)");
            goto done;
        }
    }
    colsum = malloc(sizeof(int64_t) * (w ? w : 1));
    if (!colsum) {
        PyErr_NoMemory();
        goto done;
    }
    const uint8_t *table = tb.buf;
    const int64_t empty = table[0];
    for (Py_ssize_t p = 0; p < n_pass; p++) {
        const uint8_t *img = (const uint8_t *)bb.buf + p * h * w;
        int32_t *out = (int32_t *)ob.buf + p * n_rows * w;
        memset(colsum, 0, sizeof(int64_t) * (w ? w : 1));
        Py_ssize_t next = 0;
        for (Py_ssize_t y = 0; y < h && next < n_rows; y++) {
            if (rows[next] == y) { /* the table's row y: quads of rows 0..y-1 */
                int32_t *o = out + next * w;
                int64_t acc = 0;
                o[0] = 0;
                for (Py_ssize_t x = 1; x < w; x++) {
                    acc += colsum[x - 1];
                    o[x] = (int32_t)(acc + empty * (int64_t)x * y); /* every quad's table[0] */
                }
                next++;
            }
            if (y + 1 < h) {
                const uint8_t *a = img + y * w, *c = a + w;
                Py_ssize_t x = 0;
                while (x + 1 < w) {
                    /* an empty quad adds only table[0]: skip runs of them eight at a time */
                    if (x + 9 <= w) {
                        uint64_t ua, uc;
                        memcpy(&ua, a + x, 8);
                        memcpy(&uc, c + x, 8);
                        if (!(ua | uc | a[x + 8] | c[x + 8])) {
                            x += 8;
                            continue;
                        }
                    }
                    unsigned top = sat_add(a[x], sat_add(a[x + 1], a[x + 1]));
                    unsigned bot = sat_add(c[x], sat_add(c[x + 1], c[x + 1]));
                    unsigned bot4 = sat_add(bot, bot);
                    colsum[x] += (int64_t)table[sat_add(top, sat_add(bot4, bot4))] - empty;
                    x++;
                }
            }
        }
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    free(colsum);
    PyBuffer_Release(&bb);
    PyBuffer_Release(&tb);
    PyBuffer_Release(&rb);
    PyBuffer_Release(&ob);
    return ret;
}

static PyMethodDef methods[] = {
    {"zhang_suen", zhang_suen, METH_VARARGS, "Zhang-Suen thinning in place (see strands_skeleton)."},
    {"remove_staircases", remove_staircases, METH_VARARGS, "Staircase corners removed in place."},
    {"compass_histograms", compass_histograms, METH_VARARGS, "Histograms of the eight compass edge maps."},
    {"compass_binaries", compass_binaries, METH_VARARGS, "Thresholded compass edge maps in a box."},
    {"colour_index", colour_index, METH_VARARGS, "Each pixel's distinct colour, and those colours."},
    {"foreground_distance_indexed", foreground_distance_indexed, METH_VARARGS, "Weighted Lab distance from colour tables, float32."},
    {"area_quarter", area_quarter, METH_VARARGS, "cv2.resize to a quarter by INTER_AREA, uint8."},
    {"quad_sum_rows", quad_sum_rows, METH_VARARGS, "Rows of the summed-area tables of 2x2 quad codes."},
    {"fit_patches", fit_patches, METH_VARARGS, "Polynomial fits of many patches (see batch_fit)."},
    {"decide_windows", decide_windows, METH_VARARGS, "Section VI's decision for many windows (see batch_decide)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "detector._native", NULL, -1, methods};

PyMODINIT_FUNC PyInit__native(void)
{
    return PyModule_Create(&module);
}
