/*
 * The Python C API, looked up at run time (the library links no libpython, so one
 * binary serves any Python 3.8+), and what the other units do with it: calls into the
 * slave with its log and its exceptions, the slave's arrays through the buffer
 * protocol, and the registries of live FMU states and instances.
 */
#include "avis.h"

#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

PyApi py;

int load_python_api(char *err, size_t n)
{
    void *h = started_python() != NULL ? started_python() : RTLD_DEFAULT;
    if (py.ready) return 1;
#define PY_LOOKUP(ret, name, params)                                                   \
    py.name = (ret (*) params)dlsym(h, #name);                                        \
    if (py.name == NULL) {                                                            \
        snprintf(err, n, WHO ": the running Python lacks %s", #name);                 \
        return 0;                                                                     \
    }
    PY_API(PY_LOOKUP)
#undef PY_LOOKUP
    py.None = (PyObject *)dlsym(h, "_Py_NoneStruct");
    py.ValueError = (PyObject **)dlsym(h, "PyExc_ValueError");
    if (py.None == NULL || py.ValueError == NULL) {
        snprintf(err, n, WHO ": the running Python lacks _Py_NoneStruct or PyExc_ValueError");
        return 0;
    }
    py.ready = 1;
    return 1;
}

void host_log(Instance *g, fmi2Status status, const char *category, const char *msg)
{
    if ((int)status > g->worst) g->worst = (int)status;
    /* the message is text: never hand it to the host as a format */
    if (g->outer.logger != NULL && (status != fmi2OK || g->host_logging))
        g->outer.logger(g->outer.componentEnvironment, g->name, status, category, "%s",
                        msg ? msg : "");
}

void log_error(Instance *g, const char *msg)
{
    host_log(g, fmi2Error, "logStatusError", msg);
}

/* Hand the slave's queued log messages to the host, and empty the queue. */
void flush_log(Instance *g)
{
    py_ssize i, n;
    if (g->queue == NULL) return;
    n = py.PyList_Size(g->queue);
    for (i = 0; i < n; i++) {
        PyObject *m = py.PyList_GetItem(g->queue, i);     /* borrowed */
        PyObject *msg = m ? py.PyObject_GetAttrString(m, "msg") : NULL;
        PyObject *cat = m ? py.PyObject_GetAttrString(m, "category") : NULL;
        PyObject *st = m ? py.PyObject_GetAttrString(m, "status") : NULL;
        PyObject *text = msg ? py.PyObject_Str(msg) : NULL;
        const char *t = text ? py.PyUnicode_AsUTF8(text) : NULL;
        const char *c = (cat && cat != py.None) ? py.PyUnicode_AsUTF8(cat) : NULL;
        long s = st ? py.PyLong_AsLong(st) : (long)fmi2Error;
        if (s < (long)fmi2OK || s > (long)fmi2Pending) s = (long)fmi2Error;
        if (py.PyErr_Occurred()) py.PyErr_Clear();
        host_log(g, (fmi2Status)s, c ? c : (s >= fmi2Error ? "logStatusError" : "logAll"),
                 t ? t : "(a log message that is not text)");
        DECREF(text);
        DECREF(msg);
        DECREF(cat);
        DECREF(st);
    }
    if (n > 0) py.PyList_SetSlice(g->queue, 0, n, NULL);
    if (py.PyErr_Occurred()) py.PyErr_Clear();
}

/* The pending Python exception as text (a new string object, or NULL): its type, message
 * and traceback; with ``short_values``, a ValueError by its message alone (a bad value,
 * say in baked.json, not a bug). Clears the exception. */
static PyObject *exception_text(int short_values)
{
    PyObject *type = NULL, *value = NULL, *tb = NULL, *mod, *fmt, *args, *lines, *sep, *all;
    all = NULL;
    py.PyErr_Fetch(&type, &value, &tb);
    py.PyErr_NormalizeException(&type, &value, &tb);
    if (short_values && type != NULL && value != NULL &&
        py.PyErr_GivenExceptionMatches(type, *py.ValueError)) {
        all = py.PyObject_Str(value);
    } else if (type != NULL) {
        mod = py.PyImport_ImportModule("traceback");
        fmt = mod ? py.PyObject_GetAttrString(mod, "format_exception") : NULL;
        args = fmt ? py.PyTuple_New(3) : NULL;
        if (args != NULL) {
            py.Py_IncRef(type);
            py.PyTuple_SetItem(args, 0, type);
            py.Py_IncRef(value ? value : py.None);
            py.PyTuple_SetItem(args, 1, value ? value : py.None);
            py.Py_IncRef(tb ? tb : py.None);
            py.PyTuple_SetItem(args, 2, tb ? tb : py.None);
            lines = py.PyObject_CallObject(fmt, args);
            DECREF(args);
            sep = lines ? py.PyUnicode_FromString("") : NULL;
            if (sep != NULL) {
                PyObject *join = py.PyObject_GetAttrString(sep, "join");
                PyObject *a1 = join ? py.PyTuple_New(1) : NULL;
                if (a1 != NULL) {
                    py.Py_IncRef(lines);
                    py.PyTuple_SetItem(a1, 0, lines);
                    all = py.PyObject_CallObject(join, a1);
                }
                DECREF(a1);
                DECREF(join);
            }
            DECREF(sep);
            DECREF(lines);
        }
        DECREF(fmt);
        DECREF(mod);
    }
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    DECREF(type);
    DECREF(value);
    DECREF(tb);
    return all;
}

/* Log the pending Python exception at fmi2Error: "<call>: <what>: <the exception>". */
void log_exception(Instance *g, const char *call, const char *what, int short_values)
{
    PyObject *all = exception_text(short_values);
    const char *text = all ? py.PyUnicode_AsUTF8(all) : NULL;
    char buf[8192];
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    snprintf(buf, sizeof buf, "%s: %s: %s", call, what, text ? text : "(no traceback)");
    log_error(g, buf);
    DECREF(all);
}

#define BROKEN "unexpected Python exception (the instance refuses further calls until " \
               "fmi2Reset)"

/* Call target.<method>(*args) (args: a new tuple, stolen; NULL when building it failed).
 * Returns a new reference, or NULL: after logging the exception and marking the instance
 * broken, or (args NULL) after logging that the arguments could not be built. */
PyObject *call(Instance *g, PyObject *target, const char *method, PyObject *args,
                      const char *fmi)
{
    PyObject *f, *r = NULL;
    char msg[256];
    if (args == NULL) {
        if (py.PyErr_Occurred()) py.PyErr_Clear();
        snprintf(msg, sizeof msg, "%s: out of memory for the arguments of the call", fmi);
        log_error(g, msg);
        return NULL;
    }
    f = py.PyObject_GetAttrString(target, method);
    if (f != NULL) r = py.PyObject_CallObject(f, args);
    DECREF(f);
    DECREF(args);
    flush_log(g);
    if (r == NULL) {
        log_exception(g, fmi, BROKEN, 0);
        g->broken = 1;
        drop_buffers(g);      /* the slave may be half-updated: no fast path either */
    }
    return r;
}

/* A new tuple of the n items (references stolen), or NULL (every item released) when
 * one of them is NULL or the tuple cannot be made. */
PyObject *tuple(int n, ...)
{
    va_list ap;
    int i, ok = 1;
    PyObject *item[8], *t;
    va_start(ap, n);
    for (i = 0; i < n && i < 8; i++) {
        item[i] = va_arg(ap, PyObject *);
        ok &= item[i] != NULL;
    }
    va_end(ap);
    t = ok ? py.PyTuple_New(n) : NULL;
    for (i = 0; i < n && i < 8; i++) {
        if (t != NULL) py.PyTuple_SetItem(t, i, item[i]);  /* steals */
        else DECREF(item[i]);
    }
    return t;
}

PyObject *vr_list(const fmi2ValueReference vr[], size_t n)
{
    PyObject *l = n <= (size_t)LONG_MAX ? py.PyList_New((py_ssize)n) : NULL;
    size_t i;
    for (i = 0; l != NULL && i < n; i++) {
        PyObject *x = py.PyLong_FromUnsignedLong(vr[i]);
        if (x == NULL) {
            DECREF(l);
            return NULL;
        }
        py.PyList_SetItem(l, (py_ssize)i, x);
    }
    return l;
}

/* Live FMU states of this FMU (its binary: every instance of it), so that a state
 * handle can be told from anything else a host passes: a freed state, garbage, or the
 * state itself where its address belongs. Touched under the GIL only. */
static PyObject **live = NULL;
static size_t n_live = 0, cap_live = 0;

long live_index(const void *s)
{
    size_t i;
    if (s == NULL) return -1;
    for (i = 0; i < n_live; i++)
        if ((const void *)live[i] == s) return (long)i;
    return -1;
}

int live_add(PyObject *s)
{
    if (n_live == cap_live) {
        size_t cap = cap_live ? 2 * cap_live : 16;
        PyObject **grown = (PyObject **)realloc(live, cap * sizeof *grown);
        if (grown == NULL) return 0;
        live = grown;
        cap_live = cap;
    }
    live[n_live++] = s;
    return 1;
}

/* Forget live state i and release it. */
void live_release(long i)
{
    PyObject *s = live[i];
    live[i] = live[--n_live];
    DECREF(s);
}

/* Instances alive in this binary, so that a call that gets a freed one (fmi2FreeFMUstate
 * after fmi2FreeInstance, which some hosts do) does not log through it. */
static pthread_mutex_t instances_lock = PTHREAD_MUTEX_INITIALIZER;
static Instance **instances = NULL;
static size_t n_instances = 0, cap_instances = 0;

int instance_add(Instance *g)
{
    int ok = 1;
    pthread_mutex_lock(&instances_lock);
    if (n_instances == cap_instances) {
        size_t cap = cap_instances ? 2 * cap_instances : 16;
        Instance **grown = (Instance **)realloc(instances, cap * sizeof *grown);
        if (grown == NULL) ok = 0;
        else {
            instances = grown;
            cap_instances = cap;
        }
    }
    if (ok) instances[n_instances++] = g;
    pthread_mutex_unlock(&instances_lock);
    return ok;
}

void instance_remove(Instance *g)
{
    size_t i;
    pthread_mutex_lock(&instances_lock);
    for (i = 0; i < n_instances; i++)
        if (instances[i] == g) {
            instances[i] = instances[--n_instances];
            break;
        }
    pthread_mutex_unlock(&instances_lock);
}

int instance_alive(const void *c)
{
    size_t i;
    int alive = 0;
    pthread_mutex_lock(&instances_lock);
    for (i = 0; i < n_instances && !alive; i++) alive = (const void *)instances[i] == c;
    pthread_mutex_unlock(&instances_lock);
    return alive;
}

/* --- the slave's arrays, through the buffer protocol ------------------------------ */

/* Element size and kind of a buffer format ("d", "q", "l", "B", maybe with a byte-order
 * prefix): 1 when it is the kind BUFFER_FORMAT asks for. */
static int format_ok(const py_buffer *v, char want)
{
    const char *f = v->format != NULL ? v->format : "B";
    if (*f == '@' || *f == '=' || *f == '<') f++;
    if (f[0] == '\0' || f[1] != '\0') return 0;
    switch (want) {
    case 'd': return f[0] == 'd' && v->itemsize == 8;
    case 'q': return (f[0] == 'q' || f[0] == 'l') && v->itemsize == 8;  /* int64 on LP64 */
    case 'B': return f[0] == 'B' && v->itemsize == 1;
    default: return 0;
    }
}

/* Release every view the instance holds (the GIL held); the pointers go with them, so
 * nothing here can read an array after its release. */
void drop_buffers(Instance *g)
{
    int i;
    g->values = NULL;
    g->block = NULL;
    g->code = NULL;
    g->index = NULL;
    g->fast_in = NULL;
    g->flags = NULL;
    if (!g->held) return;
    for (i = 0; i < N_BUFFERS; i++)
        if (g->view[i].obj != NULL) py.PyBuffer_Release(&g->view[i]);
    memset(g->view, 0, sizeof g->view);
    g->held = 0;
}

/* Take the slave's arrays (a tuple in the order of BUFFERS, cosim/fmu/abi.py): a
 * C-contiguous one-dimensional view of each, writable where the binary writes. Views
 * hold a reference to their array and forbid resizing it, so the memory stays where it
 * is until drop_buffers. Anything unexpected is a warning and no fast path. */
void take_buffers(Instance *g, PyObject *arrays)
{
    char msg[512];
    int i, ok = py.PyTuple_Size(arrays) == N_BUFFERS;
    size_t n[N_BUFFERS] = {0};
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    drop_buffers(g);
    g->held = 1;
    for (i = 0; ok && i < N_BUFFERS; i++) {
        PyObject *a = py.PyTuple_GetItem(arrays, i);
        int flags = PYBUF_C_CONTIGUOUS | PYBUF_FORMAT | (BUFFER_WRITABLE[i] ? PYBUF_WRITABLE : 0);
        if (a == NULL || py.PyObject_GetBuffer(a, &g->view[i], flags) != 0) {
            memset(&g->view[i], 0, sizeof g->view[i]);
            ok = 0;
        } else {
            ok = g->view[i].ndim == 1 && format_ok(&g->view[i], BUFFER_FORMAT[i]);
            n[i] = ok ? (size_t)(g->view[i].len / g->view[i].itemsize) : 0;
        }
    }
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    ok = ok && n[BUFFER_FAST_IN] == n[BUFFER_INDEX] && n[BUFFER_INDEX] > 0 &&
         n[BUFFER_FLAGS] >= N_FLAGS && n[BUFFER_BLOCK] >= NATIVE_HEADER &&
         n[BUFFER_CODE] >= CODE_HEADER;
    if (!ok) {
        snprintf(msg, sizeof msg, "fmi2Instantiate: the slave's arrays are not %d "
                 "one-dimensional contiguous arrays of the formats of the contract %s; the "
                 "fast path is off (every call goes to Python)", N_BUFFERS, AVIS_ABI);
        host_log(g, fmi2Warning, "logStatusWarning", msg);
        drop_buffers(g);
        return;
    }
    g->n_values = n[BUFFER_VALUES];
    g->index = (const long long *)g->view[BUFFER_INDEX].buf;
    g->fast_in = (const unsigned char *)g->view[BUFFER_FAST_IN].buf;
    g->n_vr = n[BUFFER_INDEX];
    g->flags = (long long *)g->view[BUFFER_FLAGS].buf;
    g->block = (double *)g->view[BUFFER_BLOCK].buf;
    g->n_block = n[BUFFER_BLOCK];
    g->code = (const long long *)g->view[BUFFER_CODE].buf;
    g->n_code = n[BUFFER_CODE];
    g->values = (double *)g->view[BUFFER_VALUES].buf;
    g->flags[FLAG_READER] = 1;         /* programs published from now on have a reader */
}
