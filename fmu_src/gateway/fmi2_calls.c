/*
 * The FMI calls of a running instance: get and set (the cheap ones served from the
 * slave's arrays without Python), FMU states, and fmi2DoStep with its native steps.
 *
 * Fast path. fmi2SetReal of finite Real inputs and fmi2GetReal of fresh values are
 * served from the slave's arrays without entering Python; every other call (a
 * non-finite value, a parameter, stale outputs, state, steps) goes to Python. An input
 * that no output depends on leaves the outputs fresh.
 *
 * Native steps. A slave whose next step runs without Python publishes a step program
 * (cosim/fmu/native.py). fmi2DoStep at the instance's time with a step the program
 * accepts (the slave's own tests, in the same floating-point operations) and rows of its
 * streams filled runs it here, without Python, after program_check.c accepted every
 * field; a malformed program is refused with a warning, once, and the instance goes on
 * in Python; a step the program is not ready for goes to Python, which refills.
 *
 * FMU states are the slave's state objects, owned by the host, and live in this
 * binary until fmi2FreeFMUstate: a handle that is not live (freed, garbage) is
 * refused, and fmusim 0.0.39's fmi2FreeFMUstate with the state itself in place of its
 * address frees that state.
 */
#include "avis.h"

#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

/* One value of a get call's result into out[i]; 0 when it is not of the call's type. */
typedef int convert_fn(PyObject *x, void *out, size_t i);

static int to_real(PyObject *x, void *out, size_t i)
{
    double v = py.PyFloat_AsDouble(x);
    if (py.PyErr_Occurred()) return 0;
    ((fmi2Real *)out)[i] = v;
    return 1;
}

static int to_integer(PyObject *x, void *out, size_t i)
{
    long v = py.PyLong_AsLong(x);
    if (py.PyErr_Occurred() || v < INT_MIN || v > INT_MAX) return 0;
    ((fmi2Integer *)out)[i] = (fmi2Integer)v;
    return 1;
}

static int to_boolean(PyObject *x, void *out, size_t i)
{
    int v = py.PyObject_IsTrue(x);
    if (v < 0) return 0;
    ((fmi2Boolean *)out)[i] = v ? fmi2True : fmi2False;
    return 1;
}

static int to_string(PyObject *x, void *out, size_t i)
{
    const char *v = py.PyUnicode_AsUTF8(x);
    if (v == NULL) return 0;
    ((fmi2String *)out)[i] = v;
    return 1;
}

/* The slave's <method>(vrs), a list of n values, each converted into out: a value of
 * another type is fmi2Error, not a guess. The strings of fmi2GetString stay valid until
 * its next call (the list is kept). */
static fmi2Status get_values(Instance *g, const char *fmi, const char *method,
                             const fmi2ValueReference vr[], size_t n, void *out,
                             convert_fn *convert, const char *expected)
{
    PyObject *r;
    size_t i;
    char msg[256];
    fmi2Status st = fmi2OK;
    ENTER(g, fmi, 1)
    r = call(g, g->slave, method, tuple(1, vr_list(vr, n)), fmi);
    if (r == NULL) LEAVE(g, fmi2Error);
    if ((py_ssize)n != py.PyList_Size(r)) {
        if (py.PyErr_Occurred()) py.PyErr_Clear();
        snprintf(msg, sizeof msg, "%s: the slave returned a wrong number of values", fmi);
        log_error(g, msg);
        DECREF(r);
        LEAVE(g, fmi2Error);
    }
    for (i = 0; i < n && st == fmi2OK; i++)
        if (!convert(py.PyList_GetItem(r, (py_ssize)i), out, i)) {
            if (py.PyErr_Occurred()) py.PyErr_Clear();
            snprintf(msg, sizeof msg, "%s: the value of value reference %u (item %zu) is not "
                     "%s", fmi, (unsigned)vr[i], i, expected);
            log_error(g, msg);
            st = fmi2Error;
        }
    if (convert == to_string) {
        DECREF(g->strings);
        g->strings = r;
    } else {
        DECREF(r);
    }
    LEAVE(g, st);
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       fmi2Real v[])
{
    Instance *g = G;
    size_t i;
    ARRAYS(g, "fmi2GetReal", vr, v, n)
    if (g->values != NULL && !g->pending && g->flags[FLAG_STALE] == 0) {
        for (i = 0; i < n; i++)
            if (vr[i] >= g->n_vr || g->index[vr[i]] < 0 ||
                (unsigned long long)g->index[vr[i]] >= g->n_values)
                break;
        if (i == n) {
            for (i = 0; i < n; i++) v[i] = g->values[g->index[vr[i]]];
            return fmi2OK;
        }
    }
    return get_values(g, "fmi2GetReal", "get_real", vr, n, v, to_real, "a number");
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[])
{
    ARRAYS(G, "fmi2GetInteger", vr, v, n)
    return get_values(G, "fmi2GetInteger", "get_integer", vr, n, v, to_integer,
                      "an fmi2Integer (32 bits)");
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[])
{
    ARRAYS(G, "fmi2GetBoolean", vr, v, n)
    return get_values(G, "fmi2GetBoolean", "get_boolean", vr, n, v, to_boolean, "a Boolean");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[])
{
    ARRAYS(G, "fmi2GetString", vr, v, n)
    return get_values(G, "fmi2GetString", "get_string", vr, n, v, to_string, "a UTF-8 string");
}

