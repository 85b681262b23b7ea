/* The aircraft as an FMI 2.0 co-simulation FMU: aircraft, actuators and sensors stepped by
 * plant_model.h's Heun step (the code the Python extension steps too), noise-free, with no
 * control law. plant_node/fmu_export.py writes modelDescription.xml and, from the same
 * variable list, aircraft_fmu_variables.h (the value references, start values and who may
 * set what), then compiles this file against FMPy's FMI headers.
 *
 * The inputs are the two surface commands, held over a doStep; the outputs at time t are
 * those of the state at t: the measurement is taken before the state advances, as
 * plant.Plant.measure then plant.Plant.step. doStep(t, H) takes H a whole multiple of the
 * Heun step h and flies that many steps. The constants are folded from the parameters
 * exactly as aircraft.AircraftDynamics, actuators.Actuator and sensors.SensorFilter fold
 * them in Python, in the same order of operations, so the flight is the Python plant's bit
 * for bit. Every failure returns fmi2Error with one logged line naming the value, and
 * leaves the instance as it was.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "plant_model.h"
#include "aircraft_fmu_variables.h"

typedef enum { MODE_INSTANTIATED, MODE_INITIALIZATION, MODE_STEPPING, MODE_TERMINATED } Mode;
static const char *const MODE_NAMES[] = {"instantiated", "initialization mode", "step mode", "terminated"};

/* Everything an FMU state holds: plain data, copied and serialized whole. */
typedef struct {
    int mode;
    double start_time;
    long long tick; /* Heun steps flown since the start: the time is start_time + tick * h */
    double x[N_STATES];
    double real[N_REALS]; /* every Real variable by value reference */
    int boolean[N_BOOLEANS];
} Snapshot;

typedef struct {
    fmi2CallbackFunctions callbacks;
    char *name;
    int logging_on;
    Snapshot s;
    PlantConstants constants; /* folded from s.real and s.boolean */
} Aircraft;

/* The folding below reads each group of parameters from its first value reference on. */
_Static_assert(VR_aircraft_cy_dr == VR_aircraft_cy_beta3 + 6 && VR_aircraft_cl_dr == VR_aircraft_cl_beta3 + 6 &&
                   VR_aircraft_cn_dr == VR_aircraft_cn_beta3 + 6,
               "each coefficient row is beta3, beta2, beta, p, r, da, dr");
_Static_assert(VR_aileron_damping == VR_aileron_position_limit + 3 && VR_rudder_damping == VR_rudder_position_limit + 3,
               "each actuator is position_limit, rate_limit, natural_frequency, damping");
_Static_assert(VR_sensor_p_den_s0 == VR_sensor_p_num_s2 + 5 && VR_sensor_r_den_s0 == VR_sensor_r_num_s2 + 5 &&
                   VR_sensor_beta_den_s0 == VR_sensor_beta_num_s2 + 5 && VR_sensor_phi_den_s0 == VR_sensor_phi_num_s2 + 5,
               "each sensor is num_s2, num_s1, num_s0, den_s2, den_s1, den_s0");

/* The value references of the 16 states, in plant.STATE_NAMES order. */
static const fmi2ValueReference STATE_VR[N_STATES] = {
    VR_beta, VR_p, VR_r, VR_phi, VR_da, VR_da_rate, VR_dr, VR_dr_rate,
    VR_sensor_p_1, VR_sensor_p_2, VR_sensor_r_1, VR_sensor_r_2,
    VR_sensor_beta_1, VR_sensor_beta_2, VR_sensor_phi_1, VR_sensor_phi_2,
};
static const fmi2ValueReference MEASURED_VR[6] = {
    VR_measured_beta, VR_measured_p, VR_measured_r, VR_measured_phi, VR_measured_da, VR_measured_dr,
};

/* A refused call: its one line to the importer's logger (always: FMI leaves debug messages
 * to fmi2SetDebugLogging, and this FMU writes none), and fmi2Error. */
