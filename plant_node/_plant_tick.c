/* The plant's Heun step compiled, and the real-time plant's whole tick: the Python API
 * around the plant's physics, which is plant_model.h (shared with the FMU, aircraft_fmu.c).
 *
 * Why it exists: a 1 kHz tick that finds its core's caches cold (the hypervisor ran
 * something else there) takes several times longer in Python, whose interpreter walks a
 * large footprint of code and objects; this step touches a few hundred bytes.
 *
 * Bit-for-bit with the Python step is the contract (tests/test_compiled_plant.py,
 * plant_model.h says how it is kept).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#include "plant_model.h"

typedef struct {
    PyObject_HEAD
    PlantConstants constants;
} CompiledPlant;

/* `n` floats from a sequence; `what` names it in the error. */
static int read_doubles(PyObject *seq, double *out, Py_ssize_t n, const char *what) {
    PyObject *fast = PySequence_Fast(seq, "a sequence of floats was expected");
    if (fast == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s has %zd values, %zd expected", what, PySequence_Fast_GET_SIZE(fast), n);
        Py_DECREF(fast);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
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
    double x[N_STATES], next[N_STATES];
    if (read_doubles(args[0], x, N_STATES, "the plant state") < 0)
        return NULL;
    double da_in = PyFloat_AsDouble(args[1]);
    if (da_in == -1.0 && PyErr_Occurred())
        return NULL;
    double dr_in = PyFloat_AsDouble(args[2]);
    if (dr_in == -1.0 && PyErr_Occurred())
        return NULL;
    heun(&self->constants, x, da_in, dr_in, next);
    return tuple_of(next, N_STATES);
}

/* The constants, in the order plant.Plant.compiled_constants() lists them. */
#define N_PLANT_CONSTANTS (8 + 1 + 3 * 7 + 2 * 4 + 4 * 9 + 1)

static int init(CompiledPlant *self, PyObject *args, PyObject *kwargs) {
    static char *keywords[] = {"constants", NULL};
    PyObject *seq;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "O", keywords, &seq))
        return -1;
    double v[N_PLANT_CONSTANTS];
    if (read_doubles(seq, v, N_PLANT_CONSTANTS, "CompiledPlant(constants)") < 0)
        return -1;
    plant_constants_read(&self->constants, v);
    return 0;
}

