/* The configuration-space table's single-sample torque (the control loop's call), compiled.

   make(n, multilinear, parts, terms, cell_part) -> a plan (a capsule) of one fused single-sample torque over
   several tables (the bare arm's and, with a part, the payload's): per table its stored values (float64,
   C-contiguous, (nodes, stored)) and its grid (per dimension: joint, lower limit, 1/spacing, top node, stride,
   last cell base; the 2^d corner steps); per term of the torque its column in the tables' joined stored
   values, its monomial p[k] z[u] z[w] (z = [1, a, v], p = [1, pi]) and its joint row and coefficient. The plan
   groups the terms by joint and numbers their distinct monomials, so an evaluation computes each monomial
   once and sums each joint's terms in a register, in the order given.

   make's last argument, turning_joint, says how p is given: -1, p itself (nparams values); a joint index, as
   the 6 x nparams matrix T of a part turned by that revolute joint, p = [1, s, c, s^2, s c, c^2] T with s, c the
   sine and cosine of q[turning_joint] (csm_pipeline.table.payload_frame.PayloadFrame.turning).

   torque(plan, q, v, a, p, out) -> (flags, cell): writes tau (n) of one sample into out; flags bit 0: the bare tables'
   query was clamped onto their grid, bit 1: the payload tables', bit 2: the cell table's; cell: the flat
   nearest node of the cell table (cell_part; -1: none, cell 0). torque_rows(plan, q, v, a, p, out) does the same
   for each row of (rows, n) arrays (one p for all) and returns how many rows were clamped, bare and payload. The arithmetic is that of TableLookup's numpy path (csm_pipeline.table.table),
   the stencil that of Grid.stencil_single, so the two agree to round-off (the tests hold them to it). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define MAX_DIMS 8
#define OUTSIDE_TOLERANCE 1e-9
#define MAX_JOINTS 64
#define MAX_PARTS 16
#define MAX_PARAMS 16
#define TURNING_ROWS 6

typedef struct {
    Py_buffer values;  /* (nodes, stored) float64 */
    Py_ssize_t nodes, stored, offset;  /* offset: where its stored values start in the joined vector */
    int ndim, group;  /* group 0: the bare arm's tables, 1: the payload's */
    int joint[MAX_DIMS];
    double lower[MAX_DIMS], inverse[MAX_DIMS], top[MAX_DIMS];
    Py_ssize_t stride[MAX_DIMS], last_base[MAX_DIMS];
    Py_ssize_t corner_step[1 << MAX_DIMS];
} Part;

typedef struct {
    int n, multilinear, nparts, cell_part, nparams, turning_joint;
    Part *parts;
    Py_ssize_t nterms, joined, nmonomials;
    /* the terms ordered by joint (joint j's are [row_start[j], row_start[j + 1]), in the order given) */
    Py_ssize_t row_start[MAX_JOINTS + 1];
    Py_ssize_t *column, *monomial;  /* per term: its stored value, the number of its monomial */
    double *coefficient;
    int *k, *u, *w;  /* per distinct monomial p[k] z[u] z[w] */
    double *scratch;  /* the joined stored values of one query */
    double *values;  /* the monomials' values at one query */
} Plan;

static const char *CAPSULE = "csm_pipeline.table._kernel.plan";

static void plan_free(Plan *plan) {
    if (plan == NULL) return;
    if (plan->parts != NULL) {
        for (int i = 0; i < plan->nparts; i++)
            if (plan->parts[i].values.obj != NULL) PyBuffer_Release(&plan->parts[i].values);
        free(plan->parts);
    }
    free(plan->column); free(plan->monomial); free(plan->coefficient); free(plan->k); free(plan->u); free(plan->w);
    free(plan->scratch); free(plan->values);
    free(plan);
}

static void capsule_free(PyObject *capsule) {
    plan_free((Plan *)PyCapsule_GetPointer(capsule, CAPSULE));
}

/* A sequence of count numbers as C doubles (sizes == 0) or Py_ssize_t (sizes == 1); -1 and a Python error on
   failure. */
