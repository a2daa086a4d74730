/*
 * FMI 2.0 co-simulation binary for this project's Python FMUs.
 *
 * Every FMI call goes through this library into the FMU's Python slave (a
 * pythonfmu Fmi2Slave subclass, bundled in resources/), over the Python C API,
 * which it looks up at run time: the library links no libpython and is built
 * against glibc 2.17, so one binary serves any Python 3.8+ and any linux64 host
 * from the manylinux2014 baseline on. It replaces pythonfmu's own C++ binary.
 *
 * Status. The slaves never raise on bad input: they log the problem at fmi2Error,
 * count it in their error counter and refuse it (a wrong type or an unknown value
 * reference included: the slave checks them before pythonfmu's own code would raise).
 * A call returns the worst status its messages carry, fmi2Error when the counter
 * moved, fmi2Discard when do_step returned False. An unexpected Python exception is
 * logged with its traceback and gives fmi2Error; the instance then refuses everything
 * but reads, fmi2Reset and fmi2FreeInstance. Nothing here returns fmi2Fatal for a
 * Python problem: the instance stays valid. A NULL array or pointer where the call
 * needs one is fmi2Error with a message, never a dereference.
 *
 * Fast path. A slave publishes, in the String variable with value reference 0,
 * the addresses of its value array, its value-reference to index map, its mask
 * of Real inputs (marking those an output depends on) and its "outputs stale"
 * flag. fmi2SetReal of finite Real inputs and fmi2GetReal of fresh values are then
 * served from that memory without entering Python; every other call (a non-finite
 * value, a parameter, stale outputs, state, steps) goes to Python. An input that no
 * output depends on leaves the outputs fresh. The addresses are read again after
 * fmi2Reset, which replaces the Python object.
 *
 * Native steps. A slave whose next step is purely linear also publishes a step
 * program (cosim/fmu/native.py): a few vector operations over its value array and
 * its native block, which holds its state, its step maps and its time. fmi2DoStep
 * at the instance's time with a step the program accepts (the slave's own tests, in
 * the same floating-point operations) runs the program here, without Python; any
 * other step goes to Python, which withdraws the program
 * whenever something it does not cover happens and publishes it again after a
 * step of its own. Every field of a program is checked against the array sizes
 * before it runs; a malformed program is refused with a warning, once, and the
 * instance goes on in Python.
 *
 * Python. In a host that runs Python already (fmpy, libcosimpy), the calls go to
 * that interpreter. In a host without one, the library starts one, once per
 * process: the first of $AVIS_FMU_PYTHON, the Python the FMU was built with
 * (resources/python.txt) and python3 on PATH whose probe imports numpy and
 * scipy. Its libpython is loaded locally, initialised with that Python's home and
 * sys.path through the PyConfig API (no environment variables are set), made global
 * once it runs, and never finalised, so no interpreter teardown runs at process exit.
 * A candidate that cannot start is skipped, with its reason, for the next one.
 *
 * FMU states are the slave's state objects, owned by the host, and live in this
 * binary until fmi2FreeFMUstate: a handle that is not live (freed, garbage) is
 * refused, and fmusim 0.0.39's fmi2FreeFMUstate with the state itself in place of its
 * address frees that state.
 *
 * Arguments. fmi2Instantiate refuses, with NULL and a logged message, a type other
 * than co-simulation, a resource location that is not this FMU's resources folder,
 * and a GUID other than the one in the FMU's modelDescription.xml.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "fmi2Functions.h"

/* --- Python ------------------------------------------------------------------------ */

/* Every message of this library names it "avis binary" (the FMU's binary). */
#define WHO "avis binary"

typedef int py_is_initialized_fn(void);
typedef void *py_save_thread_fn(void);
typedef const char *py_get_version_fn(void);

static int python_running(void)
{
    py_is_initialized_fn *is_init = (py_is_initialized_fn *)dlsym(RTLD_DEFAULT,
                                                                  "Py_IsInitialized");
    return is_init != NULL && is_init();
}

/* What a candidate Python reports: its shared libpython, home, sys.path and platlibdir;
 * the probe fails (non-zero exit) unless numpy and scipy import. */
static const char PROBE[] =
    "import os, sys, sysconfig; import numpy, scipy; "
    "d = sysconfig.get_config_var(\"LIBDIR\") or \"\"; "
    "n = sysconfig.get_config_var(\"INSTSONAME\") or \"\"; "
    "print(\"lib=\" + os.path.join(d, n)); print(\"home=\" + sys.base_prefix); "
    "print(\"path=\" + os.pathsep.join(p for p in sys.path if p)); "
    "print(\"platlib=\" + getattr(sys, \"platlibdir\", \"lib\"))";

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

typedef struct {
    char lib[PY_LIB_MAX], home[PY_LIB_MAX], platlib[256];
    char path[PY_PATH_MAX];
} Candidate;

static int probe(const char *exe, Candidate *py, char *why, size_t nw)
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
    py->lib[0] = py->home[0] = py->path[0] = '\0';
    snprintf(py->platlib, sizeof py->platlib, "lib");
    while (fgets(line, PY_PATH_MAX + 16, p) != NULL) {
        chomp(line);
        if (strncmp(line, "lib=", 4) == 0) ok &= fits(py->lib, sizeof py->lib, line + 4);
        else if (strncmp(line, "home=", 5) == 0) ok &= fits(py->home, sizeof py->home, line + 5);
        else if (strncmp(line, "path=", 5) == 0) ok &= fits(py->path, sizeof py->path, line + 5);
        else if (strncmp(line, "platlib=", 8) == 0)
            ok &= fits(py->platlib, sizeof py->platlib, line + 8);
        else if (line[0] != '\0') snprintf(last, sizeof last, "%s", line);
    }
    free(line);
    rc = pclose(p);
    /* a host that ignores SIGCHLD reaps the child itself: judge by what was printed */
    if (rc == -1 && py->lib[0] != '\0' && py->home[0] != '\0' && py->path[0] != '\0') rc = 0;
    if (!ok) {
        snprintf(why, nw, "its library path, home, sys.path or platlibdir is too long");
        return 0;
    }
    if (rc != 0 || py->lib[0] == '\0' || py->home[0] == '\0') {
        if (rc != -1 && WIFEXITED(rc) && WEXITSTATUS(rc) == 127) snprintf(why, nw, "not found");
        else snprintf(why, nw, "%s", last[0] ? last : "probe failed");
        return 0;
    }
    return 1;
}