static fmi2Status fail(const Aircraft *m, const char *format, ...) {
    if (m == NULL || m->callbacks.logger == NULL)
        return fmi2Error;
    char message[512];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof(message), format, args);
    va_end(args);
    m->callbacks.logger(m->callbacks.componentEnvironment, m->name, fmi2Error, "logStatusError", "%s", message);
    return fmi2Error;
}

/* Python's x ** y for floats calls libm's pow; with a constant exponent the compiler would
 * turn pow(x, 2.0) into x * x, which rounds differently now and then. */
static double python_pow(double x, double y) {
    volatile double exponent = y;
    return pow(x, exponent);
}

/* scipy.signal.tf2ss of (num_s2 s^2 + num_s1 s + num_s0) / (den_s2 s^2 + den_s1 s + den_s0),
 * as sensors.SensorFilter takes it: normalised by den_s2, leading numerator coefficients of
 * magnitude <= 1e-14 dropped (scipy's normalize), controller canonical form. */
static void sensor_constants(const double *v, fmi2ValueReference first, SensorConstants *s) {
    double den0 = v[first + 3];
    double n[3] = {v[first] / den0, v[first + 1] / den0, v[first + 2] / den0};
    double d1 = v[first + 4] / den0, d2 = v[first + 5] / den0;
    for (int i = 0; i < 2 && fabs(n[i]) <= 1e-14; i++)
        n[i] = 0.0;
    s->a11 = -d1, s->a12 = -d2, s->a21 = 1.0, s->a22 = 0.0;
    s->b1 = 1.0, s->b2 = 0.0;
    s->c1 = n[1] - n[0] * d1;
    s->c2 = n[2] - n[0] * d2;
    s->d = n[0];
}

static void coefficients(const double *v, fmi2ValueReference first, double effectiveness, Coefficients *k) {
    k->beta3 = v[first], k->beta2 = v[first + 1], k->beta = v[first + 2];
    k->p = v[first + 3], k->r = v[first + 4];
    /* AircraftParams.changed scales the aileron's derivative; 1.0 leaves it as it is. */
    k->da = v[first + 5] * effectiveness;
    k->dr = v[first + 6];
}

static void actuator_constants(const double *v, fmi2ValueReference first, ActuatorConstants *a) {
    double position_limit = v[first], rate_limit = v[first + 1], wn = v[first + 2], damping = v[first + 3];
    a->wn2 = python_pow(wn, 2.0);
    a->two_zeta_wn = 2.0 * damping * wn;
    a->position_limit = position_limit;
    a->rate_limit = rate_limit;
}

/* The parameters folded into the step's constants, and the calculated parameter. */
static void fold(Aircraft *m) {
    double *v = m->s.real;
    PlantConstants *c = &m->constants;
    double airspeed = v[VR_aircraft_airspeed];
    double qbar = 0.5 * v[VR_aircraft_density] * python_pow(airspeed, 2.0);
    double area = v[VR_aircraft_wing_area], span = v[VR_aircraft_span];
    c->k_side = qbar * area / (v[VR_aircraft_mass] * airspeed);
    c->k_roll = qbar * area * span / v[VR_aircraft_ixx];
    c->k_yaw = qbar * area * span / v[VR_aircraft_izz];
    c->rate_scale = span / (2.0 * airspeed);
    c->sin_a = sin(v[VR_aircraft_alpha]);
    c->cos_a = cos(v[VR_aircraft_alpha]);
    c->tan_a = tan(v[VR_aircraft_alpha]);
    c->g_cos_a_over_v = v[VR_aircraft_g] * c->cos_a / airspeed;
    c->nonlinear = m->s.boolean[VB_aircraft_nonlinear] != fmi2False;
    double effectiveness = v[VR_aircraft_aileron_effectiveness];
    coefficients(v, VR_aircraft_cy_beta3, effectiveness, &c->cy);
    coefficients(v, VR_aircraft_cl_beta3, effectiveness, &c->cl);
    coefficients(v, VR_aircraft_cn_beta3, effectiveness, &c->cn);
    actuator_constants(v, VR_aileron_position_limit, &c->aileron);
    actuator_constants(v, VR_rudder_position_limit, &c->rudder);
    sensor_constants(v, VR_sensor_p_num_s2, &c->sensor_p);
    sensor_constants(v, VR_sensor_r_num_s2, &c->sensor_r);
    sensor_constants(v, VR_sensor_beta_num_s2, &c->sensor_beta);
    sensor_constants(v, VR_sensor_phi_num_s2, &c->sensor_phi);
    c->dt = v[VR_h];
    v[VR_aircraft_dynamic_pressure] = qbar;
}

