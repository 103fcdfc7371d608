/* The parts of subcdm.world._native: each .c file's method table, joined by module.c. */
#ifndef SUBCDM_PARTS_H
#define SUBCDM_PARTS_H
#include <Python.h>

extern PyMethodDef subcdm_sense_methods[];   /* sense.c: sensing, neighbour pairs, radio */
extern PyMethodDef subcdm_bank_methods[];    /* bank.c: the built-in controllers */
int subcdm_add_types(PyObject *m);           /* bank.c: its types */
#endif
