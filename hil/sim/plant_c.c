/* The simulator's plant in C (hil/sim/plant.py is the readable reference): the same equations,
 * the same RK4 written out in the same order of operations, so with IEEE doubles, no FMA
 * contraction (-ffp-contract=off) and the same libm sin/cos the result is bit-identical to
 * Plant.step. Not firmware: it runs on the host only, loaded with ctypes by hil/sim/cplant.py.
 *
 * ddp_step          one control period, voltages held (saturated; NaN -> 0)
 * ddp_sample        record sample k (pose, wheel speeds, motor torques) and write the noisy
 *                   measurement (w_r, w_l, i_r, i_l and the pose fix x, y, wrap(theta)) of sample k
 * ddp_advance       record volt[k] and wheel_ref[k], step, then ddp_sample(k + 1): one call a period
 * ddp_period        the same with k and the inputs in the record (one pointer argument)
 * ddp_quantize_meas the measurement as the firmware's integer record, as firmware_py/fixed.py does
 * ddp_period_q      ddp_period for a fixed-point firmware: its integer volts and reference as arguments
 *                   (dequantized here), the next measurement out as its integer record (the ADC's side)
 * ddp_run_fw        a whole run with the C fixed-point firmware's top level (a function pointer to
 *                   ddt_tracker_step: this file does not link the firmware), no Python in the loop
 */
#ifdef DDP_PYTHON_MODULE /* first, as the C API asks: see the end of this file */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#endif
#include <math.h>
#include <stdint.h>

typedef struct {
    double b_j, km_j, inv_j, kb_l, ra_l, inv_l, r2, rd; /* Plant._c, computed once in Python */
    double km, v_sat, ts, h;
    int32_t substeps;
    int32_t load; /* 0: none, 1: paper Test 2 */
} ddp_params;

typedef struct {
    double x, y, th, wr, wl, ir, il, t, v_r, v_l;
} ddp_state;

typedef struct { /* hil/sim/cplant.py CMeas: the fields of firmware_py Measurement */
    double w_r, w_l, i_r, i_l, x, y, theta;
    uint8_t has_pose;
} ddp_meas;

typedef struct {
    const ddp_params *p;
    ddp_state *s;
    int32_t n;                /* samples */
    double *pose;             /* (n, 3) */
    double *wheel;            /* (n, 2) */
    double *torque;           /* (n, 2) */
    double *volt;             /* (n, 2), as applied */
    double *wheel_ref;        /* (n, 2) */
    const double *noise;      /* (n, 4) */
    const double *pose_noise; /* (n, 3) or NULL */
    ddp_meas meas;            /* the measurement of the current sample */
    int32_t k;                /* ddp_period: the current sample */
    double cmd[4];            /* ddp_period: v_r, v_l, wd_r, wd_l of sample k, set by the caller */
    int32_t meas_q[4];        /* ddp_period_q: the measurement of sample k quantized (w_r, w_l, i_r, i_l) */
    int32_t frac[3];          /* ddp_period_q: the speed, current and volt formats' fraction bits */
} ddp_record;

static const double PI = 3.141592653589793;      /* math.pi */
static const double TWO_PI = 6.283185307179586;  /* 2.0 * math.pi */

static void load_at(int32_t kind, double t, double *lr, double *ll) {
    if (kind == 1) { /* hil/sim/plant.py torque_test2 */
        *lr = 0.04 * sin(2.0 * PI * t);
        *ll = 0.2 * sin(PI * t);
    } else {
        *lr = 0.0;
        *ll = 0.0;
    }
}

static double saturate(double v, double lim) {
    if (v != v) return 0.0;
    return v > lim ? lim : (v < -lim ? -lim : v);
}

/* One wheel's rates (hil/sim/plant.py): dw = km/J i - B/J w - load/J, di = u - kb/L w - Ra/L i, u = v/L */
static inline void wheel_rates(double km_j, double b_j, double inv_j, double kb_l, double ra_l, double u, double w,
                               double i, double load, double *dw, double *di) {
    *dw = km_j * i - b_j * w - inv_j * load;
    *di = u - kb_l * w - ra_l * i;
}

