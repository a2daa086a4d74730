/*
 * The FMU's instances: fmi2Instantiate (its arguments checked: co-simulation, this FMU's
 * resources folder, its GUID), the slave created and handing its arrays over, the FMI
 * call sequence and fmi2Reset, and the frame of every call (its status).
 *
 * Status. The slaves never raise on bad input: they log the problem at fmi2Error,
 * count it in their error counter and refuse it. A call returns the worst status its
 * messages carry, fmi2Error when the counter moved, fmi2Discard when do_step returned
 * False. An unexpected Python exception is logged with its traceback and gives
 * fmi2Error; the instance then refuses everything but reads, fmi2Reset and
 * fmi2FreeInstance. Nothing here returns fmi2Fatal for a Python problem.
 */
#include "avis.h"

#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

static int hexval(char ch)
{
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* The folder of a file: URI (file:///dir, file://localhost/dir, file:/dir), decoded. */
static int uri_to_dir(const char *uri, char *out, size_t n)
{
    const char *p = uri;
    size_t k = 0;
    struct stat st;
    if (p == NULL) return 0;
    if (strncmp(p, "file://localhost/", 17) == 0) p += 16;
    else if (strncmp(p, "file://", 7) == 0) p += 7;
    else if (strncmp(p, "file:", 5) == 0) p += 5;
    else return 0;
    if (*p != '/') return 0;
    for (; *p && k + 1 < n; p++) {
        if (*p == '%' && hexval(p[1]) >= 0 && hexval(p[2]) >= 0) {
            out[k++] = (char)(hexval(p[1]) * 16 + hexval(p[2]));
            p += 2;
        } else {
            out[k++] = *p;
        }
    }
    if (*p != '\0') return 0;                 /* did not fit */
    out[k] = '\0';
    while (k > 1 && out[k - 1] == '/') out[--k] = '\0';
    return stat(out, &st) == 0 && S_ISDIR(st.st_mode);
}

/* The FMU's GUID: resources/guid.txt (baked by the build), else the guid attribute of
 * ../modelDescription.xml; "" if neither can be read. */
static void fmu_guid(const char *resources, char *out, size_t n)
{
    char file[4200], buf[8192];
    FILE *f;
    size_t got;
    char *a, *b;
    out[0] = '\0';
    snprintf(file, sizeof file, "%s/guid.txt", resources);
    read_first_line(file, out, n);
    if (out[0] != '\0') return;
    snprintf(file, sizeof file, "%s/../modelDescription.xml", resources);
    f = fopen(file, "r");
    if (f == NULL) return;
    got = fread(buf, 1, sizeof buf - 1, f);
    fclose(f);
    buf[got] = '\0';
    a = strstr(buf, " guid=\"");
    if (a == NULL) return;
    a += 7;
    b = strchr(a, '"');
    if (b == NULL || (size_t)(b - a) >= n) return;
    memcpy(out, a, (size_t)(b - a));
    out[b - a] = '\0';
}

/* --- the slave and its arrays ------------------------------------------------ */

/* The slave hands over its arrays: _gateway_buffers(AVIS_ABI) returns them (in the order
 * of BUFFERS), or None when its contract is not this binary's (it says so, as a warning).
 * The binary then serves fmi2SetReal of finite Real inputs and fmi2GetReal of fresh
 * values from that memory without entering Python, and runs published step programs. */
static void handshake(Instance *g)
{
    PyObject *r, *abi, *m = py.PyObject_GetAttrString(g->slave, "_gateway_buffers");
    g->native_refused = 0;
    if (g->worst >= (int)fmi2Error) g->pending = 1;  /* the constructor's messages */
    if (m == NULL) {                 /* a slave without the fast path: Python for all */
        py.PyErr_Clear();
        return;
    }
    DECREF(m);
    abi = py.PyUnicode_FromString(AVIS_ABI);
    r = call(g, g->slave, "_gateway_buffers", tuple(1, abi), "fmi2Instantiate");
    if (r == NULL) return;
    if (r != py.None) take_buffers(g, r);
    DECREF(r);
    /* the constructor refused its baked values */
    if (g->values != NULL && g->flags[FLAG_ERRORS] != 0) g->pending = 1;
}

/* Create the slave object (again, for fmi2Reset); ``fmi`` names the call. A slave that
 * cannot be created is logged by its message (a ValueError: a bad baked value) or its
 * traceback, with what it means for the instance. */
static int create_slave(Instance *g, const char *fmi)
{
    PyObject *kwargs = py.PyDict_New(), *empty = py.PyTuple_New(0), *v;
    int instantiate = strcmp(fmi, "fmi2Instantiate") == 0;
    /* the slave's memory goes with it: no view of it outlives it */
    drop_buffers(g);
    DECREF(g->slave);
    DECREF(g->queue);
    g->slave = g->queue = NULL;
    g->broken = g->pending = 0;
    if (kwargs != NULL && empty != NULL) {
        v = py.PyUnicode_FromString(g->name);
        if (v != NULL) py.PyDict_SetItemString(kwargs, "instance_name", v);
        DECREF(v);
        v = py.PyUnicode_FromString(g->resources);
        if (v != NULL) py.PyDict_SetItemString(kwargs, "resources", v);
        DECREF(v);
        v = py.PyBool_FromLong(g->visible);
        if (v != NULL) py.PyDict_SetItemString(kwargs, "visible", v);
        DECREF(v);
        g->slave = py.PyObject_Call(g->cls, empty, kwargs);
    }
    DECREF(empty);
    DECREF(kwargs);
    if (g->slave == NULL) {
        log_exception(g, fmi, instantiate ? "no instance was created, since the FMU's slave "
                      "could not be created" : "the FMU's slave could not be created again, "
                      "so the instance refuses every call but fmi2Reset and fmi2FreeInstance",
                      1);
        return 0;
    }
    g->queue = call(g, g->slave, "_get_log_queue", tuple(0), fmi);
    if (g->queue == NULL) return 0;
    flush_log(g);
    handshake(g);
    return !g->broken;
}

/* fmi2Reset without a new slave: the slave restores its state after construction in the
 * arrays this binary holds (_reset_in_place), 5 ms cheaper than creating it again. 0 (and
 * nothing changed) when it cannot: no slave, no arrays held, a broken instance, a slave
 * without the method or without the state it keeps; the caller then creates it again. */
static int reset_in_place(Instance *g)
{
    PyObject *m, *r;
    int ok;
    if (g->slave == NULL || g->broken || g->values == NULL) return 0;
    m = py.PyObject_GetAttrString(g->slave, "_reset_in_place");
    if (m == NULL) {
        py.PyErr_Clear();
        return 0;
    }
    DECREF(m);
    r = call(g, g->slave, "_reset_in_place", tuple(0), "fmi2Reset");
    ok = r != NULL && py.PyObject_IsTrue(r) == 1;
    DECREF(r);
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    if (!ok) return 0;
    /* as a fresh slave: the constructor's refusals (baked values) fail the call */
    g->pending = g->flags[FLAG_ERRORS] != 0;
    g->native_refused = 0;
    return 1;
}

/* The slave class: module resources/slavemodule.txt, class named like this library. */
static PyObject *find_class(Instance *g, char *err, size_t n)
{
    char file[4200], module[256], id[256];
    Dl_info info;
    const char *base;
    char *dot;
    PyObject *sys, *path, *dir, *mod, *cls;
    snprintf(file, sizeof file, "%s/slavemodule.txt", g->resources);
    read_first_line(file, module, sizeof module);
    if (!dladdr((void *)&find_class, &info) || info.dli_fname == NULL) {
        snprintf(err, n, WHO ": cannot locate its own library");
        return NULL;
    }
    base = strrchr(info.dli_fname, '/');
    snprintf(id, sizeof id, "%s", base ? base + 1 : info.dli_fname);
    dot = strrchr(id, '.');
    if (dot) *dot = '\0';
    /* the slave's modules come from the resources folder, entered once per process */
    sys = py.PyImport_ImportModule("sys");
    path = sys ? py.PyObject_GetAttrString(sys, "path") : NULL;
    dir = py.PyUnicode_FromString(g->resources);
    if (path != NULL && dir != NULL && py.PySequence_Contains(path, dir) == 0)
        py.PyList_Insert(path, 0, dir);
    DECREF(dir);
    DECREF(path);
    DECREF(sys);
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    mod = module[0] ? py.PyImport_ImportModule(module) : NULL;
    cls = mod ? py.PyObject_GetAttrString(mod, id) : NULL;
    DECREF(mod);
    if (cls == NULL) {
        if (py.PyErr_Occurred())
            log_exception(g, "fmi2Instantiate", "no instance was created, since the slave's "
                          "module does not import", 0);
        snprintf(err, n, "fmi2Instantiate: cannot load the slave class %s from module '%s' "
                 "in %s", id, module, g->resources);
        return NULL;
    }
    return cls;
}

/* lastSuccessfulTime from the slave's own time: after fmi2SetupExperiment, fmi2Reset and
 * a restored FMU state (the GIL held). */
void sync_time(Instance *g)
{
    PyObject *t = g->slave ? py.PyObject_GetAttrString(g->slave, "_time") : NULL;
    double v = t ? py.PyFloat_AsDouble(t) : 0.0;
    if (t != NULL && !py.PyErr_Occurred()) g->last_time = v;
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    DECREF(t);
}

/* --- the frame of a call ---------------------------------------------------- */


/* Status of a call: the worst logged status, fmi2Error when the slave's error counter
 * moved or an error was logged outside any call (by the constructor). */
fmi2Status settle(Instance *g, fmi2Status s, long long errors_before)
{
    if (g->pending) {
        g->pending = 0;
        return fmi2Error;
    }
    if (g->worst >= (int)fmi2Error && s < fmi2Error) s = fmi2Error;
    if (g->values != NULL && g->flags[FLAG_ERRORS] != errors_before && s < fmi2Error) s = fmi2Error;
    if (g->worst == (int)fmi2Warning && s == fmi2OK) s = fmi2Warning;
    return s;
}

/* A pointer argument that is NULL: fmi2Error with a message naming it, as the Modelica
 * Reference FMUs check them, never a dereference. No GIL needed (the host's logger). */
fmi2Status null_argument(Instance *g, const char *fmi, const char *what, size_t n)
{
    char msg[256];
    if (n > 0) snprintf(msg, sizeof msg, "%s: the %s is NULL, with nvr = %zu", fmi, what, n);
    else snprintf(msg, sizeof msg, "%s: the %s is NULL", fmi, what);
    g->worst = fmi2OK;
    log_error(g, msg);
    return fmi2Error;
}

/* A call refused on entry: the slave could not be created again (broken = 0), or the
 * instance had an unexpected Python exception (broken = 1). No GIL needed. */
fmi2Status refused_call(Instance *g, const char *fmi, int broken)
{
    char msg[300];
    snprintf(msg, sizeof msg, broken ? "%s: refused: the instance had an unexpected Python "
             "exception; call fmi2Reset or fmi2FreeInstance" : "%s: refused: the FMU's slave "
             "could not be created again by fmi2Reset; call fmi2Reset or fmi2FreeInstance",
             fmi);
    host_log(g, fmi2Error, "logStatusError", msg);
    return fmi2Error;
}

/* A call whose result is only its status (None, or True/False). */
fmi2Status plain(Instance *g, const char *method, PyObject *args, const char *fmi)
{
    PyObject *r = call(g, g->slave, method, args, fmi);
    int ok = r != NULL && (r == py.None || py.PyObject_IsTrue(r) == 1);
    DECREF(r);
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    if (r == NULL) return fmi2Error;
    return ok ? fmi2OK : fmi2Discard;
}

fmi2Status unsupported(fmi2Component c, const char *what)
{
    Instance *g = G;
    char msg[256];
    if (g == NULL) return fmi2Error;
    snprintf(msg, sizeof msg, "%s is not supported by this FMU", what);
    g->worst = fmi2OK;
    log_error(g, msg);
    return fmi2Error;
}

/* --- FMI functions: instances and the call sequence --------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void refuse(const fmi2CallbackFunctions *functions, fmi2String name, fmi2Status status,
                   const char *msg)
{
    if (functions->logger)
        functions->logger(functions->componentEnvironment, name, status,
                          status == fmi2Warning ? "logStatusWarning" : "logStatusError", "%s",
                          msg);
}

static pthread_mutex_t start_lock = PTHREAD_MUTEX_INITIALIZER;

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    char err[12000], note[12000], dir[4096], own[256];
    Instance *g;
    int gil, ok;
    struct stat st;
    if (functions == NULL) return NULL;
    if (instanceName == NULL) instanceName = "";
    if (fmuType != fmi2CoSimulation) {
        snprintf(err, sizeof err, "fmi2Instantiate: fmuType %d is not fmi2CoSimulation (%d); "
                 "this FMU supports co-simulation only", (int)fmuType, (int)fmi2CoSimulation);
        refuse(functions, instanceName, fmi2Error, err);
        return NULL;
    }
    if (!uri_to_dir(resources, dir, sizeof dir)) {
        snprintf(err, sizeof err, "fmi2Instantiate: fmuResourceLocation '%s' is not a file: "
                 "URI of an existing folder; expected the resources folder of the extracted "
                 "FMU", resources ? resources : "(null)");
        refuse(functions, instanceName, fmi2Error, err);
        return NULL;
    }
    snprintf(err, sizeof err, "%s/slavemodule.txt", dir);
    if (stat(err, &st) != 0) {
        snprintf(err, sizeof err, "fmi2Instantiate: fmuResourceLocation '%s' is not this "
                 "FMU's resources folder (it has no slavemodule.txt)", resources);
        refuse(functions, instanceName, fmi2Error, err);
        return NULL;
    }
    fmu_guid(dir, own, sizeof own);
    if (own[0] == '\0') {
        snprintf(err, sizeof err, "fmi2Instantiate: cannot read the GUID of this FMU from "
                 "%s/guid.txt or %s/../modelDescription.xml; is this the FMU's resources "
                 "folder?", dir, dir);
        refuse(functions, instanceName, fmi2Error, err);
        return NULL;
    }
    if (guid == NULL || strcmp(guid, own) != 0) {
        snprintf(err, sizeof err, "fmi2Instantiate: GUID '%s' does not match this FMU's GUID "
                 "'%s'", guid ? guid : "(null)", own);
        refuse(functions, instanceName, fmi2Error, err);
        return NULL;
    }
    pthread_mutex_lock(&start_lock);
    ok = ensure_python(dir, err, sizeof err, note, sizeof note) &&
         load_python_api(err, sizeof err);
    pthread_mutex_unlock(&start_lock);
    if (!ok) {
        refuse(functions, instanceName, fmi2Error, err);
        return NULL;
    }
    if (note[0]) refuse(functions, instanceName, fmi2Warning, note);
    g = (Instance *)calloc(1, sizeof *g);
    if (g == NULL) return NULL;
    g->outer = *functions;
    g->name = strdup(instanceName);
    g->resources = strdup(dir);
    g->visible = visible == fmi2True;
    g->host_logging = loggingOn == fmi2True;
    g->last_time = 0.0;
    if (g->name == NULL || g->resources == NULL || !instance_add(g)) {
        refuse(functions, instanceName, fmi2Error, "fmi2Instantiate: out of memory");
        free(g->name);
        free(g->resources);
        free(g);
        return NULL;
    }
    gil = py.PyGILState_Ensure();
    err[0] = '\0';
    g->cls = find_class(g, err, sizeof err);
    ok = g->cls != NULL && create_slave(g, "fmi2Instantiate");
    if (!ok) {
        if (err[0]) log_error(g, err);
        drop_buffers(g);
        DECREF(g->slave);
        DECREF(g->queue);
        DECREF(g->cls);
        py.PyGILState_Release(gil);
        instance_remove(g);
        free(g->name);
        free(g->resources);
        free(g);
        return NULL;
    }
    py.PyGILState_Release(gil);
    return g;
}

void fmi2FreeInstance(fmi2Component c)
{
    int gil;
    if (c == NULL) return;
    instance_remove(G);
    if (py.ready) {
        gil = py.PyGILState_Ensure();
        drop_buffers(G);
        DECREF(G->strings);
        DECREF(G->queue);
        DECREF(G->slave);
        DECREF(G->cls);
        py.PyGILState_Release(gil);
    }
    free(G->name);
    free(G->resources);
    free(G);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                               const fmi2String categories[])
{
    (void)n;
    (void)categories;            /* not read: every category is logged */
    if (c == NULL) return fmi2Error;
    G->host_logging = on == fmi2True;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *g = G;
    fmi2Status st;
    ENTER(g, "fmi2SetupExperiment", 0)
    {
        PyObject *stop = stopTimeDefined ? py.PyFloat_FromDouble(stopTime) : py.None;
        PyObject *tol = toleranceDefined ? py.PyFloat_FromDouble(tolerance) : py.None;
        if (!stopTimeDefined) py.Py_IncRef(py.None);
        if (!toleranceDefined) py.Py_IncRef(py.None);
        st = plain(g, "setup_experiment", tuple(3, py.PyFloat_FromDouble(startTime), stop, tol),
                   "fmi2SetupExperiment");
        sync_time(g);
        LEAVE(g, st);
    }
}

/* A call of the call sequence without arguments: its status is the slave's. */
static fmi2Status sequence(fmi2Component c, const char *fmi, const char *method)
{
    Instance *g = G;
    ENTER(g, fmi, 0)
    LEAVE(g, plain(g, method, tuple(0), fmi));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return sequence(c, "fmi2EnterInitializationMode", "enter_initialization_mode");
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    return sequence(c, "fmi2ExitInitializationMode", "exit_initialization_mode");
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    return sequence(c, "fmi2Terminate", "terminate");
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *g = G;
    int gil, ok;
    fmi2Status st;
    if (g == NULL) return fmi2Error;    /* also with no slave: Reset creates it again */
    gil = py.PyGILState_Ensure();
    g->worst = fmi2OK;
    ok = reset_in_place(g);
    if (!ok) ok = create_slave(g, "fmi2Reset");
    g->last_time = 0.0;
    if (ok) sync_time(g);
    st = settle(g, ok ? fmi2OK : fmi2Error, ERRORS(g));
    py.PyGILState_Release(gil);
    return st;
}

