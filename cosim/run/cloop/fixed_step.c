/* The master's fixed-step inner loop in C, for any FMI 2.0 co-simulation FMU.
 *
 * Python builds the plan (cosim/run/exchange.py) and hands this loop the FMUs' own
 * fmi2GetReal, fmi2SetReal and fmi2DoStep (the addresses fmpy loaded), the component
 * pointers and the same buffers the Python loop uses: the output vector, the inputs'
 * buffers, the delay rings. One call of cl_run runs the steps k0 <= k < k1 of the grid
 * t_k = t0 + k*h exactly as the Python loop does, call by call:
 *
 *   reads, then writes: for a set, gather its values from the output vector (an index
 *   map, or a gain matrix summed left to right as cosim.core.linalg.ordered_matvec does),
 *   through a delay ring if the instance's inputs are late; then call the function;
 *   record the row [t_k, vals[rec_idx]] when k % every == 0;
 *   unless k is the last point, fmi2DoStep(t_k, h, fmi2True) on every instance.
 *
 * A status above fmi2Warning stops the loop: *fail then names the call (its index in
 * calls, or -1 - i for steps[i]), the status, the step and the time, and *rows counts
 * the rows recorded before it. Built without FMA contraction (-ffp-contract=off), so
 * every sum rounds as numpy's does, operation by operation.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

typedef int (*cl_get_real)(void *, const unsigned int *, size_t, double *);
typedef int (*cl_set_real)(void *, const unsigned int *, size_t, const double *);
typedef int (*cl_do_step)(void *, double, double, int);

enum { CL_READ = 0, CL_INDEX = 1, CL_MATRIX = 2 };

typedef struct {
    void *fn;                 /* fmi2GetReal (CL_READ) or fmi2SetReal */
    void *comp;
    const unsigned int *vr;
    int64_t n;                /* value count */
    double *buf;              /* read: into the output vector; set: the input buffer */
    int64_t kind;             /* CL_READ, CL_INDEX, CL_MATRIX */
    const int64_t *src;       /* indices into the output vector: n (INDEX), ncol (MATRIX) */
    int64_t ncol;
    const double *gain;       /* n x ncol, row-major (MATRIX) */
    double *gathered;         /* ncol values (MATRIX) */
    int64_t delay;            /* steps; a ring of (delay + 1) x n values when > 0 */
    double *ring;
} cl_call;

typedef struct {
    void *fn;                 /* fmi2DoStep */
    void *comp;
} cl_step;

typedef struct {
    const cl_call *calls;
    int64_t n_calls;
    const cl_step *steps;
    int64_t n_step_calls;
    double *vals;             /* the output vector */
    double t0, h;
    int64_t n_steps;          /* the grid's last point */
    const int64_t *rec_idx;
    int64_t n_rec;
    int64_t every;
} cl_loop;

typedef struct {
    int64_t where;            /* index into calls, or -1 - i for steps[i] */
    int64_t status;
    int64_t k;
    double t;
} cl_fail;

#define CL_WORST_OK 1         /* fmi2Warning: a status above it ends the run */

static void gather(const cl_call *c, const double *vals, int64_t k)
{
    double *dst = c->buf;
    double *target = dst;
    if (c->delay > 0)
        target = c->ring + (k % (c->delay + 1)) * c->n;
    if (c->kind == CL_INDEX) {
        for (int64_t i = 0; i < c->n; i++)
            target[i] = vals[c->src[i]];
    } else {
        for (int64_t j = 0; j < c->ncol; j++)
            c->gathered[j] = vals[c->src[j]];
        for (int64_t i = 0; i < c->n; i++) {
            const double *row = c->gain + i * c->ncol;
            double acc = row[0] * c->gathered[0];
            for (int64_t j = 1; j < c->ncol; j++)
                acc = acc + row[j] * c->gathered[j];
            target[i] = acc;
        }
    }
    if (c->delay > 0) {
        int64_t m = c->delay + 1;
        int64_t late = ((k - c->delay) % m + m) % m;
        memcpy(dst, c->ring + late * c->n, (size_t)c->n * sizeof(double));
    }
}

int64_t cl_run(const cl_loop *L, int64_t k0, int64_t k1, double *rec, int64_t *rows,
               cl_fail *fail)
{
    const int64_t width = 1 + L->n_rec;
    int64_t j = *rows;
    for (int64_t k = k0; k < k1; k++) {
        const double t = L->t0 + (double)k * L->h;
        for (int64_t c = 0; c < L->n_calls; c++) {
            const cl_call *call = &L->calls[c];
            int st;
            if (call->kind == CL_READ) {
                st = ((cl_get_real)call->fn)(call->comp, call->vr, (size_t)call->n, call->buf);
            } else {
                gather(call, L->vals, k);
                st = ((cl_set_real)call->fn)(call->comp, call->vr, (size_t)call->n, call->buf);
            }
            if (st > CL_WORST_OK) {
                fail->where = c, fail->status = st, fail->k = k, fail->t = t;
                *rows = j;
                return 1;
            }
        }
        if (k % L->every == 0) {
            double *row = rec + j * width;
            row[0] = t;
            for (int64_t i = 0; i < L->n_rec; i++)
                row[1 + i] = L->vals[L->rec_idx[i]];
            j++;
        }
        if (k == L->n_steps)
            break;
        for (int64_t s = 0; s < L->n_step_calls; s++) {
            const cl_step *step = &L->steps[s];
            int st = ((cl_do_step)step->fn)(step->comp, t, L->h, 1);
            if (st > CL_WORST_OK) {
                fail->where = -1 - s, fail->status = st, fail->k = k, fail->t = t;
                *rows = j;
                return 1;
            }
        }
    }
    *rows = j;
    return 0;
}
