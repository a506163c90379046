/* _rtloop.c -- the one seam between the hard loop (rt_loop.c) and Python.
 *
 * vabh_core.rt._rtloop.Loop owns a vabh_rt and its thread. Python configures it,
 * starts it, publishes controllers, drains the ring and reads statistics; the
 * loop thread never touches a Python object or the GIL. Arrays cross as
 * buffers of doubles (numpy arrays, bytes), so no numpy headers are needed.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <string.h>

#include "coupled.h"
#include "rt_loop.h"
#include "thread_settings.h"
#include "twin.h"

typedef struct {
    PyObject_HEAD
    vabh_rt *rt;
    vabh_io io;
    int twin;
    void *dl;
    pthread_t thread;
    int started, joined;
    int fifo, cpu;
    _Atomic int options_done;
    char fifo_err[256], cpu_err[256];
    int fifo_failed, cpu_failed;
} Loop;

/* Keywords of a mapping (a controller's fields by name) parsed as a function's. */
static int parse_fields(PyObject *fields, const char *what, const char *format, char **names,
                        ...)
{
    PyObject *empty;
    va_list va;
    int ok;
    if (!PyDict_Check(fields)) {
        PyErr_Format(PyExc_TypeError, "%s: a dict of its fields by name", what);
        return 0;
    }
    { /* a field of another name is named, not counted */
        PyObject *key, *value;
        Py_ssize_t pos = 0;
        while (PyDict_Next(fields, &pos, &key, &value)) {
            const char *k = PyUnicode_Check(key) ? PyUnicode_AsUTF8(key) : NULL;
            int known = 0;
            for (char **n = names; k != NULL && *n != NULL && !known; ++n) {
                known = strcmp(*n, k) == 0;
            }
            if (!known) {
                PyErr_Format(PyExc_TypeError, "%s: no field %R", what, key);
                return 0;
            }
        }
    }
    empty = PyTuple_New(0);
    if (empty == NULL) {
        return 0;
    }
    va_start(va, names);
    ok = PyArg_VaParseTupleAndKeywords(empty, fields, format, names, va);
    va_end(va);
    Py_DECREF(empty);
    return ok;
}

/* The controller in float32 / q31 (coupled.h) from its fields: coefficients 8 x n doubles
 * (e11, e12, e21, e22, b1, b2, c1, c2 rows), shifts n doubles, every value exact in its
 * type (float32 values, int32 mantissas); limits in samples. */
static int coupled_from(PyObject *fields, vabh_coupled *q)
{
    static char *names[] = {"arithmetic", "coefficients", "shifts", "d", "out_shift",
                            "from_si", "to_si", "force_limit", "acceleration_limit",
                            "divergence_rms", "square_scale", NULL};
    Py_buffer cb, sb;
    double d, fl, al, dr, sq;
    int n, ok = 1;
    memset(q, 0, sizeof *q); /* every byte defined: the loop compares two controllers whole */
    if (!parse_fields(fields, "coupled", "iy*y*didddddd:coupled", names, &q->arithmetic, &cb,
                      &sb, &d, &q->out_shift, &q->from_si, &q->to_si, &fl, &al, &dr, &sq)) {
        return -1;
    }
    n = (int)(sb.len / (Py_ssize_t)sizeof(double));
    if (cb.len != 8 * sb.len || n > VABH_MAX_SECTIONS
            || (q->arithmetic != VABH_ARITH_FLOAT32 && q->arithmetic != VABH_ARITH_Q31)) {
        ok = 0;
    } else {
        const double *c = cb.buf, *sh = sb.buf;
        q->n_sections = n;
        for (int r = 0; r < 8; ++r) {
            for (int k = 0; k < n; ++k) {
                q->f[r][k] = (float)c[r * n + k];
                q->q[r][k] = q->arithmetic == VABH_ARITH_Q31 ? (int32_t)c[r * n + k] : 0;
            }
        }
        for (int k = 0; k < n; ++k) {
            q->shift[k] = (int32_t)sh[k];
        }
        q->fd = (float)d;
        q->qd = q->arithmetic == VABH_ARITH_Q31 ? (int32_t)d : 0;
        q->f_force_limit = (float)fl;
        q->f_acceleration_limit = (float)al;
        q->f_divergence_rms = (float)dr;
        q->square_scale = (float)sq;
        q->q_force_limit = q->arithmetic == VABH_ARITH_Q31 ? (int32_t)fl : 0;
        q->q_acceleration_limit = q->arithmetic == VABH_ARITH_Q31 ? (int32_t)al : 0;
        q->q_divergence_rms = q->arithmetic == VABH_ARITH_Q31 ? (int32_t)dr : 0;
    }
    PyBuffer_Release(&cb);
    PyBuffer_Release(&sb);
    if (!ok) {
        PyErr_Format(PyExc_ValueError, "coupled: arithmetic 1 or 2, 8 coefficients per section, "
                     "at most %d sections", VABH_MAX_SECTIONS);
        return -1;
    }
    return 0;
}

