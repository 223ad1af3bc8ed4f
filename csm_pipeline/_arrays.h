/* Float64 arrays from Python for the compiled steps (csm_pipeline/execution/_servo.c,
   csm_pipeline/world/_kernel.c): included by each, after Python.h and string.h. */

/* A float64 buffer of count values (writable when asked); 0, or -1 with a Python error and nothing held. */
static int float_buffer(PyObject *object, Py_buffer *view, Py_ssize_t count, int writable, const char *what) {
    if (PyObject_GetBuffer(object, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    if (view->itemsize != 8 || strcmp(view->format, "d") != 0 || view->len != count * 8) {
        PyErr_Format(PyExc_ValueError, "%s must be a contiguous float64 array of %zd values", what, count);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* The n values of each of count arrays (named by names) copied into targets; 0, or -1 with a Python error. */
static int copy_arrays(PyObject *const *arrays, double *const *targets, const char *const *names, int count,
                       Py_ssize_t n) {
    for (int i = 0; i < count; i++) {
        Py_buffer view;
        if (float_buffer(arrays[i], &view, n, 0, names[i])) return -1;
        memcpy(targets[i], view.buf, (size_t)n * sizeof(double));
        PyBuffer_Release(&view);
    }
    return 0;
}

/* Release the views of count buffers that were taken (a zero-initialised view was not). */
static void release(Py_buffer *views, int count) {
    for (int i = 0; i < count; i++)
        if (views[i].obj != NULL) PyBuffer_Release(&views[i]);
}
