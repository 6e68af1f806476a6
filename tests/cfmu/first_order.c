/*
 * first_order.c - a first-order lag with a closed-form solution (heactv C test FMU).
 *
 *     dx/dt = (K u - x) / tau,   y = x,   x(0) = x0
 *
 * fmi2DoStep integrates exactly for an input held constant over the step (zero-order
 * hold, which is what a co-simulation master delivers):
 *
 *     x(t + h) = K u + (x(t) - K u) exp(-h / tau)
 *
 * so for a constant input the FMU reproduces x(t) = K u + (x0 - K u) exp(-t / tau)
 * at every communication point to rounding, whatever the step size.
 */
#include <math.h>
#include <stdio.h>

#include "fmu_common.h"

int model_check_parameters(const ModelData *m, char *why, size_t n)
{
    const double tau = m->r[VR_tau];
    if (!(tau > 0.0)) {
        snprintf(why, n, "parameter tau = %.17g is invalid; valid range: (0, inf) s", tau);
        return 1;
    }
    return 0;
}

void model_start(ModelData *m)
{
    m->x[0] = m->r[VR_x0];
}

void model_outputs(ModelData *m)
{
    m->r[VR_y] = m->x[0]; /* no direct feedthrough from u */
}

int model_do_step(ModelData *m, double t, double h, char *why, size_t n)
{
    (void)t; /* time-invariant */
    const double target = m->r[VR_K] * m->r[VR_u]; /* steady state K u for the held input */
    const double x = target + (m->x[0] - target) * exp(-h / m->r[VR_tau]);
    if (!isfinite(x)) {
        snprintf(why, n, "state x became non-finite (%g)", x);
        return 1;
    }
    m->x[0] = x;
    return 0;
}
