/* The leader controllers (agent/controllers/leader.py) in C: not yet (the
 * leader runs step in Python until LeaderBank is here). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "parts.h"

int subcdm_add_leader(PyObject *m) { (void)m; return 0; }
