/* The realistic world's per-step arithmetic, compiled: one step of the drives (csm_pipeline.world.drives) and
   one reading of the motor encoders (csm_pipeline.world.sensors). The models are those modules' docstrings';
   these functions only do their arithmetic on the Drake systems' state vectors in place.

   drives(limits, corner, mean_decay, inertia, step_s, viscous, coulomb) -> a drive set (a capsule) of n
   joints: effort limits (N·m), the current loop's corner ω_c (rad/s) and the mean of e^{−ω_c s} over one
   step, the motors' inertia, the step h (s), viscous b and Coulomb τ_c friction.

   step(drives, step_index, t, impulse, command, motor, memory): the drive step that ends at t = step_index·h.
   impulse: ∫τ_s dt now (n); command: the controller's torque (n) on a tick from T on, where the amplifier
   samples it, else None (the caller, FlexibleDrives, knows the ticks);
   motor [θ_m, θ̇_m] (2n) and memory [∫τ_s dt at the last step, u, τ_m(t_k), t_k] (3n + 1) are read as the
   state before the step and overwritten with the state after it. The motor speed takes the step's impulses
   (mean motor torque minus the transmitted torque, friction implicit: it sticks when |free speed| <= h τ_c /
   J_m), the position advances by the new speed, and on a tick the amplifier samples the saturated command.

   encoders(resolution, alpha, period_s, previous, motor_state, out): out = [θ̂, v̂] (2n), θ̂ = r round(θ_m / r),
   v̂ = α v̂_prev + (1 − α)(θ̂ − θ̂_prev) / T from previous = [θ̂_prev, v̂_prev]. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#include "../_arrays.h"

#define MAX_JOINTS 64

typedef struct {
    int n;
    double step;
    double limit[MAX_JOINTS], corner[MAX_JOINTS], mean_decay[MAX_JOINTS], inertia[MAX_JOINTS];
    double friction_impulse[MAX_JOINTS], damping[MAX_JOINTS];
} Drives;

static const char *CAPSULE = "csm_pipeline.world._kernel.drives";

static void capsule_free(PyObject *capsule) { PyMem_Free(PyCapsule_GetPointer(capsule, CAPSULE)); }

static PyObject *drives(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *arrays[6];
    double step;
    if (!PyArg_ParseTuple(args, "OOOOdOO", &arrays[0], &arrays[1], &arrays[2], &arrays[3], &step, &arrays[4],
                          &arrays[5]))
        return NULL;
    Py_ssize_t n = PyObject_Length(arrays[0]);
    if (n < 1 || n > MAX_JOINTS) {
        if (!PyErr_Occurred()) PyErr_Format(PyExc_ValueError, "limits: 1 to %d joints", MAX_JOINTS);
        return NULL;
    }
    if (!(step > 0.0)) {
        PyErr_Format(PyExc_ValueError, "step_s must be > 0, not %g", step);
        return NULL;
    }
    Drives *d = PyMem_Calloc(1, sizeof(Drives));
    if (d == NULL) return PyErr_NoMemory();
    d->n = (int)n;
    d->step = step;
    double viscous[MAX_JOINTS], coulomb[MAX_JOINTS];
    double *const targets[6] = {d->limit, d->corner, d->mean_decay, d->inertia, viscous, coulomb};
    const char *const names[6] = {"limits", "corner", "mean_decay", "inertia", "viscous", "coulomb"};
    if (copy_arrays(arrays, targets, names, 6, n)) { PyMem_Free(d); return NULL; }
    for (Py_ssize_t i = 0; i < n; i++) {
        d->friction_impulse[i] = step * coulomb[i] / d->inertia[i];
        d->damping[i] = 1.0 + step * viscous[i] / d->inertia[i];
    }
    PyObject *capsule = PyCapsule_New(d, CAPSULE, capsule_free);
    if (capsule == NULL) PyMem_Free(d);
    return capsule;
}

static PyObject *step(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "step(drives, step_index, t, impulse, command, motor, memory)");
        return NULL;
    }
    const Drives *d = PyCapsule_GetPointer(args[0], CAPSULE);
    if (d == NULL) return NULL;
    const int n = d->n;
    const Py_ssize_t index = PyLong_AsSsize_t(args[1]);
    const double t = PyFloat_AsDouble(args[2]);
    if (PyErr_Occurred()) return NULL;
    const int on_tick = args[4] != Py_None;
    Py_buffer views[4] = {{0}};  /* impulse, command, motor, memory */
    if (float_buffer(args[3], &views[0], n, 0, "impulse")
        || (on_tick && float_buffer(args[4], &views[1], n, 0, "command"))
        || float_buffer(args[5], &views[2], 2 * n, 1, "motor")
        || float_buffer(args[6], &views[3], 3 * n + 1, 1, "memory")) {
        release(views, 4);
        return NULL;
    }
    const double *impulse = views[0].buf, *command = views[1].buf;
    double *motor = views[2].buf, *last_impulse = views[3].buf, *amplifier = last_impulse + n;
    const double h = d->step, t_k = amplifier[2 * n];
    for (int i = 0; i < n; i++) {
        const double held = amplifier[i], start_k = amplifier[n + i];
        double speed = motor[n + i];
        if (index > 0) {
            /* the current loop over the step that ends now: its torque at the step's start, then its mean */
            const double start = held + (start_k - held) * exp(-d->corner[i] * (t - h - t_k));
            const double mean_torque = held + (start - held) * d->mean_decay[i];
            const double transmitted = (impulse[i] - last_impulse[i]) / h;
            const double free = speed + h * (mean_torque - transmitted) / d->inertia[i];
            const double sliding = (free - (free > 0.0 ? 1.0 : (free < 0.0 ? -1.0 : 0.0)) * d->friction_impulse[i])
                                   / d->damping[i];
            speed = fabs(free) <= d->friction_impulse[i] ? 0.0 : sliding;
        }
        motor[i] += h * speed;
        motor[n + i] = speed;
        last_impulse[i] = impulse[i];
        if (on_tick) {
            const double limit = d->limit[i], u = command[i];
            amplifier[n + i] = held + (start_k - held) * exp(-d->corner[i] * (t - t_k));
            amplifier[i] = u > limit ? limit : (u < -limit ? -limit : u);
        }
    }
    if (on_tick) amplifier[2 * n] = t;
    release(views, 4);
    Py_RETURN_NONE;
}

