/*
 * fmu_common.c - FMI 2.0 co-simulation functions shared by heactv's C test FMUs.
 *
 * What a master meets here (deliberately as strict as the Modelica Reference FMUs):
 *
 *  - The call sequence of FMI 2.0 co-simulation (section 4.2.4): every function checks
 *    the phase of the instance and answers a call that is not allowed there with
 *    fmi2Error ("Illegal call sequence").  After fmi2Error the instance is in the
 *    error phase: only getters, fmi2SetFMUstate (back to a saved state), fmi2Reset
 *    and fmi2FreeInstance remain legal.
 *  - fmi2SetDebugLogging accepts only the categories declared in modelDescription.xml
 *    (logEvents, logStatusDiscard, logStatusError); any other name is fmi2Error.
 *  - fmi2DoStep requires currentCommunicationPoint to be the instance's time, a step
 *    size > 0, and (with a stop time) not to step past fmi2SetupExperiment's stopTime.
 *  - Fixed parameters can be set only before fmi2ExitInitializationMode, inputs until
 *    the end, outputs never except an initial="exact" one while instantiated (its start
 *    value); non-finite values are refused.
 *  - A model step that cannot be taken leaves the state as it was and returns
 *    fmi2Discard (phase stepFailed).
 *  - The FMU state is a plain copy of ModelData and the phase; its serialized form is a
 *    header (magic, GUID, payload size) and the raw bytes (same-machine only).
 *
 * Error and fatal messages are always passed to the logger (they explain a failed call);
 * other messages only when logging is on and their category is enabled.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmu_common.h"

/* ---- phases of an instance (FMI 2.0 co-simulation state machine) ------------------- */
enum {
    PHASE_INSTANTIATED = 1u << 0,
    PHASE_INIT         = 1u << 1, /* initialization mode */
    PHASE_STEP_DONE    = 1u << 2, /* stepComplete: ready for fmi2DoStep */
    PHASE_STEP_FAILED  = 1u << 3, /* the last fmi2DoStep returned fmi2Discard */
    PHASE_TERMINATED   = 1u << 4,
    PHASE_ERROR        = 1u << 5,
    PHASE_FATAL        = 1u << 6
};

#define ANY_LIVE (PHASE_INSTANTIATED | PHASE_INIT | PHASE_STEP_DONE | PHASE_STEP_FAILED | \
                  PHASE_TERMINATED | PHASE_ERROR)
#define MASK_GET (PHASE_INIT | PHASE_STEP_DONE | PHASE_STEP_FAILED | PHASE_TERMINATED | PHASE_ERROR)
#define MASK_SET (PHASE_INSTANTIATED | PHASE_INIT | PHASE_STEP_DONE)

/* ---- log categories (the same names as <LogCategories> in modelDescription.xml) ---- */
enum { LOG_EVENTS, LOG_STATUS_DISCARD, LOG_STATUS_ERROR, N_LOG_CATEGORIES };
static const char *const log_category_names[N_LOG_CATEGORIES] = {
    "logEvents", "logStatusDiscard", "logStatusError"
};

/* What an FMU state holds: everything that evolves. */
typedef struct {
    ModelData m;
    unsigned phase;
    double start_time;
    int stop_time_defined;
    double stop_time;
} Snapshot;

typedef struct {
    Snapshot s;                               /* the live state */
    fmi2CallbackFunctions cb;                 /* copied at instantiation */
    char *instance_name;
    char *resource_location;                  /* fmuResourceLocation as given (may be NULL) */
    int logging_on;
    int category_on[N_LOG_CATEGORIES];
} Instance;

/* Serialized state: this header, then the Snapshot's bytes. */
#define STATE_MAGIC "HCFMUST1"
typedef struct {
    char magic[8];
    char guid[64];
    uint64_t payload_size;
} StateHeader;

/* ---- helpers ------------------------------------------------------------------------ */
static char *copy_string(const fmi2CallbackFunctions *cb, const char *s)
{
    if (s == NULL)
        return NULL;
    size_t n = strlen(s) + 1;
    char *p = (char *)cb->allocateMemory(n, 1);
    if (p != NULL)
        memcpy(p, s, n);
    return p;
}

/* The logger treats the message as a printf format: double every '%'. */
static void escape_percent(const char *in, char *out, size_t n)
{
    size_t j = 0;
    for (size_t i = 0; in[i] != '\0' && j + 2 < n; i++) {
        out[j++] = in[i];
        if (in[i] == '%')
            out[j++] = '%';
    }
    out[j] = '\0';
}

