/*
 * host.c - a minimal FMI 2.0 co-simulation host in C (no Python in the process).
 *
 * usage: host UNZIPDIR MODEL_IDENTIFIER GUID INPUTS OUTPUTS
 *
 *   UNZIPDIR          the extracted FMU (binaries/linux64/<MODEL_IDENTIFIER>.so inside)
 *   INPUTS            "vr=value,vr=value,..." Real inputs held fixed, or "-" for none
 *   OUTPUTS           "vr,vr,..." Real variables to print
 *
 * The sequence (the same as tests/test_c_host.py drives through fmpy):
 *
 *   fmi2Instantiate(resource URI = file:// URI of UNZIPDIR/resources, percent-encoded)
 *   fmi2SetupExperiment(start 0, stop N_STEPS * H), fmi2EnterInitializationMode,
 *   fmi2SetReal(inputs), fmi2ExitInitializationMode, print row 0;
 *   for k = 0 .. N_STEPS-1: at k = SAVE_AT fmi2GetFMUstate and fmi2SerializeFMUstate;
 *       fmi2SetReal(inputs), fmi2DoStep(t_k = k H, H), print row k+1;
 *   fmi2SetFMUstate(saved): print row SAVE_AT, re-step to the end ("rollback");
 *   fmi2DeSerializeFMUstate + fmi2SetFMUstate: the same again ("deserialized");
 *   fmi2Terminate, fmi2FreeInstance (the library is never dlclose'd).
 *
 * Output: CSV on stdout, "phase,step,time,vr<N>,...", every number with %.17g (exact
 * round trip).  Any FMI call returning more than fmi2Warning: message on stderr, exit 1.
 *
 * Teardown: the process ends with fflush(stdout) and _exit(0).  pythonfmu 0.7.0 FMUs can
 * crash a process in its exit handlers (libgfortran's, after pythonfmu's interpreter
 * shutdown) although the run was correct; _exit skips the exit handlers.
 */
#define _XOPEN_SOURCE 700 /* POSIX 2008 with XSI: realpath, _exit, dlopen */

#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define N_STEPS 100
#define H 0.01
#define SAVE_AT 50
#define MAX_VARS 256

/* ---- the FMI functions this host calls -------------------------------------------------- */
typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *freeInstance;
    fmi2SetupExperimentTYPE *setupExperiment;
    fmi2EnterInitializationModeTYPE *enterInitializationMode;
    fmi2ExitInitializationModeTYPE *exitInitializationMode;
    fmi2TerminateTYPE *terminate;
    fmi2GetRealTYPE *getReal;
    fmi2SetRealTYPE *setReal;
    fmi2DoStepTYPE *doStep;
    fmi2GetFMUstateTYPE *getFMUstate;
    fmi2SetFMUstateTYPE *setFMUstate;
    fmi2FreeFMUstateTYPE *freeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *serializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *serializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *deSerializeFMUstate;
} Api;

static void die(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fputs("host: ", stderr);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    fflush(stdout);
    fflush(stderr);
    _exit(1);
}

static void *symbol(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (f == NULL)
        die("the FMU's binary has no %s: %s", name, dlerror());
    return f;
}

static void load_api(void *lib, Api *api)
{
    /* dlsym returns void*; POSIX guarantees the conversion to a function pointer works */
#define LOAD(field, name) *(void **)(&api->field) = symbol(lib, name)
    LOAD(instantiate, "fmi2Instantiate");
    LOAD(freeInstance, "fmi2FreeInstance");
    LOAD(setupExperiment, "fmi2SetupExperiment");
    LOAD(enterInitializationMode, "fmi2EnterInitializationMode");
    LOAD(exitInitializationMode, "fmi2ExitInitializationMode");
    LOAD(terminate, "fmi2Terminate");
    LOAD(getReal, "fmi2GetReal");
    LOAD(setReal, "fmi2SetReal");
    LOAD(doStep, "fmi2DoStep");
    LOAD(getFMUstate, "fmi2GetFMUstate");
    LOAD(setFMUstate, "fmi2SetFMUstate");
    LOAD(freeFMUstate, "fmi2FreeFMUstate");
    LOAD(serializedFMUstateSize, "fmi2SerializedFMUstateSize");
    LOAD(serializeFMUstate, "fmi2SerializeFMUstate");
    LOAD(deSerializeFMUstate, "fmi2DeSerializeFMUstate");
#undef LOAD
}

