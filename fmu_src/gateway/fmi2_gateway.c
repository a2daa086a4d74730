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
 *
 * Python. pythonfmu's binary does not link libpython, so a C or C++ host would
 * need LD_PRELOAD and PYTHONHOME. In a host without Python the gateway starts one
 * itself, before it loads pythonfmu's binary: the first of $AVIS_FMU_PYTHON, the
 * Python the FMU was built with (resources/python.txt) and python3 on PATH whose
 * probe imports numpy and scipy; its libpython is loaded RTLD_GLOBAL and
 * initialised with that Python's home and sys.path, and never finalised. pythonfmu
 * then finds Python running and leaves its lifetime alone, so no interpreter
 * teardown runs at process exit (pythonfmu's, with numpy loaded, could abort the
 * process). pythonfmu's binary stays loaded once loaded (its C++ unique symbols
 * pin it anyway). Its exit-time code has an ordering bug: the ELF destructor
 * finalizePythonInterpreter() assigns to a static shared_ptr that the C++
 * static destructors, run earlier by exit(), have already destroyed, which
 * corrupts the heap (a later free() aborts the process). So the gateway calls
 * finalizePythonInterpreter() itself from an exit handler registered after the
 * binary's static constructors, which therefore runs before their destructors;
 * the destructors then find the pointer empty.
 *
 * Arguments. fmi2Instantiate refuses, with NULL and a logged message, a type other
 * than co-simulation, a resource location that is not this FMU's resources folder,
 * and a GUID other than the one in the FMU's modelDescription.xml.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <errno.h>
#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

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
static pthread_mutex_t lib_lock = PTHREAD_MUTEX_INITIALIZER;

/* --- Python ------------------------------------------------------------------------ */

typedef int py_is_initialized_fn(void);
typedef void py_initialize_ex_fn(int);
typedef void *py_save_thread_fn(void);

static int python_running(void)
{
    py_is_initialized_fn *is_init = (py_is_initialized_fn *)dlsym(RTLD_DEFAULT,
                                                                  "Py_IsInitialized");
    return is_init != NULL && is_init();
}

/* What a candidate Python reports: its shared libpython, home and sys.path; the probe
 * fails (non-zero exit) unless numpy and scipy import. */
static const char PROBE[] =
    "import os, sys, sysconfig; import numpy, scipy; "
    "d = sysconfig.get_config_var(\"LIBDIR\") or \"\"; "
    "n = sysconfig.get_config_var(\"INSTSONAME\") or \"\"; "
    "print(\"lib=\" + os.path.join(d, n)); print(\"home=\" + sys.base_prefix); "
    "print(\"path=\" + os.pathsep.join(p for p in sys.path if p))";

static void chomp(char *line)
{
    size_t n = strlen(line);
    while (n > 0 && (line[n - 1] == '\n' || line[n - 1] == '\r')) line[--n] = '\0';
}

#define PY_LIB_MAX 4096
#define PY_PATH_MAX 65536

/* Copy ``src`` into ``dst`` of size ``n``; 0 if it does not fit. */
static int fits(char *dst, size_t n, const char *src)
{
    return (size_t)snprintf(dst, n, "%s", src) < n;
}