/* The outputs of the state at the current time: the states themselves, and the
 * measurement (plant.Plant.measure with no noise, which adds 0.0). */
static void publish(Aircraft *m) {
    double y[6];
    plant_measure(&m->constants, m->s.x, 0.0, 0.0, 0.0, y);
    for (int i = 0; i < N_STATES; i++)
        m->s.real[STATE_VR[i]] = m->s.x[i];
    for (int i = 0; i < 6; i++)
        m->s.real[MEASURED_VR[i]] = y[i];
}

static void start(Aircraft *m) {
    memset(&m->s, 0, sizeof(m->s));
    m->s.mode = MODE_INSTANTIATED;
    memcpy(m->s.real, REAL_START, sizeof(REAL_START));
    memcpy(m->s.boolean, BOOLEAN_START, sizeof(BOOLEAN_START));
    fold(m);
    publish(m);
}

static double now(const Aircraft *m) { return m->s.start_time + (double)m->s.tick * m->constants.dt; }

/* ---- Common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Aircraft *m = c;
    for (size_t i = 0; i < nCategories; i++)
        if (categories[i] == NULL || strcmp(categories[i], "logStatusError") != 0)
            return fail(m, "fmi2SetDebugLogging: log category %s: the only one is logStatusError",
                        categories[i] ? categories[i] : "(null)");
    m->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation, (void)visible;
    if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL)
        return NULL;
    Aircraft probe = {.callbacks = *functions, .name = (char *)(instanceName ? instanceName : MODEL_IDENTIFIER)};
    if (instanceName == NULL || instanceName[0] == '\0') {
        fail(&probe, "fmi2Instantiate: the instance needs a name");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        fail(&probe, "fmi2Instantiate: %s is a co-simulation FMU; model exchange is not supported", MODEL_IDENTIFIER);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        fail(&probe, "fmi2Instantiate: GUID %s is not this FMU's (%s)", fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    Aircraft *m = functions->allocateMemory(1, sizeof(Aircraft));
    if (m == NULL)
        return NULL;
    m->callbacks = *functions;
    m->name = functions->allocateMemory(strlen(instanceName) + 1, 1);
    if (m->name == NULL) {
        functions->freeMemory(m);
        return NULL;
    }
    strcpy(m->name, instanceName);
    m->logging_on = loggingOn != fmi2False;
    start(m);
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    Aircraft *m = c;
    if (m == NULL)
        return;
    fmi2CallbackFreeMemory release = m->callbacks.freeMemory;
    release(m->name);
    release(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Aircraft *m = c;
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    if (m->s.mode != MODE_INSTANTIATED)
        return fail(m, "fmi2SetupExperiment in %s: only after fmi2Instantiate or fmi2Reset", MODE_NAMES[m->s.mode]);
    if (!isfinite(startTime))
        return fail(m, "fmi2SetupExperiment: startTime %g must be finite", startTime);
    m->s.start_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Aircraft *m = c;
    if (m->s.mode != MODE_INSTANTIATED)
        return fail(m, "fmi2EnterInitializationMode in %s", MODE_NAMES[m->s.mode]);
    m->s.mode = MODE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Aircraft *m = c;
    if (m->s.mode != MODE_INITIALIZATION)
        return fail(m, "fmi2ExitInitializationMode in %s", MODE_NAMES[m->s.mode]);
    m->s.mode = MODE_STEPPING;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Aircraft *m = c;
    if (m->s.mode != MODE_STEPPING)
        return fail(m, "fmi2Terminate in %s: only in step mode", MODE_NAMES[m->s.mode]);
    m->s.mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    start((Aircraft *)c);
    return fmi2OK;
}

/* ---- Getting and setting values */