static int read_numbers(PyObject *seq, void *out, int sizes, Py_ssize_t count, const char *what) {
    PyObject *fast = PySequence_Fast(seq, what);
    if (fast == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != count) {
        PyErr_Format(PyExc_ValueError, "%s: %zd values, expected %zd", what, PySequence_Fast_GET_SIZE(fast), count);
        Py_DECREF(fast);
        return -1;
    }
    for (Py_ssize_t i = 0; i < count; i++) {
        PyObject *item = PySequence_Fast_GET_ITEM(fast, i);
        if (sizes)
            ((Py_ssize_t *)out)[i] = PyLong_AsSsize_t(item);
        else
            ((double *)out)[i] = PyFloat_AsDouble(item);
        if (PyErr_Occurred()) { Py_DECREF(fast); return -1; }
    }
    Py_DECREF(fast);
    return 0;
}

static int read_doubles(PyObject *seq, double *out, Py_ssize_t count, const char *what) {
    return read_numbers(seq, out, 0, count, what);
}

static int read_sizes(PyObject *seq, Py_ssize_t *out, Py_ssize_t count, const char *what) {
    return read_numbers(seq, out, 1, count, what);
}

static int read_part(PyObject *spec, Part *part, int n) {
    /* (values, joints, lower, inverse, top, strides, last_bases, corner_steps, group) */
    PyObject *values, *joints, *lower, *inverse, *top, *strides, *last_bases, *corners;
    int group;
    if (!PyArg_ParseTuple(spec, "OOOOOOOOi", &values, &joints, &lower, &inverse, &top, &strides, &last_bases,
                          &corners, &group))
        return -1;
    Py_ssize_t ndim = PySequence_Size(joints);
    if (ndim < 0) return -1;
    if (ndim > MAX_DIMS) {
        PyErr_Format(PyExc_ValueError, "a grid of %zd dimensions (at most %d)", ndim, MAX_DIMS);
        return -1;
    }
    part->ndim = (int)ndim;
    part->group = group;
    Py_ssize_t joint[MAX_DIMS];
    if (read_sizes(joints, joint, ndim, "joints") || read_doubles(lower, part->lower, ndim, "lower")
        || read_doubles(inverse, part->inverse, ndim, "inverse") || read_doubles(top, part->top, ndim, "top")
        || read_sizes(strides, part->stride, ndim, "strides") || read_sizes(last_bases, part->last_base, ndim, "last_bases")
        || read_sizes(corners, part->corner_step, (Py_ssize_t)1 << ndim, "corner_steps"))
        return -1;
    for (Py_ssize_t d = 0; d < ndim; d++) {
        if (joint[d] < 0 || joint[d] >= n) {
            PyErr_Format(PyExc_ValueError, "joint %zd of a grid outside 0..%d", joint[d], n - 1);
            return -1;
        }
        part->joint[d] = (int)joint[d];
    }
    if (PyObject_GetBuffer(values, &part->values, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND) < 0) return -1;
    if (part->values.ndim != 2 || part->values.itemsize != 8 || strcmp(part->values.format, "d") != 0) {
        PyErr_SetString(PyExc_ValueError, "a table's values must be a C-contiguous (nodes, stored) float64 array");
        return -1;
    }
    part->nodes = part->values.shape[0];
    part->stored = part->values.shape[1];
    return 0;
}

