/*
 * fmu_common.h - the FMI 2.0 co-simulation shell shared by heactv's C test FMUs.
 *
 * fmu_common.c implements every fmi2XXX function once: the instance, the call-sequence
 * state machine of FMI 2.0 (section 4.2.4, co-simulation), value access by value
 * reference, logging, and the FMU state (get/set/free/serialize/deserialize).
 * A model (first_order.c, propeller_c.c) only supplies the physics through the four
 * model_* functions below, and its variables through the generated header
 * model_vars.h (written by tests/cfmu/build.py from the same table as the
 * modelDescription.xml, so value references cannot drift apart).
 *
 * Only Real variables exist in these FMUs; every variable value lives in
 * ModelData.r[vr], the continuous states in ModelData.x[].
 */
#ifndef HEACTV_FMU_COMMON_H
#define HEACTV_FMU_COMMON_H

#include <stddef.h>

#include "fmi2Functions.h"

/* causality / variability of a variable (the subset these FMUs use) */
typedef enum { CAUSALITY_PARAMETER, CAUSALITY_INPUT, CAUSALITY_OUTPUT } Causality;
typedef enum { VARIABILITY_FIXED, VARIABILITY_CONTINUOUS } Variability;
typedef enum { INITIAL_NONE, INITIAL_EXACT, INITIAL_CALCULATED } Initial; /* NONE: not given */

typedef struct {
    const char *name;
    Causality causality;
    Variability variability;
    Initial initial;
    double start;   /* the start value (0 for a calculated output) */
} VariableInfo;

#include "model_vars.h" /* N_VARIABLES, N_STATES, VR_* constants, MODEL_GUID, model_variables[] */

/* Everything that evolves in time or can be set: what an FMU state saves. */
typedef struct {
    double time;            /* current communication point [s] */
    double r[N_VARIABLES];  /* value of every variable, indexed by value reference */
    double x[N_STATES];     /* continuous states */
} ModelData;

/*
 * The model interface.  `why` receives a message of at most `n` bytes when a call fails.
 *
 * model_check_parameters: 0 if every parameter in m->r is valid, else nonzero (and why).
 * model_start:            the initial state from the parameters (m->x from m->r).
 * model_outputs:          every output in m->r from m->x and the inputs in m->r.
 * model_do_step:          advance m->x over [t, t + h] with the inputs held constant
 *                         (m->time is set by the caller); 0 on success, nonzero if the
 *                         step cannot be taken (the caller then keeps the old state and
 *                         returns fmi2Discard).
 */
int model_check_parameters(const ModelData *m, char *why, size_t n);
void model_start(ModelData *m);
void model_outputs(ModelData *m);
int model_do_step(ModelData *m, double t, double h, char *why, size_t n);

#endif /* HEACTV_FMU_COMMON_H */
