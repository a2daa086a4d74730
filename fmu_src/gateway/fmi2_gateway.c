/*
 * FMI 2.0 status gateway for pythonfmu FMUs.
 *
 * pythonfmu's binary can only return fmi2OK, fmi2Discard (doStep returned
 * False) or fmi2Fatal (a Python exception, after which the instance is
 * dropped). The slaves of this project never raise on bad input: they log
 * the problem at fmi2Error and refuse it. This library sits in front of the
 * pythonfmu binary (loaded from <modelIdentifier>_pythonfmu.so beside it),
 * forwards every call, watches the log messages of the call, and returns
 * fmi2Error when the call logged an error.
 *
 * Fast path. A slave of this project publishes, in the String variable with
 * value reference 0, the addresses of its value array, its value-reference to
 * index map, its mask of Real inputs and its "outputs stale" flag. The gateway
 * then serves fmi2SetReal of finite Real inputs and fmi2GetReal of values that
 * are fresh straight from that memory, without entering Python; every other
 * call (a non-finite value, a parameter, stale outputs, state, steps) goes to
 * pythonfmu as before. The addresses are read again after fmi2Reset, which
 * replaces the Python object.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions outer;  /* the host's callbacks */
    fmi2CallbackFunctions mine;   /* handed to pythonfmu: our logger, env = this */
    int worst;                    /* worst status logged during the current call */
    /* fast path: the slave's memory (NULL when the slave did not publish it) */
    double *values;
    const long long *index;       /* value reference -> index in values, or -1 */
    const unsigned char *fast_in; /* value reference -> 1 for a Real input */
    size_t n_vr;
    long long *flags;             /* [0] != 0: outputs stale; [1]: errors so far */
    int pending;                  /* an error logged outside a call (during the handshake) */
    int dead;                     /* pythonfmu returned fmi2Fatal: it dropped the instance */
    int host_logging;             /* the host's loggingOn: forward OK-level messages */
} Gateway;

#define INNER_FUNCTIONS(X) \
    X(fmi2SetDebugLogging) X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment) \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) \
    X(fmi2Reset) X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) \
    X(fmi2SetReal) X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString) \
    X(fmi2GetFMUstate) X(fmi2SetFMUstate) X(fmi2FreeFMUstate) \
    X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate) \
    X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives) \
    X(fmi2GetRealOutputDerivatives) X(fmi2DoStep) X(fmi2CancelStep) X(fmi2GetStatus) \
    X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) X(fmi2GetBooleanStatus) \
    X(fmi2GetStringStatus)

static struct {
#define DECLARE(name) name##TYPE *name;
    INNER_FUNCTIONS(DECLARE)
#undef DECLARE
} inner;

static void *inner_lib = NULL;
static int live_instances = 0;
static pthread_mutex_t lib_lock = PTHREAD_MUTEX_INITIALIZER;

/* Unload pythonfmu's library with the last instance, as a host that loaded it
 * directly would: left loaded, its destructor would run at process exit, while
 * the Python interpreter is being torn down. */
static void unload_inner(void)
{
    if (inner_lib != NULL) {
        dlclose(inner_lib);
        inner_lib = NULL;
        memset(&inner, 0, sizeof inner);
    }
}

static int load_inner(char *err, size_t n)
{
    Dl_info info;
    char path[4096];
    char *dot;
    if (inner_lib != NULL) return 1;
    if (!dladdr((void *)&load_inner, &info) || info.dli_fname == NULL) {
        snprintf(err, n, "fmi2 gateway: cannot locate its own library");
        return 0;
    }
    snprintf(path, sizeof path, "%s", info.dli_fname);
    dot = strrchr(path, '.');
    if (dot == NULL || (size_t)(dot - path) + 20 > sizeof path) {
        snprintf(err, n, "fmi2 gateway: unexpected library name %s", path);
        return 0;
    }
    strcpy(dot, "_pythonfmu.so");
    inner_lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (inner_lib == NULL) {
        snprintf(err, n, "fmi2 gateway: cannot load %s: %s", path, dlerror());
        return 0;
    }
#define LOOKUP(name) inner.name = (name##TYPE *)dlsym(inner_lib, #name);
    INNER_FUNCTIONS(LOOKUP)
#undef LOOKUP
    if (inner.fmi2Instantiate == NULL || inner.fmi2DoStep == NULL) {
        snprintf(err, n, "fmi2 gateway: %s lacks the FMI 2.0 functions", path);
        dlclose(inner_lib);
        inner_lib = NULL;
        return 0;
    }
    return 1;
}

