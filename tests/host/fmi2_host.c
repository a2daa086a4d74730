/*
 * A small FMI 2.0 co-simulation host, for the tests: what a C or C++ simulator does.
 *
 *   fmi2_host UNZIPDIR MODEL_IDENTIFIER GUID STEPS H OUT_VRS [BAD_STATE_FILE]
 *   fmi2_host --instantiate UNZIPDIR MODEL_IDENTIFIER GUID TYPE RESOURCE_URI
 *   fmi2_host --two DIR1 ID1 GUID1 DIR2 ID2 GUID2 STEPS H
 *   fmi2_host --parallel DIR1 ID1 GUID1 [DIR ID GUID ...]
 *
 * The second form only instantiates, with the given fmi2Type (0 model exchange,
 * 1 co-simulation) and resource location, and exits 0 when fmi2Instantiate
 * returned NULL (refused), 1 when it returned an instance. The third loads two FMUs
 * into one process, two instances of each, steps all four, frees them and exits 0.
 * The fourth instantiates each FMU on a thread of its own, all at once, steps each
 * ten times and exits 0 when all succeeded.
 *
 * Loads UNZIPDIR/binaries/linux64/MODEL_IDENTIFIER.so, instantiates, initialises and
 * takes STEPS steps of H; saves the FMU state (get and serialise), takes STEPS more
 * steps recording the Real outputs OUT_VRS (comma-separated value references), then
 * restores the state twice (set, and deserialise + set) and checks that both reruns
 * are bit-identical to the first. With BAD_STATE_FILE it deserialises those bytes and
 * requires fmi2Error (never fmi2Fatal) and an instance that still steps. Frees,
 * unloads the library and exits 0 when all of it holds; every failure prints what
 * failed and exits non-zero.
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define CHECK(call, what)                                                          \
    do {                                                                           \
        fmi2Status st_ = (call);                                                   \
        if (st_ != fmi2OK) {                                                       \
            fprintf(stderr, "host: %s returned status %d\n", what, (int)st_);      \
            exit(20);                                                              \
        }                                                                          \
    } while (0)

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    char text[4096];
    va_list ap;
    (void)env;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message, ap);
    va_end(ap);
    fprintf(stderr, "[%s|%d|%s] %s\n", name ? name : "", (int)status,
            category ? category : "", text);
}

static void *sym(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (f == NULL) {
        fprintf(stderr, "host: the library lacks %s\n", name);
        exit(11);
    }
    return f;
}

static int instantiate_only(int argc, char **argv)
{
    char path[4096];
    void *lib;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    if (argc != 7) return 2;
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[2], argv[3]);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "host: cannot load %s: %s\n", path, dlerror());
        return 10;
    }
    instantiate = sym(lib, "fmi2Instantiate");
    free_instance = sym(lib, "fmi2FreeInstance");
    c = instantiate("host", (fmi2Type)atoi(argv[5]), argv[4], argv[6], &cb, fmi2False,
                    fmi2False);
    if (c == NULL) {
        printf("refused\n");
        return 0;
    }
    free_instance(c);
    printf("instantiated\n");
    return 1;
}

static int two_fmus(int argc, char **argv)
{
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c[4];
    fmi2DoStepTYPE *step[2];
    fmi2FreeInstanceTYPE *free_instance[2];
    void *lib[2];
    char path[4096], uri[4200];
    int steps, f, i;
    double h;
    if (argc != 10) return 2;
    steps = atoi(argv[8]);
    h = atof(argv[9]);
    for (f = 0; f < 2; f++) {
        const char *dir = argv[2 + 3 * f], *id = argv[3 + 3 * f], *guid = argv[4 + 3 * f];
        fmi2InstantiateTYPE *instantiate;
        fmi2SetupExperimentTYPE *setup;
        fmi2EnterInitializationModeTYPE *enter;
        fmi2ExitInitializationModeTYPE *exit_init;
        snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
        lib[f] = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (lib[f] == NULL) {
            fprintf(stderr, "host: cannot load %s: %s\n", path, dlerror());
            return 10;
        }
        instantiate = sym(lib[f], "fmi2Instantiate");
        setup = sym(lib[f], "fmi2SetupExperiment");
        enter = sym(lib[f], "fmi2EnterInitializationMode");
        exit_init = sym(lib[f], "fmi2ExitInitializationMode");
        step[f] = sym(lib[f], "fmi2DoStep");
        free_instance[f] = sym(lib[f], "fmi2FreeInstance");
        snprintf(uri, sizeof uri, "file://%s/resources", dir);
        for (i = 0; i < 2; i++) {
            fmi2Component x = instantiate(i ? "second" : "first", fmi2CoSimulation, guid, uri,
                                          &cb, fmi2False, fmi2False);
            if (x == NULL) {
                fprintf(stderr, "host: fmi2Instantiate of %s returned NULL\n", id);
                return 12;
            }
            CHECK(setup(x, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
            CHECK(enter(x), "fmi2EnterInitializationMode");
            CHECK(exit_init(x), "fmi2ExitInitializationMode");
            c[2 * f + i] = x;
        }
    }
    for (long k = 0; k < steps; k++)
        for (i = 0; i < 4; i++) CHECK(step[i / 2](c[i], k * h, h, fmi2True), "fmi2DoStep");
    for (i = 0; i < 4; i++) free_instance[i / 2](c[i]);
    dlclose(lib[1]);
    dlclose(lib[0]);
    printf("ok two FMUs, four instances\n");
    return 0;
}

typedef struct {
    const char *dir, *id, *guid;
    int ok;
} Job;

static pthread_barrier_t barrier;

static void *parallel_job(void *arg)
{
    Job *j = (Job *)arg;
    char path[4096], uri[4200];
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", j->dir, j->id);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) return NULL;
    fmi2InstantiateTYPE *instantiate = sym(lib, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = sym(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = sym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exit_init = sym(lib, "fmi2ExitInitializationMode");
    fmi2DoStepTYPE *do_step = sym(lib, "fmi2DoStep");
    fmi2FreeInstanceTYPE *free_instance = sym(lib, "fmi2FreeInstance");
    snprintf(uri, sizeof uri, "file://%s/resources", j->dir);
    pthread_barrier_wait(&barrier);             /* all instantiate at once */
    fmi2Component c = instantiate(j->id, fmi2CoSimulation, j->guid, uri, &cb, fmi2False,
                                  fmi2False);
    if (c == NULL) return NULL;
    int ok = setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK && enter(c) == fmi2OK
             && exit_init(c) == fmi2OK;
    for (int k = 0; ok && k < 10; k++) ok = do_step(c, k * 2.5e-4, 2.5e-4, fmi2True) == fmi2OK;
    free_instance(c);
    j->ok = ok;
    return NULL;
}

