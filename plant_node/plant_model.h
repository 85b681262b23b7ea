/* The plant's physics in C: the aircraft's lateral-directional dynamics (Table 4.2's
 * coefficients), the two surface actuators with their limits, the four sensor filters, and
 * one Heun step of all sixteen states. No Python and no FMI here: the Python extension
 * (_plant_tick.c) and the FMU (aircraft_fmu.c) both include this file, so the plant they
 * step is one code.
 *
 * Bit-for-bit with the Python step (plant.Plant.step) is the contract: every expression
 * evaluates in the order Python evaluates its twin, min/max keep Python's tie rules,
 * sin/cos come from the same libm, and both builds turn floating-point contraction off
 * (-ffp-contract=off) so no multiply-add is fused behind our back.
 */
#ifndef PLANT_MODEL_H
#define PLANT_MODEL_H

#include <math.h>

#define N_STATES 16

typedef struct {
    double beta3, beta2, beta, p, r, da, dr;
} Coefficients;

typedef struct {
    double wn2, two_zeta_wn, position_limit, rate_limit;
} ActuatorConstants;

typedef struct {
    double a11, a12, a21, a22, b1, b2, c1, c2, d;
} SensorConstants;

/* Every constant of the step, folded as aircraft.AircraftDynamics, actuators.Actuator and
 * sensors.SensorFilter fold them. */
typedef struct {
    double k_side, k_roll, k_yaw, rate_scale, sin_a, cos_a, tan_a, g_cos_a_over_v;
    int nonlinear;
    Coefficients cy, cl, cn;
    ActuatorConstants aileron, rudder;
    SensorConstants sensor_p, sensor_r, sensor_beta, sensor_phi;
    double dt;
} PlantConstants;

/* Python's max(a, b) and min(a, b): the first argument unless the second is strictly
 * beyond it, which decides the sign of a zero result as Python does. */
static inline double py_max(double a, double b) { return b > a ? b : a; }
static inline double py_min(double a, double b) { return b < a ? b : a; }
/* min(max(value, -limit), limit), as the Python step writes it. */
static inline double saturate(double value, double limit) { return py_min(py_max(value, -limit), limit); }

static double coefficient(const PlantConstants *c, const Coefficients *k, double beta, double p, double r,
                          double da, double dr) {
    double linear = k->beta * beta + (k->p * p + k->r * r) * c->rate_scale + k->da * da + k->dr * dr;
    if (c->nonlinear)
        return linear + (k->beta3 * beta + k->beta2) * beta * beta;
    return linear;
}

static void actuator_derivatives(const ActuatorConstants *a, double position, double rate, double command,
                                 double *out) {
    out[0] = saturate(rate, a->rate_limit);
    out[1] = a->wn2 * (command - position) - a->two_zeta_wn * rate;
}

static void sensor_derivatives(const SensorConstants *s, double x1, double x2, double true_value, double *out) {
    out[0] = s->a11 * x1 + s->a12 * x2 + s->b1 * true_value;
    out[1] = s->a21 * x1 + s->a22 * x2 + s->b2 * true_value;
}

static void derivatives(const PlantConstants *c, const double *x, double da_cmd, double dr_cmd, double *out) {
    double beta = x[0], p = x[1], r = x[2], phi = x[3], da = x[4], dr = x[6];
    double cy = coefficient(c, &c->cy, beta, p, r, da, dr);
    double cl = coefficient(c, &c->cl, beta, p, r, da, dr);
    double cn = coefficient(c, &c->cn, beta, p, r, da, dr);
    double gravity, phi_dot;
    if (c->nonlinear) {
        gravity = c->g_cos_a_over_v * sin(phi);
        phi_dot = p + r * c->tan_a * cos(phi);
    } else {
        gravity = c->g_cos_a_over_v * phi;
        phi_dot = p + r * c->tan_a;
    }
    out[0] = c->k_side * cy - r * c->cos_a + p * c->sin_a + gravity;
    out[1] = c->k_roll * cl;
    out[2] = c->k_yaw * cn;
    out[3] = phi_dot;
    actuator_derivatives(&c->aileron, x[4], x[5], da_cmd, out + 4);
    actuator_derivatives(&c->rudder, x[6], x[7], dr_cmd, out + 6);
    sensor_derivatives(&c->sensor_p, x[8], x[9], p, out + 8);
    sensor_derivatives(&c->sensor_r, x[10], x[11], r, out + 10);
    sensor_derivatives(&c->sensor_beta, x[12], x[13], beta, out + 12);
    sensor_derivatives(&c->sensor_phi, x[14], x[15], phi, out + 14);
}