static void vlog(Instance *inst, fmi2Status status, int category, const char *fmt, va_list ap)
{
    if (inst == NULL || inst->cb.logger == NULL)
        return;
    int always = status == fmi2Error || status == fmi2Fatal;
    if (!always && !(inst->logging_on && inst->category_on[category]))
        return;
    char raw[1024], msg[2048];
    vsnprintf(raw, sizeof raw, fmt, ap);
    escape_percent(raw, msg, sizeof msg);
    inst->cb.logger(inst->cb.componentEnvironment, inst->instance_name, status,
                    log_category_names[category], msg);
}

static void log_event(Instance *inst, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vlog(inst, fmi2OK, LOG_EVENTS, fmt, ap);
    va_end(ap);
}

static void log_discard(Instance *inst, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vlog(inst, fmi2Discard, LOG_STATUS_DISCARD, fmt, ap);
    va_end(ap);
}

/* Log at status Error and move the instance to the error phase; returns fmi2Error. */
static fmi2Status fail(Instance *inst, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vlog(inst, fmi2Error, LOG_STATUS_ERROR, fmt, ap);
    va_end(ap);
    inst->s.phase = PHASE_ERROR;
    return fmi2Error;
}

static const char *phase_name(unsigned phase)
{
    switch (phase) {
    case PHASE_INSTANTIATED: return "instantiated";
    case PHASE_INIT: return "initializationMode";
    case PHASE_STEP_DONE: return "stepComplete";
    case PHASE_STEP_FAILED: return "stepFailed";
    case PHASE_TERMINATED: return "terminated";
    case PHASE_ERROR: return "error";
    case PHASE_FATAL: return "fatal";
    default: return "unknown";
    }
}

/* Is `function` allowed in the current phase?  If not: log, error phase, fmi2Error. */
static int not_allowed(Instance *inst, const char *function, unsigned mask, fmi2Status *status)
{
    if (inst->s.phase & mask)
        return 0;
    if (inst->s.phase == PHASE_FATAL) { /* nothing but fmi2FreeInstance after fmi2Fatal */
        *status = fmi2Fatal;
        return 1;
    }
    *status = fail(inst, "%s: Illegal call sequence (the instance is in phase %s).", function,
                   phase_name(inst->s.phase));
    return 1;
}

/* Guard at the top of each function taking an instance. */
#define ENTER(function, mask)                                          \
    Instance *inst = (Instance *)c;                                    \
    fmi2Status guard_status;                                           \
    if (inst == NULL)                                                  \
        return fmi2Error;                                              \
    if (not_allowed(inst, function, (mask), &guard_status))            \
        return guard_status

static void reset_values(ModelData *m, double start_time)
{
    m->time = start_time;
    for (int i = 0; i < N_VARIABLES; i++)
        m->r[i] = model_variables[i].start;
    for (int i = 0; i < N_STATES; i++)
        m->x[i] = 0.0;
}

/* ---- inquire platform and version, logging --------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    ENTER("fmi2SetDebugLogging", ANY_LIVE);
    int which[N_LOG_CATEGORIES] = {0};
    for (size_t i = 0; i < nCategories; i++) { /* check every name before changing anything */
        int found = -1;
        for (int k = 0; k < N_LOG_CATEGORIES && categories != NULL && categories[i] != NULL; k++)
            if (strcmp(categories[i], log_category_names[k]) == 0)
                found = k;
        if (found < 0)
            return fail(inst, "fmi2SetDebugLogging: log category '%s' is not declared in "
                        "modelDescription.xml (declared: logEvents, logStatusDiscard, logStatusError).",
                        (categories != NULL && categories[i] != NULL) ? categories[i] : "(null)");
        which[found] = 1;
    }
    inst->logging_on = loggingOn != fmi2False;
    for (int k = 0; k < N_LOG_CATEGORIES; k++)
        if (nCategories == 0 || which[k]) /* no names: every category */
            inst->category_on[k] = inst->logging_on;
    return fmi2OK;
}