/* A controller from its fields by name (vabh_core.rt.hardloop.LoopController.fields);
 * c->coupled points into *coupled when it has the coupled form (NULL otherwise). */
static int coeffs_from(PyObject *fields, vabh_rt_coeffs *c, Py_buffer bufs[4],
                       vabh_coupled *coupled)
{
    static char *names[] = {"config_id", "enabled", "apply_from", "d", "b1", "b2", "a1", "a2",
                            "force_limit_n", "acceleration_limit_m_s2", "divergence_rms_m_s2",
                            "window_len", "coupled", NULL};
    unsigned int id;
    long long apply_from;
    PyObject *cp = Py_None;
    if (!parse_fields(fields, "controller", "IpLdy*y*y*y*dddl|O:controller", names, &id,
                      &c->enabled, &apply_from, &c->d, &bufs[0], &bufs[1], &bufs[2], &bufs[3],
                      &c->force_limit_n, &c->acceleration_limit_m_s2, &c->divergence_rms_m_s2,
                      &c->window_len, &cp)) {
        return -1;
    }
    c->coupled = NULL;
    if (cp != Py_None) {
        if (coupled_from(cp, coupled) != 0) {
            for (int j = 0; j < 4; ++j) PyBuffer_Release(&bufs[j]);
            return -1;
        }
        c->coupled = coupled;
    }
    c->config_id = id;
    c->apply_from = apply_from;
    c->n_sections = (int)(bufs[0].len / (Py_ssize_t)sizeof(double));
    for (int k = 1; k < 4; ++k) {
        if (bufs[k].len != bufs[0].len) {
            for (int j = 0; j < 4; ++j) PyBuffer_Release(&bufs[j]);
            PyErr_SetString(PyExc_ValueError, "controller: b1, b2, a1, a2 differ in length");
            return -1;
        }
    }
    c->b1 = bufs[0].buf;
    c->b2 = bufs[1].buf;
    c->a1 = bufs[2].buf;
    c->a2 = bufs[3].buf;
    return 0;
}

static void release4(Py_buffer b[4])
{
    for (int k = 0; k < 4; ++k) PyBuffer_Release(&b[k]);
}