static PyObject *make(PyObject *self, PyObject *args) {
    (void)self;
    int n, multilinear, cell_part, nparams, turning_joint;
    PyObject *parts, *terms;
    if (!PyArg_ParseTuple(args, "iiOOiii", &n, &multilinear, &parts, &terms, &cell_part, &nparams, &turning_joint))
        return NULL;
    if (n < 1 || n > MAX_JOINTS) {
        PyErr_Format(PyExc_ValueError, "%d joints (1 to %d)", n, MAX_JOINTS);
        return NULL;
    }
    if (nparams < 1 || nparams > MAX_PARAMS || turning_joint < -1 || turning_joint >= n) {
        PyErr_Format(PyExc_ValueError, "%d parameters (1 to %d), turning joint %d (-1 to %d)", nparams, MAX_PARAMS,
                     turning_joint, n - 1);
        return NULL;
    }
    Plan *plan = calloc(1, sizeof(Plan));
    if (plan == NULL) return PyErr_NoMemory();
    plan->n = n;
    plan->multilinear = multilinear;
    plan->cell_part = cell_part;
    plan->nparams = nparams;
    plan->turning_joint = turning_joint;
    Py_ssize_t nparts = PySequence_Size(parts);
    if (nparts < 0) goto fail;
    plan->parts = calloc(nparts > 0 ? nparts : 1, sizeof(Part));
    if (plan->parts == NULL) { PyErr_NoMemory(); goto fail; }
    if (nparts > MAX_PARTS) {
        PyErr_Format(PyExc_ValueError, "%zd tables (at most %d)", nparts, MAX_PARTS);
        goto fail;
    }
    plan->nparts = (int)nparts;
    for (Py_ssize_t i = 0; i < nparts; i++) {
        PyObject *spec = PySequence_GetItem(parts, i);
        if (spec == NULL) goto fail;
        int failed = read_part(spec, &plan->parts[i], n);
        Py_DECREF(spec);
        if (failed) goto fail;
        plan->parts[i].offset = plan->joined;
        plan->joined += plan->parts[i].stored;
    }
    if (cell_part < -1 || cell_part >= nparts) {
        PyErr_Format(PyExc_ValueError, "cell_part %d outside -1..%zd", cell_part, nparts - 1);
        goto fail;
    }
    /* (columns, parameters, u, w, rows, coefficients) */
    PyObject *columns, *params, *us, *ws, *rows, *coefficients;
    if (!PyArg_ParseTuple(terms, "OOOOOO", &columns, &params, &us, &ws, &rows, &coefficients)) goto fail;
    Py_ssize_t nterms = PySequence_Size(columns);
    if (nterms < 0) goto fail;
    plan->nterms = nterms;
    const Py_ssize_t size = nterms > 0 ? nterms : 1, side = 2 * n + 1, keys = (Py_ssize_t)nparams * side * side;
    Py_ssize_t *column = malloc(size * sizeof(Py_ssize_t)), *k = malloc(size * sizeof(Py_ssize_t));
    Py_ssize_t *u = malloc(size * sizeof(Py_ssize_t)), *w = malloc(size * sizeof(Py_ssize_t));
    Py_ssize_t *row = malloc(size * sizeof(Py_ssize_t)), *number = malloc((keys > 0 ? keys : 1) * sizeof(Py_ssize_t));
    double *coefficient = malloc(size * sizeof(double));
    plan->column = malloc(size * sizeof(Py_ssize_t));
    plan->monomial = malloc(size * sizeof(Py_ssize_t));
    plan->coefficient = malloc(size * sizeof(double));
    plan->k = malloc(size * sizeof(int)); plan->u = malloc(size * sizeof(int)); plan->w = malloc(size * sizeof(int));
    plan->scratch = malloc((plan->joined > 0 ? plan->joined : 1) * sizeof(double));
    plan->values = malloc(size * sizeof(double));
    int ok = column && k && u && w && row && number && coefficient && plan->column && plan->monomial
             && plan->coefficient && plan->k && plan->u && plan->w && plan->scratch && plan->values;
    if (!ok) PyErr_NoMemory();
    ok = ok && !read_sizes(columns, column, nterms, "columns") && !read_sizes(params, k, nterms, "parameters")
         && !read_sizes(us, u, nterms, "u") && !read_sizes(ws, w, nterms, "w") && !read_sizes(rows, row, nterms, "rows")
         && !read_doubles(coefficients, coefficient, nterms, "coefficients");
    for (Py_ssize_t t = 0; ok && t < nterms; t++) {
        if (column[t] < 0 || column[t] >= plan->joined || k[t] < 0 || k[t] >= nparams || u[t] < 0 || u[t] > 2 * n
            || w[t] < 0 || w[t] > 2 * n || row[t] < 0 || row[t] >= n) {
            PyErr_Format(PyExc_ValueError, "term %zd indexes outside its table, parameters, state or joints", t);
            ok = 0;
        }
    }
    if (ok) {
        /* the terms grouped by joint, stably (each joint's sum adds its terms in the order given), and their
           distinct monomials numbered in order of first use */
        for (int j = 0; j <= n; j++) plan->row_start[j] = 0;
        for (Py_ssize_t t = 0; t < nterms; t++) plan->row_start[row[t] + 1]++;
        for (int j = 0; j < n; j++) plan->row_start[j + 1] += plan->row_start[j];
        Py_ssize_t next[MAX_JOINTS];
        for (int j = 0; j < n; j++) next[j] = plan->row_start[j];
        for (Py_ssize_t key = 0; key < keys; key++) number[key] = -1;
        for (Py_ssize_t t = 0; t < nterms; t++) {
            const Py_ssize_t key = (k[t] * side + u[t]) * side + w[t], place = next[row[t]]++;
            if (number[key] < 0) {
                number[key] = plan->nmonomials;
                plan->k[plan->nmonomials] = (int)k[t];
                plan->u[plan->nmonomials] = (int)u[t];
                plan->w[plan->nmonomials] = (int)w[t];
                plan->nmonomials++;
            }
            plan->column[place] = column[t];
            plan->monomial[place] = number[key];
            plan->coefficient[place] = coefficient[t];
        }
    }
    free(column); free(k); free(u); free(w); free(row); free(number); free(coefficient);
    if (!ok) goto fail;
    PyObject *capsule = PyCapsule_New(plan, CAPSULE, capsule_free);
    if (capsule == NULL) goto fail;
    return capsule;
fail:
    plan_free(plan);
    return NULL;
}