/* ---- creation and destruction ----------------------------------------------------------- */
fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)visible;
    if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL)
        return NULL;
    /* a temporary instance, so that errors before allocation reach the logger */
    Instance tmp;
    memset(&tmp, 0, sizeof tmp);
    tmp.cb = *functions;
    tmp.instance_name = (char *)(instanceName != NULL ? instanceName : "?");
    if (instanceName == NULL || instanceName[0] == '\0') {
        fail(&tmp, "fmi2Instantiate: instanceName must be a non-empty string.");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        fail(&tmp, "fmi2Instantiate: this FMU supports co-simulation only (fmuType = %d).", (int)fmuType);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        fail(&tmp, "fmi2Instantiate: GUID '%s' does not match this FMU's '%s'.",
             fmuGUID != NULL ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    Instance *inst = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    if (inst == NULL) {
        fail(&tmp, "fmi2Instantiate: out of memory.");
        return NULL;
    }
    memset(inst, 0, sizeof *inst);
    inst->cb = *functions;
    inst->instance_name = copy_string(functions, instanceName);
    inst->resource_location = copy_string(functions, fmuResourceLocation);
    inst->logging_on = loggingOn != fmi2False;
    for (int k = 0; k < N_LOG_CATEGORIES; k++)
        inst->category_on[k] = inst->logging_on;
    reset_values(&inst->s.m, 0.0);
    inst->s.phase = PHASE_INSTANTIATED;
    log_event(inst, "fmi2Instantiate: resources at %s",
              fmuResourceLocation != NULL ? fmuResourceLocation : "(none given)");
    return inst;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *inst = (Instance *)c;
    if (inst == NULL)
        return;
    fmi2CallbackFreeMemory free_memory = inst->cb.freeMemory;
    free_memory(inst->instance_name);
    free_memory(inst->resource_location);
    free_memory(inst);
}

/* ---- initialization, termination, reset ------------------------------------------------- */
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    ENTER("fmi2SetupExperiment", PHASE_INSTANTIATED);
    (void)toleranceDefined;
    (void)tolerance; /* the models integrate exactly or with a fixed RK4 step */
    if (!isfinite(startTime))
        return fail(inst, "fmi2SetupExperiment: startTime %g is not finite.", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return fail(inst, "fmi2SetupExperiment: stopTime %.17g is before startTime %.17g.", stopTime,
                    startTime);
    inst->s.start_time = startTime;
    inst->s.m.time = startTime;
    inst->s.stop_time_defined = stopTimeDefined != fmi2False;
    inst->s.stop_time = stopTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    ENTER("fmi2EnterInitializationMode", PHASE_INSTANTIATED);
    inst->s.phase = PHASE_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    ENTER("fmi2ExitInitializationMode", PHASE_INIT);
    char why[512] = "";
    if (model_check_parameters(&inst->s.m, why, sizeof why) != 0)
        return fail(inst, "fmi2ExitInitializationMode: %s", why);
    model_start(&inst->s.m);
    model_outputs(&inst->s.m);
    inst->s.phase = PHASE_STEP_DONE;
    log_event(inst, "fmi2ExitInitializationMode: initialized at t = %.17g s", inst->s.m.time);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    ENTER("fmi2Terminate", PHASE_STEP_DONE | PHASE_STEP_FAILED);
    inst->s.phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    ENTER("fmi2Reset", ANY_LIVE);
    memset(&inst->s, 0, sizeof inst->s);
    reset_values(&inst->s.m, 0.0);
    inst->s.phase = PHASE_INSTANTIATED;
    return fmi2OK;
}

/* ---- getting and setting variable values ---------------------------------------------- */
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    ENTER("fmi2GetReal", MASK_GET);
    if (nvr > 0 && (vr == NULL || value == NULL))
        return fail(inst, "fmi2GetReal: NULL array.");
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= N_VARIABLES)
            return fail(inst, "fmi2GetReal: unknown value reference %u.", vr[i]);
    if (inst->s.phase == PHASE_INIT) /* outputs of the parameters set so far */
        model_start(&inst->s.m);
    model_outputs(&inst->s.m); /* outputs with direct feedthrough follow the inputs */
    for (size_t i = 0; i < nvr; i++)
        value[i] = inst->s.m.r[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    ENTER("fmi2SetReal", MASK_SET);
    if (nvr > 0 && (vr == NULL || value == NULL))
        return fail(inst, "fmi2SetReal: NULL array.");
    for (size_t i = 0; i < nvr; i++) { /* check all before setting any */
        if (vr[i] >= N_VARIABLES)
            return fail(inst, "fmi2SetReal: unknown value reference %u.", vr[i]);
        const VariableInfo *v = &model_variables[vr[i]];
        if (!isfinite(value[i]))
            return fail(inst, "fmi2SetReal: %s = %g refused: not a finite number.", v->name, value[i]);
        if (v->causality == CAUSALITY_PARAMETER && !(inst->s.phase & (PHASE_INSTANTIATED | PHASE_INIT)))
            return fail(inst, "fmi2SetReal: parameter %s is fixed: it can be set only before "
                        "fmi2ExitInitializationMode.", v->name);
        if (v->causality == CAUSALITY_OUTPUT &&
            !(v->initial == INITIAL_EXACT && inst->s.phase == PHASE_INSTANTIATED))
            return fail(inst, "fmi2SetReal: %s is an output: it cannot be set (phase %s).", v->name,
                        phase_name(inst->s.phase));
    }
    for (size_t i = 0; i < nvr; i++)
        inst->s.m.r[vr[i]] = value[i];
    return fmi2OK;
}

