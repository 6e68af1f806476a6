/*
 * propeller_c.c - a C implementation of heactv's propeller (components/propeller.py),
 * with the same FMI interface as fmus/propeller_fmu.py, as an independent drop-in.
 *
 * Physics: a pusher propeller on a one-quadrant DC drive (an ESC that only drives).
 *
 *   motor:  V_m = clip(voltage_cmd, 0, v_max),  i = (V_m - K_e omega) / R_a; above i_max the
 *           ESC limits the current (i = i_max at V_m = K_e omega + R_a i_max), else i = max(i, 0)
 *   aero:   T = k_T w^2  (w = max(omega, 0)),   actuator-disc momentum theory with the
 *           axial inflow V = v_air:  T = 2 rho A (V + v_i) v_i, so
 *           v_i = -V/2 + sqrt(V^2/4 + T / (2 rho A)),   A = pi D^2 / 4
 *           P_ideal = T (V + v_i),  P_shaft = T V + T v_i / FM  (figure of merit on the
 *           induced part),  Q_aero = P_shaft / omega = k_T w (V + v_i / FM)
 *   rotor:  J d(omega)/dt = K_e i - Q_aero - b omega   (K_t = K_e in SI units)
 *
 * Outputs: thrust T, omega, P_shaft, P_ideal, P_electric = V_m i (>= 0, no regeneration),
 * current i, torque K_e i.
 *
 * Integration: classical RK4 with the input held over the communication step, on
 * n = ceil(h / MAX_STEP) equal sub-steps (MAX_STEP = 10 ms, the speed time constant is
 * ~0.9 s), the scheme heactv's Subsystem.advance uses.
 */
#include <math.h>
#include <stdio.h>

#include "fmu_common.h"

#define MAX_STEP 1e-2 /* largest RK4 sub-step [s] */
#define PI 3.14159265358979323846 /* (M_PI is not ISO C) */

/* max/min that keep the first argument on ties, as Python's max(a, b)/min(a, b) do */
static double max_of(double a, double b) { return b > a ? b : a; }
static double min_of(double a, double b) { return b < a ? b : a; }

/* the parameters, by name, from the variable values */
typedef struct {
    double D, FM, k_T, J, R_a, K_e, b, rho, v_max, i_max;
} Params;

static Params params_of(const ModelData *m)
{
    Params p;
    p.D = m->r[VR_D];
    p.FM = m->r[VR_FM];
    p.k_T = m->r[VR_k_T];
    p.J = m->r[VR_J];
    p.R_a = m->r[VR_R_a];
    p.K_e = m->r[VR_K_e];
    p.b = m->r[VR_b];
    p.rho = m->r[VR_rho];
    p.v_max = m->r[VR_v_max];
    p.i_max = m->r[VR_i_max];
    return p;
}

/* everything the outputs and the derivative need at speed omega */
typedef struct {
    double v_m, i;            /* motor voltage [V] and current [A] */
    double T, v_i, Q, P_ideal; /* thrust [N], induced velocity [m/s], aero torque [N.m], ideal power [W] */
} Operating;

static Operating operating_point(const Params *p, double omega, double voltage_cmd, double V)
{
    Operating o;
    /* the ESC regulates the motor voltage to the command, at most v_max; one quadrant */
    o.v_m = min_of(max_of(voltage_cmd, 0.0), p->v_max);
    o.i = (o.v_m - p->K_e * omega) / p->R_a;
    if (o.i > p->i_max) {
        /* current limit: the ESC lowers its output voltage to K_e omega + R_a i_max */
        o.v_m = p->K_e * omega + p->R_a * p->i_max;
        o.i = p->i_max;
    } else {
        o.i = max_of(o.i, 0.0);
    }
    /* thrust and momentum theory */
    const double w = max_of(omega, 0.0);
    const double area = PI * (p->D * p->D) / 4.0;
    o.T = p->k_T * w * w;
    o.v_i = -0.5 * V + sqrt(0.25 * V * V + max_of(o.T, 0.0) / (2.0 * p->rho * area));
    o.Q = p->k_T * w * (V + o.v_i / p->FM);
    o.P_ideal = o.T * (V + o.v_i);
    return o;
}