/* The interpreter is started with the PyConfig API (PEP 587, Python 3.8+), never with
 * environment variables set around it (not thread-safe against the host's threads).
 * The binary is built without Python's headers, so it knows the offsets of the two
 * PyConfig fields it sets, per version (from the headers of each, linux x86_64; the
 * free-threaded 3.13 build has the same offsets); Python 3.14 and newer are configured
 * by name (PyInitConfig, PEP 741). A PyStatus is returned by value, as in Python.h. */
typedef struct {
    int type;
    const char *func;
    const char *err_msg;
    int exitcode;
} py_status;

typedef void py_config_init_fn(void *config);
typedef py_status py_config_set_bytes_fn(void *config, wchar_t **field, const char *value);
typedef py_status py_init_from_config_fn(const void *config);
typedef void py_config_clear_fn(void *config);
typedef int py_status_exception_fn(py_status status);
typedef py_status py_pre_initialize_fn(const void *preconfig);
typedef void *py_initconfig_create_fn(void);
typedef void py_initconfig_free_fn(void *config);
typedef int py_initconfig_set_str_fn(void *config, const char *name, const char *value);
typedef int py_initconfig_set_int_fn(void *config, const char *name, long long value);
typedef int py_initconfig_get_error_fn(void *config, const char **message);
typedef int py_init_from_initconfig_fn(void *config);

static const struct {
    int minor;
    size_t pythonpath_env, home;
} PYCONFIG_LAYOUT[] = {{8, 232, 240}, {9, 232, 240}, {10, 248, 256}, {11, 272, 280},
                       {12, 280, 288}, {13, 288, 296}};
/* int fields at the same offset from 3.8 to 3.14: PyConfig.install_signal_handlers,
 * PyPreConfig.coerce_c_locale */
#define PYCONFIG_INSTALL_SIGNAL_HANDLERS 16
#define PYPRECONFIG_COERCE_C_LOCALE 20
#define PYCONFIG_BYTES 4096         /* more than any PyConfig (448 bytes in 3.13) */
#define PYPRECONFIG_BYTES 256       /* more than any PyPreConfig (40 bytes) */

/* libpythons whose initialisation failed in this process: one cannot be initialised
 * again (its runtime is left half set up), so later candidates that share it are
 * skipped. Only touched under start_lock. */
#define MAX_FAILED 4
static char failed_libs[MAX_FAILED][PY_LIB_MAX];
static int n_failed = 0;

static void *sym_of(void *h, const char *name) { return dlsym(h, name); }

static int init_with_pyconfig(void *h, size_t off_path, size_t off_home, const Candidate *py,
                              char *why, size_t nw)
{
    py_config_init_fn *init_cfg = (py_config_init_fn *)sym_of(h, "PyConfig_InitPythonConfig");
    py_config_set_bytes_fn *set = (py_config_set_bytes_fn *)sym_of(h, "PyConfig_SetBytesString");
    py_init_from_config_fn *init = (py_init_from_config_fn *)sym_of(h, "Py_InitializeFromConfig");
    py_config_clear_fn *clear = (py_config_clear_fn *)sym_of(h, "PyConfig_Clear");
    py_status_exception_fn *exc = (py_status_exception_fn *)sym_of(h, "PyStatus_Exception");
    py_config_init_fn *init_pre = (py_config_init_fn *)sym_of(h, "PyPreConfig_InitPythonConfig");
    py_pre_initialize_fn *pre_init = (py_pre_initialize_fn *)sym_of(h, "Py_PreInitialize");
    unsigned char *cfg, *pre;
    py_status st;
    if (!init_cfg || !set || !init || !clear || !exc || !init_pre || !pre_init) {
        snprintf(why, nw, "its libpython lacks the PyConfig API");
        return 0;
    }
    cfg = (unsigned char *)calloc(1, PYCONFIG_BYTES);
    pre = (unsigned char *)calloc(1, PYPRECONFIG_BYTES);
    if (cfg == NULL || pre == NULL) {
        free(cfg);
        free(pre);
        snprintf(why, nw, "out of memory");
        return 0;
    }
    /* the Python configuration, but: no C locale coercion (it sets LC_CTYPE in the
     * host's environment) and no signal handlers of Python's in the host */
    init_pre(pre);
    *(int *)(pre + PYPRECONFIG_COERCE_C_LOCALE) = 0;
    st = pre_init(pre);
    free(pre);
    if (!exc(st)) {
        init_cfg(cfg);
        *(int *)(cfg + PYCONFIG_INSTALL_SIGNAL_HANDLERS) = 0;
        st = set(cfg, (wchar_t **)(cfg + off_home), py->home);
        if (!exc(st)) st = set(cfg, (wchar_t **)(cfg + off_path), py->path);
        if (!exc(st)) st = init(cfg);
        clear(cfg);
    }
    free(cfg);
    if (exc(st)) {
        snprintf(why, nw, "Python initialisation failed (%s%s%s)", st.func ? st.func : "",
                 st.func ? ": " : "", st.err_msg ? st.err_msg : "no message");
        return 0;
    }
    return 1;
}

