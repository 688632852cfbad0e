/* The plant's step in C: the same arithmetic as firmware_emulator/plant.py, bit for bit.
 *
 * plant.py is the reference; this file is a line-by-line transcription of its ``_advance``
 * (rigid) and ``_advance_compliant`` (compliant) for dt_s > 0, in the same operation order,
 * calling the libm functions Python's math module calls (math.exp -> exp, math.cos -> cos).
 * It must be compiled without floating-point contraction or fast-math (setup.py:
 * -O2 -ffp-contract=off -fno-fast-math), so every + and * rounds as Python's do.
 * tests/emulator/test_plant_kernel.py compares both with ==.
 *
 * Parameters arrive as one tuple of floats (plant._kernel_params): the joint ranges, the
 * longest stable sub-step (computed by plant.max_substep_s, so Python's own math.hypot is
 * used) and then the fields named in PARAM_NAMES, in that order. A new parameter is one
 * line in PARAM_NAMES and its index in the enum below.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

/* Derived entries first (plant._kernel_params), then PARAM_NAMES in order. */
enum {
    K_LO1, K_HI1, K_LO2, K_HI2, K_HMAX,
    K_COMPLIANT, K_SUBSTEPS,
    K_A1_FS, K_A1_FC, K_A1_CV, K_A1_VS, K_A1_MUL, K_A1_GAIN, K_A1_LAG, K_A1_SAT, K_A1_JR,
    K_A2_FS, K_A2_FC, K_A2_CV, K_A2_VS, K_A2_MUL, K_A2_GAIN, K_A2_LAG, K_A2_SAT, K_A2_JR,
    K_JL1, K_JL2,
    K_KK1, K_KK2, K_DD,
    K_G_AMP, K_G_ORIENT,
    K_KS, K_DST,
    K_PLATE_ON, K_QP, K_KE, K_DE, K_MU, K_KT, K_DTAN, K_CN,
    K_COUNT
};
#define K_DERIVED 5

static const char *const PARAM_NAMES[] = {
    "transmission.enabled",
    "substeps",
    "actuator1.static_friction_nmm",
    "actuator1.coulomb_friction_nmm",
    "actuator1.viscous_nmm_per_deg_s",
    "actuator1.stribeck_velocity_deg_s",
    "actuator1.load_friction_coeff",
    "actuator1.torque_gain",
    "actuator1.current_lag_s",
    "actuator1.saturation_nmm",
    "actuator1.rotor_inertia_nmm_s2_per_deg",
    "actuator2.static_friction_nmm",
    "actuator2.coulomb_friction_nmm",
    "actuator2.viscous_nmm_per_deg_s",
    "actuator2.stribeck_velocity_deg_s",
    "actuator2.load_friction_coeff",
    "actuator2.torque_gain",
    "actuator2.current_lag_s",
    "actuator2.saturation_nmm",
    "actuator2.rotor_inertia_nmm_s2_per_deg",
    "joint.abduction_link_inertia_nmm_s2_per_deg",
    "joint.flexion_link_inertia_nmm_s2_per_deg",
    "transmission.abduction_stiffness_nmm_per_deg",
    "transmission.flexion_stiffness_nmm_per_deg",
    "transmission.damping_nmm_s_per_deg",
    "gravity.amplitude_nmm",
    "gravity.orientation_deg",
    "stops.stiffness_nmm_per_deg",
    "stops.damping_nmm_s_per_deg",
    "plate.enabled",
    "plate.flexion_deg",
    "plate.stiffness_nmm_per_deg",
    "plate.damping_nmm_s_per_deg",
    "plate.tangential_friction_coeff",
    "plate.tangential_stiffness_nmm_per_deg",
    "plate.tangential_damping_nmm_s_per_deg",
    "plate.normal_to_abduction_coeff",
};
#define N_NAMES ((Py_ssize_t)(sizeof PARAM_NAMES / sizeof PARAM_NAMES[0]))

/* plant._DEG and plant._CUT */
static double DEG;
#define CUT 4.0

typedef struct {
    double g_amp, g_phase, lo1, hi1, lo2, hi2, ks, dst, qp, ke, de, mu, kt, dtan, cn;
    int plate_on;
} Env;

