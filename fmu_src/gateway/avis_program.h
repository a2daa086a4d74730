/*
 * Step programs (cosim/fmu/native.py): the checker and the interpreter of the FMUs'
 * binary. Plain C over plain arrays, without Python, so that tests/test_abi.py compiles
 * these two units alone and holds them to their numpy twins.
 */
#ifndef AVIS_PROGRAM_H
#define AVIS_PROGRAM_H

#include <stddef.h>

/* 1 when the program in ``code`` (n_code int64) may run over a block of n_block and a
 * value array of n_values doubles; else 0, with the reason in msg (the message of
 * cosim.fmu.native.check_program, word for word). */
int avis_check_program(const long long *code, size_t n_code, size_t n_block,
                       size_t n_values, char *msg, size_t n);

/* 1 when a checked program may run for a step of h from t over this block: the header
 * accepts the step (its size, and the times before which the program runs), and every
 * stream the program reads has its next row (ROW + 1) filled, inside the operation's
 * rows, and keyed by t + h where the operation has keys (cosim.fmu.native.ready). 0:
 * Python takes the step. Reads the block only. */
int avis_program_ready(const long long *code, const double *block, double t, double h);

/* Run a checked, ready program for a step of h that ends at t_new (written into the
 * header's H and TIME slots first, and ROW advanced by one); 1 when every value it
 * stored is finite, else 0. */
int avis_run_program(const long long *code, double *block, double *values, double h,
                     double t_new);

#endif
