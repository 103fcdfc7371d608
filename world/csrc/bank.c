/* The built-in controllers (agent/controllers/), all robots of a run in one
 * object, bit for bit. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "parts.h"

PyMethodDef subcdm_bank_methods[] = {
    {NULL, NULL, 0, NULL},
};

int subcdm_add_types(PyObject *m) { (void)m; return 0; }