typedef struct {
    double x1, x2, k1, k2, d1, d2, fn, ft, anchor;
    int in_contact;
} EnvOut;

/* plant._environment; returns -1 (ValueError set) where Python's math.cos would raise. */
static int environment(double q1, double q2, double v1, double v2, double anchor,
                       int in_contact, const Env *env, EnvOut *o)
{
    double x1 = 0.0, x2, k1 = 0.0, k2 = 0.0, d1 = 0.0, d2 = 0.0, s, fn, ft;
    if (env->g_amp != 0.0) {
        double arg = q2 * DEG + env->g_phase;
        if (isinf(arg)) {
            PyErr_SetString(PyExc_ValueError, "math domain error");
            return -1;
        }
        x2 = -env->g_amp * cos(arg);
    } else {
        x2 = 0.0;
    }
    double ks = env->ks, dst = env->dst;
    if (q1 < env->lo1) {
        s = ks * (env->lo1 - q1) - dst * v1;
        if (s > 0.0) { x1 += s; k1 += ks; d1 += dst; }
    } else if (q1 > env->hi1) {
        s = ks * (q1 - env->hi1) + dst * v1;
        if (s > 0.0) { x1 -= s; k1 += ks; d1 += dst; }
    }
    if (q2 < env->lo2) {
        s = ks * (env->lo2 - q2) - dst * v2;
        if (s > 0.0) { x2 += s; k2 += ks; d2 += dst; }
    } else if (q2 > env->hi2) {
        s = ks * (q2 - env->hi2) + dst * v2;
        if (s > 0.0) { x2 -= s; k2 += ks; d2 += dst; }
    }
    fn = ft = 0.0;
    if (env->plate_on && q2 > env->qp) {
        fn = env->ke * (q2 - env->qp) + env->de * v2;
        if (fn < 0.0) {
            fn = 0.0;
        } else {
            k2 += env->ke;
            d2 += env->de;
        }
        if (!in_contact) {
            in_contact = 1;
            anchor = q1;
        }
        double kt = env->kt;
        ft = kt * (q1 - anchor);
        double lim = env->mu * fn;
        if (ft > lim) {
            ft = lim;
            anchor = q1 - lim / kt;
        } else if (ft < -lim) {
            ft = -lim;
            anchor = q1 + lim / kt;
        } else {
            ft += env->dtan * v1;
            if (ft > lim) {
                ft = lim;
            } else if (ft < -lim) {
                ft = -lim;
            } else {
                k1 += kt;
                d1 += env->dtan;
            }
        }
        x2 -= fn;
        x1 -= ft + env->cn * fn;
    } else {
        in_contact = 0;
    }
    o->x1 = x1; o->x2 = x2; o->k1 = k1; o->k2 = k2; o->d1 = d1; o->d2 = d2;
    o->fn = fn; o->ft = ft; o->anchor = anchor; o->in_contact = in_contact;
    return 0;
}

static void env_of(const double *k, Env *env)
{
    env->g_amp = k[K_G_AMP];
    env->g_phase = k[K_G_ORIENT] * DEG;
    env->lo1 = k[K_LO1]; env->hi1 = k[K_HI1]; env->lo2 = k[K_LO2]; env->hi2 = k[K_HI2];
    env->ks = k[K_KS]; env->dst = k[K_DST];
    env->plate_on = k[K_PLATE_ON] != 0.0;
    env->qp = k[K_QP]; env->ke = k[K_KE]; env->de = k[K_DE]; env->mu = k[K_MU];
    env->kt = k[K_KT]; env->dtan = k[K_DTAN]; env->cn = k[K_CN];
}

/* plant._drive for actuator parameters starting at index a. */
static void drive(const double *k, int a, double command, int enabled, double h,
                  double *u, double *k_lag)
{
    /* a is K_A1_FS or K_A2_FS; offsets follow the enum. */
    if (enabled) {
        double sat = k[a + (K_A1_SAT - K_A1_FS)];
        double c = command > sat ? sat : (command < -sat ? -sat : command);
        *u = k[a + (K_A1_GAIN - K_A1_FS)] * c;
    } else {
        *u = 0.0;
    }
    double tau = k[a + (K_A1_LAG - K_A1_FS)];
    *k_lag = tau > 0.0 ? 1.0 - exp(-h / tau) : 1.0;
}