static int parallel(int argc, char **argv)
{
    int n = (argc - 2) / 3;
    Job jobs[8];
    pthread_t th[8];
    if (n < 1 || n > 8 || (argc - 2) % 3 != 0) return 2;
    pthread_barrier_init(&barrier, NULL, (unsigned)n);
    for (int i = 0; i < n; i++) {
        jobs[i] = (Job){argv[2 + 3 * i], argv[3 + 3 * i], argv[4 + 3 * i], 0};
        pthread_create(&th[i], NULL, parallel_job, &jobs[i]);
    }
    int ok = 1;
    for (int i = 0; i < n; i++) {
        pthread_join(th[i], NULL);
        if (!jobs[i].ok) {
            fprintf(stderr, "host: %s failed on its thread\n", jobs[i].id);
            ok = 0;
        }
    }
    if (ok) printf("ok %d FMUs in parallel\n", n);
    return ok ? 0 : 50;
}

int main(int argc, char **argv)
{
    if (argc > 1 && strcmp(argv[1], "--parallel") == 0) return parallel(argc, argv);
    if (argc > 1 && strcmp(argv[1], "--instantiate") == 0) return instantiate_only(argc, argv);
    if (argc > 1 && strcmp(argv[1], "--two") == 0) return two_fmus(argc, argv);
    if (argc < 7) {
        fprintf(stderr, "usage: %s UNZIPDIR ID GUID STEPS H OUT_VRS [BAD_STATE_FILE]\n",
                argv[0]);
        return 2;
    }
    const char *dir = argv[1], *id = argv[2], *guid = argv[3];
    int steps = atoi(argv[4]);
    double h = atof(argv[5]);
    fmi2ValueReference vrs[256];
    size_t nvr = 0;
    for (char *tok = strtok(argv[6], ","); tok && nvr < 256; tok = strtok(NULL, ","))
        vrs[nvr++] = (fmi2ValueReference)strtoul(tok, NULL, 10);

    char path[4096], uri[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "host: cannot load %s: %s\n", path, dlerror());
        return 10;
    }
    fmi2InstantiateTYPE *instantiate = sym(lib, "fmi2Instantiate");
    fmi2FreeInstanceTYPE *free_instance = sym(lib, "fmi2FreeInstance");
    fmi2SetupExperimentTYPE *setup = sym(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = sym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exit_init = sym(lib, "fmi2ExitInitializationMode");
    fmi2DoStepTYPE *do_step = sym(lib, "fmi2DoStep");
    fmi2GetRealTYPE *get_real = sym(lib, "fmi2GetReal");
    fmi2GetFMUstateTYPE *get_state = sym(lib, "fmi2GetFMUstate");
    fmi2SetFMUstateTYPE *set_state = sym(lib, "fmi2SetFMUstate");
    fmi2FreeFMUstateTYPE *free_state = sym(lib, "fmi2FreeFMUstate");
    fmi2SerializedFMUstateSizeTYPE *ser_size = sym(lib, "fmi2SerializedFMUstateSize");
    fmi2SerializeFMUstateTYPE *serialize = sym(lib, "fmi2SerializeFMUstate");
    fmi2DeSerializeFMUstateTYPE *deserialize = sym(lib, "fmi2DeSerializeFMUstate");
    fmi2TerminateTYPE *terminate = sym(lib, "fmi2Terminate");

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    fmi2Component c = instantiate("host", fmi2CoSimulation, guid, uri, &cb, fmi2False,
                                  fmi2False);
    if (c == NULL) {
        fprintf(stderr, "host: fmi2Instantiate returned NULL\n");
        return 12;
    }
    CHECK(setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
    CHECK(enter(c), "fmi2EnterInitializationMode");
    CHECK(exit_init(c), "fmi2ExitInitializationMode");
    long k = 0;
    for (; k < steps; k++) CHECK(do_step(c, k * h, h, fmi2True), "fmi2DoStep");

    fmi2FMUstate saved = NULL;
    CHECK(get_state(c, &saved), "fmi2GetFMUstate");
    size_t size = 0;
    CHECK(ser_size(c, saved, &size), "fmi2SerializedFMUstateSize");
    fmi2Byte *bytes = malloc(size);
    CHECK(serialize(c, saved, bytes, size), "fmi2SerializeFMUstate");

    double *run[3];
    for (int r = 0; r < 3; r++) {
        run[r] = calloc((size_t)steps * nvr + 1, sizeof(double));
        if (r == 1) CHECK(set_state(c, saved), "fmi2SetFMUstate");
        if (r == 2) {
            fmi2FMUstate back = NULL;
            CHECK(deserialize(c, bytes, size, &back), "fmi2DeSerializeFMUstate");
            CHECK(set_state(c, back), "fmi2SetFMUstate (deserialised)");
            CHECK(free_state(c, &back), "fmi2FreeFMUstate (deserialised)");
        }
        for (long j = 0; j < steps; j++) {
            CHECK(do_step(c, (k + j) * h, h, fmi2True), "fmi2DoStep");
            CHECK(get_real(c, vrs, nvr, run[r] + j * nvr), "fmi2GetReal");
        }
    }
    for (int r = 1; r < 3; r++)
        if (memcmp(run[0], run[r], (size_t)steps * nvr * sizeof(double)) != 0) {
            fprintf(stderr, "host: the run after restore %d differs from the first\n", r);
            return 30;
        }
    CHECK(free_state(c, &saved), "fmi2FreeFMUstate");

    if (argc > 7) {
        FILE *f = fopen(argv[7], "rb");
        if (f == NULL) {
            fprintf(stderr, "host: cannot read %s\n", argv[7]);
            return 2;
        }
        static fmi2Byte bad[1 << 20];
        size_t nbad = fread(bad, 1, sizeof bad, f);
        fclose(f);
        fmi2FMUstate s = NULL;
        fmi2Status st = deserialize(c, bad, nbad, &s);
        if (st == fmi2OK) {          /* accepted as bytes: setting it must be refused */
            st = set_state(c, s);
            free_state(c, &s);
        }
        if (st != fmi2Error) {
            fprintf(stderr, "host: bad state bytes gave status %d, expected fmi2Error (3)\n",
                    (int)st);
            return 40;
        }
        /* and the instance goes on */
        /* the last rerun ended at (k + steps) h */
        CHECK(do_step(c, (k + steps) * h, h, fmi2True), "fmi2DoStep after bad state");
    }
    CHECK(terminate(c), "fmi2Terminate");
    free_instance(c);
    dlclose(lib);
    printf("ok %s %zu bytes of state\n", id, size);
    return 0;
}