static int init_with_initconfig(void *h, const Candidate *py, char *why, size_t nw)
{
    py_initconfig_create_fn *create = (py_initconfig_create_fn *)sym_of(h, "PyInitConfig_Create");
    py_initconfig_free_fn *release = (py_initconfig_free_fn *)sym_of(h, "PyInitConfig_Free");
    py_initconfig_set_str_fn *set_str =
        (py_initconfig_set_str_fn *)sym_of(h, "PyInitConfig_SetStr");
    py_initconfig_set_int_fn *set_int =
        (py_initconfig_set_int_fn *)sym_of(h, "PyInitConfig_SetInt");
    py_initconfig_get_error_fn *get_error =
        (py_initconfig_get_error_fn *)sym_of(h, "PyInitConfig_GetError");
    py_init_from_initconfig_fn *init =
        (py_init_from_initconfig_fn *)sym_of(h, "Py_InitializeFromInitConfig");
    const char *msg = NULL;
    void *cfg;
    int bad;
    if (!create || !release || !set_str || !set_int || !get_error || !init) {
        snprintf(why, nw, "its libpython lacks the PyInitConfig API");
        return 0;
    }
    cfg = create();             /* isolated defaults: made like the Python configuration */
    if (cfg == NULL) {
        snprintf(why, nw, "out of memory");
        return 0;
    }
    bad = set_int(cfg, "isolated", 0) || set_int(cfg, "use_environment", 1) ||
          set_int(cfg, "install_signal_handlers", 0) || set_str(cfg, "home", py->home) ||
          set_str(cfg, "pythonpath_env", py->path) || init(cfg);
    if (bad) {
        if (get_error(cfg, &msg) == 0 || msg == NULL) msg = "no message";
        snprintf(why, nw, "Python initialisation failed (%s)", msg);
    }
    release(cfg);
    return !bad;
}

/* Whether ``home`` has a standard library for Python 3.minor, as Python's own search
 * checks it (its os.py, or the zipped library): a home without one would make the
 * initialisation fail half-way, and such a libpython cannot be initialised again. */
static int has_stdlib(const Candidate *py, int minor)
{
    char f[PY_LIB_MAX + 300];
    snprintf(f, sizeof f, "%s/%s/python3.%d/os.py", py->home, py->platlib, minor);
    if (access(f, R_OK) == 0) return 1;
    snprintf(f, sizeof f, "%s/lib/python3.%d/os.py", py->home, minor);
    if (access(f, R_OK) == 0) return 1;
    snprintf(f, sizeof f, "%s/lib/python3%d.zip", py->home, minor);
    return access(f, R_OK) == 0;
}

/* Load the candidate's libpython, initialise it with its home and sys.path and make it
 * global (extension modules such as numpy's find the C API there); release the GIL,
 * which every call takes for itself. Never finalised. A failure is explained in
 * ``why`` and leaves nothing global behind: the next candidate can be tried. */
static void *py_lib = NULL;   /* the libpython this library started, or NULL */