/* The state read from a PlantState. */
typedef struct {
    double t, q1, q2, v1, v2, m1, m2, f1, f2, anchor, r1, r2, w1, w2;
    int stuck1, stuck2, in_contact;
} State;

/* The result of one step, handed back as a PlantState. */
typedef struct {
    double t, q1, q2, v1, v2, m1, m2, l1, l2, fn, ft, anchor, f1, f2, p1, p2, pv1, pv2;
    int in_contact, stuck1, stuck2;
} Out;

static PyObject *S_T, *S_JOINT, *S_JVEL, *S_MOTOR, *S_FRICTION, *S_STUCK, *S_ANCHOR,
    *S_CONTACT, *S_ACT, *S_AVEL;

static int get_double(PyObject *obj, PyObject *name, double *out)
{
    PyObject *v = PyObject_GetAttr(obj, name);
    if (v == NULL)
        return -1;
    *out = PyFloat_AsDouble(v);
    Py_DECREF(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static int get_truth(PyObject *obj, PyObject *name, int *out)
{
    PyObject *v = PyObject_GetAttr(obj, name);
    if (v == NULL)
        return -1;
    *out = PyObject_IsTrue(v);
    Py_DECREF(v);
    return *out < 0 ? -1 : 0;
}

/* A two-item sequence, as Python's ``a, b = value`` unpacks it. */
static PyObject *pair_items(PyObject *v, PyObject **a, PyObject **b)
{
    PyObject *seq = PySequence_Fast(v, "a pair is needed");
    if (seq == NULL)
        return NULL;
    if (PySequence_Fast_GET_SIZE(seq) != 2) {
        Py_DECREF(seq);
        PyErr_SetString(PyExc_ValueError, "expected a pair (2 values to unpack)");
        return NULL;
    }
    *a = PySequence_Fast_GET_ITEM(seq, 0);
    *b = PySequence_Fast_GET_ITEM(seq, 1);
    return seq;
}

static int unpack_doubles(PyObject *v, double *a, double *b)
{
    PyObject *x, *y, *seq = pair_items(v, &x, &y);
    if (seq == NULL)
        return -1;
    *a = PyFloat_AsDouble(x);
    if (!(*a == -1.0 && PyErr_Occurred()))
        *b = PyFloat_AsDouble(y);
    Py_DECREF(seq);
    return PyErr_Occurred() ? -1 : 0;
}

static int get_pair(PyObject *obj, PyObject *name, double *a, double *b)
{
    PyObject *v = PyObject_GetAttr(obj, name);
    if (v == NULL)
        return -1;
    int rc = unpack_doubles(v, a, b);
    Py_DECREF(v);
    return rc;
}

static int get_truths(PyObject *obj, PyObject *name, int *a, int *b)
{
    PyObject *v = PyObject_GetAttr(obj, name);
    if (v == NULL)
        return -1;
    PyObject *x, *y, *seq = pair_items(v, &x, &y);
    Py_DECREF(v);
    if (seq == NULL)
        return -1;
    *a = PyObject_IsTrue(x);
    *b = *a < 0 ? -1 : PyObject_IsTrue(y);
    Py_DECREF(seq);
    return (*a < 0 || *b < 0) ? -1 : 0;
}

static int read_state(PyObject *s, State *st)
{
    if (get_double(s, S_T, &st->t) || get_pair(s, S_JOINT, &st->q1, &st->q2) ||
        get_pair(s, S_JVEL, &st->v1, &st->v2) || get_pair(s, S_MOTOR, &st->m1, &st->m2) ||
        get_pair(s, S_FRICTION, &st->f1, &st->f2) ||
        get_truths(s, S_STUCK, &st->stuck1, &st->stuck2) ||
        get_double(s, S_ANCHOR, &st->anchor) || get_truth(s, S_CONTACT, &st->in_contact) ||
        get_pair(s, S_ACT, &st->r1, &st->r2) || get_pair(s, S_AVEL, &st->w1, &st->w2))
        return -1;
    return 0;
}

/* Sub-steps for dt_s: params.substeps, more if a sub-step would exceed h_max. */
static int substeps(const double *k, double dt_s, double *h, Py_ssize_t *n_out)
{
    double n = k[K_SUBSTEPS];
    double h_max = k[K_HMAX];
    if (dt_s > n * h_max) {
        n = ceil(dt_s / h_max);
        if (!(n < 9.0e15)) {
            PyErr_SetString(PyExc_OverflowError, "too many plant sub-steps");
            return -1;
        }
    }
    *h = dt_s / n;
    *n_out = (Py_ssize_t)n;
    return 0;
}

/* One actuator's projected Gauss-Seidel update in the rigid plant (plant._advance's sweep):
 * stuck (returns 1, f = z / (h W_ii)) if z is within lim of zero, else sliding at the
 * Stribeck level of r = w / vs (returns 0). */
static inline int dry(double z, double lim, double inv_hw, double r, double fcl, double ds,
                      double *f)
{
    if (-lim <= z && z <= lim) {
        *f = z * inv_hw;
        return 1;
    }
    double lev = (-CUT < r && r < CUT) ? fcl + ds * exp(-r * r) : fcl;
    *f = z > 0.0 ? lev : -lev;
    return 0;
}

/* One compliant-plant rotor's constants (plant._friction and h / J_r). */
typedef struct {
    double fs, fc, ds, cv, ivs, mul, hj, ihj;
} Rotor;

static void rotor_of(const double *k, int a, double h, Rotor *r)
{
    r->fs = k[a];
    r->fc = k[a + (K_A1_FC - K_A1_FS)];
    r->ds = r->fs - r->fc;
    r->cv = k[a + (K_A1_CV - K_A1_FS)];
    r->ivs = 1.0 / k[a + (K_A1_VS - K_A1_FS)];
    r->mul = k[a + (K_A1_MUL - K_A1_FS)];
    r->hj = h / k[a + (K_A1_JR - K_A1_FS)];
    r->ihj = 1.0 / r->hj;
}

/* One rotor's explicit step with Karnopp friction (plant._advance_compliant's per-actuator
 * block): the reaction ta of the spring, the motor torque m. */
static inline void rotor(const Rotor *a, double ta, double m, double *w, double *f, int *stuck)
{
    double gl = a->mul * (ta > 0.0 ? ta : -ta);
    double z = *w + a->hj * (m - a->cv * *w - ta);
    double lim = a->hj * (a->fs + gl);
    if (-lim <= z && z <= lim) {
        *f = z * a->ihj;
        *w = 0.0;
        *stuck = 1;
    } else {
        double r = *w * a->ivs;
        double lev = a->fc + gl + ((-CUT < r && r < CUT) ? a->ds * exp(-r * r) : 0.0);
        *f = z > 0.0 ? lev : -lev;
        *w = z - a->hj * *f;
        *stuck = 0;
    }
}

/* What both plants compute first in a call: the sub-steps, both current loops' inputs and
 * lag factors over one, both actuators' friction constants. */
typedef struct {
    double h, u1, k_lag1, u2, k_lag2;
    Py_ssize_t n;
    Rotor a1, a2;
} Call;

static int call_of(const double *k, double dt_s, double c1, double c2, int enabled, Call *cl)
{
    if (substeps(k, dt_s, &cl->h, &cl->n))
        return -1;
    drive(k, K_A1_FS, c1, enabled, cl->h, &cl->u1, &cl->k_lag1);
    drive(k, K_A2_FS, c2, enabled, cl->h, &cl->u2, &cl->k_lag2);
    rotor_of(k, K_A1_FS, cl->h, &cl->a1);
    rotor_of(k, K_A2_FS, cl->h, &cl->a2);
    return 0;
}

/* plant._advance for dt_s > 0 (the rigid plant). */
static int advance_rigid(const double *k, const State *st, double c1, double c2, int enabled,
                         double dt_s, Out *o)
{
    double jr1 = k[K_A1_JR], jr2 = k[K_A2_JR];
    double m11 = jr1 + jr2 + k[K_JL1];
    double m12 = jr2 - jr1;
    double m22 = jr1 + jr2 + k[K_JL2];
    Call cl;
    if (call_of(k, dt_s, c1, c2, enabled, &cl))
        return -1;
    double h = cl.h, u1 = cl.u1, k_lag1 = cl.k_lag1, u2 = cl.u2, k_lag2 = cl.k_lag2;
    Py_ssize_t n = cl.n;
    Rotor a1 = cl.a1, a2 = cl.a2;
    double fs1 = a1.fs, fc1 = a1.fc, ds1 = a1.ds, cv1 = a1.cv, ivs1 = a1.ivs, mul1 = a1.mul;
    double fs2 = a2.fs, fc2 = a2.fc, ds2 = a2.ds, cv2 = a2.cv, ivs2 = a2.ivs, mul2 = a2.mul;

    double det = m11 * m22 - m12 * m12;
    double p11 = m22 / det;
    double p12 = -m12 / det;
    double p22 = m11 / det;
    double hp11 = h * p11;
    double hp12 = h * p12;
    double hp22 = h * p22;
    double hw11 = h * (p11 - 2.0 * p12 + p22);
    double hw12 = h * (p11 - p22);
    double hw22 = h * (p11 + 2.0 * p12 + p22);
    double lim1 = hw11 * fs1;
    double lim2 = hw22 * fs2;
    double inv_hw11 = hw11 > 0.0 ? 1.0 / hw11 : 0.0;
    double inv_hw22 = hw22 > 0.0 ? 1.0 / hw22 : 0.0;
    int sweeps = hw12 != 0.0 ? 2 : 1;
    double jl1 = k[K_JL1], jl2 = k[K_JL2];
    Env env;
    env_of(k, &env);

    double q1 = st->q1, q2 = st->q2, v1 = st->v1, v2 = st->v2, m1 = st->m1, m2 = st->m2;
    double f1 = st->f1, f2 = st->f2, anchor = st->anchor;
    int stuck1 = st->stuck1, stuck2 = st->stuck2, in_contact = st->in_contact;
    double v1_prev = v1, v2_prev = v2;
    EnvOut e = {0};

    for (Py_ssize_t i = 0; i < n + 1; i++) {
        if (i) {
            m1 += (u1 - m1) * k_lag1;
            m2 += (u2 - m2) * k_lag2;
            double w1 = v1 - v2;
            double w2 = v1 + v2;
            double d1 = m1 - cv1 * w1;
            double d2 = m2 - cv2 * w2;
            double t1 = d1 + d2 + e.x1;
            double t2 = d2 - d1 + e.x2;
            v1_prev = v1;
            v2_prev = v2;
            double vs1 = v1 + hp11 * t1 + hp12 * t2;
            double vs2 = v2 + hp12 * t1 + hp22 * t2;
            double ws1 = vs1 - vs2;
            double ws2 = vs1 + vs2;
            double fcl1, fcl2;
            if (mul1 != 0.0 || mul2 != 0.0) {
                double ta1 = 0.5 * (e.x2 - e.x1);
                double ta2 = -0.5 * (e.x1 + e.x2);
                double gl1 = mul1 * (ta1 > 0.0 ? ta1 : -ta1);
                double gl2 = mul2 * (ta2 > 0.0 ? ta2 : -ta2);
                lim1 = hw11 * (fs1 + gl1);
                lim2 = hw22 * (fs2 + gl2);
                fcl1 = fc1 + gl1;
                fcl2 = fc2 + gl2;
            } else {
                fcl1 = fc1;
                fcl2 = fc2;
            }
            for (int sweep = 0; sweep < sweeps; sweep++) {
                stuck1 = dry(ws1 - hw12 * f2, lim1, inv_hw11, w1 * ivs1, fcl1, ds1, &f1);
                stuck2 = dry(ws2 - hw12 * f1, lim2, inv_hw22, w2 * ivs2, fcl2, ds2, &f2);
            }
            w1 = stuck1 ? 0.0 : ws1 - hw11 * f1 - hw12 * f2;
            w2 = stuck2 ? 0.0 : ws2 - hw12 * f1 - hw22 * f2;
            v1 = 0.5 * (w1 + w2);
            v2 = 0.5 * (w2 - w1);
            q1 += h * v1;
            q2 += h * v2;
        }
        if (environment(q1, q2, v1, v2, anchor, in_contact, &env, &e))
            return -1;
        anchor = e.anchor;
        in_contact = e.in_contact;
    }
    double inv_h = 1.0 / h; /* n >= 1: dt_s > 0 */
    o->l1 = jl1 * (v1 - v1_prev) * inv_h - e.x1;
    o->l2 = jl2 * (v2 - v2_prev) * inv_h - e.x2;
    o->q1 = q1; o->q2 = q2; o->v1 = v1; o->v2 = v2; o->m1 = m1; o->m2 = m2;
    o->fn = e.fn; o->ft = e.ft; o->in_contact = in_contact;
    o->anchor = in_contact ? anchor : 0.0;
    o->f1 = f1; o->f2 = f2; o->stuck1 = stuck1; o->stuck2 = stuck2;
    o->p1 = q1 - q2; o->p2 = q1 + q2; o->pv1 = v1 - v2; o->pv2 = v1 + v2;
    return 0;
}

/* plant._advance_compliant. */
static int advance_compliant(const double *k, const State *st, double c1, double c2,
                             int enabled, double dt_s, Out *o)
{
    Env env;
    env_of(k, &env);
    Call cl;
    if (call_of(k, dt_s, c1, c2, enabled, &cl))
        return -1;
    double h = cl.h, u1 = cl.u1, k_lag1 = cl.k_lag1, u2 = cl.u2, k_lag2 = cl.k_lag2;
    Py_ssize_t n = cl.n;
    const Rotor a1 = cl.a1, a2 = cl.a2;
    double kk1 = k[K_KK1], kk2 = k[K_KK2], dd = k[K_DD];
    double hl1 = h / k[K_JL1];
    double hl2 = h / k[K_JL2];

    double q1 = st->q1, q2 = st->q2, v1 = st->v1, v2 = st->v2;
    double r1 = st->r1, r2 = st->r2, w1 = st->w1, w2 = st->w2, m1 = st->m1, m2 = st->m2;
    int stuck1 = st->stuck1, stuck2 = st->stuck2;
    double f1 = st->f1, f2 = st->f2;
    EnvOut e;
    if (environment(q1, q2, v1, v2, st->anchor, st->in_contact, &env, &e))
        return -1;
    double s1, s2;
    for (Py_ssize_t i = 0; i < n; i++) {
        m1 += (u1 - m1) * k_lag1;
        m2 += (u2 - m2) * k_lag2;
        s1 = kk1 * (0.5 * (r1 + r2) - q1) + dd * (0.5 * (w1 + w2) - v1);
        s2 = kk2 * (0.5 * (r2 - r1) - q2) + dd * (0.5 * (w2 - w1) - v2);
        double ta1 = 0.5 * (s1 - s2);
        double ta2 = 0.5 * (s1 + s2);
        rotor(&a1, ta1, m1, &w1, &f1, &stuck1);
        rotor(&a2, ta2, m2, &w2, &f2, &stuck2);
        r1 += h * w1;
        r2 += h * w2;
        double dk = dd + e.d1;
        s1 = kk1 * (0.5 * (r1 + r2) - q1) + dd * (0.5 * (w1 + w2) - v1);
        v1 = (v1 + hl1 * (s1 + e.x1 + dk * v1)) / (1.0 + hl1 * (dk + h * (kk1 + e.k1)));
        dk = dd + e.d2;
        s2 = kk2 * (0.5 * (r2 - r1) - q2) + dd * (0.5 * (w2 - w1) - v2);
        v2 = (v2 + hl2 * (s2 + e.x2 + dk * v2)) / (1.0 + hl2 * (dk + h * (kk2 + e.k2)));
        q1 += h * v1;
        q2 += h * v2;
        if (environment(q1, q2, v1, v2, e.anchor, e.in_contact, &env, &e))
            return -1;
    }
    s1 = kk1 * (0.5 * (r1 + r2) - q1) + dd * (0.5 * (w1 + w2) - v1);
    s2 = kk2 * (0.5 * (r2 - r1) - q2) + dd * (0.5 * (w2 - w1) - v2);
    o->q1 = q1; o->q2 = q2; o->v1 = v1; o->v2 = v2; o->m1 = m1; o->m2 = m2;
    o->l1 = s1; o->l2 = s2; o->fn = e.fn; o->ft = e.ft; o->in_contact = e.in_contact;
    o->anchor = e.in_contact ? e.anchor : 0.0;
    o->f1 = f1; o->f2 = f2; o->stuck1 = stuck1; o->stuck2 = stuck2;
    o->p1 = r1; o->p2 = r2; o->pv1 = w1; o->pv2 = w2;
    return 0;
}

static PyObject *float_pair(double a, double b)
{
    PyObject *x = PyFloat_FromDouble(a), *y = PyFloat_FromDouble(b), *t = NULL;
    if (x != NULL && y != NULL)
        t = PyTuple_Pack(2, x, y);
    Py_XDECREF(x);
    Py_XDECREF(y);
    return t;
}

/* PlantState's fields in declaration order (plant.py checks them against STATE_FIELDS). */
static const char *const STATE_FIELDS[] = {
    "t_s", "joint_deg", "joint_vel_deg_s", "motor_torque_nmm", "link_torque_nmm",
    "contact_nmm", "tangential_nmm", "in_contact", "contact_anchor_deg", "friction_nmm",
    "actuator_stuck", "actuator_deg", "actuator_vel_deg_s",
};
#define N_FIELDS 13
static PyObject *FIELD_NAMES[N_FIELDS];
static PyObject *EMPTY;

/* A PlantState filled the way its frozen dataclass __init__ fills it (object.__setattr__ on
 * each slot), without running that Python code: it was most of this step's cost. */
static PyObject *make_state(PyObject *state_type, const Out *o)
{
    PyObject *args[N_FIELDS];
    args[0] = PyFloat_FromDouble(o->t);
    args[1] = float_pair(o->q1, o->q2);
    args[2] = float_pair(o->v1, o->v2);
    args[3] = float_pair(o->m1, o->m2);
    args[4] = float_pair(o->l1, o->l2);
    args[5] = PyFloat_FromDouble(o->fn);
    args[6] = PyFloat_FromDouble(o->ft);
    args[7] = PyBool_FromLong(o->in_contact);
    args[8] = PyFloat_FromDouble(o->anchor);
    args[9] = float_pair(o->f1, o->f2);
    args[10] = PyTuple_Pack(2, o->stuck1 ? Py_True : Py_False, o->stuck2 ? Py_True : Py_False);
    args[11] = float_pair(o->p1, o->p2);
    args[12] = float_pair(o->pv1, o->pv2);
    PyObject *result = NULL;
    int ok = 1;
    for (int i = 0; i < N_FIELDS; i++)
        ok = ok && args[i] != NULL;
    if (ok && PyType_Check(state_type)) {
        PyTypeObject *tp = (PyTypeObject *)state_type;
        result = tp->tp_new(tp, EMPTY, NULL);
        for (int i = 0; result != NULL && i < N_FIELDS; i++) {
            if (PyObject_GenericSetAttr(result, FIELD_NAMES[i], args[i]) < 0)
                Py_CLEAR(result);
        }
    } else if (ok) {
        PyErr_SetString(PyExc_TypeError, "state_type must be a type");
    }
    for (int i = 0; i < N_FIELDS; i++)
        Py_XDECREF(args[i]);
    return result;
}

PyDoc_STRVAR(step_doc,
             "step(state, command_nmm, enabled, dt_s, kernel_params, state_type)\n--\n\n"
             "plant.step for dt_s > 0 with the parameters marshalled by "
             "plant._kernel_params; returns a state_type (PlantState).");

static PyObject *plantc_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "step() takes 6 arguments");
        return NULL;
    }
    PyObject *kp = args[4];
    if (!PyTuple_CheckExact(kp) || PyTuple_GET_SIZE(kp) != K_COUNT) {
        PyErr_Format(PyExc_TypeError, "kernel_params must be a tuple of %d floats", K_COUNT);
        return NULL;
    }
    double k[K_COUNT];
    for (Py_ssize_t i = 0; i < K_COUNT; i++) {
        PyObject *v = PyTuple_GET_ITEM(kp, i);
        if (!PyFloat_CheckExact(v)) {
            PyErr_SetString(PyExc_TypeError, "kernel_params must hold floats");
            return NULL;
        }
        k[i] = PyFloat_AS_DOUBLE(v);
    }
    State st;
    double c1, c2;
    if (read_state(args[0], &st) || unpack_doubles(args[1], &c1, &c2))
        return NULL;
    int enabled = PyObject_IsTrue(args[2]);
    if (enabled < 0)
        return NULL;
    double dt_s = PyFloat_AsDouble(args[3]);
    if (dt_s == -1.0 && PyErr_Occurred())
        return NULL;
    if (!(dt_s > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "dt_s must be > 0");
        return NULL;
    }
    Out o;
    int rc = k[K_COMPLIANT] != 0.0 ? advance_compliant(k, &st, c1, c2, enabled, dt_s, &o)
                                   : advance_rigid(k, &st, c1, c2, enabled, dt_s, &o);
    if (rc)
        return NULL;
    o.t = st.t + dt_s;
    return make_state(args[5], &o);
}