/* One value of a set call as a Python object (NULL: it cannot be made). */
typedef PyObject *make_fn(const void *v, size_t i);

static PyObject *from_real(const void *v, size_t i)
{
    return py.PyFloat_FromDouble(((const fmi2Real *)v)[i]);
}

static PyObject *from_integer(const void *v, size_t i)
{
    return py.PyLong_FromLong(((const fmi2Integer *)v)[i]);
}

static PyObject *from_boolean(const void *v, size_t i)
{
    return py.PyBool_FromLong(((const fmi2Boolean *)v)[i] != 0);
}

static PyObject *from_string(const void *v, size_t i)
{
    return py.PyUnicode_FromString(((const fmi2String *)v)[i]);
}

/* The slave's <method>(vrs, values), the values made by ``make``: fmi2Error when the
 * slave refuses them (it logs why), or when one cannot be made (a string that is not
 * UTF-8, named; out of memory). */
static fmi2Status set_values(Instance *g, const char *fmi, const char *method,
                             const fmi2ValueReference vr[], size_t n, const void *v,
                             make_fn *make)
{
    PyObject *l;
    size_t i;
    char msg[256];
    ENTER(g, fmi, 0)
    l = n <= (size_t)LONG_MAX ? py.PyList_New((py_ssize)n) : NULL;
    for (i = 0; l != NULL && i < n; i++) {
        PyObject *x = make(v, i);
        if (x == NULL) {
            if (py.PyErr_Occurred()) py.PyErr_Clear();
            DECREF(l);
            l = NULL;
            if (make == from_string) {
                snprintf(msg, sizeof msg, "%s: value %zu (of value reference %u) is not UTF-8",
                         fmi, i, (unsigned)vr[i]);
                log_error(g, msg);
                LEAVE(g, fmi2Error);
            }
        } else {
            py.PyList_SetItem(l, (py_ssize)i, x);
        }
    }
    /* a NULL list: the call logs that its arguments could not be made */
    LEAVE(g, plain(g, method, tuple(2, vr_list(vr, n), l), fmi) == fmi2Error ? fmi2Error
                                                                              : fmi2OK);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[])
{
    Instance *g = G;
    size_t i;
    ARRAYS(g, "fmi2SetReal", vr, v, n)
    if (g->values != NULL && !g->pending && !g->broken) {
        unsigned char stales = 0;
        for (i = 0; i < n; i++) {    /* Real inputs with finite values only */
            if (vr[i] >= g->n_vr || !(g->fast_in[vr[i]] & FAST_INPUT) || !isfinite(v[i]) ||
                g->index[vr[i]] < 0 || (unsigned long long)g->index[vr[i]] >= g->n_values)
                break;
            stales |= g->fast_in[vr[i]];
        }
        if (i == n) {
            for (i = 0; i < n; i++) g->values[g->index[vr[i]]] = v[i];
            /* outputs that come from the state alone stay fresh */
            if (stales & FAST_STALES) g->flags[FLAG_STALE] = 1;
            return fmi2OK;
        }
    }
    return set_values(g, "fmi2SetReal", "set_real", vr, n, v, from_real);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[])
{
    ARRAYS(G, "fmi2SetInteger", vr, v, n)
    return set_values(G, "fmi2SetInteger", "set_integer", vr, n, v, from_integer);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[])
{
    ARRAYS(G, "fmi2SetBoolean", vr, v, n)
    return set_values(G, "fmi2SetBoolean", "set_boolean", vr, n, v, from_boolean);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[])
{
    size_t i;
    char msg[256];
    ARRAYS(G, "fmi2SetString", vr, v, n)
    for (i = 0; i < n; i++)
        if (v[i] == NULL) {
            snprintf(msg, sizeof msg, "fmi2SetString: value %zu (of value reference %u) is "
                     "NULL; expected a string", i, (unsigned)vr[i]);
            G->worst = fmi2OK;
            log_error(G, msg);
            return fmi2Error;
        }
    return set_values(G, "fmi2SetString", "set_string", vr, n, v, from_string);
}

