/* subcdm.world._native: the in-process engine's tick in C (docs/speed.md).
 *
 * Every function here repeats the arithmetic of a Python/numpy function of
 * the pure-Python path bit for bit (the same IEEE operations in the same
 * order, libm for the transcendental functions, as numpy and CPython's math
 * call them here), so traces are identical with or without this module.
 * Each part (sense.c, ...) exports its own method table; this file joins them.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "parts.h"


/* Raised by world/fast.py when the built module and the Python code that
 * drives it disagree (an editable install whose C changed: pip install -e . again). */
#define INTERFACE_VERSION 1

static PyObject *version(PyObject *self, PyObject *args) {
    (void)self; (void)args;
    return PyLong_FromLong(INTERFACE_VERSION);
}

#ifndef SUBCDM_SOURCE_HASH
#define SUBCDM_SOURCE_HASH ""
#endif

static PyObject *source_hash(PyObject *self, PyObject *args) {
    (void)self; (void)args;
    return PyUnicode_FromString(SUBCDM_SOURCE_HASH);
}

static PyMethodDef methods[] = {
    {"version", version, METH_NOARGS, "The kernel's interface version."},
    {"source_hash", source_hash, METH_NOARGS, "SHA-256 of the C sources it was built from."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_native", NULL, -1, methods};

PyMODINIT_FUNC PyInit__native(void) {
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    if (PyModule_AddFunctions(m, subcdm_sense_methods) < 0 || subcdm_add_swarm(m) < 0
        || subcdm_add_leader(m) < 0 || subcdm_add_distributed(m) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
