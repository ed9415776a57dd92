/* What detector/_native.c and detector/_native_curves.c share: one module, two sources. */
#ifndef TANGLE_VIZ_NATIVE_H
#define TANGLE_VIZ_NATIVE_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

static inline int check_size(Py_buffer *b, Py_ssize_t n, const char *what)
{
    if (b->len != n) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", what, b->len, n);
        return -1;
    }
    return 0;
}

PyObject *fit_patches(PyObject *self, PyObject *args);
PyObject *decide_windows(PyObject *self, PyObject *args);

#endif