static double domega_dt(const Params *p, double omega, double voltage_cmd, double V)
{
    const Operating o = operating_point(p, omega, voltage_cmd, V);
    return (p->K_e * o.i - o.Q - p->b * omega) / p->J;
}

/* valid ranges: those of components/propeller.py PropellerParams */
int model_check_parameters(const ModelData *m, char *why, size_t n)
{
    static const struct {
        int vr;
        const char *name, *unit;
        double low, high;
        int low_open; /* 1: low excluded */
    } ranges[] = {
        {VR_D, "D", " m", 0.0, 5.0, 1},          {VR_FM, "FM", "", 0.0, 1.0, 1},
        {VR_k_T, "k_T", " N.s2/rad2", 0.0, INFINITY, 1}, {VR_J, "J", " kg.m2", 0.0, INFINITY, 1},
        {VR_R_a, "R_a", " Ohm", 0.0, INFINITY, 1}, {VR_K_e, "K_e", " V.s/rad", 0.0, INFINITY, 1},
        {VR_b, "b", " N.m.s/rad", 0.0, INFINITY, 0}, {VR_rho, "rho", " kg/m3", 0.0, INFINITY, 1},
        {VR_v_max, "v_max", " V", 0.0, INFINITY, 1}, {VR_omega0, "omega0", " rad/s", 0.0, INFINITY, 0},
        {VR_i_max, "i_max", " A", 0.0, INFINITY, 1},
    };
    for (size_t k = 0; k < sizeof ranges / sizeof ranges[0]; k++) {
        const double v = m->r[ranges[k].vr];
        const int low_ok = ranges[k].low_open ? v > ranges[k].low : v >= ranges[k].low;
        if (!(low_ok && v <= ranges[k].high)) {
            snprintf(why, n, "parameter %s = %.17g is invalid; valid range: %s%g, %g]%s", ranges[k].name,
                     v, ranges[k].low_open ? "(" : "[", ranges[k].low, ranges[k].high, ranges[k].unit);
            return 1;
        }
    }
    return 0;
}

void model_start(ModelData *m)
{
    m->x[0] = m->r[VR_omega0];
}

void model_outputs(ModelData *m)
{
    const Params p = params_of(m);
    const double omega = m->x[0];
    const Operating o = operating_point(&p, omega, m->r[VR_voltage_cmd], m->r[VR_v_air]);
    m->r[VR_thrust] = o.T;
    m->r[VR_omega] = omega;
    m->r[VR_P_shaft] = o.Q * max_of(omega, 0.0);
    m->r[VR_P_ideal] = o.P_ideal;
    m->r[VR_P_electric] = o.v_m * o.i;
    m->r[VR_current] = o.i;
    m->r[VR_torque] = p.K_e * o.i;
}

int model_do_step(ModelData *m, double t, double h, char *why, size_t n)
{
    (void)t; /* autonomous for held inputs */
    const Params p = params_of(m);
    const double u = m->r[VR_voltage_cmd], V = m->r[VR_v_air];
    /* equal sub-steps of at most MAX_STEP (the 1e-9 keeps h = k MAX_STEP at k sub-steps) */
    int steps = (int)ceil(h / MAX_STEP - 1e-9);
    if (steps < 1)
        steps = 1;
    const double dt = h / steps, half = 0.5 * dt, sixth = dt / 6.0;
    double x = m->x[0];
    for (int k = 0; k < steps; k++) {
        const double k1 = domega_dt(&p, x, u, V);
        const double k2 = domega_dt(&p, x + half * k1, u, V);
        const double k3 = domega_dt(&p, x + half * k2, u, V);
        const double k4 = domega_dt(&p, x + dt * k3, u, V);
        x = x + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    }
    if (!isfinite(x)) {
        snprintf(why, n, "state omega became non-finite (%g)", x);
        return 1;
    }
    m->x[0] = x;
    return 0;
}