void ddp_step(const ddp_params *p, ddp_state *s, double v_r, double v_l) {
    v_r = saturate(v_r, p->v_sat);
    v_l = saturate(v_l, p->v_sat);
    s->v_r = v_r;
    s->v_l = v_l;
    const double b_j = p->b_j, km_j = p->km_j, inv_j = p->inv_j, kb_l = p->kb_l, ra_l = p->ra_l;
    const double r2 = p->r2, rd = p->rd, h = p->h;
    const double h2 = 0.5 * h, h6 = h / 6.0;
    const double ur = p->inv_l * v_r, ul = p->inv_l * v_l;
    double x = s->x, y = s->y, th = s->th, wr = s->wr, wl = s->wl, ir = s->ir, il = s->il;
    const double t0 = s->t;
    double lr0, ll0, lr1, ll1, lr2, ll2;
    load_at(p->load, t0, &lr2, &ll2);
    for (int32_t n = 0; n < p->substeps; n++) {
        const double t = t0 + (double)n * h;
        lr0 = lr2; ll0 = ll2;
        load_at(p->load, t + h2, &lr1, &ll1);
        load_at(p->load, t + h, &lr2, &ll2);
        const double v1 = r2 * (wr + wl);
        const double a1 = v1 * cos(th), b1 = v1 * sin(th), c1 = rd * (wr - wl);
        double d1, e1, f1, g1;
        wheel_rates(km_j, b_j, inv_j, kb_l, ra_l, ur, wr, ir, lr0, &d1, &f1);
        wheel_rates(km_j, b_j, inv_j, kb_l, ra_l, ul, wl, il, ll0, &e1, &g1);
        const double th2 = th + h2 * c1, wr2 = wr + h2 * d1, wl2 = wl + h2 * e1, ir2 = ir + h2 * f1, il2 = il + h2 * g1;
        const double v2 = r2 * (wr2 + wl2);
        const double a2 = v2 * cos(th2), b2 = v2 * sin(th2), c2 = rd * (wr2 - wl2);
        double d2, e2, f2, g2;
        wheel_rates(km_j, b_j, inv_j, kb_l, ra_l, ur, wr2, ir2, lr1, &d2, &f2);
        wheel_rates(km_j, b_j, inv_j, kb_l, ra_l, ul, wl2, il2, ll1, &e2, &g2);
        const double th3 = th + h2 * c2, wr3 = wr + h2 * d2, wl3 = wl + h2 * e2, ir3 = ir + h2 * f2, il3 = il + h2 * g2;
        const double v3 = r2 * (wr3 + wl3);
        const double a3 = v3 * cos(th3), b3 = v3 * sin(th3), c3 = rd * (wr3 - wl3);
        double d3, e3, f3, g3;
        wheel_rates(km_j, b_j, inv_j, kb_l, ra_l, ur, wr3, ir3, lr1, &d3, &f3);
        wheel_rates(km_j, b_j, inv_j, kb_l, ra_l, ul, wl3, il3, ll1, &e3, &g3);
        const double th4 = th + h * c3, wr4 = wr + h * d3, wl4 = wl + h * e3, ir4 = ir + h * f3, il4 = il + h * g3;
        const double v4 = r2 * (wr4 + wl4);
        const double a4 = v4 * cos(th4), b4 = v4 * sin(th4), c4 = rd * (wr4 - wl4);
        double d4, e4, f4, g4;
        wheel_rates(km_j, b_j, inv_j, kb_l, ra_l, ur, wr4, ir4, lr2, &d4, &f4);
        wheel_rates(km_j, b_j, inv_j, kb_l, ra_l, ul, wl4, il4, ll2, &e4, &g4);
        x += h6 * (a1 + 2.0 * (a2 + a3) + a4);
        y += h6 * (b1 + 2.0 * (b2 + b3) + b4);
        th += h6 * (c1 + 2.0 * (c2 + c3) + c4);
        wr += h6 * (d1 + 2.0 * (d2 + d3) + d4);
        wl += h6 * (e1 + 2.0 * (e2 + e3) + e4);
        ir += h6 * (f1 + 2.0 * (f2 + f3) + f4);
        il += h6 * (g1 + 2.0 * (g2 + g3) + g4);
    }
    s->x = x; s->y = y; s->th = th; s->wr = wr; s->wl = wl; s->ir = ir; s->il = il;
    s->t = t0 + p->ts;
}