static PyMethodDef methods[] = {
    {"step", (PyCFunction)(void (*)(void))plantc_step, METH_FASTCALL, step_doc},
    {NULL, NULL, 0, NULL},
};

static int plantc_exec(PyObject *m)
{
    DEG = M_PI / 180.0;
    PyObject *names = PyTuple_New(N_NAMES);
    if (names == NULL)
        return -1;
    for (Py_ssize_t i = 0; i < N_NAMES; i++) {
        PyObject *s = PyUnicode_FromString(PARAM_NAMES[i]);
        if (s == NULL) {
            Py_DECREF(names);
            return -1;
        }
        PyTuple_SET_ITEM(names, i, s);
    }
    if (N_NAMES + K_DERIVED != K_COUNT) {
        Py_DECREF(names);
        PyErr_SetString(PyExc_ImportError, "_plantc: PARAM_NAMES and the enum disagree");
        return -1;
    }
    if (PyModule_AddObject(m, "PARAM_NAMES", names) < 0) {
        Py_DECREF(names);
        return -1;
    }
    PyObject *fields = PyTuple_New(N_FIELDS);
    if (fields == NULL)
        return -1;
    for (int i = 0; i < N_FIELDS; i++) {
        if (FIELD_NAMES[i] == NULL && (FIELD_NAMES[i] = PyUnicode_InternFromString(STATE_FIELDS[i])) == NULL) {
            Py_DECREF(fields);
            return -1;
        }
        Py_INCREF(FIELD_NAMES[i]);
        PyTuple_SET_ITEM(fields, i, FIELD_NAMES[i]);
    }
    if (PyModule_AddObject(m, "STATE_FIELDS", fields) < 0) {
        Py_DECREF(fields);
        return -1;
    }
    if (EMPTY == NULL && (EMPTY = PyTuple_New(0)) == NULL)
        return -1;
    struct { PyObject **slot; const char *name; } attrs[] = {
        {&S_T, "t_s"}, {&S_JOINT, "joint_deg"}, {&S_JVEL, "joint_vel_deg_s"},
        {&S_MOTOR, "motor_torque_nmm"}, {&S_FRICTION, "friction_nmm"},
        {&S_STUCK, "actuator_stuck"}, {&S_ANCHOR, "contact_anchor_deg"},
        {&S_CONTACT, "in_contact"}, {&S_ACT, "actuator_deg"}, {&S_AVEL, "actuator_vel_deg_s"},
    };
    for (size_t i = 0; i < sizeof attrs / sizeof attrs[0]; i++) {
        if (*attrs[i].slot == NULL) {
            *attrs[i].slot = PyUnicode_InternFromString(attrs[i].name);
            if (*attrs[i].slot == NULL)
                return -1;
        }
    }
    return 0;
}

static PyModuleDef_Slot slots[] = {
    {Py_mod_exec, plantc_exec},
    {0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_plantc",
    "The plant's step compiled: plant.py's arithmetic, bit for bit.",
    0, methods, slots, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__plantc(void)
{
    return PyModuleDef_Init(&module);
}