static int Loop_init(Loop *self, PyObject *args, PyObject *kw)
{
    static char *names[] = {"sample_rate_hz", "excitation", "controller", "plant", "backend",
                            "backend_args", "ring_capacity", "pace", "end_sample",
                            "fifo_priority", "cpu", NULL};
    double fs;
    Py_buffer exc;
    PyObject *ctrl, *plant = Py_None;
    const char *backend = NULL, *backend_args = "";
    long ring = 1 << 20;
    int pace = VABH_PACE_FREE;
    long long end = 0;
    char err[512] = "";
    vabh_rt_config cfg;
    vabh_rt_coeffs c;
    Py_buffer cb[4];
    vabh_coupled *coupled;
    self->fifo = 0;
    self->cpu = -1;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "dy*O|$OzsliLii", names, &fs, &exc, &ctrl, &plant,
                                     &backend, &backend_args, &ring, &pace, &end, &self->fifo,
                                     &self->cpu)) {
        return -1;
    }
    memset(&self->io, 0, sizeof self->io);
    if (backend == NULL) { /* the plant twin: A, B, C as double buffers, D, its noise */
        static char *plant_names[] = {"A", "B", "C", "D", "noise_rms_m_s2", "seed", NULL};
        Py_buffer A, B, C;
        double D, noise = 0.0;
        unsigned long long seed = 0;
        if (!parse_fields(plant, "plant", "y*y*y*d|dK:plant", plant_names, &A, &B, &C, &D,
                          &noise, &seed)) {
            PyBuffer_Release(&exc);
            return -1;
        }
        int n = (int)(A.len / (Py_ssize_t)(4 * sizeof(double)));
        int bad = B.len != 2 * n * (Py_ssize_t)sizeof(double)
                  || C.len != 2 * n * (Py_ssize_t)sizeof(double);
        int rc = bad ? -1 : vabh_twin_io(&self->io, n, A.buf, B.buf, C.buf, D, err, sizeof err);
        PyBuffer_Release(&A);
        PyBuffer_Release(&B);
        PyBuffer_Release(&C);
        if (rc != 0) {
            PyBuffer_Release(&exc);
            PyErr_Format(PyExc_ValueError, "plant twin: %s", bad ? "A, B, C disagree" : err);
            return -1;
        }
        vabh_twin_noise(&self->io, noise, (uint64_t)seed);
        self->twin = 1;
    } else { /* a backend of the user's: a shared library exporting vabh_io_backend */
        vabh_io_backend_fn fn;
        self->dl = dlopen(backend, RTLD_NOW | RTLD_LOCAL);
        if (self->dl == NULL) {
            PyBuffer_Release(&exc);
            PyErr_Format(PyExc_OSError, "backend %s: cannot load it: %s", backend, dlerror());
            return -1;
        }
        *(void **)(&fn) = dlsym(self->dl, VABH_IO_BACKEND_SYMBOL);
        if (fn == NULL) {
            PyBuffer_Release(&exc);
            PyErr_Format(PyExc_OSError, "backend %s: no %s() in it", backend,
                         VABH_IO_BACKEND_SYMBOL);
            return -1;
        }
        if (fn(&self->io, backend_args, err, sizeof err) != 0) {
            PyBuffer_Release(&exc);
            PyErr_Format(PyExc_OSError, "backend %s: %s", backend, err);
            return -1;
        }
    }
    coupled = PyMem_Malloc(sizeof *coupled); /* ~30 kB: not on the stack */
    if (coupled == NULL || coeffs_from(ctrl, &c, cb, coupled) != 0) {
        if (coupled == NULL) {
            PyErr_NoMemory();
        }
        PyBuffer_Release(&exc);
        PyMem_Free(coupled);
        return -1;
    }
    cfg.sample_rate_hz = fs;
    cfg.excitation = exc.buf;
    cfg.excitation_len = (long)(exc.len / (Py_ssize_t)sizeof(double));
    cfg.ring_capacity = ring;
    cfg.pace = pace;
    cfg.end_sample = end;
    self->rt = vabh_rt_create(&cfg, self->io, &c, err, sizeof err);
    release4(cb);
    PyMem_Free(coupled);
    PyBuffer_Release(&exc);
    if (self->rt == NULL) {
        self->io.close = NULL; /* never opened, or closed by vabh_rt_destroy */
        PyErr_Format(PyExc_OSError, "%s: %s", backend ? backend : "plant twin", err);
        return -1;
    }
    return 0;
}

