/* The distributed controllers (agent/controllers/distributed.py) in C: not yet (the
 * distributed runs step in Python until DistributedBank is here). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "parts.h"

int subcdm_add_distributed(PyObject *m) { (void)m; return 0; }
