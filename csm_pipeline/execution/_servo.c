/* The controller's tick, compiled: the shared PID servo added to a model term, saturated, and the tick's
   telemetry (csm_pipeline.execution.controller_system).

   make(kp, kd, ki, integral_bound, effort_limits, period_s) -> a servo (a capsule) of n joints: the gains of
   ServoGains (N·m/rad, N·m·s/rad, N·m/(rad·s)), the integral clamp |∫e| <= integral_bound (rad·s), the
   actuators' effort limits (N·m) and the control period (s).

   tick(servo, q, x, desired, tau_model, schedule, cell, clamped, t, actuation, telemetry) writes, for the
   measured position q (n), the read state x = [θ, θ̇] (2n; θ̇ is the velocity the servo damps), the desired
   [θ_d, θ̇_d, θ̈_d] (3n), the model term tau_model (n) and its gain schedule s (a number or n values):

       e = θ_d − q,  ė = θ̇_d − θ̇,  ∫e ← clamp(∫e + T e, ±integral_bound),
       τ_commanded = τ_model + s ⊙ (K_p e + K_d ė + K_i ∫e),  τ_applied = clamp(τ_commanded, ±effort_limits),

   τ_applied into actuation (n) and [q, θ̇, desired, τ_applied, τ_commanded, τ_model, cell, clamped, t, ∫e]
   (9n + 3, telemetry_layout) into telemetry, whose last n values are read first as the previous tick's ∫e
   (a Drake update's output starts as a copy of the state it updates). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

#include "../_arrays.h"

#define MAX_JOINTS 64

typedef struct {
    int n;
    double period;
    double kp[MAX_JOINTS], kd[MAX_JOINTS], ki[MAX_JOINTS], bound[MAX_JOINTS], limit[MAX_JOINTS];
} Servo;

static const char *CAPSULE = "csm_pipeline.execution._servo.servo";

static void capsule_free(PyObject *capsule) { PyMem_Free(PyCapsule_GetPointer(capsule, CAPSULE)); }

static PyObject *make(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *arrays[5];
    double period;
    if (!PyArg_ParseTuple(args, "OOOOOd", &arrays[0], &arrays[1], &arrays[2], &arrays[3], &arrays[4], &period))
        return NULL;
    const char *const names[5] = {"kp", "kd", "ki", "integral_bound", "effort_limits"};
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
    double *const targets[5] = {servo->kp, servo->kd, servo->ki, servo->bound, servo->limit};
    if (copy_arrays(arrays, targets, names, 5, n)) { PyMem_Free(servo); return NULL; }
    PyObject *capsule = PyCapsule_New(servo, CAPSULE, capsule_free);
    if (capsule == NULL) PyMem_Free(servo);
    return capsule;
}

static PyObject *tick(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    static const char *signature = "tick(servo, q, x, desired, tau_model, schedule, cell, clamped, t, actuation, telemetry)";
    if (nargs != 11) {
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
    /* q, x, desired, tau_model, schedule (when not a number), actuation, telemetry */
    const int index[7] = {1, 2, 3, 4, 5, 9, 10};
    const Py_ssize_t counts[7] = {n, 2 * n, 3 * n, n, n, n, 9 * n + 3};
    const char *names[7] = {"q", "x", "desired", "tau_model", "schedule", "actuation", "telemetry"};
    Py_buffer views[7] = {{0}};
    for (int i = 0; i < 7; i++) {
        if (i == 4 && !scheduled) continue;
        if (float_buffer(args[index[i]], &views[i], counts[i], i >= 5, names[i])) {
            release(views, 7);
            return NULL;
        }
    }
    const double *q = views[0].buf, *x = views[1].buf, *desired = views[2].buf, *model = views[3].buf;
    const double *schedule = scheduled ? views[4].buf : NULL;
    double *actuation = views[5].buf, *telemetry = views[6].buf;
    double *integral = telemetry + 8 * n + 3;
    double commanded[MAX_JOINTS], applied[MAX_JOINTS];
    for (int i = 0; i < n; i++) {
        const double e = desired[i] - q[i], e_dot = desired[n + i] - x[n + i];
        double s = integral[i] + servo->period * e;
        s = s > servo->bound[i] ? servo->bound[i] : (s < -servo->bound[i] ? -servo->bound[i] : s);
        integral[i] = s;
        const double pid = servo->kp[i] * e + servo->kd[i] * e_dot + servo->ki[i] * s;
        commanded[i] = model[i] + (scheduled ? schedule[i] : scale) * pid;
        const double limit = servo->limit[i];
        applied[i] = commanded[i] > limit ? limit : (commanded[i] < -limit ? -limit : commanded[i]);
        actuation[i] = applied[i];
    }
    memmove(telemetry, q, (size_t)n * sizeof(double));
    memmove(telemetry + n, x + n, (size_t)n * sizeof(double));
    memmove(telemetry + 2 * n, desired, (size_t)(3 * n) * sizeof(double));
    memcpy(telemetry + 5 * n, applied, (size_t)n * sizeof(double));
    memcpy(telemetry + 6 * n, commanded, (size_t)n * sizeof(double));
    memmove(telemetry + 7 * n, model, (size_t)n * sizeof(double));
    telemetry[8 * n] = cell;
    telemetry[8 * n + 1] = clamped;
    telemetry[8 * n + 2] = t;
    release(views, 7);
    Py_RETURN_NONE;
}

static PyMethodDef METHODS[] = {
    {"make", make, METH_VARARGS, "make(kp, kd, ki, integral_bound, effort_limits, period_s) -> a servo"},
    {"tick", (PyCFunction)(void (*)(void))tick, METH_FASTCALL,
     "tick(servo, q, x, desired, tau_model, schedule, cell, clamped, t, actuation, telemetry): one control tick"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef MODULE = {PyModuleDef_HEAD_INIT, "_servo", "The controller's tick, compiled.", -1, METHODS,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__servo(void) { return PyModule_Create(&MODULE); }