static void *thread_main(void *arg)
{
    Loop *self = arg;
    if (self->fifo > 0) {
        self->fifo_failed = vabh_rt_fifo(self->fifo, self->fifo_err, sizeof self->fifo_err);
    }
    if (self->cpu >= 0) {
        self->cpu_failed = vabh_rt_affinity(self->cpu, self->cpu_err, sizeof self->cpu_err);
    }
    atomic_store(&self->options_done, 1);
    vabh_rt_run(self->rt);
    return NULL;
}

static PyObject *Loop_start(Loop *self, PyObject *noargs)
{
    (void)noargs;
    PyObject *warnings = PyList_New(0);
    if (self->started) {
        return warnings;
    }
    if (pthread_create(&self->thread, NULL, thread_main, self) != 0) {
        Py_DECREF(warnings);
        PyErr_SetString(PyExc_OSError, "cannot start the loop thread");
        return NULL;
    }
    self->started = 1;
    Py_BEGIN_ALLOW_THREADS
    while (!atomic_load(&self->options_done)) {
        sched_yield();
    }
    Py_END_ALLOW_THREADS
    if (self->fifo_failed) {
        PyList_Append(warnings, PyUnicode_FromString(self->fifo_err));
    }
    if (self->cpu_failed) {
        PyList_Append(warnings, PyUnicode_FromString(self->cpu_err));
    }
    return warnings;
}

static void join(Loop *self)
{
    if (self->rt != NULL && self->started && !self->joined) {
        vabh_rt_stop(self->rt);
        Py_BEGIN_ALLOW_THREADS
        pthread_join(self->thread, NULL);
        Py_END_ALLOW_THREADS
        self->joined = 1;
    }
}

static PyObject *Loop_stop(Loop *self, PyObject *noargs)
{
    (void)noargs;
    join(self);
    Py_RETURN_NONE;
}

static PyObject *Loop_pause(Loop *self, PyObject *arg)
{
    vabh_rt_pause(self->rt, PyObject_IsTrue(arg));
    Py_RETURN_NONE;
}

static PyObject *Loop_hold(Loop *self, PyObject *arg)
{
    long long s = PyLong_AsLongLong(arg);
    if (s == -1 && PyErr_Occurred()) {
        return NULL;
    }
    vabh_rt_hold(self->rt, s);
    Py_RETURN_NONE;
}

static PyObject *Loop_end(Loop *self, PyObject *arg)
{
    long long s = PyLong_AsLongLong(arg);
    if (s == -1 && PyErr_Occurred()) {
        return NULL;
    }
    vabh_rt_end(self->rt, s);
    Py_RETURN_NONE;
}

static PyObject *Loop_publish(Loop *self, PyObject *args, PyObject *kw)
{
    vabh_rt_coeffs c;
    Py_buffer cb[4];
    int rc;
    vabh_coupled *coupled = PyMem_Malloc(sizeof *coupled);
    if (coupled == NULL) {
        return PyErr_NoMemory();
    }
    if (PyTuple_GET_SIZE(args) != 0 || kw == NULL) {
        PyMem_Free(coupled);
        PyErr_SetString(PyExc_TypeError, "publish: the controller's fields as keywords");
        return NULL;
    }
    if (coeffs_from(kw, &c, cb, coupled) != 0) {
        PyMem_Free(coupled);
        return NULL;
    }
    rc = vabh_rt_publish(self->rt, &c);
    release4(cb);
    PyMem_Free(coupled);
    if (rc != 0) {
        PyErr_SetString(PyExc_ValueError, "controller: too many sections or too long a "
                        "divergence window for the loop");
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyObject *Loop_drain(Loop *self, PyObject *arg)
{
    long max = PyLong_AsLong(arg), n;
    PyObject *s, *e, *a, *f, *out;
    if (max < 0 || PyErr_Occurred()) {
        return NULL;
    }
    s = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)max * 8);
    e = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)max * 8);
    a = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)max * 8);
    f = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)max * 8);
    if (!s || !e || !a || !f) {
        Py_XDECREF(s); Py_XDECREF(e); Py_XDECREF(a); Py_XDECREF(f);
        return NULL;
    }
    n = vabh_rt_drain(self->rt, max, (int64_t *)PyBytes_AS_STRING(s),
                      (double *)PyBytes_AS_STRING(e), (double *)PyBytes_AS_STRING(a),
                      (double *)PyBytes_AS_STRING(f));
    _PyBytes_Resize(&s, n * 8);
    _PyBytes_Resize(&e, n * 8);
    _PyBytes_Resize(&a, n * 8);
    _PyBytes_Resize(&f, n * 8);
    out = Py_BuildValue("(NNNN)", s, e, a, f);
    return out;
}