static void check(fmi2Status status, const char *call)
{
    if (status > fmi2Warning)
        die("%s returned status %d", call, (int)status);
}

/* ---- FMI callbacks ---------------------------------------------------------------------- */
/* The message is a printf format; any arguments follow it. */
static void logger(fmi2ComponentEnvironment env, fmi2String instanceName, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s] %s (status %d): ", category != NULL ? category : "",
            instanceName != NULL ? instanceName : "", (int)status);
    vfprintf(stderr, message, ap);
    fputc('\n', stderr);
    va_end(ap);
}

/* ---- the resource URI --------------------------------------------------------------------- */
/* file:// URI of an absolute path, every byte but unreserved ones and '/' percent-encoded
 * (RFC 3986), as Python's pathlib.Path.as_uri() writes it. */
static void file_uri(const char *path, char *uri, size_t n)
{
    static const char hex[] = "0123456789ABCDEF";
    size_t j = (size_t)snprintf(uri, n, "file://");
    for (const unsigned char *p = (const unsigned char *)path; *p != '\0'; p++) {
        int plain = (*p >= 'A' && *p <= 'Z') || (*p >= 'a' && *p <= 'z') || (*p >= '0' && *p <= '9') ||
                    *p == '-' || *p == '.' || *p == '_' || *p == '~' || *p == '/';
        if (j + 4 >= n)
            die("resource path too long");
        if (plain) {
            uri[j++] = (char)*p;
        } else {
            uri[j++] = '%';
            uri[j++] = hex[*p >> 4];
            uri[j++] = hex[*p & 15];
        }
    }
    uri[j] = '\0';
}

/* ---- arguments ------------------------------------------------------------------------------ */
static size_t parse_inputs(const char *arg, fmi2ValueReference vr[], fmi2Real value[])
{
    size_t n = 0;
    if (strcmp(arg, "-") == 0)
        return 0;
    const char *p = arg;
    while (*p != '\0') {
        char *end;
        if (n == MAX_VARS)
            die("too many inputs");
        unsigned long r = strtoul(p, &end, 10);
        if (end == p || *end != '=')
            die("bad INPUTS near '%s' (want vr=value,...)", p);
        p = end + 1;
        double v = strtod(p, &end);
        if (end == p || (*end != ',' && *end != '\0'))
            die("bad value near '%s'", p);
        vr[n] = (fmi2ValueReference)r;
        value[n] = v;
        n++;
        p = *end == ',' ? end + 1 : end;
    }
    return n;
}

static size_t parse_outputs(const char *arg, fmi2ValueReference vr[])
{
    size_t n = 0;
    const char *p = arg;
    while (*p != '\0') {
        char *end;
        if (n == MAX_VARS)
            die("too many outputs");
        unsigned long r = strtoul(p, &end, 10);
        if (end == p || (*end != ',' && *end != '\0'))
            die("bad OUTPUTS near '%s' (want vr,vr,...)", p);
        vr[n++] = (fmi2ValueReference)r;
        p = *end == ',' ? end + 1 : end;
    }
    return n;
}

/* ---- the run ------------------------------------------------------------------------------- */
typedef struct {
    const Api *api;
    fmi2Component c;
    size_t n_in, n_out;
    fmi2ValueReference in_vr[MAX_VARS], out_vr[MAX_VARS];
    fmi2Real in_value[MAX_VARS];
} Run;

static void print_row(const Run *run, const char *phase, int k)
{
    fmi2Real y[MAX_VARS];
    check(run->api->getReal(run->c, run->out_vr, run->n_out, y), "fmi2GetReal");
    printf("%s,%d,%.17g", phase, k, k * H);
    for (size_t i = 0; i < run->n_out; i++)
        printf(",%.17g", y[i]);
    putchar('\n');
}

