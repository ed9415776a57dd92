/* An image's distinct colours in C (`detector/common/color.py`: lab_table). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "_native.h"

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

PyObject *colour_index(PyObject *self, PyObject *args)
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