static int probe(const char *exe, char *lib, char *home, char *path, char *why, size_t nw)
{
    char *cmd, *line, last[256] = "";
    FILE *p;
    int rc, ok = 1;
    if (strchr(exe, '\'') != NULL || strlen(exe) > PY_LIB_MAX - 16) {
        snprintf(why, nw, "a quote in the path, or a path too long");
        return 0;
    }
    cmd = (char *)malloc(PY_LIB_MAX + sizeof PROBE + 64);
    line = (char *)malloc(PY_PATH_MAX + 16);
    if (cmd == NULL || line == NULL) {
        free(cmd);
        free(line);
        snprintf(why, nw, "out of memory");
        return 0;
    }
    /* -E: the host's own PYTHONHOME or PYTHONPATH must not steer the candidate */
    snprintf(cmd, PY_LIB_MAX + sizeof PROBE + 64, "'%s' -E -c '%s' 2>&1", exe, PROBE);
    p = popen(cmd, "r");
    free(cmd);
    if (p == NULL) {
        free(line);
        snprintf(why, nw, "cannot run it");
        return 0;
    }
    lib[0] = home[0] = path[0] = '\0';
    while (fgets(line, PY_PATH_MAX + 16, p) != NULL) {
        chomp(line);
        if (strncmp(line, "lib=", 4) == 0) ok &= fits(lib, PY_LIB_MAX, line + 4);
        else if (strncmp(line, "home=", 5) == 0) ok &= fits(home, PY_LIB_MAX, line + 5);
        else if (strncmp(line, "path=", 5) == 0) ok &= fits(path, PY_PATH_MAX, line + 5);
        else if (line[0] != '\0') snprintf(last, sizeof last, "%s", line);
    }
    free(line);
    rc = pclose(p);
    /* a host that ignores SIGCHLD reaps the child itself: judge by what was printed */
    if (rc == -1 && lib[0] != '\0' && home[0] != '\0' && path[0] != '\0') rc = 0;
    if (!ok) {
        snprintf(why, nw, "its library path, home or sys.path is too long");
        return 0;
    }
    if (rc != 0 || lib[0] == '\0' || home[0] == '\0') {
        if (rc != -1 && WIFEXITED(rc) && WEXITSTATUS(rc) == 127) snprintf(why, nw, "not found");
        else snprintf(why, nw, "%s", last[0] ? last : "probe failed");
        return 0;
    }
    return 1;
}

/* Load libpython globally and initialise it with the candidate's home and sys.path;
 * release the GIL, as pythonfmu takes it per call. Never finalised. */
static int start_python(const char *lib, const char *home, const char *path, char *why,
                        size_t nw)
{
    void *h = dlopen(lib, RTLD_NOW | RTLD_GLOBAL);
    py_is_initialized_fn *is_init;
    py_initialize_ex_fn *init_ex;
    py_save_thread_fn *save_thread;
    const char *names[2] = {"PYTHONHOME", "PYTHONPATH"};
    const char *values[2] = {home, path};
    char *old[2];
    int i;
    if (h == NULL) {
        snprintf(why, nw, "cannot load %s: %s", lib, dlerror());
        return 0;
    }
    is_init = (py_is_initialized_fn *)dlsym(h, "Py_IsInitialized");
    init_ex = (py_initialize_ex_fn *)dlsym(h, "Py_InitializeEx");
    save_thread = (py_save_thread_fn *)dlsym(h, "PyEval_SaveThread");
    if (is_init == NULL || init_ex == NULL || save_thread == NULL) {
        snprintf(why, nw, "%s is not a libpython", lib);
        return 0;
    }
    if (is_init()) return 1;
    /* the variables are read once, by the initialisation; the host's are restored */
    for (i = 0; i < 2; i++) {
        const char *v = getenv(names[i]);
        old[i] = v ? strdup(v) : NULL;
        setenv(names[i], values[i], 1);
    }
    init_ex(0);
    for (i = 0; i < 2; i++) {
        if (old[i]) setenv(names[i], old[i], 1);
        else unsetenv(names[i]);
        free(old[i]);
    }
    if (!is_init()) {
        snprintf(why, nw, "%s did not initialise", lib);
        return 0;
    }
    save_thread();
    return 1;
}

static void read_first_line(const char *file, char *out, size_t n)
{
    FILE *f = fopen(file, "r");
    out[0] = '\0';
    if (f == NULL) return;
    if (fgets(out, (int)n, f) == NULL) out[0] = '\0';
    fclose(f);
    chomp(out);
}

/* Python is one per process, but every FMU has a gateway of its own (its own statics):
 * the FMUs of one process agree through a lock on a file named after the process. */