static PyMethodDef methods[] = {
    {"step", (PyCFunction)(void (*)(void))step, METH_FASTCALL,
     "step(state, da_command_rad, dr_command_rad) -> the next state: one Heun step, as plant.Plant.step."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject CompiledPlantType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "plant_node._plant_tick.CompiledPlant",
    .tp_basicsize = sizeof(CompiledPlant),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The plant's Heun step with its constants folded in, compiled.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)init,
    .tp_methods = methods,
};

/* ---- The whole plant tick compiled (plant_node/compiled_tick.py builds and explains it).
 *
 * One call does what task.PlantTask.step and node.PlantLog.add do in Python for one tick:
 * measure y_k (sensor outputs plus the tick's noise), look the references up, choose the
 * command (open-loop table, classical law, the MPC's command or the held one), write the
 * tick's row into the record columns, and advance the state with the Heun step above.
 * What is a pure function of time (noise, open-loop commands, the roll table) comes in as
 * tables the Python code computed, so those values are Python's own; the rest is written
 * in the order Python evaluates it (bit for bit: tests/test_compiled_tick.py). `run` flies
 * many such ticks in one call (the lockstep engine's batches, plant_node/lockstep.py), and
 * an actuator input offset (task.ActuatorInputOffset: the margins' gain and delay) can be
 * set, so the study's perturbed runs fly compiled too. */

enum { COL_PHASE, COL_MPC_APPLIED, COL_STATE, COL_MEASUREMENT, COL_COMMAND, COL_REFERENCE,
       TABLE_NOISE, TABLE_OPEN_LOOP, TABLE_EDGES, TABLE_P_COM, N_VIEWS };
static const char *view_names[N_VIEWS] = {"phase", "mpc_applied", "state", "measurement", "command", "reference",
                                          "noise", "open_loop", "reference_edges", "reference_p_com"};
/* Bytes per row of each view: every view must hold whole rows. */
static const Py_ssize_t row_bytes[N_VIEWS] = {1, 1, 8 * N_STATES, 8 * 6, 8 * 2, 8 * 2, 8 * 3, 8 * 2, 8, 8};

typedef struct {
    PyObject_HEAD
    CompiledPlant *plant;
    /* The aircraft after a change in flight (rt_target.core.flight.AircraftChange), stepping from tick
     * `change_tick` on; NULL for none. The sensors and noise stay `plant`'s. */
    CompiledPlant *changed;
    long long change_tick;
    Py_buffer views[N_VIEWS];
    int held_views;
    Py_ssize_t n_ticks, n_open_loop, n_edges;
    int noisy, classic;
    long long first_tick; /* the tick of row 0 of the columns and of the noise and open-loop tables */
    long long training_end_tick, control_start_tick;
    double dt, control_start_s, beta_com;
    double k_p, k_p_int, k_r, k_beta, k_beta_int, k_ari, claw_dt;
    double departure_beta, departure_p;
    /* The actuator input offset, when set: gain and delay per surface from `offset_from` on,
     * and the delay line of the last commands (a ring of `line_size` pairs, `line_count` held). */
    int offset;
    double gain[2];
    long long delay[2], offset_from;
    double *line;
    Py_ssize_t line_size, line_start, line_count;
    /* The task's state before the next tick. */
    long long tick;
    double x[N_STATES];
    double p_error_integral, beta_error_integral;
    double held[2];
} CompiledTick;

static void tick_dealloc(CompiledTick *self) {
    for (int i = 0; i < self->held_views; i++)
        PyBuffer_Release(&self->views[i]);
    Py_XDECREF(self->plant);
    Py_XDECREF(self->changed);
    PyMem_Free(self->line);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* CompiledTick(plant, views, settings, initial, first_tick=0): `views` the 10 arrays of
 * view_names (C-contiguous; the columns writable; noise None when the run is noise-free),
 * their row 0 that of tick `first_tick` (the edges and values of the roll table excepted:
 * they are indexed by time), `settings` (dt, control_start_s, beta_com, training_end_tick,
 * control_start_tick, classic, k_p, k_p_int, k_r, k_beta, k_beta_int, k_ari, claw_dt,
 * departure_beta, departure_p), `initial` the task's state before tick `first_tick`: the 16
 * states, the claw's two integrals and the held command (da, dr). */
#define N_SETTINGS 15
#define N_INITIAL (N_STATES + 4)

static int tick_init(CompiledTick *self, PyObject *args, PyObject *kwargs) {
    static char *keywords[] = {"plant", "views", "settings", "initial", "first_tick", NULL};
    PyObject *plant, *views, *settings_seq, *initial_seq;
    long long first_tick = 0;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "O!OOO|L", keywords, &CompiledPlantType, &plant, &views,
                                     &settings_seq, &initial_seq, &first_tick))
        return -1;
    if (self->plant != NULL || self->held_views) {
        PyErr_SetString(PyExc_RuntimeError, "CompiledTick is initialised once");
        return -1;
    }
    if (first_tick < 0) {
        PyErr_Format(PyExc_ValueError, "CompiledTick first_tick %lld: must be >= 0", first_tick);
        return -1;
    }
    double settings[N_SETTINGS], initial[N_INITIAL];
    if (read_doubles(settings_seq, settings, N_SETTINGS, "CompiledTick settings") < 0 ||
        read_doubles(initial_seq, initial, N_INITIAL, "CompiledTick initial state") < 0)
        return -1;
    PyObject *fast = PySequence_Fast(views, "CompiledTick views must be a sequence of arrays");
    if (fast == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(fast) != N_VIEWS) {
        PyErr_Format(PyExc_ValueError, "CompiledTick: %zd views given, %d expected", PySequence_Fast_GET_SIZE(fast),
                     N_VIEWS);
        Py_DECREF(fast);
        return -1;
    }
    Py_ssize_t rows[N_VIEWS];
    for (int i = 0; i < N_VIEWS; i++) {
        PyObject *item = PySequence_Fast_GET_ITEM(fast, i);
        if (i == TABLE_NOISE && item == Py_None) {
            memset(&self->views[i], 0, sizeof(Py_buffer));
            self->held_views++;
            rows[i] = -1;
            continue;
        }
        int flags = PyBUF_C_CONTIGUOUS | (i <= COL_REFERENCE ? PyBUF_WRITABLE : 0);
        if (PyObject_GetBuffer(item, &self->views[i], flags) < 0) {
            Py_DECREF(fast);
            return -1;
        }
        self->held_views++;
        if (self->views[i].len % row_bytes[i]) {
            PyErr_Format(PyExc_ValueError, "CompiledTick view %s: %zd bytes, not whole rows of %zd", view_names[i],
                         self->views[i].len, row_bytes[i]);
            Py_DECREF(fast);
            return -1;
        }
        rows[i] = self->views[i].len / row_bytes[i];
    }
    Py_DECREF(fast);
    self->n_ticks = rows[COL_STATE];
    for (int i = 0; i <= COL_REFERENCE; i++)
        if (rows[i] != self->n_ticks) {
            PyErr_Format(PyExc_ValueError, "CompiledTick column %s holds %zd ticks, the state column %zd",
                         view_names[i], rows[i], self->n_ticks);
            return -1;
        }
    if (rows[TABLE_NOISE] >= 0 && rows[TABLE_NOISE] < self->n_ticks) {
        PyErr_Format(PyExc_ValueError, "CompiledTick noise table: %zd ticks, the columns %zd", rows[TABLE_NOISE],
                     self->n_ticks);
        return -1;
    }
    if (rows[TABLE_EDGES] != rows[TABLE_P_COM]) {
        PyErr_Format(PyExc_ValueError, "CompiledTick reference table: %zd edges, %zd values", rows[TABLE_EDGES],
                     rows[TABLE_P_COM]);
        return -1;
    }
    self->noisy = rows[TABLE_NOISE] >= 0;
    self->n_open_loop = rows[TABLE_OPEN_LOOP];
    self->n_edges = rows[TABLE_EDGES];
    const double *s = settings;
    self->dt = *s++;
    self->control_start_s = *s++;
    self->beta_com = *s++;
    self->training_end_tick = (long long)*s++;
    self->control_start_tick = (long long)*s++;
    self->classic = *s++ != 0.0;
    self->k_p = *s++;
    self->k_p_int = *s++;
    self->k_r = *s++;
    self->k_beta = *s++;
    self->k_beta_int = *s++;
    self->k_ari = *s++;
    self->claw_dt = *s++;
    self->departure_beta = *s++;
    self->departure_p = *s++;
    /* The open-loop ticks among the columns' must all be in the table. */
    long long open_loop_stop = self->control_start_tick < first_tick + self->n_ticks ? self->control_start_tick
                                                                                     : first_tick + self->n_ticks;
    if (self->n_open_loop < open_loop_stop - first_tick) {
        PyErr_Format(PyExc_ValueError, "CompiledTick open-loop table: %zd ticks from tick %lld, the open-loop phases "
                     "%lld", self->n_open_loop, first_tick, self->control_start_tick);
        return -1;
    }
    memcpy(self->x, initial, sizeof(self->x));
    self->p_error_integral = initial[N_STATES];
    self->beta_error_integral = initial[N_STATES + 1];
    self->held[0] = initial[N_STATES + 2];
    self->held[1] = initial[N_STATES + 3];
    self->first_tick = first_tick;
    self->tick = first_tick;
    Py_INCREF(plant);
    self->plant = (CompiledPlant *)plant;
    return 0;
}

