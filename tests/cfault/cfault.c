/*
 * cfault.c - a tiny FMI 2.0 co-simulation FMU (C) that fails hard on purpose, for the
 * crash and hang isolation tests (tests/test_isolation.py, docs/isolation.md).
 *
 * One state x' = 1 + u, output y = x (no direct feedthrough), exact for a held input.
 * From the first fmi2DoStep whose start time t >= fail_time on, a step fails as
 * fail_mode says:
 *
 *   0 never      1 segfault (writes through a null pointer)   2 _exit(0)
 *   3 hang (sleeps forever, ignoring nothing)                 4 abort() (SIGABRT)
 *   5 error: logs at status Error and returns fmi2Error (the process survives)
 *   6 no reset: steps never fail, fmi2Reset returns fmi2Error (tests/test_instance_reuse.py)
 *
 * The FMU state (fmi2Get/Set/Free/Serialize/DeSerializeFMUstate) is the struct below.
 * Variables (value references): 0 u (input), 1 y (output), 2 fail_time, 3 fail_mode,
 * 4 x0 (parameters).
 */
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define N_VARS 5
enum { VR_U = 0, VR_Y = 1, VR_FAIL_TIME = 2, VR_FAIL_MODE = 3, VR_X0 = 4 };

typedef struct {
    double r[N_VARS];
    double x;
    double time;
} State;

typedef struct {
    State s;
    fmi2CallbackFunctions cb;
    char *name;
} Comp;

/* msg is passed as the format itself (hosts such as fmpy do not expand varargs): no '%' */
static void log_msg(Comp *c, fmi2Status st, const char *cat, const char *msg) {
    if (c->cb.logger)
        c->cb.logger(c->cb.componentEnvironment, c->name, st, cat, msg);
}

static const double START[N_VARS] = {0.0, 0.0, 1e30, 0.0, 0.0};

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)c; (void)on; (void)n; (void)cats;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    (void)guid; (void)res; (void)vis; (void)log;
    if (type != fmi2CoSimulation || !cb) return NULL;
    Comp *c = (Comp *)calloc(1, sizeof(Comp));
    if (!c) return NULL;
    c->cb = *cb;
    c->name = strdup(name ? name : "cfault");
    memcpy(c->s.r, START, sizeof START);
    return c;
}

void fmi2FreeInstance(fmi2Component c) {
    Comp *m = (Comp *)c;
    if (!m) return;
    free(m->name);
    free(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDef, fmi2Real stop) {
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    ((Comp *)c)->s.time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Comp *m = (Comp *)c;
    m->s.x = m->s.r[VR_X0];
    m->s.r[VR_Y] = m->s.x;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    Comp *m = (Comp *)c;
    if ((int)m->s.r[VR_FAIL_MODE] == 6) {
        log_msg(m, fmi2Error, "logStatusError", "cfault: fmi2Reset refused (fail_mode 6)");
        return fmi2Error;
    }
    memset(&m->s, 0, sizeof m->s);
    memcpy(m->s.r, START, sizeof START);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Comp *m = (Comp *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARS) return fmi2Error;
        v[i] = vr[i] == VR_Y ? m->s.x : m->s.r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Comp *m = (Comp *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARS || vr[i] == VR_Y) return fmi2Error;
        m->s.r[vr[i]] = v[i];
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Comp *m = (Comp *)c;
    (void)noSetPrior;
    if (t >= m->s.r[VR_FAIL_TIME]) {
        int mode = (int)m->s.r[VR_FAIL_MODE];
        char msg[160];
        switch (mode) {
        case 1: { volatile int *p = NULL; *p = 1; break; }  /* SIGSEGV */
        case 2: _exit(0);
        case 3: for (;;) sleep(1);
        case 4: abort();
        case 5:
            snprintf(msg, sizeof msg, "cfault: planned error at t=%g s", t);
            log_msg(m, fmi2Error, "logStatusError", msg);
            return fmi2Error;
        default: break;
        }
    }
    m->s.x += h * (1.0 + m->s.r[VR_U]);
    m->s.time = t + h;
    m->s.r[VR_Y] = m->s.x;
    return fmi2OK;
}

/* -- FMU state ------------------------------------------------------------------------ */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *st) {
    State *s = *st ? (State *)*st : (State *)malloc(sizeof(State));
    if (!s) return fmi2Error;
    *s = ((Comp *)c)->s;
    *st = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate st) {
    if (!st) return fmi2Error;
    ((Comp *)c)->s = *(State *)st;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *st) {
    (void)c;
    if (st && *st) { free(*st); *st = NULL; }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate st, size_t *size) {
    (void)c; (void)st;
    *size = sizeof(State);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate st, fmi2Byte out[], size_t size) {
    (void)c;
    if (size < sizeof(State)) return fmi2Error;
    memcpy(out, st, sizeof(State));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte in[], size_t size, fmi2FMUstate *st) {
    (void)c;
    if (size != sizeof(State)) return fmi2Error;
    State *s = (State *)malloc(sizeof(State));
    if (!s) return fmi2Error;
    memcpy(s, in, sizeof(State));
    *st = s;
    return fmi2OK;
}

/* -- not supported: Integer/Boolean/String variables, derivatives, async steps -------- */
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)v; return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)v; return fmi2Error;
}
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)c; (void)k; (void)v; return fmi2Error;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    (void)c; (void)k; (void)v; return fmi2Error;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)c; (void)k; (void)v; return fmi2Error;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    (void)c; (void)k; (void)v; return fmi2Error;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)c; (void)k; (void)v; return fmi2Error;
}

/* model exchange: not supported (the modelDescription declares co-simulation only) */
fmi2Status fmi2EnterEventMode(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *e) { (void)c; (void)e; return fmi2Error; }
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSet, fmi2Boolean *enter,
                                       fmi2Boolean *term) {
    (void)c; (void)noSet; (void)enter; (void)term; return fmi2Error;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { (void)c; (void)t; return fmi2Error; }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n) {
    (void)c; (void)x; (void)n; return fmi2Error;
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real d[], size_t n) { (void)c; (void)d; (void)n; return fmi2Error; }
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real e[], size_t n) { (void)c; (void)e; (void)n; return fmi2Error; }
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) { (void)c; (void)x; (void)n; return fmi2Error; }
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    (void)c; (void)x; (void)n; return fmi2Error;
}