static int lock_python(void)
{
    char name[256];
    const char *dir = getenv("TMPDIR");
    int fd;
    snprintf(name, sizeof name, "%s/avis-fmu-python-%ld.lock",
             dir && dir[0] && strlen(dir) < 200 ? dir : "/tmp", (long)getpid());
    fd = open(name, O_RDWR | O_CREAT | O_CLOEXEC, 0600);
    if (fd >= 0 && flock(fd, LOCK_EX) != 0) {
        close(fd);
        fd = -1;
    }
    return fd;
}

static void unlock_python(int fd, int started)
{
    char name[256];
    const char *dir = getenv("TMPDIR");
    if (fd < 0) return;
    if (started) {   /* Python runs now: later callers see it without the lock */
        snprintf(name, sizeof name, "%s/avis-fmu-python-%ld.lock",
                 dir && dir[0] && strlen(dir) < 200 ? dir : "/tmp", (long)getpid());
        unlink(name);
    }
    flock(fd, LOCK_UN);
    close(fd);
}

static int ensure_python(const char *resources, char *err, size_t n)
{
    char recorded[PY_LIB_MAX], file[4200], why[512];
    char *lib, *home, *path, *tried;
    const char *env = getenv("AVIS_FMU_PYTHON");
    const char *cand[3], *label[3] = {"$AVIS_FMU_PYTHON", "the Python the FMU was built with",
                                      "python3 on PATH"};
    size_t ntried = 8192;
    int i, fd, started = 0;
    if (python_running()) return 1;
    fd = lock_python();
    if (python_running()) {          /* another FMU of this process started it meanwhile */
        unlock_python(fd, 0);
        return 1;
    }
    lib = (char *)malloc(PY_LIB_MAX);
    home = (char *)malloc(PY_LIB_MAX);
    path = (char *)malloc(PY_PATH_MAX);
    tried = (char *)calloc(1, ntried);
    if (lib == NULL || home == NULL || path == NULL || tried == NULL) {
        snprintf(err, n, "fmi2 gateway: out of memory");
        goto done;
    }
    snprintf(file, sizeof file, "%s/python.txt", resources);
    read_first_line(file, recorded, sizeof recorded);
    cand[0] = env && env[0] ? env : NULL;
    cand[1] = recorded[0] ? recorded : NULL;
    cand[2] = "python3";
    for (i = 0; i < 3; i++) {
        size_t used = strlen(tried);
        if (cand[i] == NULL) {
            snprintf(tried + used, ntried - used, "%s%s (%s)", used ? "; " : "",
                     label[i], i == 0 ? "unset" : "not recorded");
            continue;
        }
        if (probe(cand[i], lib, home, path, why, sizeof why) &&
            start_python(lib, home, path, why, sizeof why)) {
            started = 1;
            goto done;
        }
        snprintf(tried + used, ntried - used, "%s%s%s%s (%s)", used ? "; " : "",
                 label[i], i < 2 ? " " : "", i < 2 ? cand[i] : "", why);
    }
    snprintf(err, n, "fmi2 gateway: found no Python 3 that imports numpy and scipy to run "
                     "this FMU; tried %s. Set AVIS_FMU_PYTHON to such a python3 executable.",
             tried);
done:
    free(lib);
    free(home);
    free(path);
    free(tried);
    unlock_python(fd, started);
    return started;
}

/* --- arguments --------------------------------------------------------------------- */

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
    /* pythonfmu decodes the URI itself, %20 only: a '%' in the folder is ambiguous */
    if (strchr(out, '%') != NULL) return 0;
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

static void (*release)(void) = NULL;

static void release_pythonfmu(void)
{
    if (release != NULL) release();
    release = NULL;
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
        memset(&inner, 0, sizeof inner);
        return 0;
    }
    release = (void (*)(void))dlsym(inner_lib, "finalizePythonInterpreter");
    /* in glibc a library's exit handler also runs when the library is unloaded */
    if (release != NULL) atexit(release_pythonfmu);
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

