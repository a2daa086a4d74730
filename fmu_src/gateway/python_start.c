/*
 * Starting a Python in a host that runs none (C and C++ hosts): once per process, the
 * first of $AVIS_FMU_PYTHON, the Python the FMU was built with (resources/python.txt)
 * and python3 on PATH whose probe imports numpy and scipy. Its libpython is loaded
 * locally, initialised with that Python's home and sys.path through the PyConfig API
 * (no environment variables are set), made global once it runs, and never finalised,
 * so no interpreter teardown runs at process exit. A candidate that cannot start is
 * skipped, with its reason, for the next one.
 */
#include "avis.h"

#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include <wchar.h>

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

/* The libpython this library started (NULL: the host's Python, or none yet). */
void *started_python(void)
{
    return py_lib;
}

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

void read_first_line(const char *file, char *out, size_t n)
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
int ensure_python(const char *resources, char *err, size_t n, char *note, size_t nn)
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