/* --- FMU states: Python objects of the slave's, live in this binary until freed ---- */

/* A handle that is not a live state of this FMU: fmi2Error, and it is not touched. */
static fmi2Status not_live(Instance *g, const char *fmi)
{
    char msg[320];
    snprintf(msg, sizeof msg, "%s: the state is not a live FMU state of this FMU (freed "
             "already, or not from fmi2GetFMUstate or fmi2DeSerializeFMUstate)", fmi);
    log_error(g, msg);
    return fmi2Error;
}

/* Return the new state r in *s, replacing a live state found there (FMI: the old state is
 * replaced); anything else in *s is not a state of ours and is left alone. */
static fmi2Status hand_out(Instance *g, PyObject *r, fmi2FMUstate *s, const char *fmi)
{
    long old = live_index(*s);
    char msg[256];
    if (!live_add(r)) {
        snprintf(msg, sizeof msg, "%s: out of memory for the state", fmi);
        log_error(g, msg);
        DECREF(r);
        return fmi2Error;
    }
    if (old >= 0) live_release(old);
    *s = (fmi2FMUstate)r;
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    Instance *g = G;
    PyObject *r;
    if (g == NULL) return fmi2Error;
    if (s == NULL) return null_argument(g, "fmi2GetFMUstate", "FMUstate pointer", 0);
    {
        ENTER(g, "fmi2GetFMUstate", 0)
        r = call(g, g->slave, "_get_fmu_state", tuple(0), "fmi2GetFMUstate");
        if (r == NULL) LEAVE(g, fmi2Error);
        LEAVE(g, hand_out(g, r, s, "fmi2GetFMUstate"));
    }
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{
    Instance *g = G;
    fmi2Status st;
    if (g == NULL) return fmi2Error;
    if (s == NULL) return null_argument(g, "fmi2SetFMUstate", "state", 0);
    {
        ENTER(g, "fmi2SetFMUstate", 1)
        if (live_index(s) < 0) LEAVE(g, not_live(g, "fmi2SetFMUstate"));
        py.Py_IncRef((PyObject *)s);               /* the tuple steals one reference */
        st = plain(g, "_set_fmu_state", tuple(1, (PyObject *)s), "fmi2SetFMUstate");
        if (st != fmi2Error) g->broken = 0;     /* a good state heals an exception */
        sync_time(g);                            /* the restored time (or the kept one) */
        LEAVE(g, st == fmi2Error ? fmi2Error : fmi2OK);
    }
}

/* fmusim v0.0.39 passes the state itself, not its address (FMIUtil.c): a live state
 * handle in place of the pointer is freed as the host meant. Only after that test is
 * the argument dereferenced. Never logs through a freed instance. */
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    int gil;
    long i;
    fmi2Status st = fmi2OK;
    const char *msg = NULL;
    if (c == NULL) return fmi2Error;
    if (s == NULL) {
        if (instance_alive(c)) return null_argument(G, "fmi2FreeFMUstate", "FMUstate pointer", 0);
        return fmi2Error;
    }
    if (!py.ready) return fmi2Error;
    gil = py.PyGILState_Ensure();
    if ((i = live_index(s)) >= 0) {
        live_release(i);
        msg = "fmi2FreeFMUstate: given the state itself instead of its address (a host "
              "bug); freed that state";
    } else if (*s != NULL) {
        if ((i = live_index(*s)) >= 0) {
            live_release(i);
            *s = NULL;
        } else {
            st = fmi2Error;
            msg = "fmi2FreeFMUstate: the state is not a live FMU state of this FMU (freed "
                  "already, or not from fmi2GetFMUstate or fmi2DeSerializeFMUstate); it is "
                  "left alone";
        }
    }
    py.PyGILState_Release(gil);
    if (msg != NULL && instance_alive(c))
        host_log(G, st == fmi2OK ? fmi2OK : fmi2Error, st == fmi2OK ? "logAll" :
                 "logStatusError", msg);
    return st;
}