static PyObject *encoders(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "encoders(resolution, alpha, period_s, previous, motor_state, out)");
        return NULL;
    }
    const double alpha = PyFloat_AsDouble(args[1]), period = PyFloat_AsDouble(args[2]);
    if (PyErr_Occurred()) return NULL;
    const Py_ssize_t n = PyObject_Length(args[0]);
    if (n < 0) return NULL;
    Py_buffer views[4] = {{0}};  /* resolution, previous, motor_state, out */
    if (float_buffer(args[0], &views[0], n, 0, "resolution") || float_buffer(args[3], &views[1], 2 * n, 0, "previous")
        || float_buffer(args[4], &views[2], 2 * n, 0, "motor_state") || float_buffer(args[5], &views[3], 2 * n, 1, "out")) {
        release(views, 4);
        return NULL;
    }
    const double *resolution = views[0].buf, *previous = views[1].buf, *motor = views[2].buf;
    double *out = views[3].buf;
    for (Py_ssize_t i = 0; i < n; i++) {
        const double reading = resolution[i] * nearbyint(motor[i] / resolution[i]);
        out[n + i] = alpha * previous[n + i] + (1.0 - alpha) * ((reading - previous[i]) / period);
        out[i] = reading;
    }
    release(views, 4);
    Py_RETURN_NONE;
}

static PyMethodDef METHODS[] = {
    {"drives", drives, METH_VARARGS,
     "drives(limits, corner, mean_decay, inertia, step_s, viscous, coulomb) -> a drive set"},
    {"step", (PyCFunction)(void (*)(void))step, METH_FASTCALL,
     "step(drives, step_index, t, impulse, command, motor, memory): one drive step, state in place"},
    {"encoders", (PyCFunction)(void (*)(void))encoders, METH_FASTCALL,
     "encoders(resolution, alpha, period_s, previous, motor_state, out): one encoder reading into out"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef MODULE = {PyModuleDef_HEAD_INIT, "_kernel", "The realistic world's steps, compiled.", -1,
                                    METHODS, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&MODULE); }