static PyObject *Loop_events(Loop *self, PyObject *noargs)
{
    (void)noargs;
    vabh_rt_event ev[64];
    PyObject *out = PyList_New(0);
    int n;
    while ((n = vabh_rt_events(self->rt, ev, 64)) > 0) {
        for (int k = 0; k < n; ++k) {
            PyObject *t = Py_BuildValue("(iIL)", ev[k].kind, ev[k].config_id,
                                        (long long)ev[k].sample);
            PyList_Append(out, t);
            Py_DECREF(t);
        }
    }
    return out;
}

static PyObject *hist_list(const int64_t *h, int n)
{
    PyObject *l = PyList_New(n);
    for (int k = 0; k < n; ++k) {
        PyList_SET_ITEM(l, k, PyLong_FromLongLong((long long)h[k]));
    }
    return l;
}

static PyObject *Loop_stats(Loop *self, PyObject *noargs)
{
    (void)noargs;
    vabh_rt_stats st;
    vabh_rt_get_stats(self->rt, &st);
    return Py_BuildValue(
        "{s:L,s:L,s:L,s:L,s:L,s:L,s:L,s:L,s:i,s:N,s:L,s:d,s:d,s:d,s:N,s:L,s:d,s:d}",
        "samples", (long long)st.samples, "late", (long long)st.late,
        "ring_drops", (long long)st.ring_drops, "ring_waits", (long long)st.ring_waits,
        "swaps", (long long)st.swaps, "input_faults", (long long)st.input_faults,
        "saturated", (long long)st.saturated,
        "state_saturated", (long long)st.state_saturated, "diverged", st.diverged,
        "late_hist", hist_list(st.late_hist, VABH_LATE_BINS),
        "late_overflow", (long long)st.late_overflow, "late_min_us", st.late_min_us,
        "late_max_us", st.late_max_us, "late_sum_us", st.late_sum_us,
        "compute_hist", hist_list(st.compute_hist, VABH_COMPUTE_BINS),
        "compute_overflow", (long long)st.compute_overflow,
        "compute_max_ns", st.compute_max_ns, "wall_s", st.wall_s);
}

static PyObject *Loop_sample(Loop *self, void *closure)
{
    (void)closure;
    return PyLong_FromLongLong((long long)vabh_rt_sample(self->rt));
}

static PyObject *Loop_finished(Loop *self, void *closure)
{
    (void)closure;
    return PyBool_FromLong(vabh_rt_finished(self->rt));
}