/* steps k0 .. N_STEPS-1, printing rows k0+1 .. N_STEPS; saves the state at k = save_at */
static void step_from(const Run *run, const char *phase, int k0, int save_at, fmi2FMUstate *saved,
                      fmi2Byte **blob, size_t *blob_size)
{
    for (int k = k0; k < N_STEPS; k++) {
        if (k == save_at) {
            check(run->api->getFMUstate(run->c, saved), "fmi2GetFMUstate");
            check(run->api->serializedFMUstateSize(run->c, *saved, blob_size), "fmi2SerializedFMUstateSize");
            *blob = (fmi2Byte *)malloc(*blob_size);
            if (*blob == NULL)
                die("out of memory");
            check(run->api->serializeFMUstate(run->c, *saved, *blob, *blob_size), "fmi2SerializeFMUstate");
        }
        if (run->n_in > 0)
            check(run->api->setReal(run->c, run->in_vr, run->n_in, run->in_value), "fmi2SetReal");
        /* t_k = k H, never a running sum; a later rollback is coming: noSetFMUStatePriorToCurrentPoint false */
        check(run->api->doStep(run->c, k * H, H, fmi2False), "fmi2DoStep");
        print_row(run, phase, k + 1);
    }
}

int main(int argc, char **argv)
{
    if (argc != 6)
        die("usage: host UNZIPDIR MODEL_IDENTIFIER GUID INPUTS OUTPUTS");
    const char *unzipdir = argv[1], *model_identifier = argv[2], *guid = argv[3];

    char dir[PATH_MAX], path[PATH_MAX + 256], uri[4 * PATH_MAX + 16];
    if (realpath(unzipdir, dir) == NULL)
        die("no such folder: %s", unzipdir);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model_identifier);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL)
        die("dlopen %s: %s", path, dlerror());
    Api api;
    load_api(lib, &api);
    snprintf(path, sizeof path, "%s/resources", dir);
    file_uri(path, uri, sizeof uri);

    Run run;
    memset(&run, 0, sizeof run);
    run.api = &api;
    run.n_in = parse_inputs(argv[4], run.in_vr, run.in_value);
    run.n_out = parse_outputs(argv[5], run.out_vr);

    /* the callbacks must outlive the instance */
    static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    run.c = api.instantiate("host", fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
    if (run.c == NULL)
        die("fmi2Instantiate failed (resources %s)", uri);
    check(api.setupExperiment(run.c, fmi2False, 0.0, 0.0, fmi2True, N_STEPS * H), "fmi2SetupExperiment");
    check(api.enterInitializationMode(run.c), "fmi2EnterInitializationMode");
    if (run.n_in > 0)
        check(api.setReal(run.c, run.in_vr, run.n_in, run.in_value), "fmi2SetReal");
    check(api.exitInitializationMode(run.c), "fmi2ExitInitializationMode");

    printf("phase,step,time");
    for (size_t i = 0; i < run.n_out; i++)
        printf(",vr%u", run.out_vr[i]);
    putchar('\n');

    /* the straight run, saving the state at step SAVE_AT */
    fmi2FMUstate saved = NULL, restored = NULL;
    fmi2Byte *blob = NULL;
    size_t blob_size = 0;
    print_row(&run, "run", 0);
    step_from(&run, "run", 0, SAVE_AT, &saved, &blob, &blob_size);

    /* back to the saved state and on again */
    check(api.setFMUstate(run.c, saved), "fmi2SetFMUstate");
    print_row(&run, "rollback", SAVE_AT);
    step_from(&run, "rollback", SAVE_AT, -1, NULL, NULL, NULL);

    /* the same from the serialized copy */
    check(api.deSerializeFMUstate(run.c, blob, blob_size, &restored), "fmi2DeSerializeFMUstate");
    check(api.setFMUstate(run.c, restored), "fmi2SetFMUstate");
    print_row(&run, "deserialized", SAVE_AT);
    step_from(&run, "deserialized", SAVE_AT, -1, NULL, NULL, NULL);

    check(api.freeFMUstate(run.c, &saved), "fmi2FreeFMUstate");
    check(api.freeFMUstate(run.c, &restored), "fmi2FreeFMUstate");
    free(blob);
    check(api.terminate(run.c), "fmi2Terminate");
    api.freeInstance(run.c);

    /* see the teardown note at the top: flush, then leave without the exit handlers */
    fflush(stdout);
    fflush(stderr);
    _exit(0);
}
