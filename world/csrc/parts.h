/* The parts of subcdm.world._native, joined by module.c: sense.c's method
 * table, and each bank's type (swarm.c, leader.c, distributed.c). */
#ifndef SUBCDM_PARTS_H
#define SUBCDM_PARTS_H
#include <Python.h>

extern PyMethodDef subcdm_sense_methods[];   /* sense.c: sensing, neighbour pairs, radio */
int subcdm_add_swarm(PyObject *m);           /* swarm.c: SwarmBank */
int subcdm_add_leader(PyObject *m);          /* leader.c: LeaderBank */
int subcdm_add_distributed(PyObject *m);     /* distributed.c: DistributedBank */
#endif