static void Loop_dealloc(Loop *self)
{
    join(self);
    if (self->rt != NULL) {
        vabh_rt_destroy(self->rt);
    } else if (self->io.close != NULL) {
        self->io.close(self->io.ctx);
    }
    if (self->twin) {
        vabh_twin_free(&self->io);
    }
    if (self->dl != NULL) {
        dlclose(self->dl);
    }
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyMethodDef Loop_methods[] = {
    {"start", (PyCFunction)Loop_start, METH_NOARGS, "Start the loop thread; returns warnings."},
    {"stop", (PyCFunction)Loop_stop, METH_NOARGS, "Stop the loop and join its thread."},
    {"pause", (PyCFunction)Loop_pause, METH_O, "pause(True|False)."},
    {"hold", (PyCFunction)Loop_hold, METH_O, "hold(sample): free pace waits before it; 0: none."},
    {"publish", (PyCFunction)(void (*)(void))Loop_publish, METH_VARARGS | METH_KEYWORDS,
     "publish(**fields): a controller by its fields' names."},
    {"end", (PyCFunction)Loop_end, METH_O, "end(sample): stop before it; 0: never."},
    {"drain", (PyCFunction)Loop_drain, METH_O, "drain(max) -> bytes of (sample, e, a, u)."},
    {"events", (PyCFunction)Loop_events, METH_NOARGS, "[(kind, config_id, sample)]."},
    {"stats", (PyCFunction)Loop_stats, METH_NOARGS, "The loop's statistics."},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Loop_getset[] = {
    {"sample", (getter)Loop_sample, NULL, "the next sample the loop computes", NULL},
    {"finished", (getter)Loop_finished, NULL, "the loop has ended", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject LoopType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "vabh_core.rt._rtloop.Loop",
    .tp_basicsize = sizeof(Loop),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The hard loop: one sample per iteration in a C thread (rt_loop.h).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Loop_init,
    .tp_dealloc = (destructor)Loop_dealloc,
    .tp_methods = Loop_methods,
    .tp_getset = Loop_getset,
};

static PyObject *lock_memory(PyObject *mod, PyObject *noargs)
{
    (void)mod;
    (void)noargs;
    char err[256];
    if (vabh_rt_lock_memory(err, sizeof err) != 0) {
        return PyUnicode_FromString(err);
    }
    Py_RETURN_NONE;
}

static PyMethodDef module_methods[] = {
    {"lock_memory", lock_memory, METH_NOARGS, "mlockall; None, or the reason it failed."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_rtloop", NULL, -1, module_methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__rtloop(void)
{
    PyObject *m;
    if (PyType_Ready(&LoopType) < 0) {
        return NULL;
    }
    m = PyModule_Create(&module);
    if (m == NULL) {
        return NULL;
    }
    Py_INCREF(&LoopType);
    PyModule_AddObject(m, "Loop", (PyObject *)&LoopType);
    PyModule_AddIntConstant(m, "PACE_FREE", VABH_PACE_FREE);
    PyModule_AddIntConstant(m, "PACE_REALTIME", VABH_PACE_REALTIME);
    PyModule_AddIntConstant(m, "EVENT_SWAP", VABH_EVENT_SWAP);
    PyModule_AddIntConstant(m, "EVENT_DIVERGED", VABH_EVENT_DIVERGED);
    PyModule_AddIntConstant(m, "EVENT_IO_ERROR", VABH_EVENT_IO_ERROR);
    PyModule_AddIntConstant(m, "EVENT_END", VABH_EVENT_END);
    PyModule_AddIntConstant(m, "LATE_BINS", VABH_LATE_BINS);
    PyModule_AddIntConstant(m, "COMPUTE_BINS", VABH_COMPUTE_BINS);
    /* the compiled capacities and codes, which Python reads here and never copies */
    PyModule_AddIntConstant(m, "MAX_SECTIONS", VABH_MAX_SECTIONS);
    PyModule_AddIntConstant(m, "WINDOW_CAPACITY", VABH_WINDOW_CAPACITY);
    PyModule_AddIntConstant(m, "ARITH_FLOAT64", VABH_ARITH_FLOAT64);
    PyModule_AddIntConstant(m, "ARITH_FLOAT32", VABH_ARITH_FLOAT32);
    PyModule_AddIntConstant(m, "ARITH_Q31", VABH_ARITH_Q31);
    PyModule_AddIntConstant(m, "SQUARE_BITS", VABH_SQUARE_BITS);
    PyModule_AddIntConstant(m, "Q31_SQUARE_SHIFT", VABH_Q31_SQUARE_SHIFT);
    return m;
}
