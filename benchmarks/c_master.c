/* A minimal C co-simulation master, the yardstick of benchmarks/bench_master.py.
 *
 *   c_master PLAN_FILE
 *
 * dlopen each FMU's binary, instantiate, set the start values, initialise, then per
 * step the same fmi2GetReal / fmi2SetReal / fmi2DoStep calls as the Python master's
 * plan, in its order, on the grid t_k = t0 + k*h; print the wall time per step of the
 * step loop (loading and initialisation excluded) as "us_per_step X", and the last
 * output vector's first value as "check X" (so the loop cannot be optimised away).
 *
 * PLAN_FILE (whitespace separated, written by bench_master.py):
 *   n_fmus logging_on
 *   n_fmus x: library instance_name guid resource_uri
 *   n_starts; n_starts x: fmu R|I|B|S value_reference value
 *   n_vals n_calls; n_calls x: G fmu n vr.. offset | S fmu n (vr src)..
 *   t0 h n_steps
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

typedef struct {
    void *lib;
    fmi2Component c;
    fmi2GetRealTYPE *getReal;
    fmi2SetRealTYPE *setReal;
    fmi2DoStepTYPE *doStep;
} Fmu;

typedef struct {
    int get, fmu;
    size_t n;
    fmi2ValueReference *vr;
    int *src;          /* set: indices into vals */
    int offset;        /* get: where the outputs go in vals */
    double *buf;
} Call;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    char text[2048];
    va_list ap;
    (void)env;
    (void)category;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message, ap);
    va_end(ap);
    if (status > fmi2OK)
        fprintf(stderr, "[%s|%d] %s\n", name ? name : "", (int)status, text);
}

static void die(const char *what)
{
    fprintf(stderr, "c_master: %s\n", what);
    exit(2);
}

static void *sym(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (!f)
        die(name);
    return f;
}

#define OK(call, what) do { if ((call) > fmi2Warning) die(what); } while (0)