static int start_python(const Candidate *py, char *why, size_t nw)
{
    char real[PATH_MAX];
    void *h;
    py_is_initialized_fn *is_init;
    py_save_thread_fn *save_thread;
    py_get_version_fn *version;
    int i, major = 0, minor = 0, ok;
    if (realpath(py->lib, real) == NULL) snprintf(real, sizeof real, "%s", py->lib);
    for (i = 0; i < n_failed; i++)
        if (strcmp(failed_libs[i], real) == 0) {
            snprintf(why, nw, "its libpython %.900s failed to initialise before and cannot be "
                     "initialised a second time in this process", real);
            return 0;
        }
    h = dlopen(py->lib, RTLD_NOW | RTLD_LOCAL);
    if (h == NULL) {
        snprintf(why, nw, "cannot load %.500s: %.400s", py->lib, dlerror());
        return 0;
    }
    is_init = (py_is_initialized_fn *)dlsym(h, "Py_IsInitialized");
    save_thread = (py_save_thread_fn *)dlsym(h, "PyEval_SaveThread");
    version = (py_get_version_fn *)dlsym(h, "Py_GetVersion");
    if (is_init == NULL || save_thread == NULL || version == NULL) {
        snprintf(why, nw, "%.900s is not a libpython", py->lib);
        return 0;
    }
    if (!is_init()) {
        if (sscanf(version(), "%d.%d", &major, &minor) != 2 || major != 3 || minor < 8) {
            snprintf(why, nw, "%.900s is Python %.20s; Python 3.8 or newer is needed", py->lib,
                     version());
            return 0;
        }
        if (!has_stdlib(py, minor)) {
            snprintf(why, nw, "its home %.800s has no standard library (no %.60s/python3.%d/os.py)",
                     py->home, py->platlib, minor);
            return 0;
        }
        ok = -1;
        for (i = 0; i < (int)(sizeof PYCONFIG_LAYOUT / sizeof PYCONFIG_LAYOUT[0]); i++)
            if (PYCONFIG_LAYOUT[i].minor == minor)
                ok = init_with_pyconfig(h, PYCONFIG_LAYOUT[i].pythonpath_env,
                                        PYCONFIG_LAYOUT[i].home, py, why, nw);
        if (ok == -1) {
            if (dlsym(h, "PyInitConfig_Create") != NULL) {
                ok = init_with_initconfig(h, py, why, nw);
            } else {
                snprintf(why, nw, "the " WHO " knows no way to configure Python 3.%d", minor);
                return 0;
            }
        }
        if (!ok) {
            if (n_failed < MAX_FAILED) snprintf(failed_libs[n_failed++], PY_LIB_MAX, "%s", real);
            return 0;
        }
        save_thread();
    }
    /* running: make its symbols global for the extension modules it will load */
    if (dlopen(py->lib, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL) == NULL) {
        snprintf(why, nw, "cannot make %.500s global: %.400s", py->lib, dlerror());
        return 0;
    }
    py_lib = h;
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

/* Python is one per process, but every FMU has a binary of its own (its own statics):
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

/* Start a Python unless one runs: the first candidate that probes and starts. On
 * failure ``err`` says what was tried and why each failed; on success ``note`` says
 * which candidates were skipped, and why ("" if none). */
static int ensure_python(const char *resources, char *err, size_t n, char *note, size_t nn)
{
    char recorded[PY_LIB_MAX], file[4200], why[1024];
    char *tried, *skipped;
    Candidate *py;
    const char *env = getenv("AVIS_FMU_PYTHON");
    const char *cand[3], *label[3] = {"$AVIS_FMU_PYTHON", "the Python the FMU was built with",
                                      "python3 on PATH"};
    size_t ntried = 8192;
    int i, fd, started = 0;
    note[0] = '\0';
    if (python_running()) return 1;
    fd = lock_python();
    if (python_running()) {          /* another FMU of this process started it meanwhile */
        unlock_python(fd, 0);
        return 1;
    }
    py = (Candidate *)malloc(sizeof *py);
    tried = (char *)calloc(1, ntried);
    skipped = (char *)calloc(1, ntried);
    if (py == NULL || tried == NULL || skipped == NULL) {
        snprintf(err, n, WHO ": out of memory");
        goto done;
    }
    snprintf(file, sizeof file, "%s/python.txt", resources);
    read_first_line(file, recorded, sizeof recorded);
    cand[0] = env && env[0] ? env : NULL;
    cand[1] = recorded[0] ? recorded : NULL;
    cand[2] = "python3";
    for (i = 0; i < 3; i++) {
        size_t used = strlen(tried), used_s = strlen(skipped);
        if (cand[i] == NULL) {
            snprintf(tried + used, ntried - used, "%s%s (%s)", used ? "; " : "",
                     label[i], i == 0 ? "unset" : "not recorded");
            continue;
        }
        if (probe(cand[i], py, why, sizeof why) && start_python(py, why, sizeof why)) {
            started = 1;
            if (skipped[0])
                snprintf(note, nn, WHO ": skipped %s; started %s%s%s", skipped, label[i],
                         i < 2 ? " " : "", i < 2 ? cand[i] : "");
            goto done;
        }
        snprintf(tried + used, ntried - used, "%s%s%s%s (%s)", used ? "; " : "",
                 label[i], i < 2 ? " " : "", i < 2 ? cand[i] : "", why);
        snprintf(skipped + used_s, ntried - used_s, "%s%s%s%s (%s)", used_s ? "; " : "",
                 label[i], i < 2 ? " " : "", i < 2 ? cand[i] : "", why);
    }
    snprintf(err, n, WHO ": found no Python 3 that imports numpy and scipy to run this FMU; "
                     "tried %s. Set AVIS_FMU_PYTHON to such a python3 executable.", tried);
done:
    free(py);
    free(tried);
    free(skipped);
    unlock_python(fd, started);
    return started;
}

/* --- the Python C API, looked up at run time ------------------------------------- */

typedef struct PyObj PyObject;        /* opaque: only ever handled by pointer */
typedef long py_ssize;                /* Py_ssize_t on linux64 */

#define PY_API(X) \
    X(int, PyGILState_Ensure, (void)) \
    X(void, PyGILState_Release, (int)) \
    X(PyObject *, PyImport_ImportModule, (const char *)) \
    X(PyObject *, PyObject_GetAttrString, (PyObject *, const char *)) \
    X(PyObject *, PyObject_Call, (PyObject *, PyObject *, PyObject *)) \
    X(PyObject *, PyObject_CallObject, (PyObject *, PyObject *)) \
    X(PyObject *, PyObject_Str, (PyObject *)) \
    X(int, PyObject_IsTrue, (PyObject *)) \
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
    X(PyObject *, PyDict_New, (void)) \
    X(int, PyDict_SetItemString, (PyObject *, const char *, PyObject *)) \
    X(int, PySequence_Contains, (PyObject *, PyObject *)) \
    X(PyObject *, PyErr_Occurred, (void)) \
    X(int, PyErr_GivenExceptionMatches, (PyObject *, PyObject *)) \
    X(void, PyErr_Fetch, (PyObject **, PyObject **, PyObject **)) \
    X(void, PyErr_NormalizeException, (PyObject **, PyObject **, PyObject **)) \
    X(void, PyErr_Clear, (void))

static struct {
#define PY_DECLARE(ret, name, params) ret (*name) params;
    PY_API(PY_DECLARE)
#undef PY_DECLARE
    PyObject *None;
    PyObject **ValueError;            /* &PyExc_ValueError */
    int ready;
} py;

static int load_python_api(char *err, size_t n)
{
    void *h = py_lib != NULL ? py_lib : RTLD_DEFAULT;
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

#define DECREF(o) do { if ((o) != NULL) py.Py_DecRef(o); } while (0)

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
    double last_time;             /* end of the last successful step */
    /* fast path: the slave's memory (NULL when the slave did not publish it) */
    double *values;
    const long long *index;       /* value reference -> index in values, or -1 */
    const unsigned char *fast_in; /* value reference -> FAST_* bits */
    size_t n_vr;
    long long *flags;             /* FLAG_* slots below */
    int pending;                  /* an error logged outside a call (by the constructor) */
    /* native steps: the slave's native block and step program (NULL when not published) */
    size_t n_values;
    double *block;
    size_t n_block;
    const long long *code;
    size_t n_code;
    int native_refused;           /* a malformed program was seen: Python from now on */
} Instance;

static void host_log(Instance *g, fmi2Status status, const char *category, const char *msg)
{
    if ((int)status > g->worst) g->worst = (int)status;
    /* the message is text: never hand it to the host as a format */
    if (g->outer.logger != NULL && (status != fmi2OK || g->host_logging))
        g->outer.logger(g->outer.componentEnvironment, g->name, status, category, "%s",
                        msg ? msg : "");
}

static void log_error(Instance *g, const char *msg)
{
    host_log(g, fmi2Error, "logStatusError", msg);
}

/* Hand the slave's queued log messages to the host, and empty the queue. */
static void flush_log(Instance *g)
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
static void log_exception(Instance *g, const char *call, const char *what, int short_values)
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
static PyObject *call(Instance *g, PyObject *target, const char *method, PyObject *args,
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
        g->values = NULL;     /* the slave may be half-updated: no fast path either */
        g->block = NULL;
        g->code = NULL;
    }
    return r;
}

/* A new tuple of the n items (references stolen), or NULL (every item released) when
 * one of them is NULL or the tuple cannot be made. */
static PyObject *tuple(int n, ...)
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

