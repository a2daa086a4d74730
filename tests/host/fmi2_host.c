/*
 * A small FMI 2.0 co-simulation host, for the tests: what a C or C++ simulator does.
 *
 *   fmi2_host UNZIPDIR MODEL_IDENTIFIER GUID STEPS H OUT_VRS [BAD_STATE_FILE]
 *   fmi2_host --instantiate UNZIPDIR MODEL_IDENTIFIER GUID TYPE RESOURCE_URI
 *   fmi2_host --two DIR1 ID1 GUID1 DIR2 ID2 GUID2 STEPS H
 *   fmi2_host --parallel DIR1 ID1 GUID1 [DIR ID GUID ...]
 *   fmi2_host --abuse UNZIPDIR MODEL_IDENTIFIER GUID REAL_VR
 *
 * The second form only instantiates, with the given fmi2Type (0 model exchange,
 * 1 co-simulation) and resource location, and exits 0 when fmi2Instantiate
 * returned NULL (refused), 1 when it returned an instance. The third loads two FMUs
 * into one process, two instances of each, steps all four, frees them and exits 0.
 * The fourth instantiates each FMU on a thread of its own, all at once, steps each
 * ten times and exits 0 when all succeeded. The fifth makes the calls a careless host
 * makes (see abuse() below) and exits 0 when each is refused with fmi2Error, never
 * crashes, and the instance steps on after each.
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

/* The FMU's linux64 binary under an unzip folder; exits 10 when it cannot be loaded. */
static void *load_fmu(const char *dir, const char *id)
{
    char path[4096];
    void *lib;
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "host: cannot load %s: %s\n", path, dlerror());
        exit(10);
    }
    return lib;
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

#define EXPECT(call, want, what)                                                    \
    do {                                                                           \
        fmi2Status st_ = (call);                                                   \
        if (st_ != (want)) {                                                       \
            fprintf(stderr, "host: %s returned status %d, expected %d\n", what,     \
                    (int)st_, (int)(want));                                        \
            exit(60);                                                              \
        }                                                                          \
        fprintf(stderr, "host: %s: status %d as expected\n", what, (int)st_);      \
    } while (0)

/* What a careless or buggy host does, each followed by a step that must succeed:
 * lastSuccessfulTime after a restore, calls with NULL arrays and pointers, wrong types
 * and unknown value references, a huge state size, fmusim v0.0.39's fmi2FreeFMUstate
 * with the state itself instead of its address, and a garbage *FMUstate on entry. */
