/* The windows' Euler sums in C (`detector/paper/patches.py`: component_bound). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "_native.h"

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

PyObject *quad_sum_rows(PyObject *self, PyObject *args)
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

/* --- the patches of many windows -----------------------------------------------------------------
 * trace_windows(bin, n_pass, h, w, cand_pass, boxes, n_cand, min_pixels, points, cap_points,
 * cand, area, start, length, on_border, cap_rows): `patches.find_patches`' rows, without the
 * mosaic. For each candidate c (pass cand_pass[c], box boxes[c] = x0, y0, x1, y1 inside the
 * image), the 8-connected components of the crop, in raster order of their first pixel; those
 * of at least min_pixels pixels are traced from that pixel with the paper's algorithm
 * (`contour.trace_boundary`, Fig. 7, the same walk as OpenCV's border following) and written
 * as rows: the candidate, the pixel count, the contour's first point and length in `points`
 * (int32 x, y, image px) and how many of its points lie on the crop's border. Returns the
 * number of rows, or -1 when `points` or the rows would overflow (nothing is then to be used). */
static const int STEP_X[8] = {1, 1, 0, -1, -1, -1, 0, 1}, STEP_Y[8] = {0, -1, -1, -1, 0, 1, 1, 1};

PyObject *trace_windows(PyObject *self, PyObject *args)
{
    Py_buffer bb, pb, xb, ptb, cb, ab, sb, lb, ob;
    Py_ssize_t n_pass, h, w, n_cand, min_pixels, cap_points, cap_rows;
    if (!PyArg_ParseTuple(args, "y*nnny*y*nnw*nw*w*w*w*w*n", &bb, &n_pass, &h, &w, &pb, &xb, &n_cand, &min_pixels,
                          &ptb, &cap_points, &cb, &ab, &sb, &lb, &ob, &cap_rows))
        return NULL;
    PyObject *ret = NULL;
    uint8_t *tile = NULL;
    int32_t *stack = NULL;
    if (check_size(&bb, n_pass * h * w, "images") || check_size(&pb, n_cand * 8, "cand_pass") ||
        check_size(&xb, n_cand * 32, "boxes") || check_size(&ptb, cap_points * 8, "points") ||
        check_size(&cb, cap_rows * 8, "cand") || check_size(&ab, cap_rows * 8, "area") ||
        check_size(&sb, cap_rows * 8, "start") || check_size(&lb, cap_rows * 8, "length") ||
        check_size(&ob, cap_rows * 8, "on_border"))
        goto done;
    const int64_t *cand_pass = pb.buf, *boxes = xb.buf;
    Py_ssize_t largest = 1;
    for (Py_ssize_t c = 0; c < n_cand; c++) {
        const int64_t *bx = boxes + 4 * c;
        if (cand_pass[c] < 0 || cand_pass[c] >= n_pass || bx[0] < 0 || bx[1] < 0 || bx[2] > w || bx[3] > h ||
            bx[0] >= bx[2] || bx[1] >= bx[3]) {
            PyErr_SetString(PyExc_ValueError, "cand_pass, boxes: a pass or a non-empty box outside the images");
            goto done;
        }
        Py_ssize_t a = (Py_ssize_t)((bx[2] - bx[0] + 2) * (bx[3] - bx[1] + 2));
        largest = a > largest ? a : largest;
    }
    /* the crop with a blank frame: 0 background, 1 edge not yet reached, 2 reached by the fill */
    tile = malloc((size_t)largest);
    stack = malloc(sizeof(int32_t) * (size_t)largest);
    if (!tile || !stack) {
        PyErr_NoMemory();
        goto done;
    }
    int32_t *pts = ptb.buf;
    int64_t *o_cand = cb.buf, *o_area = ab.buf, *o_start = sb.buf, *o_len = lb.buf, *o_border = ob.buf;
    Py_ssize_t n_pts = 0, n_rows = 0;
    for (Py_ssize_t c = 0; c < n_cand; c++) {
        const int64_t *bx = boxes + 4 * c;
        const int x0 = (int)bx[0], y0 = (int)bx[1], bw = (int)(bx[2] - bx[0]), bh = (int)(bx[3] - bx[1]);
        const int pw = bw + 2; /* the framed tile's row pitch */
        const int off[8] = {1, 1 - pw, -pw, -1 - pw, -1, pw - 1, pw, pw + 1}; /* STEP_X + pw * STEP_Y */
        const uint8_t *img = (const uint8_t *)bb.buf + cand_pass[c] * h * w;
        memset(tile, 0, (size_t)pw * (bh + 2));
        for (int y = 0; y < bh; y++)
            memcpy(tile + (y + 1) * pw + 1, img + (Py_ssize_t)(y0 + y) * w + x0, (size_t)bw);
        for (int sy = 0; sy < bh; sy++) {
            for (int sx = 0; sx < bw; sx++) {
                const int s0 = (sy + 1) * pw + sx + 1;
                if (tile[s0] != 1)
                    continue;
                /* a new component: its first pixel in raster order; count it (8-connected fill) */
                Py_ssize_t area = 0, top = 0;
                tile[s0] = 2;
                stack[top++] = s0;
                while (top) {
                    int q = stack[--top];
                    area++;
                    for (int d = 0; d < 8; d++) {
                        int r = q + off[d];
                        if (tile[r] == 1) {
                            tile[r] = 2;
                            stack[top++] = r;
                        }
                    }
                }
                if (area < min_pixels)
                    continue;
                if (n_rows >= cap_rows)
                    goto overflow;
                /* trace_boundary from (sx, sy): direction 7, the search from (d + 6) or (d + 7) mod 8 */
                Py_ssize_t first = n_pts, n = 1;
                int cx = sx, cy = sy, cur = s0, dir = 7;
                if (n_pts + 1 >= cap_points)
                    goto overflow;
                pts[2 * n_pts] = cx, pts[2 * n_pts + 1] = cy, n_pts++;
                for (;;) {
                    int d = dir & 1 ? dir + 6 : dir + 7, k = 0;
                    for (; k < 8; k++, d++) {
                        d &= 7;
                        if (tile[cur + off[d]])
                            break;
                    }
                    if (k == 8)
                        break; /* a lone pixel */
                    dir = d, cur += off[d], cx += STEP_X[d], cy += STEP_Y[d];
                    if (n_pts >= cap_points)
                        goto overflow;
                    pts[2 * n_pts] = cx, pts[2 * n_pts + 1] = cy, n_pts++, n++;
                    const int32_t *p = pts + 2 * first;
                    if (n >= 3 && cx == p[2] && cy == p[3] && p[2 * (n - 2)] == p[0] && p[2 * (n - 2) + 1] == p[1]) {
                        n -= 2, n_pts -= 2;
                        break;
                    }
                }
                int64_t border = 0;
                for (Py_ssize_t i = first; i < n_pts; i++) {
                    int px = pts[2 * i], py = pts[2 * i + 1];
                    border += px == 0 || px == bw - 1 || py == 0 || py == bh - 1;
                    pts[2 * i] = px + x0, pts[2 * i + 1] = py + y0;
                }
                o_cand[n_rows] = c, o_area[n_rows] = area, o_start[n_rows] = first, o_len[n_rows] = n;
                o_border[n_rows] = border;
                n_rows++;
            }
        }
    }
    ret = PyLong_FromSsize_t(n_rows);
    goto done;
overflow:
    ret = PyLong_FromSsize_t(-1);
done:
    free(tile);
    free(stack);
    PyBuffer_Release(&bb);
    PyBuffer_Release(&pb);
    PyBuffer_Release(&xb);
    PyBuffer_Release(&ptb);
    PyBuffer_Release(&cb);
    PyBuffer_Release(&ab);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&lb);
    PyBuffer_Release(&ob);
    return ret;
}