static PyObject *vr_list(const fmi2ValueReference vr[], size_t n)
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

static long live_index(const void *s)
{
    size_t i;
    if (s == NULL) return -1;
    for (i = 0; i < n_live; i++)
        if ((const void *)live[i] == s) return (long)i;
    return -1;
}

static int live_add(PyObject *s)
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
static void live_release(long i)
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

static int instance_add(Instance *g)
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

static void instance_remove(Instance *g)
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

static int instance_alive(const void *c)
{
    size_t i;
    int alive = 0;
    pthread_mutex_lock(&instances_lock);
    for (i = 0; i < n_instances && !alive; i++) alive = (const void *)instances[i] == c;
    pthread_mutex_unlock(&instances_lock);
    return alive;
}

/* The layout string of cosim/fmu/slave.py (GATEWAY_LAYOUT_VERSION of cosim/fmu/layout.py): version, the
 * addresses of values, index, fast-input mask, the VR count, the flags, then the
 * element sizes and the number of flag slots, all checked before the fast path is on;
 * then the number of values, the native block and the code array, each with its
 * size (cosim/fmu/native.py). */
#define LAYOUT_VERSION 2
#define FLAG_STALE 0      /* outputs must be computed in Python before a read */
#define FLAG_ERRORS 1     /* the slave's count of refusals so far */
#define FLAG_NATIVE 2     /* a step program is published */
#define FLAG_NATIVE_STEPS 3   /* steps run here, counted for diagnostics */
#define N_FLAGS 4
/* bits of the fast-input mask (FAST_INPUT, FAST_STALES of cosim/fmu/layout.py) */
#define FAST_INPUT 1      /* a Real input this library may set */
#define FAST_STALES 2     /* an output depends on it: setting it makes the outputs stale */

/* --- native steps (the program format of cosim/fmu/native.py) --------------------- */

#define CODE_VERSION 1
#define CODE_HEADER 2      /* version, number of operations */
#define OP_WIDTH 6         /* opcode and five fields */
/* the block's header: the instance's time; the steps the program accepts (its step, the
 * relative tolerance around it, the largest step); the size of the step being run */
#define NATIVE_HEADER 5
#define NATIVE_TIME 0
#define NATIVE_STEP 1
#define NATIVE_STEP_RTOL 2
#define NATIVE_STEP_MAX 3
#define NATIVE_H 4
/* a communication point this close to the instance's time is that time (TIME_RTOL of
 * fmu/slave.py, which refuses any other) */
#define TIME_RTOL 1e-9
enum { OP_COPY = 1, OP_LOAD, OP_STORE, OP_GEMV, OP_ADD, OP_SUB, OP_SCALE, OP_TABLE };

/* [off, off + n) lies in [0, size) */
static int in_range(long long off, long long n, size_t size)
{
    return off >= 0 && n >= 0 && (unsigned long long)off <= size &&
           (unsigned long long)n <= size - (unsigned long long)off;
}

/* [a, a + n) and [b, b + m) share no element */
static int apart(long long a, long long n, long long b, long long m)
{
    return a + n <= b || b + m <= a;
}

/* An element-wise operand: the destination itself, or apart from it. */
static int elementwise(long long dst, long long src, long long n)
{
    return src == dst || apart(dst, n, src, n);
}

/* A destination in the block: past the header, which only this library writes. */
static int dst_ok(long long off, long long n, size_t size)
{
    return off >= NATIVE_HEADER && in_range(off, n, size);
}

static int op_ok(const long long *o, size_t nw, size_t nv)
{
    long long a = o[1], b = o[2], c = o[3], d = o[4], e = o[5];
    switch (o[0]) {
    case OP_COPY:
        return dst_ok(a, c, nw) && in_range(b, c, nw);
    case OP_LOAD:
        return dst_ok(a, c, nw) && in_range(b, c, nv);
    case OP_STORE:
        return in_range(a, c, nv) && in_range(b, c, nw);
    case OP_GEMV:     /* rows d, columns e: d * e fits, since it is at most nw */
        return d >= 0 && e >= 0 && d <= (long long)nw && e <= (long long)nw &&
               (e == 0 || d <= (long long)nw / e) &&
               in_range(b, d * e, nw) && in_range(c, e, nw) && dst_ok(a, d, nw) &&
               apart(a, d, b, d * e) && apart(a, d, c, e);
    case OP_ADD:
    case OP_SUB:
        return dst_ok(a, d, nw) && in_range(b, d, nw) && in_range(c, d, nw) &&
               elementwise(a, b, d) && elementwise(a, c, d);
    case OP_SCALE:
        return dst_ok(a, c, nw) && in_range(b, c, nw) && in_range(d, 1, nw) &&
               elementwise(a, b, c) && apart(a, c, d, 1);
    case OP_TABLE:    /* c thresholds, c + 1 rows of e: (c + 1) * e fits, as above */
        return c >= 0 && e >= 0 && c < (long long)nw && e <= (long long)nw &&
               (e == 0 || c + 1 <= (long long)nw / e) &&
               in_range(b, c, nw) && in_range(d, (c + 1) * e, nw) && dst_ok(a, e, nw) &&
               apart(a, e, b, c) && apart(a, e, d, (c + 1) * e);
    default:
        return 0;
    }
}

/* Run the published program for a step of h to t_new: 1 when it ran and every output it
 * stored is finite, 2 when it ran and an output is not finite, 0 when the program is
 * malformed (nothing changed). A program stores every output (the slave publishes none
 * that does not), so the outputs are fresh after it. Outputs that are not finite (a
 * cheap isfinite over what it stores) leave the outputs stale and withdraw the program;
 * the caller has Python fail the step, with the message of a step of its own. */
