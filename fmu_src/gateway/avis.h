/*
 * The FMUs' binary ("avis binary"): what its units share. The units are
 *
 *   python_start.c   starting a Python in a host that runs none
 *   python_calls.c   the Python C API, looked up at run time; calls into the slave, its
 *                    log, its buffers; the live FMU states and instances
 *   program_check.c  the step-program checker (the rules of cosim/fmu/native.py)
 *   program_run.c    the step-program interpreter
 *   fmi2_instance.c  instantiation, reset, the call sequence
 *   fmi2_calls.c     get/set, FMU states, doStep
 *
 * avis_abi.h, the contract with the slaves (flags, header slots, opcodes and the
 * operand rules), is generated from cosim/fmu/abi.py by the build. The library is
 * compiled with -fvisibility=hidden: it exports the fmi2 functions alone.
 */
#ifndef AVIS_H
#define AVIS_H

#define _GNU_SOURCE
#include <stddef.h>
#include "fmi2Functions.h"
#include "avis_abi.h"
#include "avis_program.h"

/* Every message of this library names it "avis binary" (the FMU's binary). */
#define WHO "avis binary"

/* --- the Python C API (python_calls.c) ------------------------------------------- */

typedef struct PyObj PyObject;        /* opaque: only ever handled by pointer */
typedef long py_ssize;                /* Py_ssize_t on linux64 */

/* Py_buffer, the same in every Python since 3.3 (PEP 3118) */
typedef struct {
    void *buf;
    PyObject *obj;
    py_ssize len;
    py_ssize itemsize;
    int readonly;
    int ndim;
    char *format;
    py_ssize *shape;
    py_ssize *strides;
    py_ssize *suboffsets;
    void *internal;
} py_buffer;
#define PYBUF_WRITABLE 0x0001
#define PYBUF_FORMAT 0x0004
#define PYBUF_C_CONTIGUOUS 0x0038

#define PY_API(X) \
    X(int, PyGILState_Ensure, (void)) \
    X(void, PyGILState_Release, (int)) \
    X(PyObject *, PyImport_ImportModule, (const char *)) \
    X(PyObject *, PyObject_GetAttrString, (PyObject *, const char *)) \
    X(PyObject *, PyObject_Call, (PyObject *, PyObject *, PyObject *)) \
    X(PyObject *, PyObject_CallObject, (PyObject *, PyObject *)) \
    X(PyObject *, PyObject_Str, (PyObject *)) \
    X(int, PyObject_IsTrue, (PyObject *)) \
    X(int, PyObject_GetBuffer, (PyObject *, py_buffer *, int)) \
    X(void, PyBuffer_Release, (py_buffer *)) \
    X(void, Py_IncRef, (PyObject *)) \
    X(void, Py_DecRef, (PyObject *)) \
    X(PyObject *, PyFloat_FromDouble, (double)) \
    X(double, PyFloat_AsDouble, (PyObject *)) \
    X(PyObject *, PyLong_FromLong, (long)) \
    X(PyObject *, PyLong_FromUnsignedLong, (unsigned long)) \
    X(long, PyLong_AsLong, (PyObject *)) \
    X(PyObject *, PyBool_FromLong, (long)) \
    X(PyObject *, PyUnicode_FromString, (const char *)) \
    X(const char *, PyUnicode_AsUTF8, (PyObject *)) \
    X(PyObject *, PyBytes_FromStringAndSize, (const char *, py_ssize)) \
    X(int, PyBytes_AsStringAndSize, (PyObject *, char **, py_ssize *)) \
    X(PyObject *, PyList_New, (py_ssize)) \
    X(int, PyList_SetItem, (PyObject *, py_ssize, PyObject *)) \
    X(PyObject *, PyList_GetItem, (PyObject *, py_ssize)) \
    X(py_ssize, PyList_Size, (PyObject *)) \
    X(int, PyList_SetSlice, (PyObject *, py_ssize, py_ssize, PyObject *)) \
    X(int, PyList_Insert, (PyObject *, py_ssize, PyObject *)) \
    X(PyObject *, PyTuple_New, (py_ssize)) \
    X(int, PyTuple_SetItem, (PyObject *, py_ssize, PyObject *)) \
    X(PyObject *, PyTuple_GetItem, (PyObject *, py_ssize)) \
    X(py_ssize, PyTuple_Size, (PyObject *)) \
    X(PyObject *, PyDict_New, (void)) \
    X(int, PyDict_SetItemString, (PyObject *, const char *, PyObject *)) \
    X(int, PySequence_Contains, (PyObject *, PyObject *)) \
    X(PyObject *, PyErr_Occurred, (void)) \
    X(int, PyErr_GivenExceptionMatches, (PyObject *, PyObject *)) \
    X(void, PyErr_Fetch, (PyObject **, PyObject **, PyObject **)) \
    X(void, PyErr_NormalizeException, (PyObject **, PyObject **, PyObject **)) \
    X(void, PyErr_Clear, (void))

