/* The controller's tick, compiled: the shared PID servo added to a model term and the drive feedforward,
   saturated, and the tick's telemetry (csm_pipeline.execution.controller_system).

   make(kp, kd, ki, integral_bound, effort_limits, viscous, coulomb, coulomb_speed, compliance, motor_inertia,
   offset_pole, period_s) -> a servo (a capsule) of n joints: the gains of ServoGains (N·m/rad, N·m·s/rad,
   N·m/(rad·s)), the integral clamp |∫e| <= integral_bound (rad·s), the actuators' effort limits (N·m), the drive
   feedforward's friction b̂, τ̂_c, v_s (N·m·s/rad, N·m, rad/s; zeros: none), transmission compliance 1/K̂
   (rad/(N·m); zeros: none), motor inertia Ĵ_m (kg·m²) and the offset's filter pole β (0: unfiltered), and the
   control period T (s).

   tick(servo, q, x, desired, tau_model, schedule, cell, clamped, t, actuation, telemetry[, correction]) writes,
   for the measured position q (n), the read state x = [θ, θ̇] (2n; θ̇ is the velocity the servo damps), the
   desired [θ_d, θ̇_d, θ̈_d] (3n), the model term tau_model (n, the rigid arm's), its gain schedule s (a number or
   n values) and the optional torque correction u (n; a learned feedforward, csm_pipeline.execution.learning;
   absent or None: zero, which is added at the motor and so is not carried into the transmission offset):

       τ_f = b̂ θ̇_d + τ̂_c tanh(θ̇_d / v_s),  δ ← β δ + (1 − β) (τ_model − Ĵ_m θ̈_d) / K̂ (unfiltered on the first
       tick),  δ̇ = (δ − δ_previous) / T (0 on the first tick),
       e = θ_d + δ − q,  ė = θ̇_d + δ̇ − θ̇,  ∫e ← clamp(∫e + T e, ±integral_bound),
       τ_commanded = τ_model + τ_f + u + s ⊙ (K_p e + K_d ė + K_i ∫e),  τ_applied = clamp(τ_commanded, ±effort_limits),

   τ_applied into actuation (n) and [q, θ̇, desired, τ_applied, τ_commanded, τ_model + τ_f + u, cell, clamped, t, ∫e, δ,
   u] (11n + 3, telemetry_layout) into telemetry, whose ∫e, δ and t are read first as the previous tick's (a Drake
   update's output starts as a copy of the state it updates; t < 0 before the first tick). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#include "../_arrays.h"

#define MAX_JOINTS 64

typedef struct {
    int n;
    double period;
    double kp[MAX_JOINTS], kd[MAX_JOINTS], ki[MAX_JOINTS], bound[MAX_JOINTS], limit[MAX_JOINTS];
    double viscous[MAX_JOINTS], coulomb[MAX_JOINTS], speed[MAX_JOINTS], compliance[MAX_JOINTS], rotor[MAX_JOINTS];
    double pole[MAX_JOINTS];
} Servo;

#define SERVO_ARRAYS 11

static const char *CAPSULE = "csm_pipeline.execution._servo.servo";

static void capsule_free(PyObject *capsule) { PyMem_Free(PyCapsule_GetPointer(capsule, CAPSULE)); }

static PyObject *make(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *arrays[SERVO_ARRAYS];
    double period;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOd", &arrays[0], &arrays[1], &arrays[2], &arrays[3], &arrays[4],
                          &arrays[5], &arrays[6], &arrays[7], &arrays[8], &arrays[9], &arrays[10], &period))
        return NULL;
    const char *const names[SERVO_ARRAYS] = {"kp", "kd", "ki", "integral_bound", "effort_limits", "viscous",
                                             "coulomb", "coulomb_speed", "compliance", "motor_inertia",
                                             "offset_pole"};
    Py_ssize_t n = PyObject_Length(arrays[0]);
    if (n < 1 || n > MAX_JOINTS) {
        if (!PyErr_Occurred()) PyErr_Format(PyExc_ValueError, "kp: 1 to %d joints", MAX_JOINTS);
        return NULL;
    }
    if (!(period > 0.0)) {
        PyErr_Format(PyExc_ValueError, "period_s must be > 0, not %g", period);
        return NULL;
    }
    Servo *servo = PyMem_Calloc(1, sizeof(Servo));
    if (servo == NULL) return PyErr_NoMemory();
    servo->n = (int)n;
    servo->period = period;
    double *const targets[SERVO_ARRAYS] = {servo->kp, servo->kd, servo->ki, servo->bound, servo->limit,
                                           servo->viscous, servo->coulomb, servo->speed, servo->compliance,
                                           servo->rotor, servo->pole};
    if (copy_arrays(arrays, targets, names, SERVO_ARRAYS, n)) { PyMem_Free(servo); return NULL; }
    for (int i = 0; i < n; i++) {
        if (servo->coulomb[i] != 0.0 && !(servo->speed[i] > 0.0)) {
            PyErr_Format(PyExc_ValueError, "coulomb_speed[%d] must be > 0 where coulomb is not 0", i);
            PyMem_Free(servo);
            return NULL;
        }
    }
    PyObject *capsule = PyCapsule_New(servo, CAPSULE, capsule_free);
    if (capsule == NULL) PyMem_Free(servo);
    return capsule;
}

static PyObject *tick(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    static const char *signature =
        "tick(servo, q, x, desired, tau_model, schedule, cell, clamped, t, actuation, telemetry[, correction])";
    if (nargs != 11 && nargs != 12) {
        PyErr_SetString(PyExc_TypeError, signature);
        return NULL;
    }
    const Servo *servo = PyCapsule_GetPointer(args[0], CAPSULE);
    if (servo == NULL) return NULL;
    const int n = servo->n;
    double cell = PyFloat_AsDouble(args[6]), clamped = PyObject_IsTrue(args[7]), t = PyFloat_AsDouble(args[8]);
    double scale = 0.0;
    int scheduled = !PyFloat_Check(args[5]);
    if (!scheduled) scale = PyFloat_AS_DOUBLE(args[5]);
    if (PyErr_Occurred() || clamped < 0) return NULL;
    const int corrected = nargs == 12 && args[11] != Py_None;
    /* q, x, desired, tau_model, schedule (when not a number), actuation, telemetry, correction (when given) */
    const int index[8] = {1, 2, 3, 4, 5, 9, 10, 11};
    const Py_ssize_t counts[8] = {n, 2 * n, 3 * n, n, n, n, 11 * n + 3, n};
    const char *names[8] = {"q", "x", "desired", "tau_model", "schedule", "actuation", "telemetry", "correction"};
    Py_buffer views[8] = {{0}};
    for (int i = 0; i < 8; i++) {
        if ((i == 4 && !scheduled) || (i == 7 && !corrected)) continue;
        if (float_buffer(args[index[i]], &views[i], counts[i], i == 5 || i == 6, names[i])) {
            release(views, 8);
            return NULL;
        }
    }
    const double *q = views[0].buf, *x = views[1].buf, *desired = views[2].buf, *model = views[3].buf;
    const double *schedule = scheduled ? views[4].buf : NULL;
    double *actuation = views[5].buf, *telemetry = views[6].buf;
    const double *correction = corrected ? views[7].buf : NULL;
    double *integral = telemetry + 8 * n + 3, *offset = telemetry + 9 * n + 3;
    const int first_tick = telemetry[8 * n + 2] < 0.0;
    double commanded[MAX_JOINTS], applied[MAX_JOINTS], feedforward[MAX_JOINTS];
    for (int i = 0; i < n; i++) {
        const double v_d = desired[n + i];
        const double friction = servo->viscous[i] * v_d
            + (servo->coulomb[i] != 0.0 ? servo->coulomb[i] * tanh(v_d / servo->speed[i]) : 0.0);
        /* the transmission carries the model torque less the rotor's own inertial torque (motor side) */
        const double deflection = servo->compliance[i] * (model[i] - servo->rotor[i] * desired[2 * n + i]);
        const double delta = first_tick ? deflection : servo->pole[i] * offset[i] + (1.0 - servo->pole[i]) * deflection;
        const double delta_dot = first_tick ? 0.0 : (delta - offset[i]) / servo->period;
        offset[i] = delta;
        feedforward[i] = model[i] + friction + (corrected ? correction[i] : 0.0);
        const double e = desired[i] + delta - q[i], e_dot = v_d + delta_dot - x[n + i];
        double s = integral[i] + servo->period * e;
        s = s > servo->bound[i] ? servo->bound[i] : (s < -servo->bound[i] ? -servo->bound[i] : s);
        integral[i] = s;
        const double pid = servo->kp[i] * e + servo->kd[i] * e_dot + servo->ki[i] * s;
        commanded[i] = feedforward[i] + (scheduled ? schedule[i] : scale) * pid;
        const double limit = servo->limit[i];
        applied[i] = commanded[i] > limit ? limit : (commanded[i] < -limit ? -limit : commanded[i]);
        actuation[i] = applied[i];
    }
    memmove(telemetry, q, (size_t)n * sizeof(double));
    memmove(telemetry + n, x + n, (size_t)n * sizeof(double));
    memmove(telemetry + 2 * n, desired, (size_t)(3 * n) * sizeof(double));
    memcpy(telemetry + 5 * n, applied, (size_t)n * sizeof(double));
    memcpy(telemetry + 6 * n, commanded, (size_t)n * sizeof(double));
    memcpy(telemetry + 7 * n, feedforward, (size_t)n * sizeof(double));
    telemetry[8 * n] = cell;
    telemetry[8 * n + 1] = clamped;
    telemetry[8 * n + 2] = t;
    for (int i = 0; i < n; i++) telemetry[10 * n + 3 + i] = corrected ? correction[i] : 0.0;
    release(views, 8);
    Py_RETURN_NONE;
}

static PyMethodDef METHODS[] = {
    {"make", make, METH_VARARGS,
     "make(kp, kd, ki, integral_bound, effort_limits, viscous, coulomb, coulomb_speed, compliance, motor_inertia, "
     "offset_pole, period_s) -> a servo"},
    {"tick", (PyCFunction)(void (*)(void))tick, METH_FASTCALL,
     "tick(servo, q, x, desired, tau_model, schedule, cell, clamped, t, actuation, telemetry[, correction]): one "
     "control tick"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef MODULE = {PyModuleDef_HEAD_INIT, "_servo", "The controller's tick, compiled.", -1, METHODS,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__servo(void) { return PyModule_Create(&MODULE); }