static int run_native(Instance *g, double h, double t_new)
{
    const long long *code = g->code, *o;
    double *W = g->block, *V = g->values;
    long long nops = code[1], i, j, k;
    size_t nw = g->n_block, nv = g->n_values;
    int finite = 1;
    if (code[0] != CODE_VERSION || nops <= 0 ||
        (unsigned long long)nops > (g->n_code - CODE_HEADER) / OP_WIDTH)
        return 0;
    for (i = 0; i < nops; i++)
        if (!op_ok(code + CODE_HEADER + i * OP_WIDTH, nw, nv)) return 0;
    W[NATIVE_H] = h;
    W[NATIVE_TIME] = t_new;
    for (i = 0; i < nops; i++) {
        long long a, b, c, d, e;
        o = code + CODE_HEADER + i * OP_WIDTH;
        a = o[1], b = o[2], c = o[3], d = o[4], e = o[5];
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
                /* left to right, products rounded one by one: the order of
                 * cosim.core.linalg.ordered_matvec, so Python agrees bit for bit */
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
    g->flags[FLAG_STALE] = finite ? 0 : 1;
    if (!finite) g->flags[FLAG_NATIVE] = 0;
    g->flags[FLAG_NATIVE_STEPS]++;
    return finite ? 1 : 2;
}

static void handshake(Instance *g)
{
    void *values, *index, *fast_in, *flags, *block, *code;
    size_t n, s_value, s_index, s_mask, n_flags, n_values, n_block, n_code;
    int version = 0;
    PyObject *r, *s;
    const char *text;
    char msg[512];
    fmi2ValueReference vr = 0;
    g->values = NULL;
    g->block = NULL;
    g->code = NULL;
    g->native_refused = 0;
    r = call(g, g->slave, "get_string", tuple(1, vr_list(&vr, 1)), "fmi2Instantiate");
    if (r == NULL) return;
    if (g->worst >= (int)fmi2Error) g->pending = 1;  /* the constructor's messages */
    s = py.PyList_GetItem(r, 0);
    text = s ? py.PyUnicode_AsUTF8(s) : NULL;
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    if (text == NULL || text[0] == '\0') {   /* a slave without the fast path */
        DECREF(r);
        return;
    }
    if (sscanf(text, "AVISGW%d %p %p %p %zu %p %zu %zu %zu %zu %zu %p %zu %p %zu", &version,
               &values, &index, &fast_in, &n, &flags, &s_value, &s_index, &s_mask, &n_flags,
               &n_values, &block, &n_block, &code, &n_code) != 15 ||
        version != LAYOUT_VERSION || s_value != sizeof(double) ||
        s_index != sizeof(long long) || s_mask != 1 || n_flags < N_FLAGS) {
        snprintf(msg, sizeof msg, "fmi2Instantiate: the slave's memory layout '%.200s' is "
                 "not version %d with 8-byte values and indices; the fast path is off (every "
                 "call goes to Python)", text, LAYOUT_VERSION);
        host_log(g, fmi2Warning, "logStatusWarning", msg);
        DECREF(r);
        return;
    }
    if (values != NULL && index != NULL && fast_in != NULL && flags != NULL && n > 0) {
        g->index = (const long long *)index;
        g->fast_in = (const unsigned char *)fast_in;
        g->n_vr = n;
        g->flags = (long long *)flags;
        g->n_values = n_values;
        if (block != NULL && code != NULL && n_block >= NATIVE_HEADER && n_code >= CODE_HEADER) {
            g->block = (double *)block;
            g->n_block = n_block;
            g->code = (const long long *)code;
            g->n_code = n_code;
        }
        g->values = (double *)values;
        if (g->flags[FLAG_ERRORS] != 0) g->pending = 1;   /* the constructor refused its baked values */
    }
    DECREF(r);
}

/* Create the slave object (again, for fmi2Reset); ``fmi`` names the call. A slave that
 * cannot be created is logged by its message (a ValueError: a bad baked value) or its
 * traceback, with what it means for the instance. */
static int create_slave(Instance *g, const char *fmi)
{
    PyObject *kwargs = py.PyDict_New(), *empty = py.PyTuple_New(0), *v;
    int instantiate = strcmp(fmi, "fmi2Instantiate") == 0;
    /* the slave's memory goes with it: no pointer into it outlives it */
    g->values = NULL;
    g->block = NULL;
    g->code = NULL;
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
static void sync_time(Instance *g)
{
    PyObject *t = g->slave ? py.PyObject_GetAttrString(g->slave, "_time") : NULL;
    double v = t ? py.PyFloat_AsDouble(t) : 0.0;
    if (t != NULL && !py.PyErr_Occurred()) g->last_time = v;
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    DECREF(t);
}

/* --- FMI functions ---------------------------------------------------------------- */

#define G ((Instance *)c)
#define ERRORS(g) ((g)->values != NULL ? (g)->flags[FLAG_ERRORS] : 0)

/* Status of a call: the worst logged status, fmi2Error when the slave's error counter
 * moved or an error was logged outside any call (by the constructor). */
static fmi2Status settle(Instance *g, fmi2Status s, long long errors_before)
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

/* Enter a call: the GIL, a clean status; refuse a broken instance (except reads). */
#define ENTER(g, fmi, allow_broken)                                                  \
    int gil_;                                                                         \
    long long errors_;                                                                \
    if ((g) == NULL) return fmi2Error;                                                \
    if ((g)->slave == NULL) {                                                         \
        host_log((g), fmi2Error, "logStatusError", fmi ": refused: the FMU's slave "   \
                 "could not be created again by fmi2Reset; call fmi2Reset or "          \
                 "fmi2FreeInstance");                                                 \
        return fmi2Error;                                                             \
    }                                                                                 \
    gil_ = py.PyGILState_Ensure();                                                    \
    (g)->worst = fmi2OK;                                                              \
    errors_ = ERRORS(g);                                                              \
    if ((g)->broken && !(allow_broken)) {                                             \
        host_log((g), fmi2Error, "logStatusError", fmi ": refused: the instance had an " \
                 "unexpected Python exception; call fmi2Reset or fmi2FreeInstance");    \
        py.PyGILState_Release(gil_);                                                  \
        return fmi2Error;                                                             \
    }
#define LEAVE(g, status)                                                              \
    do {                                                                              \
        fmi2Status st_ = settle((g), (status), errors_);                              \
        py.PyGILState_Release(gil_);                                                  \
        return st_;                                                                   \
    } while (0)

/* A pointer argument that is NULL: fmi2Error with a message naming it, as the Modelica
 * Reference FMUs check them, never a dereference. No GIL needed (the host's logger). */
static fmi2Status null_argument(Instance *g, const char *fmi, const char *what, size_t n)
{
    char msg[256];
    if (n > 0) snprintf(msg, sizeof msg, "%s: the %s is NULL, with nvr = %zu", fmi, what, n);
    else snprintf(msg, sizeof msg, "%s: the %s is NULL", fmi, what);
    g->worst = fmi2OK;
    log_error(g, msg);
    return fmi2Error;
}

/* vr[] and value[] of a get or set call of n values: fmi2Error unless both are there. */
#define ARRAYS(g, fmi, vr, v, n)                                                     \
    if ((g) == NULL) return fmi2Error;                                                \
    if ((n) > 0 && (vr) == NULL) return null_argument((g), fmi, "value-reference array", (n)); \
    if ((n) > 0 && (v) == NULL) return null_argument((g), fmi, "value array", (n));

/* A call whose result is only its status (None, or True/False). */
static fmi2Status plain(Instance *g, const char *method, PyObject *args, const char *fmi)
{
    PyObject *r = call(g, g->slave, method, args, fmi);
    int ok = r != NULL && (r == py.None || py.PyObject_IsTrue(r) == 1);
    DECREF(r);
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    if (r == NULL) return fmi2Error;
    return ok ? fmi2OK : fmi2Discard;
}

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

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Instance *g = G;
    ENTER(g, "fmi2EnterInitializationMode", 0)
    LEAVE(g, plain(g, "enter_initialization_mode", tuple(0), "fmi2EnterInitializationMode"));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Instance *g = G;
    ENTER(g, "fmi2ExitInitializationMode", 0)
    LEAVE(g, plain(g, "exit_initialization_mode", tuple(0), "fmi2ExitInitializationMode"));
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    Instance *g = G;
    ENTER(g, "fmi2Terminate", 0)
    LEAVE(g, plain(g, "terminate", tuple(0), "fmi2Terminate"));
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *g = G;
    int gil, ok;
    fmi2Status st;
    if (g == NULL) return fmi2Error;    /* also with no slave: Reset creates it again */
    gil = py.PyGILState_Ensure();
    g->worst = fmi2OK;
    ok = create_slave(g, "fmi2Reset");
    g->last_time = 0.0;
    if (ok) sync_time(g);
    st = settle(g, ok ? fmi2OK : fmi2Error, ERRORS(g));
    py.PyGILState_Release(gil);
    return st;
}

/* get_<kind>(vrs) -> list; NULL (after logging) if it is not a list of n values. */
static PyObject *get_values(Instance *g, const char *method, const fmi2ValueReference vr[],
                            size_t n, const char *fmi)
{
    PyObject *r = call(g, g->slave, method, tuple(1, vr_list(vr, n)), fmi);
    char msg[256];
    if (r != NULL && (py_ssize)n != py.PyList_Size(r)) {
        if (py.PyErr_Occurred()) py.PyErr_Clear();
        snprintf(msg, sizeof msg, "%s: the slave returned a wrong number of values", fmi);
        log_error(g, msg);
        DECREF(r);
        return NULL;
    }
    return r;
}

/* A value the slave returned that is not of the call's type: fmi2Error, not a guess. */
static fmi2Status bad_value(Instance *g, const char *fmi, size_t i, fmi2ValueReference vr,
                            const char *expected)
{
    char msg[256];
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    snprintf(msg, sizeof msg, "%s: the value of value reference %u (item %zu) is not %s",
             fmi, (unsigned)vr, i, expected);
    log_error(g, msg);
    return fmi2Error;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       fmi2Real v[])
{
    Instance *g = G;
    PyObject *r;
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
    {
        fmi2Status st = fmi2OK;
        ENTER(g, "fmi2GetReal", 1)
        r = get_values(g, "get_real", vr, n, "fmi2GetReal");
        if (r == NULL) LEAVE(g, fmi2Error);
        for (i = 0; i < n && st == fmi2OK; i++) {
            v[i] = py.PyFloat_AsDouble(py.PyList_GetItem(r, (py_ssize)i));
            if (py.PyErr_Occurred()) st = bad_value(g, "fmi2GetReal", i, vr[i], "a number");
        }
        DECREF(r);
        LEAVE(g, st);
    }
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[])
{
    Instance *g = G;
    PyObject *r;
    size_t i;
    fmi2Status st = fmi2OK;
    ARRAYS(g, "fmi2GetInteger", vr, v, n)
    {
        ENTER(g, "fmi2GetInteger", 1)
        r = get_values(g, "get_integer", vr, n, "fmi2GetInteger");
        if (r == NULL) LEAVE(g, fmi2Error);
        for (i = 0; i < n && st == fmi2OK; i++) {
            long x = py.PyLong_AsLong(py.PyList_GetItem(r, (py_ssize)i));
            if (py.PyErr_Occurred() || x < INT_MIN || x > INT_MAX)
                st = bad_value(g, "fmi2GetInteger", i, vr[i], "an fmi2Integer (32 bits)");
            else v[i] = (fmi2Integer)x;
        }
        DECREF(r);
        LEAVE(g, st);
    }
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[])
{
    Instance *g = G;
    PyObject *r;
    size_t i;
    fmi2Status st = fmi2OK;
    ARRAYS(g, "fmi2GetBoolean", vr, v, n)
    {
        ENTER(g, "fmi2GetBoolean", 1)
        r = get_values(g, "get_boolean", vr, n, "fmi2GetBoolean");
        if (r == NULL) LEAVE(g, fmi2Error);
        for (i = 0; i < n && st == fmi2OK; i++) {
            int x = py.PyObject_IsTrue(py.PyList_GetItem(r, (py_ssize)i));
            if (x < 0) st = bad_value(g, "fmi2GetBoolean", i, vr[i], "a Boolean");
            else v[i] = x ? fmi2True : fmi2False;
        }
        DECREF(r);
        LEAVE(g, st);
    }
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[])
{
    Instance *g = G;
    PyObject *r;
    size_t i;
    fmi2Status st = fmi2OK;
    ARRAYS(g, "fmi2GetString", vr, v, n)
    {
        ENTER(g, "fmi2GetString", 1)
        r = get_values(g, "get_string", vr, n, "fmi2GetString");
        if (r == NULL) LEAVE(g, fmi2Error);
        for (i = 0; i < n && st == fmi2OK; i++) {
            const char *x = py.PyUnicode_AsUTF8(py.PyList_GetItem(r, (py_ssize)i));
            if (x == NULL) st = bad_value(g, "fmi2GetString", i, vr[i], "a UTF-8 string");
            else v[i] = x;
        }
        DECREF(g->strings);      /* the strings stay valid until the next fmi2GetString */
        g->strings = r;
        LEAVE(g, st);
    }
}

static fmi2Status set_values(Instance *g, const char *method, PyObject *values, size_t n,
                             const fmi2ValueReference vr[], const char *fmi)
{
    return plain(g, method, tuple(2, vr_list(vr, n), values), fmi) == fmi2Error ? fmi2Error
                                                                                : fmi2OK;
}

/* A list of n Python values made by ``make`` from v[i] (NULL when one cannot be made). */
#define VALUE_LIST(l, n, make)                                                        \
    do {                                                                              \
        size_t k_;                                                                    \
        l = (n) <= (size_t)LONG_MAX ? py.PyList_New((py_ssize)(n)) : NULL;            \
        for (k_ = 0; l != NULL && k_ < (n); k_++) {                                   \
            PyObject *x_ = make;                                                      \
            if (x_ == NULL) {                                                         \
                DECREF(l);                                                            \
                l = NULL;                                                             \
            } else {                                                                  \
                py.PyList_SetItem(l, (py_ssize)k_, x_);                               \
            }                                                                         \
        }                                                                             \
    } while (0)

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[])
{
    Instance *g = G;
    PyObject *l;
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
    {
        ENTER(g, "fmi2SetReal", 0)
        VALUE_LIST(l, n, py.PyFloat_FromDouble(v[k_]));
        LEAVE(g, set_values(g, "set_real", l, n, vr, "fmi2SetReal"));
    }
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[])
{
    Instance *g = G;
    PyObject *l;
    ARRAYS(g, "fmi2SetInteger", vr, v, n)
    {
        ENTER(g, "fmi2SetInteger", 0)
        VALUE_LIST(l, n, py.PyLong_FromLong(v[k_]));
        LEAVE(g, set_values(g, "set_integer", l, n, vr, "fmi2SetInteger"));
    }
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[])
{
    Instance *g = G;
    PyObject *l;
    ARRAYS(g, "fmi2SetBoolean", vr, v, n)
    {
        ENTER(g, "fmi2SetBoolean", 0)
        VALUE_LIST(l, n, py.PyBool_FromLong(v[k_] != 0));
        LEAVE(g, set_values(g, "set_boolean", l, n, vr, "fmi2SetBoolean"));
    }
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[])
{
    Instance *g = G;
    PyObject *l;
    size_t i;
    char msg[256];
    ARRAYS(g, "fmi2SetString", vr, v, n)
    for (i = 0; i < n; i++)
        if (v[i] == NULL) {
            snprintf(msg, sizeof msg, "fmi2SetString: value %zu (of value reference %u) is "
                     "NULL; expected a string", i, (unsigned)vr[i]);
            g->worst = fmi2OK;
            log_error(g, msg);
            return fmi2Error;
        }
    {
        ENTER(g, "fmi2SetString", 0)
        l = n <= (size_t)LONG_MAX ? py.PyList_New((py_ssize)n) : NULL;
        for (i = 0; l != NULL && i < n; i++) {
            PyObject *s = py.PyUnicode_FromString(v[i]);
            if (s == NULL) {         /* not UTF-8 */
                if (py.PyErr_Occurred()) py.PyErr_Clear();
                snprintf(msg, sizeof msg, "fmi2SetString: value %zu (of value reference %u) "
                         "is not UTF-8", i, (unsigned)vr[i]);
                log_error(g, msg);
                DECREF(l);
                LEAVE(g, fmi2Error);
            }
            py.PyList_SetItem(l, (py_ssize)i, s);
        }
        LEAVE(g, set_values(g, "set_string", l, n, vr, "fmi2SetString"));
    }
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

static fmi2Status unsupported(fmi2Component c, const char *what)
{
    Instance *g = G;
    char msg[256];
    if (g == NULL) return fmi2Error;
    snprintf(msg, sizeof msg, "%s is not supported by this FMU", what);
    g->worst = fmi2OK;
    log_error(g, msg);
    return fmi2Error;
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

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    Instance *g = G;
    fmi2Status st;
    int ran = 0;
    (void)noSetPrior;
    /* the published linear step, at the instance's time, for a step it accepts: the
     * tests of the slave's Python, in the same floating-point operations */
    if (g != NULL && g->values != NULL && g->block != NULL && !g->pending && !g->broken &&
        !g->native_refused && g->flags[FLAG_NATIVE] == 1 && isfinite(t) && isfinite(h) &&
        h > 0.0) {
        const double *W = g->block;
        double now = W[NATIVE_TIME], step = W[NATIVE_STEP];
        if (fabs(t - now) <= TIME_RTOL * (fabs(now) > h ? fabs(now) : h) && step > 0.0 &&
            fabs(h - step) <= W[NATIVE_STEP_RTOL] * step && h <= W[NATIVE_STEP_MAX]) {
            ran = run_native(g, h, t + h);
            if (ran == 1) {
                g->last_time = t + h;
                return fmi2OK;
            }
            if (ran == 0) {
                g->native_refused = 1;
                host_log(g, fmi2Warning, "logStatusWarning", "fmi2DoStep: the slave's native "
                         "step program is malformed; this instance runs every step in Python");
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