int main(int argc, char **argv)
{
    if (argc != 2)
        die("usage: c_master PLAN_FILE");
    FILE *f = fopen(argv[1], "r");
    if (!f)
        die("cannot open the plan");
    int n_fmus, logging;
    if (fscanf(f, "%d %d", &n_fmus, &logging) != 2 || n_fmus < 1)
        die("bad plan header");
    Fmu *fmus = calloc((size_t)n_fmus, sizeof *fmus);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    char lib[4096], name[256], guid[256], uri[4096];
    for (int i = 0; i < n_fmus; i++) {
        if (fscanf(f, "%4095s %255s %255s %4095s", lib, name, guid, uri) != 4)
            die("bad FMU line");
        fmus[i].lib = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
        if (!fmus[i].lib)
            die(dlerror());
        fmi2InstantiateTYPE *inst = sym(fmus[i].lib, "fmi2Instantiate");
        fmus[i].getReal = sym(fmus[i].lib, "fmi2GetReal");
        fmus[i].setReal = sym(fmus[i].lib, "fmi2SetReal");
        fmus[i].doStep = sym(fmus[i].lib, "fmi2DoStep");
        fmus[i].c = inst(name, fmi2CoSimulation, guid, uri, &cb, fmi2False,
                         logging ? fmi2True : fmi2False);
        if (!fmus[i].c)
            die("fmi2Instantiate returned NULL");
    }
    double t0, h;
    long n_steps;
    int n_starts;
    if (fscanf(f, "%d", &n_starts) != 1)
        die("bad start count");
    /* start values are set in initialisation mode: read them all first */
    int *s_fmu = calloc((size_t)n_starts + 1, sizeof *s_fmu);
    char *s_type = calloc((size_t)n_starts + 1, 1);
    unsigned *s_vr = calloc((size_t)n_starts + 1, sizeof *s_vr);
    char (*s_val)[256] = calloc((size_t)n_starts + 1, sizeof *s_val);
    for (int i = 0; i < n_starts; i++)
        if (fscanf(f, "%d %c %u %255s", &s_fmu[i], &s_type[i], &s_vr[i], s_val[i]) != 4)
            die("bad start value");
    int n_vals, n_calls;
    if (fscanf(f, "%d %d", &n_vals, &n_calls) != 2)
        die("bad call count");
    double *vals = calloc((size_t)n_vals + 1, sizeof *vals);
    Call *calls = calloc((size_t)n_calls, sizeof *calls);
    for (int i = 0; i < n_calls; i++) {
        char kind;
        Call *c = &calls[i];
        if (fscanf(f, " %c %d %zu", &kind, &c->fmu, &c->n) != 3)
            die("bad call");
        c->get = kind == 'G';
        c->vr = calloc(c->n + 1, sizeof *c->vr);
        c->src = calloc(c->n + 1, sizeof *c->src);
        c->buf = calloc(c->n + 1, sizeof *c->buf);
        for (size_t j = 0; j < c->n; j++) {
            if (fscanf(f, "%u", &c->vr[j]) != 1)
                die("bad value reference");
            if (!c->get && fscanf(f, "%d", &c->src[j]) != 1)
                die("bad source index");
        }
        if (c->get && fscanf(f, "%d", &c->offset) != 1)
            die("bad offset");
    }
    if (fscanf(f, "%lf %lf %ld", &t0, &h, &n_steps) != 3)
        die("bad timing");
    fclose(f);

    for (int i = 0; i < n_fmus; i++) {
        fmi2Component c = fmus[i].c;
        OK(((fmi2SetupExperimentTYPE *)sym(fmus[i].lib, "fmi2SetupExperiment"))(
               c, fmi2False, 0.0, t0, fmi2False, 0.0), "fmi2SetupExperiment");
        OK(((fmi2EnterInitializationModeTYPE *)sym(fmus[i].lib,
                                                    "fmi2EnterInitializationMode"))(c),
           "fmi2EnterInitializationMode");
        for (int s = 0; s < n_starts; s++) {
            if (s_fmu[s] != i)
                continue;
            fmi2ValueReference vr = s_vr[s];
            if (s_type[s] == 'R') {
                fmi2Real v = strtod(s_val[s], NULL);
                OK(fmus[i].setReal(c, &vr, 1, &v), "start value (Real)");
            } else if (s_type[s] == 'I' || s_type[s] == 'B') {
                int v = atoi(s_val[s]);
                if (s_type[s] == 'I')
                    OK(((fmi2SetIntegerTYPE *)sym(fmus[i].lib, "fmi2SetInteger"))(c, &vr, 1,
                                                                                 &v),
                       "start value (Integer)");
                else
                    OK(((fmi2SetBooleanTYPE *)sym(fmus[i].lib, "fmi2SetBoolean"))(c, &vr, 1,
                                                                                 &v),
                       "start value (Boolean)");
            } else {
                fmi2String v = s_val[s];
                OK(((fmi2SetStringTYPE *)sym(fmus[i].lib, "fmi2SetString"))(c, &vr, 1, &v),
                   "start value (String)");
            }
        }
        OK(((fmi2ExitInitializationModeTYPE *)sym(fmus[i].lib,
                                                   "fmi2ExitInitializationMode"))(c),
           "fmi2ExitInitializationMode");
    }

    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (long k = 0; k < n_steps; k++) {
        double t = t0 + (double)k * h;
        for (int i = 0; i < n_calls; i++) {
            Call *c = &calls[i];
            Fmu *u = &fmus[c->fmu];
            if (c->get) {
                OK(u->getReal(u->c, c->vr, c->n, vals + c->offset), "fmi2GetReal");
            } else {
                for (size_t j = 0; j < c->n; j++)
                    c->buf[j] = vals[c->src[j]];
                OK(u->setReal(u->c, c->vr, c->n, c->buf), "fmi2SetReal");
            }
        }
        for (int i = 0; i < n_fmus; i++)
            OK(fmus[i].doStep(fmus[i].c, t, h, fmi2True), "fmi2DoStep");
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    double sec = (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec);
    printf("us_per_step %.6f\ncheck %.17g\n", 1e6 * sec / (double)n_steps, vals[0]);
    for (int i = 0; i < n_fmus; i++) {
        ((fmi2TerminateTYPE *)sym(fmus[i].lib, "fmi2Terminate"))(fmus[i].c);
        ((fmi2FreeInstanceTYPE *)sym(fmus[i].lib, "fmi2FreeInstance"))(fmus[i].c);
    }
    return 0;
}
