/*
 * The step-program interpreter: the operations of avis_abi.h (cosim/fmu/abi.py) over the
 * native block W and the value array V, as cosim.fmu.native.SEMANTICS does them in
 * numpy. Every matrix-vector product sums each row left to right with the products
 * rounded one by one (the order of cosim.core.linalg.ordered_matvec); the binary is
 * compiled with -ffp-contract=off, so no multiply-add is fused and both paths round
 * alike, bit for bit. Only a program that avis_check_program accepted runs here.
 */
#include <math.h>
#include <string.h>

#include "avis_abi.h"
#include "avis_program.h"

int avis_run_program(const long long *code, double *W, double *V, double h, double t_new)
{
    long long nops = code[1], i, j, k;
    int finite = 1;
    W[NATIVE_H] = h;
    W[NATIVE_TIME] = t_new;
    for (i = 0; i < nops; i++) {
        const long long *o = code + CODE_HEADER + i * OP_WIDTH;
        long long a = o[1], b = o[2], c = o[3], d = o[4], e = o[5];
        switch (o[0]) {
        case OP_COPY:
            memmove(W + a, W + b, (size_t)c * sizeof(double));
            break;
        case OP_LOAD:
            memcpy(W + a, V + b, (size_t)c * sizeof(double));
            break;
        case OP_STORE:
            for (j = 0; j < c; j++) {
                V[a + j] = W[b + j];
                finite &= isfinite(W[b + j]) != 0;
            }
            break;
        case OP_GEMV:
            for (j = 0; j < d; j++) {
                const double *m = W + b + j * e, *x = W + c;
                double acc = e > 0 ? m[0] * x[0] : 0.0;
                for (k = 1; k < e; k++) acc += m[k] * x[k];
                W[a + j] = acc;
            }
            break;
        case OP_ADD:
            for (j = 0; j < d; j++) W[a + j] = W[b + j] + W[c + j];
            break;
        case OP_SUB:
            for (j = 0; j < d; j++) W[a + j] = W[b + j] - W[c + j];
            break;
        case OP_SCALE:
            for (j = 0; j < c; j++) W[a + j] = W[d] * W[b + j];
            break;
        case OP_TABLE:
            for (k = 0, j = 0; j < c; j++) k += W[NATIVE_TIME] >= W[b + j];
            memcpy(W + a, W + d + k * e, (size_t)e * sizeof(double));
            break;
        }
    }
    return finite;
}
