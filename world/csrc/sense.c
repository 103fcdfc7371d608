/* Sensing, neighbour pairs and the radio (world/sensors.py, world/spatial.py,
 * world/rangegate.py), bit for bit. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "parts.h"

PyMethodDef subcdm_sense_methods[] = {
    {NULL, NULL, 0, NULL},
};