/* Saturating integrators: limit the rate, then stop at a position stop. */
static void clamp_actuator(const ActuatorConstants *a, double *position, double *rate) {
    double limited = saturate(*rate, a->rate_limit);
    if (*position >= a->position_limit) {
        *position = a->position_limit;
        *rate = py_min(limited, 0.0);
    } else if (*position <= -a->position_limit) {
        *position = -a->position_limit;
        *rate = py_max(limited, 0.0);
    } else {
        *rate = limited;
    }
}

static void clamp(const PlantConstants *c, double *x) {
    clamp_actuator(&c->aileron, &x[4], &x[5]);
    clamp_actuator(&c->rudder, &x[6], &x[7]);
}

/* One Heun step of the state x under the surface commands (da_in, dr_in), into out. */
static void heun(const PlantConstants *c, const double *x, double da_in, double dr_in, double *out) {
    double k1[N_STATES], k2[N_STATES], predictor[N_STATES];
    double da_cmd = saturate(da_in, c->aileron.position_limit);
    double dr_cmd = saturate(dr_in, c->rudder.position_limit);

    derivatives(c, x, da_cmd, dr_cmd, k1);
    for (int i = 0; i < N_STATES; i++)
        predictor[i] = x[i] + c->dt * k1[i];
    clamp(c, predictor);
    derivatives(c, predictor, da_cmd, dr_cmd, k2);
    double half_h = 0.5 * c->dt;
    for (int i = 0; i < N_STATES; i++)
        out[i] = x[i] + half_h * (k1[i] + k2[i]);
    clamp(c, out);
}

static inline double sensor_output(const SensorConstants *s, double x1, double x2, double true_value) {
    return s->c1 * x1 + s->c2 * x2 + s->d * true_value;
}

/* Plant.measure: y = (beta, p, r, phi) as the sensors report them, each of the first three
 * plus its noise, and the two deflections. The noise-free case adds 0.0 too, which turns a
 * -0.0 output into 0.0, as Python's does. */
static inline void plant_measure(const PlantConstants *c, const double *x, double n_beta, double n_p, double n_r,
                                 double *y) {
    y[0] = sensor_output(&c->sensor_beta, x[12], x[13], x[0]) + n_beta;
    y[1] = sensor_output(&c->sensor_p, x[8], x[9], x[1]) + n_p;
    y[2] = sensor_output(&c->sensor_r, x[10], x[11], x[2]) + n_r;
    y[3] = sensor_output(&c->sensor_phi, x[14], x[15], x[3]);
    y[4] = x[4];
    y[5] = x[6];
}

/* The number of constants plant.Plant.compiled_constants() lists, in the order
 * plant_constants_read takes them. */
#define N_PLANT_CONSTANTS (8 + 1 + 3 * 7 + 2 * 4 + 4 * 9 + 1)

static inline void plant_constants_read(PlantConstants *out, const double *v) {
    const double *c = v;
    out->k_side = *c++;
    out->k_roll = *c++;
    out->k_yaw = *c++;
    out->rate_scale = *c++;
    out->sin_a = *c++;
    out->cos_a = *c++;
    out->tan_a = *c++;
    out->g_cos_a_over_v = *c++;
    out->nonlinear = *c++ != 0.0;
    Coefficients *coefficients[3] = {&out->cy, &out->cl, &out->cn};
    for (int i = 0; i < 3; i++) {
        Coefficients *k = coefficients[i];
        k->beta3 = *c++;
        k->beta2 = *c++;
        k->beta = *c++;
        k->p = *c++;
        k->r = *c++;
        k->da = *c++;
        k->dr = *c++;
    }
    ActuatorConstants *actuators[2] = {&out->aileron, &out->rudder};
    for (int i = 0; i < 2; i++) {
        ActuatorConstants *a = actuators[i];
        a->wn2 = *c++;
        a->two_zeta_wn = *c++;
        a->position_limit = *c++;
        a->rate_limit = *c++;
    }
    SensorConstants *sensors[4] = {&out->sensor_p, &out->sensor_r, &out->sensor_beta, &out->sensor_phi};
    for (int i = 0; i < 4; i++) {
        SensorConstants *s = sensors[i];
        s->a11 = *c++;
        s->a12 = *c++;
        s->a21 = *c++;
        s->a22 = *c++;
        s->b1 = *c++;
        s->b2 = *c++;
        s->c1 = *c++;
        s->c2 = *c++;
        s->d = *c++;
    }
    out->dt = *c++;
}

#endif