static void gateway_logger(fmi2ComponentEnvironment env, fmi2String instanceName,
                           fmi2Status status, fmi2String category, fmi2String message, ...)
{
    /* pythonfmu hands over the message text as is: never use it as a format */
    Gateway *g = (Gateway *)env;
    if ((int)status > g->worst) g->worst = (int)status;
    if (g->outer.logger != NULL && (status != fmi2OK || g->host_logging))
        g->outer.logger(g->outer.componentEnvironment, instanceName, status, category,
                        "%s", message ? message : "");
}

/* Status of a forwarded call: fmi2Error when the slave refused something during it
 * (its error counter moved, or it logged an error), fmi2Fatal kills the instance. */
static fmi2Status settle(Gateway *g, fmi2Status s, long long errors_before)
{
    if (s == fmi2Fatal) {
        g->dead = 1;
        g->values = NULL;        /* pythonfmu released the Python object and its memory */
        return s;
    }
    if (g->pending) {            /* e.g. bad baked values, logged while instantiating */
        g->pending = 0;
        return fmi2Error;
    }
    if (s != fmi2Error && g->worst >= (int)fmi2Error) return fmi2Error;
    if (s != fmi2Error && g->values != NULL && g->flags[1] != errors_before) return fmi2Error;
    return s;
}

static void handshake(Gateway *g)
{
    fmi2ValueReference vr = 0;
    fmi2String text = NULL;
    void *values, *index, *fast_in, *flags;
    size_t n;
    fmi2Status st;
    g->values = NULL;
    if (inner.fmi2GetString == NULL) return;
    g->worst = fmi2OK;
    st = inner.fmi2GetString(g->inner, &vr, 1, &text);
    /* messages queued by the slave's constructor come out here: keep their status */
    if (g->worst >= (int)fmi2Error) g->pending = 1;
    if (st == fmi2Fatal) g->dead = 1;
    if (st != fmi2OK || text == NULL) return;
    if (sscanf(text, "%p %p %p %zu %p", &values, &index, &fast_in, &n, &flags) != 5) return;
    if (values == NULL || index == NULL || fast_in == NULL || flags == NULL || n == 0) return;
    g->index = (const long long *)index;
    g->fast_in = (const unsigned char *)fast_in;
    g->n_vr = n;
    g->flags = (long long *)flags;
    g->values = (double *)values;
    if (g->flags[1] != 0) g->pending = 1;   /* the constructor refused its baked values */
}

#define G ((Gateway *)c)
#define ERRORS(g) ((g)->values != NULL ? (g)->flags[1] : 0)
#define FORWARD_CALL(name, call)                                        \
    do {                                                                \
        fmi2Status gw_status_;                                          \
        long long gw_errors_;                                           \
        if (G->dead) return fmi2Fatal;                                  \
        if (inner.name == NULL) return fmi2Error;                       \
        G->worst = fmi2OK;                                              \
        gw_errors_ = ERRORS(G);                                         \
        gw_status_ = (call);                                            \
        return settle(G, gw_status_, gw_errors_);                       \
    } while (0)
#define FORWARD(name, ...) FORWARD_CALL(name, inner.name(G->inner, __VA_ARGS__))
#define FORWARD0(name) FORWARD_CALL(name, inner.name(G->inner))

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    char err[4400];
    Gateway *g;
    if (functions == NULL) return NULL;
    pthread_mutex_lock(&lib_lock);
    if (!load_inner(err, sizeof err)) {
        pthread_mutex_unlock(&lib_lock);
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Fatal,
                              "logStatusFatal", "%s", err);
        return NULL;
    }
    live_instances++;              /* reserve: the library stays loaded meanwhile */
    pthread_mutex_unlock(&lib_lock);
    g = (Gateway *)calloc(1, sizeof *g);
    if (g != NULL) {
        g->outer = *functions;
        g->mine = *functions;
        g->mine.logger = gateway_logger;
        g->mine.componentEnvironment = g;
        g->host_logging = loggingOn == fmi2True;
        /* pythonfmu always logs to us; we forward by the host's setting (errors always) */
        g->inner = inner.fmi2Instantiate(instanceName, fmuType, guid, resources, &g->mine,
                                         visible, fmi2True);
    }
    if (g == NULL || g->inner == NULL) {
        free(g);
        pthread_mutex_lock(&lib_lock);
        if (--live_instances == 0) unload_inner();
        pthread_mutex_unlock(&lib_lock);
        return NULL;
    }
    handshake(g);
    return g;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (c == NULL) return;
    if (inner.fmi2FreeInstance) inner.fmi2FreeInstance(G->inner);
    free(G);
    pthread_mutex_lock(&lib_lock);
    if (--live_instances == 0) unload_inner();
    pthread_mutex_unlock(&lib_lock);
}