/* Where one sample reads each table: its nearest node, or its cell's base node and the corners' weights. */
typedef struct {
    Py_ssize_t nearest[MAX_PARTS], base[MAX_PARTS], cell;
    double weight[MAX_PARTS][1 << MAX_DIMS];
    int flags;
} Stencil;

static void locate(const Plan *plan, const double *q, Stencil *stencil) {
    stencil->flags = 0;
    stencil->cell = 0;
    for (int i = 0; i < plan->nparts; i++) {
        const Part *part = &plan->parts[i];
        double *weight = stencil->weight[i];
        Py_ssize_t nearest = 0, base_index = 0, count = 1;
        int outside = 0;
        weight[0] = 1.0;
        for (int d = 0; d < part->ndim; d++) {
            double x = (q[part->joint[d]] - part->lower[d]) * part->inverse[d];
            if (x < 0.0 || x > part->top[d]) {
                outside = outside || x < -OUTSIDE_TOLERANCE || x > part->top[d] + OUTSIDE_TOLERANCE;
                x = x < 0.0 ? 0.0 : part->top[d];
            }
            nearest += (Py_ssize_t)nearbyint(x) * part->stride[d];  /* to even, as Python's round */
            if (plan->multilinear) {
                Py_ssize_t base = (Py_ssize_t)x;
                if (base > part->last_base[d]) base = part->last_base[d];
                base_index += base * part->stride[d];
                double t = x - (double)base;
                for (Py_ssize_t c = count - 1; c >= 0; c--) {  /* dimension 0 is the corners' high bit */
                    weight[2 * c + 1] = weight[c] * t;
                    weight[2 * c] = weight[c] * (1.0 - t);
                }
                count *= 2;
            }
        }
        stencil->nearest[i] = nearest;
        stencil->base[i] = base_index;
        if (outside) stencil->flags |= part->group == 0 ? 1 : 2;
        if (i == plan->cell_part) {
            stencil->cell = nearest;
            if (outside) stencil->flags |= 4;
        }
    }
}

/* Ask the memory for the rows a stencil reads (a batch does it one sample ahead: the rows of random samples
   are rarely in cache, and their fetches then overlap the arithmetic of the sample before). */
static void prefetch(const Plan *plan, const Stencil *stencil) {
    for (int i = 0; i < plan->nparts; i++) {
        const Part *part = &plan->parts[i];
        const double *values = part->values.buf;
        Py_ssize_t corners = plan->multilinear ? (Py_ssize_t)1 << part->ndim : 1;
        for (Py_ssize_t c = 0; c < corners; c++) {
            const double *row = values + (plan->multilinear ? stencil->base[i] + part->corner_step[c]
                                                            : stencil->nearest[i]) * part->stored;
            for (Py_ssize_t s = 0; s < part->stored; s += 8) __builtin_prefetch(row + s);
        }
    }
}