/* Python's bisect_right: the first index whose edge is beyond t. */
static Py_ssize_t bisect_right(const double *edges, Py_ssize_t n, double t) {
    Py_ssize_t lo = 0, hi = n;
    while (lo < hi) {
        Py_ssize_t mid = (lo + hi) / 2;
        if (t < edges[mid])
            hi = mid;
        else
            lo = mid + 1;
    }
    return lo;
}

/* supervision.CommandSupervisor.departure: beta or p beyond its limit, or any of beta, p,
 * r, phi not finite (every comparison with a NaN is false). */
static inline int departed(const CompiledTick *self, const double *x) {
    return !(fabs(x[0]) <= self->departure_beta && fabs(x[1]) <= self->departure_p && fabs(x[2]) < INFINITY &&
             fabs(x[3]) < INFINITY);
}

/* The delay line's i-th command, oldest first. */
static inline const double *line_at(const CompiledTick *self, Py_ssize_t i) {
    return self->line + 2 * ((self->line_start + i) % self->line_size);
}

/* task.ActuatorInputOffset.apply: the command joins the line (the oldest leaves a full
 * one); from `offset_from` on each actuator takes gain * the command `delay` ticks back,
 * or the oldest held while the line is shorter than that. */
static void actuator_input(CompiledTick *self, long long k, const double *command, double *input) {
    double *slot;
    if (self->line_count < self->line_size) {
        slot = self->line + 2 * ((self->line_start + self->line_count) % self->line_size);
        self->line_count++;
    } else {
        slot = self->line + 2 * self->line_start;
        self->line_start = (self->line_start + 1) % self->line_size;
    }
    slot[0] = command[0], slot[1] = command[1];
    if (k < self->offset_from) {
        input[0] = command[0], input[1] = command[1];
        return;
    }
    for (int i = 0; i < 2; i++) {
        Py_ssize_t back = self->delay[i] < self->line_count ? self->line_count - 1 - self->delay[i] : 0;
        input[i] = self->gain[i] * line_at(self, back)[i];
    }
}

