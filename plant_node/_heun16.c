/* The plant's Heun step compiled: the same arithmetic as plant.Plant.step in Python.
 *
 * Why it exists: a 1 kHz tick that finds its core's caches cold (the hypervisor ran
 * something else there) takes several times longer in Python, whose interpreter walks a
 * large footprint of code and objects; this step touches a few hundred bytes.
 *
 * Bit-for-bit with the Python step is the contract (tests/test_compiled_plant.py):
 * every expression below evaluates in the order Python evaluates its twin, min/max keep
 * Python's tie rules, sin/cos come from the same libm, and the build turns floating-point
 * contraction off so no multiply-add is fused behind our back.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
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

typedef struct {
    PyObject_HEAD
    double k_side, k_roll, k_yaw, rate_scale, sin_a, cos_a, tan_a, g_cos_a_over_v;
    int nonlinear;
    Coefficients cy, cl, cn;
    ActuatorConstants aileron, rudder;
    SensorConstants sensor_p, sensor_r, sensor_beta, sensor_phi;
    double dt;
} CompiledPlant;

/* Python's max(a, b) and min(a, b): the first argument unless the second is strictly
 * beyond it, which decides the sign of a zero result as Python does. */
static inline double py_max(double a, double b) { return b > a ? b : a; }
static inline double py_min(double a, double b) { return b < a ? b : a; }
/* min(max(value, -limit), limit), as the Python step writes it. */
static inline double saturate(double value, double limit) { return py_min(py_max(value, -limit), limit); }

static double coefficient(const CompiledPlant *c, const Coefficients *k, double beta, double p, double r,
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

static void derivatives(const CompiledPlant *c, const double *x, double da_cmd, double dr_cmd, double *out) {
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

static void clamp(const CompiledPlant *c, double *x) {
    clamp_actuator(&c->aileron, &x[4], &x[5]);
    clamp_actuator(&c->rudder, &x[6], &x[7]);
}

static int read_state(PyObject *seq, double *x) {
    PyObject *fast = PySequence_Fast(seq, "the plant state must be a sequence of 16 floats");
    if (fast == NULL)
        return -1;
    int ok = PySequence_Fast_GET_SIZE(fast) == N_STATES;
    if (!ok)
        PyErr_Format(PyExc_ValueError, "the plant state has %zd values, %d expected", PySequence_Fast_GET_SIZE(fast),
                     N_STATES);
    for (int i = 0; ok && i < N_STATES; i++) {
        x[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        ok = !(x[i] == -1.0 && PyErr_Occurred());
    }
    Py_DECREF(fast);
    return ok ? 0 : -1;
}

static PyObject *tuple_of(const double *values, int n) {
    PyObject *out = PyTuple_New(n);
    if (out == NULL)
        return NULL;
    for (int i = 0; i < n; i++) {
        PyObject *item = PyFloat_FromDouble(values[i]);
        if (item == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, i, item);
    }
    return out;
}

static PyObject *step(CompiledPlant *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "step(state, da_command_rad, dr_command_rad)");
        return NULL;
    }
    double x[N_STATES], k1[N_STATES], k2[N_STATES], predictor[N_STATES], corrected[N_STATES];
    if (read_state(args[0], x) < 0)
        return NULL;
    double da_in = PyFloat_AsDouble(args[1]);
    if (da_in == -1.0 && PyErr_Occurred())
        return NULL;
    double dr_in = PyFloat_AsDouble(args[2]);
    if (dr_in == -1.0 && PyErr_Occurred())
        return NULL;
    double da_cmd = saturate(da_in, self->aileron.position_limit);
    double dr_cmd = saturate(dr_in, self->rudder.position_limit);

    derivatives(self, x, da_cmd, dr_cmd, k1);
    for (int i = 0; i < N_STATES; i++)
        predictor[i] = x[i] + self->dt * k1[i];
    clamp(self, predictor);
    derivatives(self, predictor, da_cmd, dr_cmd, k2);
    double half_h = 0.5 * self->dt;
    for (int i = 0; i < N_STATES; i++)
        corrected[i] = x[i] + half_h * (k1[i] + k2[i]);
    clamp(self, corrected);
    return tuple_of(corrected, N_STATES);
}

/* The constants, in this order, as plant.Plant.compiled_constants() lists them. */
#define N_CONSTANTS (8 + 1 + 3 * 7 + 2 * 4 + 4 * 9 + 1)

static int init(CompiledPlant *self, PyObject *args, PyObject *kwargs) {
    static char *keywords[] = {"constants", NULL};
    PyObject *seq;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "O", keywords, &seq))
        return -1;
    PyObject *fast = PySequence_Fast(seq, "CompiledPlant(constants): constants must be a sequence of floats");
    if (fast == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(fast) != N_CONSTANTS) {
        PyErr_Format(PyExc_ValueError, "CompiledPlant(constants): %zd constants given, %d expected",
                     PySequence_Fast_GET_SIZE(fast), N_CONSTANTS);
        Py_DECREF(fast);
        return -1;
    }
    double v[N_CONSTANTS];
    for (int i = 0; i < N_CONSTANTS; i++) {
        v[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (v[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    const double *c = v;
    self->k_side = *c++;
    self->k_roll = *c++;
    self->k_yaw = *c++;
    self->rate_scale = *c++;
    self->sin_a = *c++;
    self->cos_a = *c++;
    self->tan_a = *c++;
    self->g_cos_a_over_v = *c++;
    self->nonlinear = *c++ != 0.0;
    Coefficients *coefficients[3] = {&self->cy, &self->cl, &self->cn};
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
    ActuatorConstants *actuators[2] = {&self->aileron, &self->rudder};
    for (int i = 0; i < 2; i++) {
        ActuatorConstants *a = actuators[i];
        a->wn2 = *c++;
        a->two_zeta_wn = *c++;
        a->position_limit = *c++;
        a->rate_limit = *c++;
    }
    SensorConstants *sensors[4] = {&self->sensor_p, &self->sensor_r, &self->sensor_beta, &self->sensor_phi};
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
    self->dt = *c++;
    return 0;
}

static PyMethodDef methods[] = {
    {"step", (PyCFunction)(void (*)(void))step, METH_FASTCALL,
     "step(state, da_command_rad, dr_command_rad) -> the next state: one Heun step, as plant.Plant.step."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject CompiledPlantType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "plant_node._heun16.CompiledPlant",
    .tp_basicsize = sizeof(CompiledPlant),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The plant's Heun step with its constants folded in, compiled.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)init,
    .tp_methods = methods,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_heun16", "The plant's Heun step, compiled (see plant.Plant).", -1, NULL, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__heun16(void) {
    if (PyType_Ready(&CompiledPlantType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    Py_INCREF(&CompiledPlantType);
    if (PyModule_AddObject(m, "CompiledPlant", (PyObject *)&CompiledPlantType) < 0) {
        Py_DECREF(&CompiledPlantType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