/* stored = Σ_c weight[c] · values[base + corner_step[c]]: each stored column summed over the corners in their
   order (the order of numpy's path, so the same sum to the last bit), INTERPOLATION_BLOCK columns at a time
   held in registers (summing corner by corner into memory would load and store every column once a corner). */
#define INTERPOLATION_BLOCK 4
static void interpolate(double *restrict stored, const double *restrict values, const Part *part, Py_ssize_t base,
                        const double *weight) {
    const Py_ssize_t width = part->stored, corners = (Py_ssize_t)1 << part->ndim;
    const double *rows[1 << MAX_DIMS];
    for (Py_ssize_t c = 0; c < corners; c++) rows[c] = values + (base + part->corner_step[c]) * width;
    Py_ssize_t s = 0;
    for (; s + INTERPOLATION_BLOCK <= width; s += INTERPOLATION_BLOCK) {
        double sum[INTERPOLATION_BLOCK] = {0.0};
        for (Py_ssize_t c = 0; c < corners; c++) {
            const double f = weight[c], *restrict row = rows[c] + s;
            for (int b = 0; b < INTERPOLATION_BLOCK; b++) sum[b] += f * row[b];
        }
        for (int b = 0; b < INTERPOLATION_BLOCK; b++) stored[s + b] = sum[b];
    }
    for (; s < width; s++) {
        double sum = 0.0;
        for (Py_ssize_t c = 0; c < corners; c++) sum += weight[c] * rows[c][s];
        stored[s] = sum;
    }
}

/* The parameters of one sample: p as given, or [1, s, c, s^2, s c, c^2] T at q[turning_joint] into turned. */
static const double *parameters(const Plan *plan, const double *q, const double *p, double *turned) {
    if (plan->turning_joint < 0) return p;
    const double s = sin(q[plan->turning_joint]), c = cos(q[plan->turning_joint]);
    const double basis[TURNING_ROWS] = {1.0, s, c, s * s, s * c, c * c};
    for (int k = 0; k < plan->nparams; k++) {
        double sum = 0.0;
        for (int r = 0; r < TURNING_ROWS; r++) sum += basis[r] * p[r * plan->nparams + k];
        turned[k] = sum;
    }
    return turned;
}

/* tau (n) of one sample at its stencil into tau. */
static void accumulate(const Plan *plan, const Stencil *stencil, const double *v, const double *a, const double *p,
                       double *tau) {
    const int n = plan->n;
    double z[1 + 2 * MAX_JOINTS];
    z[0] = 1.0;
    for (int j = 0; j < n; j++) { z[1 + j] = a[j]; z[1 + n + j] = v[j]; }
    for (int i = 0; i < plan->nparts; i++) {
        const Part *part = &plan->parts[i];
        double *stored = plan->scratch + part->offset;
        const double *values = part->values.buf;
        if (!plan->multilinear) {
            memcpy(stored, values + stencil->nearest[i] * part->stored, part->stored * sizeof(double));
            continue;
        }
        interpolate(stored, values, part, stencil->base[i], stencil->weight[i]);
    }
    double *restrict m = plan->values;
    for (Py_ssize_t d = 0; d < plan->nmonomials; d++) m[d] = p[plan->k[d]] * (z[plan->u[d]] * z[plan->w[d]]);
    const double *restrict stored = plan->scratch;
    for (int j = 0; j < n; j++) {
        double sum = 0.0;
        for (Py_ssize_t t = plan->row_start[j]; t < plan->row_start[j + 1]; t++)
            sum += stored[plan->column[t]] * m[plan->monomial[t]] * plan->coefficient[t];
        tau[j] = sum;
    }
}

/* The plan and the five float64 buffers of torque() and torque_rows(): rows samples of q, v, a (rows × n),
   p (nparams, or 6 × nparams with a turning joint) and out (rows × n, written). 0, or -1 with a Python error and
   nothing held. */