/* The host's switch applies to what the gateway forwards; pythonfmu keeps logging to
 * the gateway, which needs every message to set the status of a call. */
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                               const fmi2String categories[])
{
    (void)n;
    (void)categories;
    if (G->dead) return fmi2Fatal;
    G->host_logging = on == fmi2True;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{ FORWARD(fmi2SetupExperiment, toleranceDefined, tolerance, startTime, stopTimeDefined,
          stopTime); }

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{ FORWARD0(fmi2EnterInitializationMode); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{ FORWARD0(fmi2ExitInitializationMode); }
fmi2Status fmi2Terminate(fmi2Component c) { FORWARD0(fmi2Terminate); }
fmi2Status fmi2Reset(fmi2Component c)
{
    fmi2Status st;
    if (G->dead) return fmi2Fatal;
    if (inner.fmi2Reset == NULL) return fmi2Error;
    G->values = NULL;               /* the Python object and its memory are replaced */
    G->worst = fmi2OK;
    st = settle(G, inner.fmi2Reset(G->inner), 0);
    if (st == fmi2OK) handshake(G);
    return st;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       fmi2Real v[])
{
    Gateway *g = G;
    if (g->values != NULL && !g->pending && g->flags[0] == 0) {
        size_t i;
        for (i = 0; i < n; i++)
            if (vr[i] >= g->n_vr || g->index[vr[i]] < 0) break;
        if (i == n) {
            for (i = 0; i < n; i++) v[i] = g->values[g->index[vr[i]]];
            return fmi2OK;
        }
    }
    FORWARD(fmi2GetReal, vr, n, v);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[]) { FORWARD(fmi2GetInteger, vr, n, v); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[]) { FORWARD(fmi2GetBoolean, vr, n, v); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[]) { FORWARD(fmi2GetString, vr, n, v); }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[])
{
    Gateway *g = G;
    if (g->values != NULL && !g->pending) {
        size_t i;
        for (i = 0; i < n; i++)      /* Real inputs with finite values only */
            if (vr[i] >= g->n_vr || !g->fast_in[vr[i]] || !isfinite(v[i])) break;
        if (i == n) {
            for (i = 0; i < n; i++) g->values[g->index[vr[i]]] = v[i];
            g->flags[0] = 1;
            return fmi2OK;
        }
    }
    FORWARD(fmi2SetReal, vr, n, v);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[]) { FORWARD(fmi2SetInteger, vr, n, v); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[]) { FORWARD(fmi2SetBoolean, vr, n, v); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[]) { FORWARD(fmi2SetString, vr, n, v); }

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{ FORWARD(fmi2GetFMUstate, s); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{ FORWARD(fmi2SetFMUstate, s); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{ FORWARD(fmi2FreeFMUstate, s); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{ FORWARD(fmi2SerializedFMUstateSize, s, size); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{ FORWARD(fmi2SerializeFMUstate, s, b, n); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s)
{ FORWARD(fmi2DeSerializeFMUstate, b, n, s); }

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real du[], fmi2Real dz[])
{ FORWARD(fmi2GetDirectionalDerivative, u, nu, z, nz, du, dz); }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t n, const fmi2Integer order[],
                                       const fmi2Real v[])
{ FORWARD(fmi2SetRealInputDerivatives, vr, n, order, v); }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t n, const fmi2Integer order[], fmi2Real v[])
{ FORWARD(fmi2GetRealOutputDerivatives, vr, n, order, v); }

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{ FORWARD(fmi2DoStep, t, h, noSetPrior); }
fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD0(fmi2CancelStep); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{ FORWARD(fmi2GetStatus, k, v); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{ FORWARD(fmi2GetRealStatus, k, v); }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{ FORWARD(fmi2GetIntegerStatus, k, v); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{ FORWARD(fmi2GetBooleanStatus, k, v); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{ FORWARD(fmi2GetStringStatus, k, v); }