static void refuse(const fmi2CallbackFunctions *functions, fmi2String name, const char *msg)
{
    if (functions->logger)
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                          "%s", msg);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    char err[12000], dir[4096], own[256], uri[4200];
    Gateway *g;
    if (functions == NULL) return NULL;
    if (fmuType != fmi2CoSimulation) {
        snprintf(err, sizeof err, "fmi2Instantiate: fmuType %d is not fmi2CoSimulation (%d); "
                 "this FMU supports co-simulation only", (int)fmuType, (int)fmi2CoSimulation);
        refuse(functions, instanceName, err);
        return NULL;
    }
    if (!uri_to_dir(resources, dir, sizeof dir)) {
        snprintf(err, sizeof err, "fmi2Instantiate: fmuResourceLocation '%s' is not a file: "
                 "URI of an existing folder; expected the resources folder of the extracted "
                 "FMU", resources ? resources : "(null)");
        refuse(functions, instanceName, err);
        return NULL;
    }
    snprintf(err, sizeof err, "%s/slavemodule.txt", dir);
    {
        struct stat st;
        if (stat(err, &st) != 0) {
            snprintf(err, sizeof err, "fmi2Instantiate: fmuResourceLocation '%s' is not this "
                     "FMU's resources folder (it has no slavemodule.txt)", resources);
            refuse(functions, instanceName, err);
            return NULL;
        }
    }
    fmu_guid(dir, own, sizeof own);
    if (own[0] == '\0') {
        snprintf(err, sizeof err, "fmi2Instantiate: cannot read the GUID of this FMU from "
                 "%s/guid.txt or %s/../modelDescription.xml; is this the FMU's resources "
                 "folder?", dir, dir);
        refuse(functions, instanceName, err);
        return NULL;
    }
    if (guid == NULL || strcmp(guid, own) != 0) {
        snprintf(err, sizeof err, "fmi2Instantiate: GUID '%s' does not match this FMU's GUID "
                 "'%s'", guid ? guid : "(null)", own);
        refuse(functions, instanceName, err);
        return NULL;
    }
    pthread_mutex_lock(&lib_lock);
    if (!ensure_python(dir, err, sizeof err) || !load_inner(err, sizeof err)) {
        pthread_mutex_unlock(&lib_lock);
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Fatal,
                              "logStatusFatal", "%s", err);
        return NULL;
    }
    pthread_mutex_unlock(&lib_lock);
    g = (Gateway *)calloc(1, sizeof *g);
    if (g != NULL) {
        g->outer = *functions;
        g->mine = *functions;
        g->mine.logger = gateway_logger;
        g->mine.componentEnvironment = g;
        g->host_logging = loggingOn == fmi2True;
        /* pythonfmu always logs to us; we forward by the host's setting (errors always) */
        /* pythonfmu strips "file://" and decodes %20 only: give it the folder as checked */
        snprintf(uri, sizeof uri, "file://%s", dir);
        g->inner = inner.fmi2Instantiate(instanceName, fmuType, guid, uri, &g->mine,
                                         visible, fmi2True);
    }
    if (g == NULL || g->inner == NULL) {
        free(g);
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
{
    /* pythonfmu copies as many bytes as the host says: give it the state's own size */
    size_t size = 0;
    if (G->dead) return fmi2Fatal;
    if (inner.fmi2SerializedFMUstateSize == NULL ||
        inner.fmi2SerializedFMUstateSize(G->inner, s, &size) != fmi2OK)
        return fmi2Error;
    if (n < size) {
        if (G->outer.logger)
            G->outer.logger(G->outer.componentEnvironment, "", fmi2Error, "logStatusError",
                            "fmi2SerializeFMUstate: a buffer of %zu bytes is too small for "
                            "the state's %zu bytes", n, size);
        return fmi2Error;
    }
    FORWARD(fmi2SerializeFMUstate, s, b, size);
}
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