/* firmware_py/outer.py wrap_pi: (-pi, pi] */
static double wrap_pi(double a) {
    double w = fmod(a + PI, TWO_PI);
    if (w <= 0.0) w += TWO_PI;
    return w - PI;
}

void ddp_sample(ddp_record *r, int32_t k) {
    if (k < 0 || k >= r->n) return;
    const ddp_state *s = r->s;
    double *pose = r->pose + 3 * k, *wheel = r->wheel + 2 * k, *tq = r->torque + 2 * k;
    const double *nz = r->noise + 4 * k;
    pose[0] = s->x; pose[1] = s->y; pose[2] = s->th;
    wheel[0] = s->wr; wheel[1] = s->wl;
    tq[0] = r->p->km * s->ir; tq[1] = r->p->km * s->il;
    r->meas.w_r = s->wr + nz[0];
    r->meas.w_l = s->wl + nz[1];
    r->meas.i_r = s->ir + nz[2];
    r->meas.i_l = s->il + nz[3];
    if (r->pose_noise) {
        const double *pn = r->pose_noise + 3 * k;
        r->meas.x = s->x + pn[0];
        r->meas.y = s->y + pn[1];
        r->meas.theta = wrap_pi(s->th + pn[2]);
        r->meas.has_pose = 1;
    }
}

void ddp_advance(ddp_record *r, int32_t k, double v_r, double v_l, double wd_r, double wd_l) {
    ddp_step(r->p, r->s, v_r, v_l);
    if (k >= 0 && k < r->n) {
        r->volt[2 * k] = r->s->v_r; r->volt[2 * k + 1] = r->s->v_l;
        r->wheel_ref[2 * k] = wd_r; r->wheel_ref[2 * k + 1] = wd_l;
    }
    ddp_sample(r, k + 1);
}

/* ddp_advance for sample r->k with r->cmd, then k + 1: one pointer argument, the cheapest ctypes call */
void ddp_period(ddp_record *r) {
    ddp_advance(r, r->k, r->cmd[0], r->cmd[1], r->cmd[2], r->cmd[3]);
    r->k++;
}

/* firmware_py/fixed.py quantize: floor(x 2^frac + 1/2) saturated to int32, NaN -> 0. */
static int32_t quantize(double x, int32_t frac) {
    if (x != x) return 0;
    if (x >= ldexp(2147483647.5, -frac)) return INT32_MAX;
    if (x < ldexp(-2147483648.5, -frac)) return INT32_MIN;
    const double y = ldexp(x, frac);
    double n = floor(y);
    if (y - n >= 0.5) n += 1.0;
    return (int32_t)n;
}

/* meas_q: the firmware's measurement record (int32 w_r, w_l, i_r, i_l); frac: speed, current, volt bits */
void ddp_quantize_meas(const ddp_record *r, int32_t *meas_q, const int32_t *frac) {
    meas_q[0] = quantize(r->meas.w_r, frac[0]);
    meas_q[1] = quantize(r->meas.w_l, frac[0]);
    meas_q[2] = quantize(r->meas.i_r, frac[1]);
    meas_q[3] = quantize(r->meas.i_l, frac[1]);
}

/* ddp_period with the firmware's integer command (volts, reference), then the next sample's measurement
 * into meas_q: the conversions of firmware_py/fixed.py (dequantize is ldexp, exact for int32), done once,
 * here. Called with no argtypes: ctypes passes Python ints as C ints. */
void ddp_period_q(ddp_record *r, int32_t v_r, int32_t v_l, int32_t wd_r, int32_t wd_l) {
    const int32_t *f = r->frac;
    ddp_advance(r, r->k, ldexp((double)v_r, -f[2]), ldexp((double)v_l, -f[2]), ldexp((double)wd_r, -f[0]),
                ldexp((double)wd_l, -f[0]));
    r->k++;
    ddp_quantize_meas(r, r->meas_q, f);
}

/* c_export/include/ddt_tracker.h ddt_tracker_step, its records seen as int32 arrays (volts: v_r, v_l
 * first; measurement: w_r, w_l, i_r, i_l) and the poses as opaque records of `pose_size` bytes. */
typedef const int32_t *(*ddp_fw_step)(void *s, const int32_t *m, const void *fix, const void *zd_now,
                                      const void *zd_next);