/* There are no Integer, Boolean or String variables: an empty request is fine. */
#define NO_VARIABLES_OF_TYPE(function, T, CONST, MASK)                                      \
    fmi2Status function(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, CONST T value[]) \
    {                                                                                       \
        ENTER(#function, MASK);                                                             \
        (void)value;                                                                        \
        if (nvr > 0)                                                                        \
            return fail(inst, #function ": unknown value reference %u (this FMU has Real " \
                        "variables only).", vr != NULL ? vr[0] : 0u);                       \
        return fmi2OK;                                                                      \
    }
NO_VARIABLES_OF_TYPE(fmi2GetInteger, fmi2Integer, , MASK_GET)
NO_VARIABLES_OF_TYPE(fmi2GetBoolean, fmi2Boolean, , MASK_GET)
NO_VARIABLES_OF_TYPE(fmi2GetString, fmi2String, , MASK_GET)
NO_VARIABLES_OF_TYPE(fmi2SetInteger, fmi2Integer, const, MASK_SET)
NO_VARIABLES_OF_TYPE(fmi2SetBoolean, fmi2Boolean, const, MASK_SET)
NO_VARIABLES_OF_TYPE(fmi2SetString, fmi2String, const, MASK_SET)

/* ---- FMU state ------------------------------------------------------------------------ */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    ENTER("fmi2GetFMUstate", ANY_LIVE);
    if (FMUstate == NULL)
        return fail(inst, "fmi2GetFMUstate: FMUstate is NULL.");
    if (*FMUstate == NULL) { /* a new state; else overwrite the one given */
        *FMUstate = inst->cb.allocateMemory(1, sizeof(Snapshot));
        if (*FMUstate == NULL)
            return fail(inst, "fmi2GetFMUstate: out of memory.");
    }
    memcpy(*FMUstate, &inst->s, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    ENTER("fmi2SetFMUstate", ANY_LIVE);
    if (FMUstate == NULL)
        return fail(inst, "fmi2SetFMUstate: FMUstate is NULL.");
    memcpy(&inst->s, FMUstate, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    ENTER("fmi2FreeFMUstate", ANY_LIVE);
    if (FMUstate == NULL)
        return fail(inst, "fmi2FreeFMUstate: FMUstate is NULL.");
    inst->cb.freeMemory(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    ENTER("fmi2SerializedFMUstateSize", ANY_LIVE);
    if (FMUstate == NULL || size == NULL)
        return fail(inst, "fmi2SerializedFMUstateSize: NULL argument.");
    *size = sizeof(StateHeader) + sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    ENTER("fmi2SerializeFMUstate", ANY_LIVE);
    if (FMUstate == NULL || serializedState == NULL)
        return fail(inst, "fmi2SerializeFMUstate: NULL argument.");
    if (size < sizeof(StateHeader) + sizeof(Snapshot))
        return fail(inst, "fmi2SerializeFMUstate: buffer of %zu bytes, %zu needed.", size,
                    sizeof(StateHeader) + sizeof(Snapshot));
    StateHeader h;
    memset(&h, 0, sizeof h);
    memcpy(h.magic, STATE_MAGIC, sizeof h.magic);
    strncpy(h.guid, MODEL_GUID, sizeof h.guid - 1);
    h.payload_size = sizeof(Snapshot);
    memcpy(serializedState, &h, sizeof h);
    memcpy(serializedState + sizeof h, FMUstate, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    ENTER("fmi2DeSerializeFMUstate", ANY_LIVE);
    if (serializedState == NULL || FMUstate == NULL)
        return fail(inst, "fmi2DeSerializeFMUstate: NULL argument.");
    StateHeader h;
    if (size != sizeof h + sizeof(Snapshot))
        return fail(inst, "fmi2DeSerializeFMUstate: %zu bytes, expected %zu.", size,
                    sizeof h + sizeof(Snapshot));
    memcpy(&h, serializedState, sizeof h);
    if (memcmp(h.magic, STATE_MAGIC, sizeof h.magic) != 0 || h.payload_size != sizeof(Snapshot) ||
        strncmp(h.guid, MODEL_GUID, sizeof h.guid) != 0)
        return fail(inst, "fmi2DeSerializeFMUstate: not a serialized state of this FMU.");
    if (*FMUstate == NULL) {
        *FMUstate = inst->cb.allocateMemory(1, sizeof(Snapshot));
        if (*FMUstate == NULL)
            return fail(inst, "fmi2DeSerializeFMUstate: out of memory.");
    }
    memcpy(*FMUstate, serializedState + sizeof h, sizeof(Snapshot));
    return fmi2OK;
}

/* ---- derivatives: not provided (providesDirectionalDerivative = false, no interpolation) */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    ENTER("fmi2GetDirectionalDerivative", MASK_GET);
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return fail(inst, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative=false).");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    ENTER("fmi2SetRealInputDerivatives", MASK_SET);
    (void)vr; (void)nvr; (void)order; (void)value;
    return fail(inst, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs=false).");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    ENTER("fmi2GetRealOutputDerivatives", MASK_GET);
    (void)vr; (void)nvr; (void)order; (void)value;
    return fail(inst, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder=0).");
}

/* ---- stepping ---------------------------------------------------------------------- */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    ENTER("fmi2DoStep", PHASE_STEP_DONE);
    (void)noSetFMUStatePriorToCurrentPoint;
    const double t = currentCommunicationPoint, h = communicationStepSize;
    const double now = inst->s.m.time;
    /* the master's time and ours may differ by rounding (start + k h against a sum) */
    const double eps = 1e-9 * (1.0 + fabs(now));
    if (!(fabs(t - now) <= eps))
        return fail(inst, "fmi2DoStep: currentCommunicationPoint = %.17g s, but the instance is at "
                    "t = %.17g s.", t, now);
    if (!(h > 0.0) || !isfinite(h))
        return fail(inst, "fmi2DoStep: communicationStepSize = %g s must be > 0.", h);
    if (inst->s.stop_time_defined && t + h > inst->s.stop_time + eps)
        return fail(inst, "fmi2DoStep: the step to t = %.17g s passes stopTime = %.17g s.", t + h,
                    inst->s.stop_time);
    ModelData next = inst->s.m;
    char why[512] = "";
    if (model_do_step(&next, t, h, why, sizeof why) != 0) {
        /* the state stays at the start of the step; the master may retry */
        log_discard(inst, "fmi2DoStep: step from t = %.17g s with h = %.17g s rejected: %s", t, h, why);
        inst->s.phase = PHASE_STEP_FAILED;
        return fmi2Discard;
    }
    next.time = t + h;
    model_outputs(&next);
    inst->s.m = next;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    ENTER("fmi2CancelStep", ANY_LIVE);
    return fail(inst, "fmi2CancelStep: no asynchronous step to cancel (fmi2DoStep never returns fmi2Pending).");
}

/* ---- status inquiry ------------------------------------------------------------------ */
#define MASK_STATUS (PHASE_STEP_DONE | PHASE_STEP_FAILED | PHASE_TERMINATED)

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    ENTER("fmi2GetStatus", MASK_STATUS);
    if (s != fmi2DoStepStatus || value == NULL)
        return fail(inst, "fmi2GetStatus: only fmi2DoStepStatus is provided.");
    *value = inst->s.phase == PHASE_STEP_FAILED ? fmi2Discard : fmi2OK;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    ENTER("fmi2GetRealStatus", MASK_STATUS);
    if (s != fmi2LastSuccessfulTime || value == NULL)
        return fail(inst, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is provided.");
    *value = inst->s.m.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    ENTER("fmi2GetIntegerStatus", MASK_STATUS);
    (void)s; (void)value;
    return fail(inst, "fmi2GetIntegerStatus: no integer status is provided.");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    ENTER("fmi2GetBooleanStatus", MASK_STATUS);
    if (s != fmi2Terminated || value == NULL)
        return fail(inst, "fmi2GetBooleanStatus: only fmi2Terminated is provided.");
    *value = fmi2False; /* the model never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    ENTER("fmi2GetStringStatus", MASK_STATUS);
    (void)s; (void)value;
    return fail(inst, "fmi2GetStringStatus: no string status is provided.");
}