/* The serialised bytes of a live state (a new bytes object), or NULL after logging. */
static PyObject *state_bytes(Instance *g, fmi2FMUstate s, const char *fmi)
{
    if (s == NULL) {
        null_argument(g, fmi, "state", 0);
        return NULL;
    }
    if (live_index(s) < 0) {
        not_live(g, fmi);
        return NULL;
    }
    py.Py_IncRef((PyObject *)s);
    return call(g, g->slave, "_fmu_state_to_bytes", tuple(1, (PyObject *)s), fmi);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    Instance *g = G;
    PyObject *b;
    char *data;
    py_ssize n;
    if (g == NULL) return fmi2Error;
    if (size == NULL) return null_argument(g, "fmi2SerializedFMUstateSize", "size pointer", 0);
    {
        ENTER(g, "fmi2SerializedFMUstateSize", 1)
        b = state_bytes(g, s, "fmi2SerializedFMUstateSize");
        if (b == NULL || py.PyBytes_AsStringAndSize(b, &data, &n) != 0) {
            if (py.PyErr_Occurred()) py.PyErr_Clear();
            DECREF(b);
            LEAVE(g, fmi2Error);
        }
        *size = (size_t)n;
        DECREF(b);
        LEAVE(g, fmi2OK);
    }
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte out[], size_t size)
{
    Instance *g = G;
    PyObject *b;
    char *data;
    py_ssize n;
    char msg[256];
    if (g == NULL) return fmi2Error;
    if (out == NULL && size > 0) return null_argument(g, "fmi2SerializeFMUstate", "buffer", 0);
    {
        ENTER(g, "fmi2SerializeFMUstate", 1)
        b = state_bytes(g, s, "fmi2SerializeFMUstate");
        if (b == NULL || py.PyBytes_AsStringAndSize(b, &data, &n) != 0) {
            if (py.PyErr_Occurred()) py.PyErr_Clear();
            DECREF(b);
            LEAVE(g, fmi2Error);
        }
        if ((size_t)n > size || (n > 0 && out == NULL)) {
            snprintf(msg, sizeof msg, "fmi2SerializeFMUstate: a buffer of %zu bytes is too "
                     "small for the state's %zu bytes", size, (size_t)n);
            log_error(g, msg);
            DECREF(b);
            LEAVE(g, fmi2Error);
        }
        if (n > 0) memcpy(out, data, (size_t)n);
        DECREF(b);
        LEAVE(g, fmi2OK);
    }
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s)
{
    Instance *g = G;
    PyObject *r, *bytes;
    char msg[256];
    if (g == NULL) return fmi2Error;
    if (s == NULL) return null_argument(g, "fmi2DeSerializeFMUstate", "FMUstate pointer", 0);
    if (b == NULL && n > 0) return null_argument(g, "fmi2DeSerializeFMUstate", "byte array", 0);
    {
        ENTER(g, "fmi2DeSerializeFMUstate", 1)
        /* a size no bytes object can have is refused before a byte is read; so is one
         * this process cannot allocate */
        bytes = n <= (size_t)LONG_MAX ? py.PyBytes_FromStringAndSize(b ? (const char *)b : "",
                                                                     (py_ssize)n) : NULL;
        if (bytes == NULL) {
            if (py.PyErr_Occurred()) py.PyErr_Clear();
            snprintf(msg, sizeof msg, "fmi2DeSerializeFMUstate: cannot take %zu bytes of "
                     "state (more than this process can hold)", n);
            log_error(g, msg);
            LEAVE(g, fmi2Error);
        }
        r = call(g, g->slave, "_fmu_state_from_bytes", tuple(1, bytes),
                 "fmi2DeSerializeFMUstate");
        if (r == NULL) LEAVE(g, fmi2Error);
        LEAVE(g, hand_out(g, r, s, "fmi2DeSerializeFMUstate"));
    }
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real du[], fmi2Real dz[])
{
    (void)u; (void)nu; (void)z; (void)nz; (void)du; (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t n, const fmi2Integer order[],
                                       const fmi2Real v[])
{
    (void)vr; (void)n; (void)order; (void)v;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t n, const fmi2Integer order[], fmi2Real v[])
{
    (void)vr; (void)n; (void)order; (void)v;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

/* Run the published program for a step of h from t: 1 when it ran and every output it
 * stored is finite, 2 when it ran and an output is not finite, 0 when it did not run:
 * the program is malformed (the instance runs in Python from now on), or it is not
 * ready for this step (the header does not accept it, or a stream's next row is not
 * filled: Python takes the step and refills). A program stores every output (the slave
 * publishes none that does not), so the outputs are fresh after it; outputs that are
 * not finite leave them stale and withdraw the program, and the caller has Python fail
 * the step, with the message of a step of its own. */
static int run_native(Instance *g, double t, double h)
{
    char why[400], msg[600];
    int finite;
    if (!avis_check_program(g->code, g->n_code, g->n_block, g->n_values, why, sizeof why)) {
        g->native_refused = 1;
        snprintf(msg, sizeof msg, "fmi2DoStep: the slave's native step program is malformed "
                 "(%s); this instance runs every step in Python", why);
        host_log(g, fmi2Warning, "logStatusWarning", msg);
        return 0;
    }
    if (!avis_program_ready(g->code, g->block, t, h)) return 0;
    finite = avis_run_program(g->code, g->block, g->values, h, t + h);
    g->flags[FLAG_STALE] = finite ? 0 : 1;
    if (!finite) g->flags[FLAG_NATIVE] = 0;
    g->flags[FLAG_NATIVE_STEPS]++;
    return finite ? 1 : 2;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    Instance *g = G;
    fmi2Status st;
    int ran = 0;
    (void)noSetPrior;
    /* the published step, at the instance's time (the test of the slave's Python) */
    if (g != NULL && g->values != NULL && !g->pending && !g->broken && !g->native_refused &&
        g->flags[FLAG_NATIVE] == 1 && isfinite(t) && isfinite(h) && h > 0.0) {
        double now = g->block[NATIVE_TIME];
        if (fabs(t - now) <= TIME_RTOL * (fabs(now) > h ? fabs(now) : h)) {
            ran = run_native(g, t, h);
            if (ran == 1) {
                g->last_time = t + h;
                return fmi2OK;
            }
        }
    }
    {
    ENTER(g, "fmi2DoStep", 0)
    if (ran == 2)         /* it ran, and an output is not finite: fail this step */
        st = plain(g, "_native_step_failed", tuple(2, py.PyFloat_FromDouble(t),
                                                   py.PyFloat_FromDouble(h)), "fmi2DoStep");
    else
        st = plain(g, "do_step", tuple(2, py.PyFloat_FromDouble(t), py.PyFloat_FromDouble(h)),
                   "fmi2DoStep");
    st = settle(g, ran == 2 ? fmi2Error : st, errors_);
    if (st == fmi2OK || st == fmi2Warning) g->last_time = t + h;
    py.PyGILState_Release(gil_);
    return st;
    }
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return unsupported(c, "fmi2CancelStep (doStep never runs asynchronously here)");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{
    (void)k; (void)v;
    return c == NULL ? fmi2Error : fmi2Discard;      /* no step is ever pending */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{
    if (c == NULL) return fmi2Error;
    if (v == NULL) return null_argument(G, "fmi2GetRealStatus", "value pointer", 0);
    if (k != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = G->last_time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{
    (void)k; (void)v;
    return c == NULL ? fmi2Error : fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{
    if (c == NULL) return fmi2Error;
    if (v == NULL) return null_argument(G, "fmi2GetBooleanStatus", "value pointer", 0);
    if (k != fmi2Terminated) return fmi2Discard;
    *v = fmi2False;                                    /* the FMU never asks to stop */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{
    (void)k; (void)v;
    return c == NULL ? fmi2Error : fmi2Discard;
}