static int abuse(int argc, char **argv)
{
    char uri[4200];
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2ValueReference real_vr, bad_vr = 99999, vr0 = 0, vrs[1];
    fmi2Real r[1] = {0.0}, t;
    fmi2Integer i[1] = {0};
    fmi2Boolean b[1] = {fmi2False};
    fmi2String s[1] = {"x"};
    fmi2FMUstate st = NULL, other = NULL, garbage;
    fmi2Byte small[16] = {0};
    size_t size = 0;
    double h = 2.5e-4;
    long k;
    void *lib;
    fmi2Component c;
    if (argc != 6) return 2;
    real_vr = (fmi2ValueReference)strtoul(argv[5], NULL, 10);
    lib = load_fmu(argv[2], argv[3]);
    fmi2InstantiateTYPE *instantiate = sym(lib, "fmi2Instantiate");
    fmi2FreeInstanceTYPE *free_instance = sym(lib, "fmi2FreeInstance");
    fmi2SetupExperimentTYPE *setup = sym(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = sym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exit_init = sym(lib, "fmi2ExitInitializationMode");
    fmi2DoStepTYPE *do_step = sym(lib, "fmi2DoStep");
    fmi2GetRealTYPE *get_real = sym(lib, "fmi2GetReal");
    fmi2SetRealTYPE *set_real = sym(lib, "fmi2SetReal");
    fmi2GetIntegerTYPE *get_int = sym(lib, "fmi2GetInteger");
    fmi2SetIntegerTYPE *set_int = sym(lib, "fmi2SetInteger");
    fmi2GetBooleanTYPE *get_bool = sym(lib, "fmi2GetBoolean");
    fmi2SetBooleanTYPE *set_bool = sym(lib, "fmi2SetBoolean");
    fmi2GetStringTYPE *get_str = sym(lib, "fmi2GetString");
    fmi2SetStringTYPE *set_str = sym(lib, "fmi2SetString");
    fmi2GetRealStatusTYPE *real_status = sym(lib, "fmi2GetRealStatus");
    fmi2GetFMUstateTYPE *get_state = sym(lib, "fmi2GetFMUstate");
    fmi2SetFMUstateTYPE *set_state = sym(lib, "fmi2SetFMUstate");
    fmi2FreeFMUstateTYPE *free_state = sym(lib, "fmi2FreeFMUstate");
    fmi2SerializedFMUstateSizeTYPE *ser_size = sym(lib, "fmi2SerializedFMUstateSize");
    fmi2SerializeFMUstateTYPE *serialize = sym(lib, "fmi2SerializeFMUstate");
    fmi2DeSerializeFMUstateTYPE *deserialize = sym(lib, "fmi2DeSerializeFMUstate");
    fmi2TerminateTYPE *terminate = sym(lib, "fmi2Terminate");

    snprintf(uri, sizeof uri, "file://%s/resources", argv[2]);
    c = instantiate("abuse", fmi2CoSimulation, argv[4], uri, &cb, fmi2False, fmi2False);
    if (c == NULL) {
        fprintf(stderr, "host: fmi2Instantiate returned NULL\n");
        return 12;
    }
    CHECK(setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
    CHECK(enter(c), "fmi2EnterInitializationMode");
    CHECK(exit_init(c), "fmi2ExitInitializationMode");
    for (k = 0; k < 10; k++) CHECK(do_step(c, k * h, h, fmi2True), "fmi2DoStep");
#define NOW ((double)k * h)
#define STEP_ON(what)                                                               \
    do {                                                                           \
        CHECK(do_step(c, NOW, h, fmi2True), what);                                 \
        k++;                                                                       \
    } while (0)

    /* lastSuccessfulTime follows a restore, and a step from there is accepted */
    CHECK(get_state(c, &st), "fmi2GetFMUstate");
    t = 0.0;
    CHECK(real_status(c, fmi2LastSuccessfulTime, &t), "fmi2GetRealStatus");
    if (t != 9 * h + h) {
        fprintf(stderr, "host: lastSuccessfulTime %.17g after 10 steps\n", t);
        return 61;
    }
    for (k = 10; k < 20; k++) CHECK(do_step(c, k * h, h, fmi2True), "fmi2DoStep");
    CHECK(set_state(c, st), "fmi2SetFMUstate");
    CHECK(real_status(c, fmi2LastSuccessfulTime, &t), "fmi2GetRealStatus after restore");
    if (t != 9 * h + h) {
        fprintf(stderr, "host: lastSuccessfulTime %.17g after the restore, expected %.17g\n",
                t, 9 * h + h);
        return 62;
    }
    k = 10;
    STEP_ON("fmi2DoStep at the restored time");

    /* NULL arrays and pointers */
    vrs[0] = real_vr;
    EXPECT(get_real(c, NULL, 1, r), fmi2Error, "fmi2GetReal(vr NULL)");
    EXPECT(get_real(c, vrs, 1, NULL), fmi2Error, "fmi2GetReal(value NULL)");
    EXPECT(set_real(c, NULL, 1, r), fmi2Error, "fmi2SetReal(vr NULL)");
    EXPECT(set_real(c, vrs, 1, NULL), fmi2Error, "fmi2SetReal(value NULL)");
    EXPECT(get_int(c, NULL, 1, i), fmi2Error, "fmi2GetInteger(vr NULL)");
    EXPECT(get_int(c, vrs, 1, NULL), fmi2Error, "fmi2GetInteger(value NULL)");
    EXPECT(set_int(c, NULL, 1, i), fmi2Error, "fmi2SetInteger(vr NULL)");
    EXPECT(set_int(c, vrs, 1, NULL), fmi2Error, "fmi2SetInteger(value NULL)");
    EXPECT(get_bool(c, NULL, 1, b), fmi2Error, "fmi2GetBoolean(vr NULL)");
    EXPECT(get_bool(c, vrs, 1, NULL), fmi2Error, "fmi2GetBoolean(value NULL)");
    EXPECT(set_bool(c, NULL, 1, b), fmi2Error, "fmi2SetBoolean(vr NULL)");
    EXPECT(set_bool(c, vrs, 1, NULL), fmi2Error, "fmi2SetBoolean(value NULL)");
    EXPECT(get_str(c, NULL, 1, s), fmi2Error, "fmi2GetString(vr NULL)");
    EXPECT(get_str(c, vrs, 1, NULL), fmi2Error, "fmi2GetString(value NULL)");
    EXPECT(set_str(c, NULL, 1, s), fmi2Error, "fmi2SetString(vr NULL)");
    EXPECT(set_str(c, vrs, 1, NULL), fmi2Error, "fmi2SetString(value NULL)");
    EXPECT(get_real(c, NULL, 0, NULL), fmi2OK, "fmi2GetReal of nothing");
    EXPECT(get_state(c, NULL), fmi2Error, "fmi2GetFMUstate(NULL)");
    EXPECT(set_state(c, NULL), fmi2Error, "fmi2SetFMUstate(NULL)");
    EXPECT(ser_size(c, st, NULL), fmi2Error, "fmi2SerializedFMUstateSize(size NULL)");
    EXPECT(ser_size(c, NULL, &size), fmi2Error, "fmi2SerializedFMUstateSize(state NULL)");
    EXPECT(serialize(c, st, NULL, 100), fmi2Error, "fmi2SerializeFMUstate(buffer NULL)");
    EXPECT(deserialize(c, NULL, 100, &other), fmi2Error, "fmi2DeSerializeFMUstate(bytes NULL)");
    EXPECT(deserialize(c, small, sizeof small, NULL), fmi2Error,
           "fmi2DeSerializeFMUstate(state NULL)");
    EXPECT(real_status(c, fmi2LastSuccessfulTime, NULL), fmi2Error, "fmi2GetRealStatus(NULL)");
    STEP_ON("fmi2DoStep after the NULL calls");

    /* wrong types and unknown value references */
    EXPECT(get_int(c, &vr0, 1, i), fmi2Error, "fmi2GetInteger of the Real at vr 0");
    STEP_ON("fmi2DoStep after fmi2GetInteger of a Real");
    EXPECT(get_str(c, &real_vr, 1, s), fmi2Error, "fmi2GetString of a Real");
    STEP_ON("fmi2DoStep after fmi2GetString of a Real");
    EXPECT(get_bool(c, &real_vr, 1, b), fmi2Error, "fmi2GetBoolean of a Real");
    STEP_ON("fmi2DoStep after fmi2GetBoolean of a Real");
    EXPECT(set_int(c, &real_vr, 1, i), fmi2Error, "fmi2SetInteger of a Real");
    STEP_ON("fmi2DoStep after fmi2SetInteger of a Real");
    EXPECT(get_int(c, &bad_vr, 1, i), fmi2Error, "fmi2GetInteger of an unknown vr");
    EXPECT(set_int(c, &bad_vr, 1, i), fmi2Error, "fmi2SetInteger of an unknown vr");
    EXPECT(get_bool(c, &bad_vr, 1, b), fmi2Error, "fmi2GetBoolean of an unknown vr");
    EXPECT(set_bool(c, &bad_vr, 1, b), fmi2Error, "fmi2SetBoolean of an unknown vr");
    EXPECT(get_str(c, &bad_vr, 1, s), fmi2Error, "fmi2GetString of an unknown vr");
    EXPECT(set_str(c, &bad_vr, 1, s), fmi2Error, "fmi2SetString of an unknown vr");
    EXPECT(get_real(c, &bad_vr, 1, r), fmi2Error, "fmi2GetReal of an unknown vr");
    EXPECT(set_real(c, &bad_vr, 1, r), fmi2Error, "fmi2SetReal of an unknown vr");
    STEP_ON("fmi2DoStep after the unknown value references");

    /* a state size that no buffer has: refused before a byte is read */
    EXPECT(deserialize(c, small, (size_t)1 << 62, &other), fmi2Error,
           "fmi2DeSerializeFMUstate of 2**62 bytes");
    EXPECT(deserialize(c, small, (size_t)-1, &other), fmi2Error,
           "fmi2DeSerializeFMUstate of SIZE_MAX bytes");
    STEP_ON("fmi2DoStep after the huge sizes");

    /* a garbage *FMUstate on entry is not taken for a state to replace */
    garbage = (fmi2FMUstate)small;
    CHECK(get_state(c, &garbage), "fmi2GetFMUstate over garbage");
    if (garbage == (fmi2FMUstate)small) return 63;
    CHECK(ser_size(c, garbage, &size), "fmi2SerializedFMUstateSize");
    CHECK(free_state(c, &garbage), "fmi2FreeFMUstate");

    /* fmusim v0.0.39: the state itself where its address belongs */
    CHECK(free_state(c, (fmi2FMUstate *)st), "fmi2FreeFMUstate(the state itself)");
    EXPECT(set_state(c, st), fmi2Error, "fmi2SetFMUstate of the freed state");
    EXPECT(ser_size(c, st, &size), fmi2Error, "fmi2SerializedFMUstateSize of the freed state");
    STEP_ON("fmi2DoStep after the freed state");
    CHECK(get_state(c, &other), "fmi2GetFMUstate again");
    CHECK(free_state(c, &other), "fmi2FreeFMUstate");
    if (other != NULL) return 64;
    CHECK(free_state(c, &other), "fmi2FreeFMUstate of NULL");
    STEP_ON("fmi2DoStep at the end");
    CHECK(terminate(c), "fmi2Terminate");
    free_instance(c);
    dlclose(lib);
    printf("ok abuse %s\n", argv[3]);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc > 1 && strcmp(argv[1], "--abuse") == 0) return abuse(argc, argv);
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

    char uri[4200];
    void *lib = load_fmu(dir, id);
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