static int arguments(PyObject *const *args, Py_ssize_t nargs, const char *signature, Plan **plan, Py_buffer *views,
                     Py_ssize_t *rows) {
    if (nargs != 6) {
        PyErr_Format(PyExc_TypeError, "%s", signature);
        return -1;
    }
    *plan = (Plan *)PyCapsule_GetPointer(args[0], CAPSULE);
    if (*plan == NULL) return -1;
    const int n = (*plan)->n;
    const char *names[5] = {"q", "v", "a", "p", "out"};
    for (int i = 0; i < 5; i++) {
        int writable = i == 4;
        if (PyObject_GetBuffer(args[1 + i], &views[i], PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0) {
            for (int j = 0; j < i; j++) PyBuffer_Release(&views[j]);
            return -1;
        }
        Py_ssize_t values = views[i].len / 8;
        if (i == 0) *rows = values / n;
        Py_ssize_t wanted = i == 3 ? (Py_ssize_t)(*plan)->nparams * ((*plan)->turning_joint < 0 ? 1 : TURNING_ROWS)
                                   : *rows * n;
        if (views[i].itemsize != 8 || strcmp(views[i].format, "d") != 0 || values != wanted || (i == 0 && values % n)) {
            PyErr_Format(PyExc_ValueError, "%s must be a contiguous float64 array of %zd values (%s)", names[i],
                         i == 0 ? (Py_ssize_t)n : wanted, signature);
            for (int j = 0; j <= i; j++) PyBuffer_Release(&views[j]);
            return -1;
        }
    }
    return 0;
}

static PyObject *torque(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Plan *plan;
    Py_buffer views[5];
    Py_ssize_t rows, cell = 0;
    if (arguments(args, nargs, "torque(plan, q, v, a, p, out): one sample", &plan, views, &rows)) return NULL;
    int flags = -1;
    if (rows != 1)
        PyErr_SetString(PyExc_ValueError, "torque() takes one sample; torque_rows() several");
    else {
        Stencil stencil;
        double turned[MAX_PARAMS];
        locate(plan, views[0].buf, &stencil);
        accumulate(plan, &stencil, views[1].buf, views[2].buf, parameters(plan, views[0].buf, views[3].buf, turned),
                   views[4].buf);
        flags = stencil.flags;
        cell = stencil.cell;
    }
    for (int i = 0; i < 5; i++) PyBuffer_Release(&views[i]);
    return flags < 0 ? NULL : Py_BuildValue("(in)", flags, cell);
}

static PyObject *torque_rows(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Plan *plan;
    Py_buffer views[5];
    Py_ssize_t rows, clamped[2] = {0, 0};
    if (arguments(args, nargs, "torque_rows(plan, q, v, a, p, out): rows × n each", &plan, views, &rows)) return NULL;
    const int n = plan->n;
    const double *q = views[0].buf, *v = views[1].buf, *a = views[2].buf, *p = views[3].buf;
    double *out = views[4].buf;
    Stencil stencils[2];
    if (rows > 0) locate(plan, q, &stencils[0]);
    for (Py_ssize_t r = 0; r < rows; r++) {
        const Stencil *now = &stencils[r % 2];
        if (r + 1 < rows) {
            locate(plan, q + (r + 1) * n, &stencils[(r + 1) % 2]);
            prefetch(plan, &stencils[(r + 1) % 2]);
        }
        double turned[MAX_PARAMS];
        accumulate(plan, now, v + r * n, a + r * n, parameters(plan, q + r * n, p, turned), out + r * n);
        clamped[0] += now->flags & 1;
        clamped[1] += (now->flags >> 1) & 1;
    }
    for (int i = 0; i < 5; i++) PyBuffer_Release(&views[i]);
    return Py_BuildValue("(nn)", clamped[0], clamped[1]);
}

static PyMethodDef METHODS[] = {
    {"make", make, METH_VARARGS, "make(n, multilinear, parts, terms, cell_part, nparams, turning_joint) -> a single-sample torque plan"},
    {"torque", (PyCFunction)(void (*)(void))torque, METH_FASTCALL,
     "torque(plan, q, v, a, p, out) -> (flags, cell): tau of one sample into out"},
    {"torque_rows", (PyCFunction)(void (*)(void))torque_rows, METH_FASTCALL,
     "torque_rows(plan, q, v, a, p, out) -> (bare clamped, payload clamped): tau of each row into out"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef MODULE = {PyModuleDef_HEAD_INIT, "_kernel", "The table's single-sample torque, compiled.",
                                    -1, METHODS, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&MODULE); }