/* Samples 0..n-1 from the current state: per period the firmware's step on the quantized measurement
 * and desired poses zq[k], zq[k+1], then its volts (and its reference `ref_q`, for the log) into
 * ddp_advance. meas_q: the firmware's measurement record, written here. */
void ddp_run_fw(ddp_record *r, ddp_fw_step fw, void *fw_state, const int32_t *ref_q, const unsigned char *zq,
                int64_t pose_size, int32_t *meas_q, const int32_t *frac) {
    ddp_sample(r, 0);
    ddp_quantize_meas(r, meas_q, frac);
    for (int32_t k = 0; k < r->n; k++) {
        const int32_t *v = fw(fw_state, meas_q, 0, zq + k * pose_size, zq + (k + 1) * pose_size);
        ddp_advance(r, k, ldexp((double)v[0], -frac[2]), ldexp((double)v[1], -frac[2]),
                    ldexp((double)ref_q[0], -frac[0]), ldexp((double)ref_q[1], -frac[0]));
        ddp_quantize_meas(r, meas_q, frac);
    }
}

#ifdef DDP_PYTHON_MODULE
/* The same .so as a CPython extension module `_ddtrack_plant` (built so when Python.h is at hand,
 * hil/sim/cplant.py): the two calls made once a period, without ctypes' per-call argument conversion,
 * libffi set-up and GIL release, which cost more than the firmware step they follow. The first
 * argument is the record's address (ctypes.addressof); the rest as ddp_period_q / ddp_advance take them. */
static int int32_arg(PyObject *o, int32_t *v) {
    const long x = PyLong_AsLong(o);
    if (x == -1 && PyErr_Occurred()) return -1;
    if (x < INT32_MIN || x > INT32_MAX) {
        PyErr_SetString(PyExc_OverflowError, "int out of int32 range");
        return -1;
    }
    *v = (int32_t)x;
    return 0;
}

/* The record of a per-period call: the first of its 5 arguments, or NULL with the Python error set. */
static ddp_record *record_arg(PyObject *const *args, Py_ssize_t n, const char *usage) {
    if (n != 5) {
        PyErr_SetString(PyExc_TypeError, usage);
        return NULL;
    }
    ddp_record *r = (ddp_record *)PyLong_AsVoidPtr(args[0]);
    if (r == NULL && !PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "record address 0");
    return r;
}

static PyObject *py_period_q(PyObject *self, PyObject *const *args, Py_ssize_t n) {
    (void)self;
    int32_t v[4];
    ddp_record *r = record_arg(args, n, "period_q(record_address, v_r, v_l, wd_r, wd_l)");
    if (r == NULL) return NULL;
    for (int i = 0; i < 4; i++)
        if (int32_arg(args[i + 1], &v[i]) < 0) return NULL;
    ddp_period_q(r, v[0], v[1], v[2], v[3]);
    Py_RETURN_NONE;
}

/* ddp_period with the command as arguments (v_r, v_l, wd_r, wd_l as floats), stored in r->cmd as the
 * ctypes path stores it */
static PyObject *py_period(PyObject *self, PyObject *const *args, Py_ssize_t n) {
    (void)self;
    double v[4];
    ddp_record *r = record_arg(args, n, "period(record_address, v_r, v_l, wd_r, wd_l)");
    if (r == NULL) return NULL;
    for (int i = 0; i < 4; i++) {
        v[i] = PyFloat_AsDouble(args[i + 1]);
        if (v[i] == -1.0 && PyErr_Occurred()) return NULL;
    }
    for (int i = 0; i < 4; i++) r->cmd[i] = v[i];
    ddp_period(r);
    Py_RETURN_NONE;
}

static PyMethodDef py_methods[] = {
    {"period_q", (PyCFunction)(void (*)(void))py_period_q, METH_FASTCALL, "ddp_period_q(*record, ...)"},
    {"period", (PyCFunction)(void (*)(void))py_period, METH_FASTCALL, "ddp_period with the command as arguments"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef py_module = {PyModuleDef_HEAD_INIT, "_ddtrack_plant", NULL, -1, py_methods,
                                       NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__ddtrack_plant(void);
PyMODINIT_FUNC PyInit__ddtrack_plant(void) { return PyModule_Create(&py_module); }
#endif