static fmi2Status check_references(Aircraft *m, const char *function, const fmi2ValueReference vr[], size_t nvr,
                                   size_t n_variables) {
    if (nvr > 0 && vr == NULL)
        return fail(m, "%s: no value references given for %zu values", function, nvr);
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= n_variables)
            return fail(m, "%s: value reference %u: this FMU has %zu such variables", function, vr[i], n_variables);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Aircraft *m = c;
    if (check_references(m, "fmi2GetReal", vr, nvr, N_REALS) != fmi2OK)
        return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        value[i] = m->s.real[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    Aircraft *m = c;
    if (check_references(m, "fmi2GetBoolean", vr, nvr, N_BOOLEANS) != fmi2OK)
        return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        value[i] = m->s.boolean[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    (void)value;
    return check_references(c, "fmi2GetInteger", vr, nvr, 0);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)value;
    return check_references(c, "fmi2GetString", vr, nvr, 0);
}

/* Whether the variable may be set now: a fixed parameter until initialization ends, an
 * input or tunable parameter until the instance terminates, nothing else ever. */
static fmi2Status check_settable(Aircraft *m, const char *function, const char *name, int settable) {
    if (settable == SET_NEVER)
        return fail(m, "%s: %s is computed by the FMU and cannot be set", function, name);
    if (m->s.mode == MODE_TERMINATED)
        return fail(m, "%s: %s cannot be set after fmi2Terminate", function, name);
    if (settable == SET_BEFORE_STEPPING && m->s.mode == MODE_STEPPING)
        return fail(m, "%s: %s is a fixed parameter: set it before fmi2ExitInitializationMode", function, name);
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Aircraft *m = c;
    if (check_references(m, "fmi2SetReal", vr, nvr, N_REALS) != fmi2OK)
        return fmi2Error;
    int parameters = 0;
    for (size_t i = 0; i < nvr; i++) { /* all checked before any is set: a refused call changes nothing */
        const char *name = REAL_NAMES[vr[i]];
        if (check_settable(m, "fmi2SetReal", name, REAL_SETTABLE[vr[i]]) != fmi2OK)
            return fmi2Error;
        if (!isfinite(value[i]))
            return fail(m, "fmi2SetReal: %s = %g at t = %.17g: must be finite", name, value[i], now(m));
        if (REAL_POSITIVE[vr[i]] && !(value[i] > 0.0))
            return fail(m, "fmi2SetReal: %s = %.17g: must be > 0", name, value[i]);
        parameters += vr[i] != VR_da_command && vr[i] != VR_dr_command;
    }
    for (size_t i = 0; i < nvr; i++)
        m->s.real[vr[i]] = value[i];
    if (parameters) {
        fold(m);
        publish(m);
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    Aircraft *m = c;
    if (check_references(m, "fmi2SetBoolean", vr, nvr, N_BOOLEANS) != fmi2OK)
        return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        if (check_settable(m, "fmi2SetBoolean", BOOLEAN_NAMES[vr[i]], BOOLEAN_SETTABLE[vr[i]]) != fmi2OK)
            return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        m->s.boolean[vr[i]] = value[i] != fmi2False;
    if (nvr) {
        fold(m);
        publish(m);
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    (void)value;
    return check_references(c, "fmi2SetInteger", vr, nvr, 0);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)value;
    return check_references(c, "fmi2SetString", vr, nvr, 0);
}

/* ---- FMU states: a Snapshot, in memory or as bytes (a header naming this build, then the
 * Snapshot as it lies in memory: a state is read back by the same build of this FMU). */

typedef struct {
    char magic[8];
    char guid[40];
    unsigned int snapshot_bytes, n_reals, n_booleans;
} SerializedHeader;

static const char MAGIC[8] = "rtacfmu";

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Aircraft *m = c;
    if (FMUstate == NULL)
        return fail(m, "fmi2GetFMUstate: no place for the state given");
    Snapshot *state = *FMUstate;
    if (state == NULL) {
        state = m->callbacks.allocateMemory(1, sizeof(Snapshot));
        if (state == NULL)
            return fail(m, "fmi2GetFMUstate: out of memory");
    }
    memcpy(state, &m->s, sizeof(Snapshot));
    *FMUstate = state;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    Aircraft *m = c;
    if (FMUstate == NULL)
        return fail(m, "fmi2SetFMUstate: no state given");
    memcpy(&m->s, FMUstate, sizeof(Snapshot));
    fold(m);
    publish(m);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Aircraft *m = c;
    if (FMUstate != NULL && *FMUstate != NULL) {
        m->callbacks.freeMemory(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)c, (void)FMUstate;
    *size = sizeof(SerializedHeader) + sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    Aircraft *m = c;
    if (FMUstate == NULL || size != sizeof(SerializedHeader) + sizeof(Snapshot))
        return fail(m, "fmi2SerializeFMUstate: %zu bytes given, %zu needed", size,
                    sizeof(SerializedHeader) + sizeof(Snapshot));
    SerializedHeader header = {.snapshot_bytes = sizeof(Snapshot), .n_reals = N_REALS, .n_booleans = N_BOOLEANS};
    memcpy(header.magic, MAGIC, sizeof(MAGIC));
    strncpy(header.guid, MODEL_GUID, sizeof(header.guid) - 1);
    memcpy(serializedState, &header, sizeof(header));
    memcpy(serializedState + sizeof(header), FMUstate, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    Aircraft *m = c;
    SerializedHeader header;
    if (serializedState == NULL || size != sizeof(header) + sizeof(Snapshot))
        return fail(m, "fmi2DeSerializeFMUstate: %zu bytes, a state of this FMU has %zu", size,
                    sizeof(header) + sizeof(Snapshot));
    memcpy(&header, serializedState, sizeof(header));
    if (memcmp(header.magic, MAGIC, sizeof(MAGIC)) != 0 || strncmp(header.guid, MODEL_GUID, sizeof(header.guid)) != 0 ||
        header.snapshot_bytes != sizeof(Snapshot) || header.n_reals != N_REALS || header.n_booleans != N_BOOLEANS)
        return fail(m, "fmi2DeSerializeFMUstate: not a state of this FMU (GUID %s)", MODEL_GUID);
    Snapshot snapshot;
    memcpy(&snapshot, serializedState + sizeof(header), sizeof(snapshot));
    if (snapshot.mode < MODE_INSTANTIATED || snapshot.mode > MODE_TERMINATED || snapshot.tick < 0)
        return fail(m, "fmi2DeSerializeFMUstate: the state's mode or tick is out of range");
    fmi2FMUstate state = *FMUstate;
    if (fmi2GetFMUstate(c, &state) != fmi2OK) /* allocated (or reused), then overwritten */
        return fmi2Error;
    memcpy(state, &snapshot, sizeof(Snapshot));
    *FMUstate = state;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return fail((Aircraft *)c, "fmi2GetDirectionalDerivative: not provided by this FMU");
}

/* ---- Co-simulation */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Aircraft *m = c;
    (void)noSetFMUStatePriorToCurrentPoint;
    double t = currentCommunicationPoint, step = communicationStepSize, h = m->constants.dt;
    if (m->s.mode != MODE_STEPPING)
        return fail(m, "fmi2DoStep in %s: only in step mode", MODE_NAMES[m->s.mode]);
    /* A master that adds its steps up drifts from start + ticks * h by rounding: a
     * thousandth of a step allows for hours of that, and still names a tick. */
    double at = now(m);
    if (!(fabs(t - at) <= 1e-3 * h))
        return fail(m, "fmi2DoStep at t = %.17g: the FMU is at t = %.17g (tick %lld)", t, at, m->s.tick);
    double ratio = step / h, steps = nearbyint(ratio);
    if (!(steps >= 1.0 && steps <= 9007199254740992.0 && fabs(ratio - steps) <= 1e-6))
        return fail(m, "fmi2DoStep at t = %.17g: communicationStepSize %.17g is not a whole multiple (>= 1) of h = %.17g",
                    t, step, h);
    double da = m->s.real[VR_da_command], dr = m->s.real[VR_dr_command];
    for (long long i = 0; i < (long long)steps; i++) {
        double next[N_STATES];
        heun(&m->constants, m->s.x, da, dr, next);
        for (int j = 0; j < N_STATES; j++)
            if (!isfinite(next[j])) {
                publish(m);
                return fail(m, "fmi2DoStep: the state %s is not finite after tick %lld (t = %.17g): the aircraft departed",
                            REAL_NAMES[STATE_VR[j]], m->s.tick, now(m));
            }
        memcpy(m->s.x, next, sizeof(next));
        m->s.tick++;
    }
    publish(m);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return fail((Aircraft *)c, "fmi2CancelStep: doStep never runs asynchronously here");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return fail((Aircraft *)c, "fmi2SetRealInputDerivatives: the inputs are held over a step, not interpolated");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return fail((Aircraft *)c, "fmi2GetRealOutputDerivatives: not provided by this FMU");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)value;
    return fail((Aircraft *)c, "fmi2GetStatus(%d): doStep never returns fmi2Pending here", (int)s);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Aircraft *m = c;
    if (s != fmi2LastSuccessfulTime)
        return fail(m, "fmi2GetRealStatus(%d): only fmi2LastSuccessfulTime", (int)s);
    *value = now(m);
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)value;
    return fail((Aircraft *)c, "fmi2GetIntegerStatus(%d): no integer status", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (s != fmi2Terminated)
        return fail((Aircraft *)c, "fmi2GetBooleanStatus(%d): only fmi2Terminated", (int)s);
    *value = fmi2False; /* the aircraft never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)value;
    return fail((Aircraft *)c, "fmi2GetStringStatus(%d): no string status", (int)s);
}

/* ---- Model exchange: not supported (modelDescription.xml declares co-simulation only). */

#define NOT_MODEL_EXCHANGE(name) fail((const Aircraft *)c, name ": model exchange is not supported")

fmi2Status fmi2EnterEventMode(fmi2Component c) { return NOT_MODEL_EXCHANGE("fmi2EnterEventMode"); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    (void)eventInfo;
    return NOT_MODEL_EXCHANGE("fmi2NewDiscreteStates");
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return NOT_MODEL_EXCHANGE("fmi2EnterContinuousTimeMode"); }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    return NOT_MODEL_EXCHANGE("fmi2CompletedIntegratorStep");
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)time;
    return NOT_MODEL_EXCHANGE("fmi2SetTime");
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x, (void)nx;
    return NOT_MODEL_EXCHANGE("fmi2SetContinuousStates");
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    (void)dx, (void)nx;
    return NOT_MODEL_EXCHANGE("fmi2GetDerivatives");
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators, (void)ni;
    return NOT_MODEL_EXCHANGE("fmi2GetEventIndicators");
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x, (void)nx;
    return NOT_MODEL_EXCHANGE("fmi2GetContinuousStates");
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal, (void)nx;
    return NOT_MODEL_EXCHANGE("fmi2GetNominalsOfContinuousStates");
}