typedef struct {
#define PY_DECLARE(ret, name, params) ret (*name) params;
    PY_API(PY_DECLARE)
#undef PY_DECLARE
    PyObject *None;
    PyObject **ValueError;            /* &PyExc_ValueError */
    int ready;
} PyApi;
extern PyApi py;

#define DECREF(o) do { if ((o) != NULL) py.Py_DecRef(o); } while (0)

/* --- an instance ------------------------------------------------------------------ */

typedef struct {
    fmi2CallbackFunctions outer;  /* the host's callbacks */
    char *name;
    char *resources;              /* the resources folder, decoded */
    PyObject *cls;                /* the slave class */
    PyObject *slave;              /* the slave object, or NULL */
    PyObject *queue;              /* its log queue (a list) */
    PyObject *strings;            /* the last fmi2GetString result, kept alive */
    int visible;
    int worst;                    /* worst status logged during the current call */
    int broken;                   /* an unexpected Python exception: refuse all but reads */
    int host_logging;             /* the host's loggingOn: forward OK-level messages */
    int pending;                  /* an error logged outside a call (by the constructor) */
    double last_time;             /* end of the last successful step */
    /* The slave's arrays, held through the buffer protocol (BUFFER_* of avis_abi.h): the
     * views pin them (the slave cannot free or resize them) and give their sizes. All
     * NULL when the slave did not hand them over, or after they were released. */
    py_buffer view[N_BUFFERS];
    int held;                     /* the views are held (release them with the GIL) */
    double *values;
    size_t n_values;
    const long long *index;       /* value reference -> index in values, or -1 */
    const unsigned char *fast_in; /* value reference -> FAST_* bits */
    size_t n_vr;
    long long *flags;             /* FLAG_* slots */
    double *block;                /* the native block: header, state, step maps */
    size_t n_block;
    const long long *code;        /* the code array of the published program */
    size_t n_code;
    int native_refused;           /* a malformed program was seen: Python from now on */
} Instance;

/* python_start.c */
int ensure_python(const char *resources, char *err, size_t n, char *note, size_t nn);
void *started_python(void);
void read_first_line(const char *file, char *out, size_t n);

/* python_calls.c */
int load_python_api(char *err, size_t n);
void host_log(Instance *g, fmi2Status status, const char *category, const char *msg);
void log_error(Instance *g, const char *msg);
void flush_log(Instance *g);
void log_exception(Instance *g, const char *call, const char *what, int short_values);
PyObject *call(Instance *g, PyObject *target, const char *method, PyObject *args,
               const char *fmi);
PyObject *tuple(int n, ...);
PyObject *vr_list(const fmi2ValueReference vr[], size_t n);
void take_buffers(Instance *g, PyObject *arrays);
void drop_buffers(Instance *g);
long live_index(const void *s);
int live_add(PyObject *s);
void live_release(long i);
int instance_add(Instance *g);
void instance_remove(Instance *g);
int instance_alive(const void *c);

/* fmi2_instance.c: the call's frame */
fmi2Status settle(Instance *g, fmi2Status s, long long errors_before);
fmi2Status null_argument(Instance *g, const char *fmi, const char *what, size_t n);
fmi2Status plain(Instance *g, const char *method, PyObject *args, const char *fmi);
fmi2Status unsupported(fmi2Component c, const char *what);
fmi2Status refused_call(Instance *g, const char *fmi, int broken);
void sync_time(Instance *g);

#define G ((Instance *)c)
#define ERRORS(g) ((g)->values != NULL ? (g)->flags[FLAG_ERRORS] : 0)

/* Enter a call: the GIL, a clean status; refuse a broken instance (except reads). */
#define ENTER(g, fmi, allow_broken)                                                  \
    int gil_;                                                                         \
    long long errors_;                                                                \
    if ((g) == NULL) return fmi2Error;                                                \
    if ((g)->slave == NULL) return refused_call((g), (fmi), 0);                       \
    gil_ = py.PyGILState_Ensure();                                                    \
    (g)->worst = fmi2OK;                                                              \
    errors_ = ERRORS(g);                                                              \
    if ((g)->broken && !(allow_broken)) {                                             \
        py.PyGILState_Release(gil_);                                                  \
        return refused_call((g), (fmi), 1);                                           \
    }
#define LEAVE(g, status)                                                              \
    do {                                                                              \
        fmi2Status st_ = settle((g), (status), errors_);                              \
        py.PyGILState_Release(gil_);                                                  \
        return st_;                                                                   \
    } while (0)

/* vr[] and value[] of a get or set call of n values: fmi2Error unless both are there. */
#define ARRAYS(g, fmi, vr, v, n)                                                     \
    if ((g) == NULL) return fmi2Error;                                                \
    if ((n) > 0 && (vr) == NULL) return null_argument((g), fmi, "value-reference array", (n)); \
    if ((n) > 0 && (v) == NULL) return null_argument((g), fmi, "value array", (n));

#endif
