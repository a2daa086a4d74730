/*
 * The step-program interpreter: the operations of avis_abi.h (cosim/fmu/abi.py) over the
 * native block W and the value array V, as cosim.fmu.native.SEMANTICS does them in
 * numpy. Every matrix-vector product sums each row left to right with the products
 * rounded one by one (the order of cosim.core.linalg.ordered_matvec); the binary is
 * compiled with -ffp-contract=off, so no multiply-add is fused and both paths round
 * alike, bit for bit. Only a program that avis_check_program accepted, and that
 * avis_program_ready found ready for the step (its streams' rows filled), runs here.
 */
#include <math.h>
#include <string.h>

#include "avis_abi.h"
#include "avis_program.h"

static const AvisOp *op_of(long long code)
{
    int i;
    for (i = 0; i < N_OPS; i++)
        if (AVIS_OPS[i].code == code) return &AVIS_OPS[i];
    return NULL;
}

int avis_program_ready(const long long *code, const double *W, double t, double h)
{
    double step = W[NATIVE_STEP], t_new = t + h, k = W[NATIVE_ROW] + 1.0;
    long long nops = code[1], i;
    /* the tests of the slave's Python, in the same floating-point operations */
    if (!(isfinite(h) && h > 0.0 && step > 0.0 && fabs(h - step) <= W[NATIVE_STEP_RTOL] * step &&
          h <= W[NATIVE_STEP_MAX]))
        return 0;
    if (!(t < W[NATIVE_START_BEFORE] && t_new < W[NATIVE_END_BEFORE])) return 0;
    for (i = 0; i < nops; i++) {
        const long long *o = code + CODE_HEADER + i * OP_WIDTH;
        const AvisOp *op = op_of(o[0]);
        if (op == NULL || op->stream_cap == 0) continue;
        /* a whole row, filled, among the operation's own: then (long long)k is exact */
        if (!(k >= 0.0 && k == floor(k) && k < W[NATIVE_ROWS] && k < (double)o[op->stream_cap]))
            return 0;
        if (op->stream_keys != 0 && !(W[o[op->stream_keys] + (long long)k] == t_new))
            return 0;
    }
    return 1;
}

int avis_run_program(const long long *code, double *W, double *V, double h, double t_new)
{
    long long nops = code[1], i, j, k;
    int finite = 1;
    W[NATIVE_H] = h;
    W[NATIVE_TIME] = t_new;
    W[NATIVE_ROW] += 1.0;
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
        case OP_MUL:
            for (j = 0; j < d; j++) W[a + j] = W[b + j] * W[c + j];
            break;
        case OP_CLIP:       /* numpy's clip: max then min, a NaN kept, the bound on ties */
            for (j = 0; j < c; j++) {
                double x = W[b + j], lo = W[d], hi = W[e];
                x = (isnan(x) || x > lo) ? x : lo;
                W[a + j] = (isnan(x) || x < hi) ? x : hi;
            }
            break;
        case OP_SELECT:
            for (j = 0; j < d; j++)
                if (W[b + j] != 0.0) W[a + j] = W[c + j];
            break;
        case OP_STREAM:     /* the row ROW, which avis_program_ready found filled */
            k = (long long)W[NATIVE_ROW];
            memcpy(W + a, W + b + k * c, (size_t)c * sizeof(double));
            break;
        case OP_STREAM_AT:
            k = (long long)W[NATIVE_ROW];
            memcpy(W + a, W + c + k * d, (size_t)d * sizeof(double));
            break;
        }
    }
    return finite;
}