/* One tick k (the next one, within the columns): its row written, the state advanced.
 * `mpc` the MPC's command due at k or NULL; `classic` the classical law flies (a
 * reversion). Returns whether x_k had departed. */
static int fly(CompiledTick *self, long long k, const double *mpc, int classic) {
    const PlantConstants *plant = &self->plant->constants;
    const double *x = self->x;
    Py_ssize_t row = (Py_ssize_t)(k - self->first_tick);
    double t_s = (double)k * self->dt;
    double n_beta = 0.0, n_p = 0.0, n_r = 0.0;
    if (self->noisy) {
        const double *noise = (const double *)self->views[TABLE_NOISE].buf + 3 * row;
        n_beta = noise[0], n_p = noise[1], n_r = noise[2];
    }
    double y[6];
    plant_measure(plant, x, n_beta, n_p, n_r, y);
    double p_com = 0.0, beta_com = 0.0;
    if (!(t_s < self->control_start_s)) {
        Py_ssize_t segment = bisect_right((const double *)self->views[TABLE_EDGES].buf, self->n_edges, t_s) - 1;
        p_com = segment >= 0 ? ((const double *)self->views[TABLE_P_COM].buf)[segment] : 0.0;
        beta_com = self->beta_com;
    }
    signed char phase;
    int applied_mpc = 0;
    double command[2];
    if (k < self->control_start_tick) {
        phase = k < self->training_end_tick ? 0 : 1;
        const double *open_loop = (const double *)self->views[TABLE_OPEN_LOOP].buf + 2 * row;
        command[0] = open_loop[0], command[1] = open_loop[1];
    } else {
        phase = 2;
        if (classic) { /* claw.ClassicalControlLaw.step */
            double e_p = p_com - y[1];
            double e_beta = beta_com - y[0];
            command[0] = self->k_p * e_p + self->k_p_int * self->p_error_integral;
            command[1] = self->k_r * (0.0 - y[2]) + self->k_beta * e_beta +
                         self->k_beta_int * self->beta_error_integral - self->k_ari * command[0];
            self->p_error_integral = self->p_error_integral + self->claw_dt * e_p;
            self->beta_error_integral = self->beta_error_integral + self->claw_dt * e_beta;
        } else if (mpc != NULL) {
            command[0] = mpc[0], command[1] = mpc[1];
            applied_mpc = 1;
        } else {
            command[0] = self->held[0], command[1] = self->held[1];
        }
    }
    ((signed char *)self->views[COL_PHASE].buf)[row] = phase;
    ((char *)self->views[COL_MPC_APPLIED].buf)[row] = (char)applied_mpc;
    memcpy((double *)self->views[COL_STATE].buf + N_STATES * row, x, sizeof(double) * N_STATES);
    memcpy((double *)self->views[COL_MEASUREMENT].buf + 6 * row, y, sizeof(y));
    memcpy((double *)self->views[COL_COMMAND].buf + 2 * row, command, sizeof(command));
    double *reference = (double *)self->views[COL_REFERENCE].buf + 2 * row;
    reference[0] = p_com, reference[1] = beta_com;

    int departure = departed(self, x);
    double input[2] = {command[0], command[1]};
    if (self->offset)
        actuator_input(self, k, command, input);
    double next[N_STATES];
    heun(self->changed != NULL && k >= self->change_tick ? &self->changed->constants : plant, x, input[0], input[1],
         next);
    memcpy(self->x, next, sizeof(next));
    self->held[0] = command[0], self->held[1] = command[1];
    self->tick = k + 1;
    return departure;
}

/* The arguments every flying call shares: k the next tick, within the columns; the MPC
 * command (or None); the optional classic flag. */
static int flying_args(CompiledTick *self, PyObject *k_arg, PyObject *mpc_arg, PyObject *classic_arg, long long *k,
                       double *mpc, int *has_mpc, int *classic) {
    *k = PyLong_AsLongLong(k_arg);
    if (*k == -1 && PyErr_Occurred())
        return -1;
    if (*k != self->tick || *k >= self->first_tick + self->n_ticks) {
        PyErr_Format(PyExc_ValueError, "tick %lld: the next tick is %lld, of %zd from %lld", *k, self->tick,
                     self->n_ticks, self->first_tick);
        return -1;
    }
    *has_mpc = mpc_arg != Py_None;
    if (*has_mpc && read_doubles(mpc_arg, mpc, 2, "the MPC command (da, dr)") < 0)
        return -1;
    /* The plant's supervision decides whether the classical law flies (a reversion). */
    *classic = self->classic;
    if (classic_arg != NULL) {
        int reverted = PyObject_IsTrue(classic_arg);
        if (reverted < 0)
            return -1;
        *classic = *classic || reverted;
    }
    return 0;
}

static PyObject *tick(CompiledTick *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2 && nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "tick(k, mpc_command_or_None[, classic])");
        return NULL;
    }
    long long k;
    double mpc[2];
    int has_mpc, classic;
    if (flying_args(self, args[0], args[1], nargs == 3 ? args[2] : NULL, &k, mpc, &has_mpc, &classic) < 0)
        return NULL;
    return PyBool_FromLong(fly(self, k, has_mpc ? mpc : NULL, classic));
}

static PyObject *run(CompiledTick *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3 && nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "run(k, stop, mpc_command_or_None[, classic])");
        return NULL;
    }
    long long k, stop;
    double mpc[2];
    int has_mpc, classic;
    if (flying_args(self, args[0], args[2], nargs == 4 ? args[3] : NULL, &k, mpc, &has_mpc, &classic) < 0)
        return NULL;
    stop = PyLong_AsLongLong(args[1]);
    if (stop == -1 && PyErr_Occurred())
        return NULL;
    if (stop <= k || stop > self->first_tick + self->n_ticks) {
        PyErr_Format(PyExc_ValueError, "run(%lld, %lld): stop must be after k and within the columns (to %lld)", k,
                     stop, self->first_tick + self->n_ticks);
        return NULL;
    }
    long long t = k;
    int departure = fly(self, t++, has_mpc ? mpc : NULL, classic);
    while (!departure && t < stop)
        departure = fly(self, t++, NULL, classic);
    return Py_BuildValue("(LO)", t - k, departure ? Py_True : Py_False);
}

/* change(plant, from_tick): the aircraft after a change in flight steps tick `from_tick` and
 * those after it (rt_target.core.flight.AircraftChange). */
static PyObject *set_change(CompiledTick *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2 || !PyObject_TypeCheck(args[0], &CompiledPlantType)) {
        PyErr_SetString(PyExc_TypeError, "change(plant, from_tick): plant a CompiledPlant");
        return NULL;
    }
    long long from_tick = PyLong_AsLongLong(args[1]);
    if (from_tick == -1 && PyErr_Occurred())
        return NULL;
    Py_INCREF(args[0]);
    Py_XSETREF(self->changed, (CompiledPlant *)args[0]);
    self->change_tick = from_tick;
    Py_RETURN_NONE;
}

/* offset(gains, delays, from_tick, line): task.ActuatorInputOffset at the actuators' inputs,
 * `line` its delay line so far (the last commands, oldest first, at most max(delays) + 1). */
static PyObject *set_offset(CompiledTick *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "offset(gains, delays, from_tick, line)");
        return NULL;
    }
    double gains[2], delays[2];
    if (read_doubles(args[0], gains, 2, "the offset's gains") < 0 || read_doubles(args[1], delays, 2, "its delays") < 0)
        return NULL;
    long long from_tick = PyLong_AsLongLong(args[2]);
    if (from_tick == -1 && PyErr_Occurred())
        return NULL;
    if (!(delays[0] >= 0 && delays[1] >= 0 && delays[0] == (long long)delays[0] && delays[1] == (long long)delays[1])) {
        PyErr_SetString(PyExc_ValueError, "the offset's delays must be whole numbers of ticks >= 0");
        return NULL;
    }
    long long longest = (long long)(delays[0] > delays[1] ? delays[0] : delays[1]);
    PyObject *fast = PySequence_Fast(args[3], "the delay line must be a sequence of commands");
    if (fast == NULL)
        return NULL;
    Py_ssize_t count = PySequence_Fast_GET_SIZE(fast);
    if (count > longest + 1) {
        PyErr_Format(PyExc_ValueError, "the delay line holds %zd commands, at most %lld expected", count, longest + 1);
        Py_DECREF(fast);
        return NULL;
    }
    double *line = PyMem_Malloc(sizeof(double) * 2 * (size_t)(longest + 1));
    if (line == NULL) {
        Py_DECREF(fast);
        return PyErr_NoMemory();
    }
    for (Py_ssize_t i = 0; i < count; i++)
        if (read_doubles(PySequence_Fast_GET_ITEM(fast, i), line + 2 * i, 2, "a command of the delay line") < 0) {
            PyMem_Free(line);
            Py_DECREF(fast);
            return NULL;
        }
    Py_DECREF(fast);
    PyMem_Free(self->line);
    self->line = line;
    self->line_size = (Py_ssize_t)(longest + 1);
    self->line_start = 0;
    self->line_count = count;
    self->gain[0] = gains[0], self->gain[1] = gains[1];
    self->delay[0] = (long long)delays[0], self->delay[1] = (long long)delays[1];
    self->offset_from = from_tick;
    self->offset = 1;
    Py_RETURN_NONE;
}

static PyObject *tick_line(CompiledTick *self, PyObject *Py_UNUSED(ignored)) {
    PyObject *out = PyTuple_New(self->offset ? self->line_count : 0);
    if (out == NULL || !self->offset)
        return out;
    for (Py_ssize_t i = 0; i < self->line_count; i++) {
        PyObject *command = tuple_of(line_at(self, i), 2);
        if (command == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, i, command);
    }
    return out;
}

static PyObject *tick_state(CompiledTick *self, PyObject *Py_UNUSED(ignored)) {
    double values[N_INITIAL];
    memcpy(values, self->x, sizeof(self->x));
    values[N_STATES] = self->p_error_integral;
    values[N_STATES + 1] = self->beta_error_integral;
    values[N_STATES + 2] = self->held[0];
    values[N_STATES + 3] = self->held[1];
    return tuple_of(values, N_INITIAL);
}

static PyObject *tick_count(CompiledTick *self, void *Py_UNUSED(closure)) { return PyLong_FromLongLong(self->tick); }

static PyMethodDef tick_methods[] = {
    {"tick", (PyCFunction)(void (*)(void))tick, METH_FASTCALL,
     "tick(k, mpc_command[, classic]) -> departed: one plant tick, its row written into the columns (k: the next "
     "tick); classic True flies the classical law (a reversion); True when x_k had departed."},
    {"run", (PyCFunction)(void (*)(void))run, METH_FASTCALL,
     "run(k, stop, mpc_command[, classic]) -> (ticks flown, departed): ticks k .. stop - 1 as `tick` flies them, the "
     "MPC command (or None) due at k, none after it; it ends after the first tick whose x_k had departed."},
    {"offset", (PyCFunction)(void (*)(void))set_offset, METH_FASTCALL,
     "offset(gains, delays, from_tick, line): an actuator input offset (task.ActuatorInputOffset) from now on, with "
     "its delay line so far (commands, oldest first)."},
    {"change", (PyCFunction)(void (*)(void))set_change, METH_FASTCALL,
     "change(plant, from_tick): the aircraft changes in flight: `plant` (a CompiledPlant) steps tick from_tick "
     "and those after it; the sensors stay the first plant's."},
    {"line", (PyCFunction)tick_line, METH_NOARGS,
     "line() -> the actuator input offset's delay line (commands, oldest first); empty without an offset."},
    {"state", (PyCFunction)tick_state, METH_NOARGS,
     "state() -> the 16 plant states, the claw's two integrals and the held command, before the next tick."},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef tick_getset[] = {
    {"ticks", (getter)tick_count, NULL, "the next tick's index (the ticks run so far, from tick 0)", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject CompiledTickType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "plant_node._plant_tick.CompiledTick",
    .tp_basicsize = sizeof(CompiledTick),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The whole plant tick compiled: measurement, references, command, row writes and the Heun step.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)tick_init,
    .tp_dealloc = (destructor)tick_dealloc,
    .tp_methods = tick_methods,
    .tp_getset = tick_getset,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_plant_tick", "The plant's Heun step, compiled (see plant.Plant).", -1, NULL, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__plant_tick(void) {
    if (PyType_Ready(&CompiledPlantType) < 0 || PyType_Ready(&CompiledTickType) < 0)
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
    Py_INCREF(&CompiledTickType);
    if (PyModule_AddObject(m, "CompiledTick", (PyObject *)&CompiledTickType) < 0) {
        Py_DECREF(&CompiledTickType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
