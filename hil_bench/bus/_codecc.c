/* The per-frame work of codec.Sender.encode and codec.Receiver.receive in C.
 *
 * hil_bench/bus/codec.py is the reference: FrameCodec's closures and Receiver.receive's
 * checks, transcribed in the same order (clamps counted before any rounding, the alive
 * counter advanced before packing, the receive counter stored before the gap checks).
 * Nothing here knows the DBC: codec._plan_table derives one table per message from the
 * same layouts the fast path uses, and refuses (the Python path runs) what this file
 * cannot reproduce exactly. A value of a type the table does not cover (a numpy scalar, a
 * list where a tuple is due) is packed by the field's own Python closure, which the table
 * carries, so odd input gives the reference's bytes or exception.
 *
 * Rounding: Python's round(float) is round-half-even; nearbyint in the default rounding
 * mode (FE_TONEAREST) is too. Compiled with -ffp-contract=off -fno-fast-math (setup.py),
 * so (v - offset) / scale and raw * scale + offset round as Python's do.
 * tests/bus/test_codec_kernel.py compares both kernels frame by frame.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

enum { R_CLAMP = 0, R_WRAP = 1, R_SATURATE = 2, R_EXACT = 3, R_BIT = 4 };
enum { S_SCALAR = 0, S_PAIR = 1, S_BITS = 2 };
/* The decoded value's type: int, float, or any other (an enum: raw -> kind(raw), cached). */
enum { K_INT = 0, K_FLOAT = 1, K_OTHER = 2 };
enum { C_OK, C_BAD_CRC, C_BAD_DLC, C_REPEATED, C_SKIPPED, C_UNKNOWN, C_NOT_FOR_US, C_BAD_FRAME,
       C_COUNT };

/* CRC-8/AUTOSAR: polynomial 0x2F, init 0xFF, final XOR 0xFF, not reflected (e2e.py). */
static uint8_t crc_table[256];

static void crc_init(void)
{
    for (int i = 0; i < 256; i++) {
        uint8_t c = (uint8_t)i;
        for (int b = 0; b < 8; b++)
            c = (uint8_t)((c & 0x80) ? (c << 1) ^ 0x2F : c << 1);
        crc_table[i] = c;
    }
}

static uint8_t crc8(const uint8_t *p, Py_ssize_t n)
{
    uint8_t c = 0xFF;
    for (Py_ssize_t i = 0; i < n; i++)
        c = crc_table[c ^ p[i]];
    return (uint8_t)(c ^ 0xFF);
}

/* Profile 2 over bytes 1..length-1 of the little-endian payload, then the data-ID byte. */
static uint8_t e2e_crc(uint64_t body, int length, long data_id, int counter)
{
    uint8_t buf[8];
    if (length < 2 || length > 8)  /* parse_plans admits 2..8 only */
        return 0;
    for (int i = 0; i < length - 1; i++)
        buf[i] = (uint8_t)(body >> (8 * i));
    buf[length - 1] = (uint8_t)((data_id + counter) & 0xFF);
    return crc8(buf, length);
}

/* -- tables ------------------------------------------------------------------------------ */

typedef struct {
    int rule, start, length;
    uint64_t mask;
    int64_t half;
    double lo, hi, scale, offset;
    int linear;
    PyObject *name; /* borrowed from the table tuple */
} Sig;

typedef struct {
    int shape, nsig, kind;
    PyObject *attr, *fallback, *kind_obj, *cache; /* borrowed */
    Sig *sig;
} Field;

typedef struct {
    PyObject *type, *fid_obj, *descrs, *py_code; /* borrowed; py_code: oracle pack/decode */
    long fid, data_id;
    int length, nfield;
    Field *field;
} Plan;

static void free_plans(Plan *plans, int n)
{
    if (plans == NULL)
        return;
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < plans[i].nfield; j++)
            PyMem_Free(plans[i].field[j].sig);
        PyMem_Free(plans[i].field);
    }
    PyMem_Free(plans);
}

static int as_int(PyObject *o, long lo, long hi, long *out)
{
    long v = PyLong_AsLong(o);
    if (v == -1 && PyErr_Occurred())
        return -1;
    if (v < lo || v > hi) {
        PyErr_Format(PyExc_ValueError, "_codecc: table value %ld outside %ld..%ld", v, lo, hi);
        return -1;
    }
    *out = v;
    return 0;
}

/* sig: (rule, start, length, signed, linear, scale, offset, lo, hi, name) */
static int parse_sig(PyObject *t, Sig *s)
{
    long rule, start, length, is_signed, linear;
    if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) != 10) {
        PyErr_SetString(PyExc_TypeError, "_codecc: a signal is a 10-tuple");
        return -1;
    }
    if (as_int(PyTuple_GET_ITEM(t, 0), R_CLAMP, R_BIT, &rule) < 0 ||
        as_int(PyTuple_GET_ITEM(t, 1), 0, 63, &start) < 0 ||
        as_int(PyTuple_GET_ITEM(t, 2), 1, 62, &length) < 0 ||
        as_int(PyTuple_GET_ITEM(t, 3), 0, 1, &is_signed) < 0 ||
        as_int(PyTuple_GET_ITEM(t, 4), 0, 1, &linear) < 0)
        return -1;
    if (start + length > 64) {
        PyErr_SetString(PyExc_ValueError, "_codecc: a signal outside 64 bits");
        return -1;
    }
    s->rule = (int)rule;
    s->start = (int)start;
    s->length = (int)length;
    s->mask = (((uint64_t)1) << length) - 1;
    s->half = is_signed ? ((int64_t)1) << (length - 1) : 0;
    s->linear = (int)linear;
    s->scale = PyFloat_AsDouble(PyTuple_GET_ITEM(t, 5));
    s->offset = PyFloat_AsDouble(PyTuple_GET_ITEM(t, 6));
    s->lo = PyFloat_AsDouble(PyTuple_GET_ITEM(t, 7));
    s->hi = PyFloat_AsDouble(PyTuple_GET_ITEM(t, 8));
    s->name = PyTuple_GET_ITEM(t, 9);
    return PyErr_Occurred() ? -1 : 0;
}

/* field: (attr, shape, fallback pack, kind code, kind, cache, (sig, ...)) */
static int parse_field(PyObject *t, Field *f)
{
    long shape, kind;
    if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) != 7 || !PyTuple_Check(PyTuple_GET_ITEM(t, 6))) {
        PyErr_SetString(PyExc_TypeError, "_codecc: a field is a 7-tuple");
        return -1;
    }
    if (as_int(PyTuple_GET_ITEM(t, 1), S_SCALAR, S_BITS, &shape) < 0 ||
        as_int(PyTuple_GET_ITEM(t, 3), K_INT, K_OTHER, &kind) < 0)
        return -1;
    PyObject *sigs = PyTuple_GET_ITEM(t, 6);
    Py_ssize_t n = PyTuple_GET_SIZE(sigs);
    if ((shape == S_SCALAR && n != 1) || (shape == S_PAIR && n != 2) || n < 1 || n > 64) {
        PyErr_SetString(PyExc_ValueError, "_codecc: the field's signals do not fit its shape");
        return -1;
    }
    f->shape = (int)shape;
    f->kind = (int)kind;
    f->attr = PyTuple_GET_ITEM(t, 0);
    f->fallback = PyTuple_GET_ITEM(t, 2);
    f->kind_obj = PyTuple_GET_ITEM(t, 4);
    f->cache = PyTuple_GET_ITEM(t, 5);
    if (kind == K_OTHER && !PyDict_CheckExact(f->cache)) {
        PyErr_SetString(PyExc_TypeError, "_codecc: an enum field needs a dict cache");
        return -1;
    }
    f->nsig = (int)n;
    f->sig = PyMem_Calloc((size_t)n, sizeof(Sig));
    if (f->sig == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++)
        if (parse_sig(PyTuple_GET_ITEM(sigs, i), &f->sig[i]) < 0)
            return -1;
    return 0;
}

/* plan: (type, fid, length, data_id, descrs or None, (field, ...) or None, py_code or None) */
static int parse_plans(PyObject *tables, Plan **out, int *count)
{
    if (!PyTuple_Check(tables)) {
        PyErr_SetString(PyExc_TypeError, "_codecc: the tables are a tuple");
        return -1;
    }
    Py_ssize_t n = PyTuple_GET_SIZE(tables);
    Plan *plans = PyMem_Calloc(n ? (size_t)n : 1, sizeof(Plan));
    if (plans == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    *out = plans;
    *count = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *t = PyTuple_GET_ITEM(tables, i);
        Plan *p = &plans[i];
        long length, data_id;
        *count = (int)i + 1;
        if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) != 7) {
            PyErr_SetString(PyExc_TypeError, "_codecc: a plan is a 7-tuple");
            return -1;
        }
        p->type = PyTuple_GET_ITEM(t, 0);
        p->fid_obj = PyTuple_GET_ITEM(t, 1);
        p->descrs = PyTuple_GET_ITEM(t, 4);
        p->py_code = PyTuple_GET_ITEM(t, 6);
        p->fid = PyLong_AsLong(p->fid_obj);
        if (p->fid == -1 && PyErr_Occurred())
            return -1;
        if (as_int(PyTuple_GET_ITEM(t, 2), 2, 8, &length) < 0 ||
            as_int(PyTuple_GET_ITEM(t, 3), 0, 0xFFFF, &data_id) < 0)
            return -1;
        p->length = (int)length;
        p->data_id = data_id;
        if (!PyType_Check(p->type)) {
            PyErr_SetString(PyExc_TypeError, "_codecc: a plan's frame type is a type");
            return -1;
        }
        if (p->descrs != Py_None && !PyTuple_Check(p->descrs)) {
            PyErr_SetString(PyExc_TypeError, "_codecc: descriptors are a tuple or None");
            return -1;
        }
        PyObject *fields = PyTuple_GET_ITEM(t, 5);
        if (fields == Py_None) {
            if (p->py_code == Py_None) {
                PyErr_SetString(PyExc_ValueError, "_codecc: a plan needs fields or code");
                return -1;
            }
            continue;
        }
        if (!PyTuple_Check(fields)) {
            PyErr_SetString(PyExc_TypeError, "_codecc: fields are a tuple");
            return -1;
        }
        Py_ssize_t nf = PyTuple_GET_SIZE(fields);
        if (nf > 64) {
            PyErr_SetString(PyExc_ValueError, "_codecc: more than 64 fields");
            return -1;
        }
        if (p->descrs != Py_None && PyTuple_GET_SIZE(p->descrs) != nf + 1) {
            PyErr_SetString(PyExc_ValueError, "_codecc: one descriptor per field and the counter");
            return -1;
        }
        p->field = PyMem_Calloc(nf ? (size_t)nf : 1, sizeof(Field));
        if (p->field == NULL) {
            PyErr_NoMemory();
            return -1;
        }
        p->nfield = (int)nf;
        for (Py_ssize_t j = 0; j < nf; j++)
            if (parse_field(PyTuple_GET_ITEM(fields, j), &p->field[j]) < 0)
                return -1;
    }
    return 0;
}

/* An instance of a slotted dataclass: the type called, or (descrs given: a frozen dataclass
 * with no __post_init__, checked by codec._descriptors) allocated and its slots set. */
static PyObject *make(PyObject *type, PyObject *descrs, PyObject *const *args, Py_ssize_t n)
{
    if (descrs == Py_None)
        return PyObject_Vectorcall(type, args, (size_t)n, NULL);
    PyTypeObject *tp = (PyTypeObject *)type;
    PyObject *obj = tp->tp_alloc(tp, 0);
    if (obj == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *d = PyTuple_GET_ITEM(descrs, i);
        if (Py_TYPE(d)->tp_descr_set(d, obj, args[i]) < 0) {
            Py_DECREF(obj);
            return NULL;
        }
    }
    return obj;
}

/* -- encode -------------------------------------------------------------------------------- */

typedef struct {
    PyObject_HEAD
    /* fixed: ((descriptor, value), ...) of can.Message's slots alike on every frame;
     * varying: the descriptors of arbitration_id, dlc, data (message.classic_slots). */
    PyObject *tables, *counters, *sender, *message_type, *fixed, *varying, *py_encode;
    Plan *plans;
    int nplan;
} Tx;

static PyObject *s_clamped, *s_counter, *s_arbitration_id, *s_is_extended_id,
    *s_is_remote_frame, *s_is_error_frame, *s_is_fd, *s_data, *s_timestamp, *one, *fifteen;

static int count_clamp(PyObject *sender)
{
    PyObject *old = PyObject_GetAttr(sender, s_clamped);
    if (old == NULL)
        return -1;
    PyObject *new = PyNumber_InPlaceAdd(old, one);
    Py_DECREF(old);
    if (new == NULL)
        return -1;
    int rc = PyObject_SetAttr(sender, s_clamped, new);
    Py_DECREF(new);
    return rc;
}

/* The bits the Python closure packs for this value (odd types, and the Python messages). */
static int fallback_bits(Field *f, PyObject *sender, PyObject *v, uint64_t *bits)
{
    PyObject *args[2] = {sender, v};
    PyObject *r = PyObject_Vectorcall(f->fallback, args, 2, NULL);
    if (r == NULL)
        return -1;
    uint64_t b = PyLong_AsUnsignedLongLong(r);
    Py_DECREF(r);
    if (b == (uint64_t)-1 && PyErr_Occurred())
        return -1;
    *bits |= b;
    return 0;
}

/* int(v) as a long long; *overflow is the sign of a value beyond it (then *out is 0). */
static int int_of(PyObject *v, long long *out, int *overflow, PyObject **as_long)
{
    PyObject *r = PyNumber_Long(v);
    if (r == NULL)
        return -1;
    *out = PyLong_AsLongLongAndOverflow(r, overflow);
    if (*out == -1 && PyErr_Occurred()) {
        Py_DECREF(r);
        return -1;
    }
    if (as_long != NULL)
        *as_long = r;
    else
        Py_DECREF(r);
    return 0;
}

static int pack_field(Field *f, PyObject *sender, PyObject *v, uint64_t *bits)
{
    PyObject *item[2];
    int n = f->nsig;
    if (f->shape == S_BITS) {
        PyObject *r = PyNumber_Long(v);
        if (r == NULL)
            return -1;
        uint64_t flags = PyLong_AsUnsignedLongLongMask(r); /* two's complement low bits */
        Py_DECREF(r);
        if (flags == (uint64_t)-1 && PyErr_Occurred())
            return -1;
        for (int i = 0; i < n; i++)
            *bits |= ((flags >> i) & 1) << f->sig[i].start;
        return 0;
    }
    if (f->shape == S_PAIR) {
        if (!PyTuple_CheckExact(v) || PyTuple_GET_SIZE(v) != 2)
            return fallback_bits(f, sender, v, bits);
        item[0] = PyTuple_GET_ITEM(v, 0);
        item[1] = PyTuple_GET_ITEM(v, 1);
    } else {
        item[0] = v;
    }
    int rule = f->sig[0].rule;
    /* Types the C arithmetic reproduces exactly; anything else goes to the closure. */
    for (int i = 0; i < n; i++) {
        PyObject *x = item[i];
        if (rule == R_CLAMP) {
            if (PyFloat_CheckExact(x))
                continue;
            if (PyLong_CheckExact(x)) {
                /* Beyond 2**53 the double is not the int, but the DBC range is within
                 * 2**52 (codec._sig_table), so both compare outside it alike and clamp. */
                int ovf;
                (void)PyLong_AsLongLongAndOverflow(x, &ovf);
                if (!ovf)
                    continue;
            }
            return fallback_bits(f, sender, v, bits);
        }
        if (rule == R_WRAP && !PyLong_CheckExact(x))
            return fallback_bits(f, sender, v, bits);
    }
    if (rule == R_CLAMP) {
        double d[2];
        for (int i = 0; i < n; i++) {  /* every clamp counted before any rounding */
            Sig *s = &f->sig[i];
            d[i] = PyFloat_CheckExact(item[i]) ? PyFloat_AS_DOUBLE(item[i])
                                               : (double)PyLong_AsLongLong(item[i]);
            if (d[i] < s->lo) {
                d[i] = s->lo;
                if (count_clamp(sender) < 0)
                    return -1;
            } else if (d[i] > s->hi) {
                d[i] = s->hi;
                if (count_clamp(sender) < 0)
                    return -1;
            }
        }
        for (int i = 0; i < n; i++) {
            Sig *s = &f->sig[i];
            double q = (d[i] - s->offset) / s->scale;
            if (isnan(q)) {
                PyErr_SetString(PyExc_ValueError, "cannot convert float NaN to integer");
                return -1;
            }
            if (isinf(q) || fabs(q) >= 9.2e18) {
                PyErr_SetString(PyExc_OverflowError, "cannot convert float infinity to integer");
                return -1;
            }
            int64_t raw = (int64_t)nearbyint(q); /* half-even, as Python's round() */
            *bits |= ((uint64_t)raw & s->mask) << s->start;
        }
        return 0;
    }
    for (int i = 0; i < n; i++) {
        Sig *s = &f->sig[i];
        PyObject *x = item[i];
        if (rule == R_WRAP) {  /* int(v & mask) */
            uint64_t low = PyLong_AsUnsignedLongLongMask(x);
            if (low == (uint64_t)-1 && PyErr_Occurred())
                return -1;
            *bits |= (low & s->mask) << s->start;
        } else if (rule == R_SATURATE) {  /* min(max(int(v), 0), mask) */
            long long r;
            int ovf;
            if (int_of(x, &r, &ovf, NULL) < 0)
                return -1;
            uint64_t u = ovf > 0 || (!ovf && r > 0 && (uint64_t)r > s->mask) ? s->mask
                         : (ovf < 0 || r < 0)                                  ? 0
                                                                               : (uint64_t)r;
            *bits |= u << s->start;
        } else {  /* R_EXACT: int(v), OverflowError beyond the raw width */
            long long r;
            int ovf;
            PyObject *as_long = NULL;
            if (int_of(x, &r, &ovf, &as_long) < 0)
                return -1;
            if (ovf || r < -s->half || r > (long long)s->mask - s->half) {
                PyErr_Format(PyExc_OverflowError, "signal %U: raw value %S out of range",
                             s->name, as_long);
                Py_DECREF(as_long);
                return -1;
            }
            Py_DECREF(as_long);
            *bits |= ((uint64_t)r & s->mask) << s->start;
        }
    }
    return 0;
}

/* What can.Message(arbitration_id=fid, data=bytearray(buf), is_extended_id=False,
 * is_fd=False) returns, its slots set without the Python constructor (message.py). */
static PyObject *classic_message(Tx *self, PyObject *fid, const char *buf, int len)
{
    PyTypeObject *tp = (PyTypeObject *)self->message_type;
    PyObject *msg = tp->tp_alloc(tp, 0);
    if (msg == NULL)
        return NULL;
    PyObject *dlc = PyLong_FromLong(len);
    PyObject *data = dlc == NULL ? NULL : PyByteArray_FromStringAndSize(buf, len);
    PyObject *vals[3] = {fid, dlc, data};
    if (data == NULL) /* no second call with an exception pending */
        goto fail;
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(self->fixed); i++) {
        PyObject *pair = PyTuple_GET_ITEM(self->fixed, i), *d = PyTuple_GET_ITEM(pair, 0);
        if (Py_TYPE(d)->tp_descr_set(d, msg, PyTuple_GET_ITEM(pair, 1)) < 0)
            goto fail;
    }
    for (int i = 0; i < 3; i++) {
        PyObject *d = PyTuple_GET_ITEM(self->varying, i);
        if (Py_TYPE(d)->tp_descr_set(d, msg, vals[i]) < 0)
            goto fail;
    }
    Py_DECREF(dlc);
    Py_DECREF(data);
    return msg;
fail:
    Py_XDECREF(dlc);
    Py_XDECREF(data);
    Py_DECREF(msg);
    return NULL;
}

static Plan *find_type(Plan *plans, int n, PyObject *type)
{
    for (int i = 0; i < n; i++)
        if (plans[i].type == type)
            return &plans[i];
    return NULL;
}

static PyObject *Tx_encode(Tx *self, PyObject *const *args, Py_ssize_t nargs, PyObject *kwnames)
{
    PyObject *forced = Py_None;
    Py_ssize_t nkw = kwnames ? PyTuple_GET_SIZE(kwnames) : 0;
    if (nargs != 1 || nkw > 1 ||
        (nkw == 1 && PyUnicode_Compare(PyTuple_GET_ITEM(kwnames, 0), s_counter) != 0)) {
        if (PyErr_Occurred())
            return NULL;
        /* the reference raises the TypeError Python gives for this call */
        return PyObject_Vectorcall(self->py_encode, args, (size_t)nargs, kwnames);
    }
    if (nkw == 1)
        forced = args[1];
    PyObject *frame = args[0];
    Plan *p = find_type(self->plans, self->nplan, (PyObject *)Py_TYPE(frame));
    if (p == NULL) {
        PyErr_SetObject(PyExc_KeyError, (PyObject *)Py_TYPE(frame));
        return NULL;
    }
    long counter;
    if (forced == Py_None) {
        PyObject *c = PyDict_GetItemWithError(self->counters, p->fid_obj);
        if (c == NULL && PyErr_Occurred())
            return NULL;
        counter = 0;
        if (c != NULL) {
            counter = PyLong_AsLong(c);
            if (counter == -1 && PyErr_Occurred())
                return NULL;
        }
        PyObject *next = PyLong_FromLong((counter + 1) & 0xF);
        if (next == NULL || PyDict_SetItem(self->counters, p->fid_obj, next) < 0) {
            Py_XDECREF(next);
            return NULL;
        }
        Py_DECREF(next);
    } else {  /* int(counter & 0xF) */
        PyObject *m = PyNumber_And(forced, fifteen);
        if (m == NULL)
            return NULL;
        PyObject *c = PyNumber_Long(m);
        Py_DECREF(m);
        if (c == NULL)
            return NULL;
        counter = PyLong_AsLong(c);
        Py_DECREF(c);
        if (counter == -1 && PyErr_Occurred())
            return NULL;
    }
    uint64_t payload = ((uint64_t)counter) << 8;
    if (p->nfield == 0 && p->py_code != Py_None) {  /* a message the oracle packs */
        PyObject *cobj = PyLong_FromLong(counter);
        if (cobj == NULL)
            return NULL;
        PyObject *a[3] = {self->sender, frame, cobj};
        PyObject *r = PyObject_Vectorcall(p->py_code, a, 3, NULL);
        Py_DECREF(cobj);
        if (r == NULL)
            return NULL;
        payload = PyLong_AsUnsignedLongLong(r);
        Py_DECREF(r);
        if (payload == (uint64_t)-1 && PyErr_Occurred())
            return NULL;
    }
    for (int j = 0; j < p->nfield; j++) {
        Field *f = &p->field[j];
        PyObject *v = PyObject_GetAttr(frame, f->attr);
        if (v == NULL)
            return NULL;
        int rc = pack_field(f, self->sender, v, &payload);
        Py_DECREF(v);
        if (rc < 0)
            return NULL;
    }
    int len = p->length;
    if (len < 8 && (payload >> (8 * len)) != 0) {
        PyErr_SetString(PyExc_OverflowError, "int too big to convert");
        return NULL;
    }
    uint64_t body = payload >> 8;
    uint8_t crc = e2e_crc(body, len, p->data_id, (int)counter);
    char buf[8];
    for (int i = 0; i < len; i++)
        buf[i] = (char)(uint8_t)(i == 0 ? crc : (body >> (8 * (i - 1))));
    return classic_message(self, p->fid_obj, buf, len);
}

static int Tx_traverse(Tx *self, visitproc visit, void *arg)
{
    Py_VISIT(self->tables);
    Py_VISIT(self->counters);
    Py_VISIT(self->sender);
    Py_VISIT(self->message_type);
    Py_VISIT(self->fixed);
    Py_VISIT(self->varying);
    Py_VISIT(self->py_encode);
    return 0;
}

static int Tx_clear(Tx *self)
{
    free_plans(self->plans, self->nplan);
    self->plans = NULL;
    self->nplan = 0;
    Py_CLEAR(self->tables);
    Py_CLEAR(self->counters);
    Py_CLEAR(self->sender);
    Py_CLEAR(self->message_type);
    Py_CLEAR(self->fixed);
    Py_CLEAR(self->varying);
    Py_CLEAR(self->py_encode);
    return 0;
}

static void Tx_dealloc(Tx *self)
{
    PyObject_GC_UnTrack(self);
    Tx_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* Tx(tables, counters, sender, can.Message, (fixed, varying), py_encode) */
static PyObject *Tx_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    PyObject *tables, *counters, *sender, *message_type, *fixed, *varying, *py_encode;
    if (!PyArg_ParseTuple(args, "OO!OO!(O!O!)O:Tx", &tables, &PyDict_Type, &counters, &sender,
                          &PyType_Type, &message_type, &PyTuple_Type, &fixed, &PyTuple_Type,
                          &varying, &py_encode))
        return NULL;
    if (PyTuple_GET_SIZE(varying) != 3) {
        PyErr_SetString(PyExc_ValueError, "_codecc: arbitration_id, dlc, data descriptors");
        return NULL;
    }
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(fixed); i++) {
        PyObject *pair = PyTuple_GET_ITEM(fixed, i);
        if (!PyTuple_Check(pair) || PyTuple_GET_SIZE(pair) != 2 ||
            !Py_IS_TYPE(PyTuple_GET_ITEM(pair, 0), &PyMemberDescr_Type)) {
            PyErr_SetString(PyExc_TypeError, "_codecc: a fixed slot is (member descriptor, value)");
            return NULL;
        }
    }
    for (Py_ssize_t i = 0; i < 3; i++)
        if (!Py_IS_TYPE(PyTuple_GET_ITEM(varying, i), &PyMemberDescr_Type)) {
            PyErr_SetString(PyExc_TypeError, "_codecc: a varying slot is a member descriptor");
            return NULL;
        }
    Tx *self = (Tx *)type->tp_alloc(type, 0);
    if (self == NULL)
        return NULL;
    self->tables = Py_NewRef(tables);
    self->counters = Py_NewRef(counters);
    self->sender = Py_NewRef(sender);
    self->message_type = Py_NewRef(message_type);
    self->fixed = Py_NewRef(fixed);
    self->varying = Py_NewRef(varying);
    self->py_encode = Py_NewRef(py_encode);
    if (parse_plans(tables, &self->plans, &self->nplan) < 0) {
        Py_DECREF(self);
        return NULL;
    }
    return (PyObject *)self;
}

static PyMethodDef Tx_methods[] = {
    {"encode", (PyCFunction)(void (*)(void))Tx_encode, METH_FASTCALL | METH_KEYWORDS,
     "Sender.encode(frame, *, counter=None), in C."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject TxType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "hil_bench.bus._codecc.Tx",
    .tp_basicsize = sizeof(Tx),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "One Sender's encoder: Tx(tables, counters, sender, can.Message, slots, py_encode).",
    .tp_new = Tx_new,
    .tp_traverse = (traverseproc)Tx_traverse,
    .tp_clear = (inquiry)Tx_clear,
    .tp_dealloc = (destructor)Tx_dealloc,
    .tp_methods = Tx_methods,
};

/* -- receive ------------------------------------------------------------------------------- */

typedef struct {
    PyObject_HEAD
    PyObject *tables, *index, *own, *last, *counts, *checks, *received, *received_descrs,
        *py_receive;
    long long max_gap;
    Plan *plans;
    int nplan;
} Rx;

static PyObject *member(Field *f, long long raw)
{
    PyObject *key = PyLong_FromLongLong(raw);
    if (key == NULL || f->kind == K_INT)
        return key;
    if (f->kind == K_FLOAT) {
        Py_DECREF(key);
        return PyFloat_FromDouble((double)raw);
    }
    PyObject *m = PyDict_GetItemWithError(f->cache, key); /* kind(raw), cached as _members */
    if (m != NULL) {
        Py_DECREF(key);
        return Py_NewRef(m);
    }
    if (PyErr_Occurred()) {
        Py_DECREF(key);
        return NULL;
    }
    m = PyObject_CallOneArg(f->kind_obj, key);
    if (m != NULL && PyDict_SetItem(f->cache, key, m) < 0)
        Py_CLEAR(m);
    Py_DECREF(key);
    return m;
}

static PyObject *unpack_sig(Field *f, Sig *s, uint64_t x)
{
    int64_t raw = (int64_t)((x >> s->start) & s->mask);
    if (s->half)
        raw = (raw ^ s->half) - s->half;
    if (!s->linear)
        return member(f, raw);
    /* raw * scale + offset; a scaled signal is a float field (codec._field_tables) */
    return PyFloat_FromDouble((double)raw * s->scale + s->offset);
}

static PyObject *unpack_frame(Plan *p, uint64_t x, int counter)
{
    PyObject *vals[65];
    int n = 0;
    PyObject *frame = NULL;
    for (int j = 0; j < p->nfield; j++) {
        Field *f = &p->field[j];
        PyObject *v;
        if (f->shape == S_BITS) {
            long long flags = 0;
            for (int i = 0; i < f->nsig; i++)
                flags |= (long long)((x >> f->sig[i].start) & 1) << i;
            v = member(f, flags);
        } else if (f->shape == S_PAIR) {
            PyObject *a = unpack_sig(f, &f->sig[0], x);
            PyObject *b = a ? unpack_sig(f, &f->sig[1], x) : NULL;
            v = b ? PyTuple_Pack(2, a, b) : NULL;
            Py_XDECREF(a);
            Py_XDECREF(b);
        } else {
            v = unpack_sig(f, &f->sig[0], x);
        }
        if (v == NULL)
            goto done;
        vals[n++] = v;
    }
    vals[n] = PyLong_FromLong(counter);
    if (vals[n] == NULL)
        goto done;
    n++;
    frame = make(p->type, p->descrs, vals, n);
done:
    for (int i = 0; i < n; i++)
        Py_DECREF(vals[i]);
    return frame;
}

static int bump(PyObject *counts, PyObject *check)
{
    PyObject *old = PyDict_GetItemWithError(counts, check);
    if (old == NULL) {
        if (!PyErr_Occurred())
            PyErr_SetObject(PyExc_KeyError, check);
        return -1;
    }
    PyObject *new = PyNumber_InPlaceAdd(old, one);
    if (new == NULL)
        return -1;
    int rc = PyDict_SetItem(counts, check, new);
    Py_DECREF(new);
    return rc;
}

static PyObject *result(Rx *self, int check, PyObject *msg, PyObject *fid, PyObject *frame,
                        long lost)
{
    PyObject *c = PyTuple_GET_ITEM(self->checks, check);
    if (bump(self->counts, c) < 0)
        return NULL;
    PyObject *ts = PyObject_GetAttr(msg, s_timestamp);
    if (ts == NULL)
        return NULL;
    PyObject *lost_obj = PyLong_FromLong(lost);
    if (lost_obj == NULL) {
        Py_DECREF(ts);
        return NULL;
    }
    PyObject *args[5] = {c, fid, frame ? frame : Py_None, lost_obj, ts};
    PyObject *r = make(self->received, self->received_descrs, args, 5);
    Py_DECREF(lost_obj);
    Py_DECREF(ts);
    return r;
}

static PyObject *Rx_receive(Rx *self, PyObject *msg)
{
    static PyObject **flags[] = {&s_is_extended_id, &s_is_remote_frame, &s_is_error_frame,
                                 &s_is_fd};
    PyObject *fid = PyObject_GetAttr(msg, s_arbitration_id);
    PyObject *out = NULL, *data = NULL;
    if (fid == NULL)
        return NULL;
    for (int i = 0; i < 4; i++) {
        PyObject *flag = PyObject_GetAttr(msg, *flags[i]);
        if (flag == NULL)
            goto done;
        int truth = PyObject_IsTrue(flag);
        Py_DECREF(flag);
        if (truth < 0)
            goto done;
        if (truth) {
            out = result(self, C_BAD_FRAME, msg, fid, NULL, 0);
            goto done;
        }
    }
    PyObject *at = PyDict_GetItemWithError(self->index, fid);
    if (at == NULL) {
        if (PyErr_Occurred())
            goto done;
        int own = PySet_Contains(self->own, fid);
        if (own >= 0)
            out = result(self, own ? C_NOT_FOR_US : C_UNKNOWN, msg, fid, NULL, 0);
        goto done;
    }
    Plan *p = &self->plans[PyLong_AsLong(at)];
    data = PyObject_GetAttr(msg, s_data);
    if (data == NULL)
        goto done;
    const uint8_t *bytes;
    if (PyByteArray_CheckExact(data))
        bytes = (const uint8_t *)PyByteArray_AS_STRING(data);
    else if (PyBytes_CheckExact(data))
        bytes = (const uint8_t *)PyBytes_AS_STRING(data);
    else {  /* any other bytes-like: the reference */
        out = PyObject_CallOneArg(self->py_receive, msg);
        goto done;
    }
    if (Py_SIZE(data) != p->length) {
        out = result(self, C_BAD_DLC, msg, fid, NULL, 0);
        goto done;
    }
    uint64_t x = 0;
    for (int i = p->length - 1; i >= 0; i--)
        x = x << 8 | bytes[i];
    int counter = (int)((x >> 8) & 0xF);
    if (e2e_crc(x >> 8, p->length, p->data_id, counter) != (x & 0xFF)) {
        out = result(self, C_BAD_CRC, msg, fid, NULL, 0);
        goto done;
    }
    long lost = 0;
    PyObject *last_obj = PyDict_GetItemWithError(self->last, fid);
    if (last_obj == NULL && PyErr_Occurred())
        goto done;
    long last = -1;
    if (last_obj != NULL && (last = PyLong_AsLong(last_obj)) == -1 && PyErr_Occurred())
        goto done;
    PyObject *cobj = PyLong_FromLong(counter);
    if (cobj == NULL)
        goto done;
    int rc = PyDict_SetItem(self->last, fid, cobj);
    Py_DECREF(cobj);
    if (rc < 0)
        goto done;
    if (last_obj != NULL) {
        long gap = (counter - last) & 0xF;
        if (gap == 0) {
            out = result(self, C_REPEATED, msg, fid, NULL, 0);
            goto done;
        }
        if (gap > self->max_gap) {
            out = result(self, C_SKIPPED, msg, fid, NULL, gap - 1);
            goto done;
        }
        lost = gap - 1;
    }
    PyObject *frame;
    if (p->nfield == 0 && p->py_code != Py_None) {  /* the oracle's decoder, or none */
        PyObject *xo = PyLong_FromUnsignedLongLong(x), *co = PyLong_FromLong(counter);
        PyObject *a[2] = {xo, co};
        frame = xo && co ? PyObject_Vectorcall(p->py_code, a, 2, NULL) : NULL;
        Py_XDECREF(xo);
        Py_XDECREF(co);
    } else {
        frame = unpack_frame(p, x, counter);
    }
    if (frame == NULL) {
        if (!PyErr_ExceptionMatches(PyExc_Exception))
            goto done;
        PyErr_Clear();  /* a CRC-valid frame that still does not decode: reject, count */
        out = result(self, C_BAD_FRAME, msg, fid, NULL, 0);
        goto done;
    }
    out = result(self, C_OK, msg, fid, frame, lost);
    Py_DECREF(frame);
done:
    Py_XDECREF(data);
    Py_DECREF(fid);
    return out;
}

static int Rx_traverse(Rx *self, visitproc visit, void *arg)
{
    Py_VISIT(self->tables);
    Py_VISIT(self->index);
    Py_VISIT(self->own);
    Py_VISIT(self->last);
    Py_VISIT(self->counts);
    Py_VISIT(self->checks);
    Py_VISIT(self->received);
    Py_VISIT(self->received_descrs);
    Py_VISIT(self->py_receive);
    return 0;
}

static int Rx_clear(Rx *self)
{
    free_plans(self->plans, self->nplan);
    self->plans = NULL;
    self->nplan = 0;
    Py_CLEAR(self->tables);
    Py_CLEAR(self->index);
    Py_CLEAR(self->own);
    Py_CLEAR(self->last);
    Py_CLEAR(self->counts);
    Py_CLEAR(self->checks);
    Py_CLEAR(self->received);
    Py_CLEAR(self->received_descrs);
    Py_CLEAR(self->py_receive);
    return 0;
}

static void Rx_dealloc(Rx *self)
{
    PyObject_GC_UnTrack(self);
    Rx_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* Rx(tables, own, last, counts, checks, max_gap, Received, descrs or None, py_receive) */
static PyObject *Rx_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    PyObject *tables, *own, *last, *counts, *checks, *received, *descrs, *py_receive;
    long long max_gap;
    if (!PyArg_ParseTuple(args, "OO!O!O!O!LOOO:Rx", &tables, &PyFrozenSet_Type, &own,
                          &PyDict_Type, &last, &PyDict_Type, &counts, &PyTuple_Type, &checks,
                          &max_gap, &received, &descrs, &py_receive))
        return NULL;
    if (PyTuple_GET_SIZE(checks) != C_COUNT) {
        PyErr_SetString(PyExc_ValueError, "_codecc: checks are OK, BAD_CRC, ... in order");
        return NULL;
    }
    if (descrs != Py_None && (!PyTuple_Check(descrs) || PyTuple_GET_SIZE(descrs) != 5)) {
        PyErr_SetString(PyExc_ValueError, "_codecc: Received has five descriptors");
        return NULL;
    }
    Rx *self = (Rx *)type->tp_alloc(type, 0);
    if (self == NULL)
        return NULL;
    self->tables = Py_NewRef(tables);
    self->own = Py_NewRef(own);
    self->last = Py_NewRef(last);
    self->counts = Py_NewRef(counts);
    self->checks = Py_NewRef(checks);
    self->received = Py_NewRef(received);
    self->received_descrs = Py_NewRef(descrs);
    self->py_receive = Py_NewRef(py_receive);
    self->max_gap = max_gap;
    self->index = PyDict_New();
    if (self->index == NULL || parse_plans(tables, &self->plans, &self->nplan) < 0) {
        Py_DECREF(self);
        return NULL;
    }
    for (int i = 0; i < self->nplan; i++) {
        PyObject *at = PyLong_FromLong(i);
        int rc = at ? PyDict_SetItem(self->index, self->plans[i].fid_obj, at) : -1;
        Py_XDECREF(at);
        if (rc < 0) {
            Py_DECREF(self);
            return NULL;
        }
    }
    return (PyObject *)self;
}

static PyObject *Rx_get_max_gap(Rx *self, void *closure)
{
    return PyLong_FromLongLong(self->max_gap);
}

static int Rx_set_max_gap(Rx *self, PyObject *value, void *closure)
{
    long long v = value ? PyLong_AsLongLong(value) : -1;
    if (value == NULL)
        PyErr_SetString(PyExc_AttributeError, "max_gap cannot be deleted");
    if (v == -1 && PyErr_Occurred())
        return -1;
    self->max_gap = v;
    return 0;
}

static PyGetSetDef Rx_getset[] = {
    {"max_gap", (getter)Rx_get_max_gap, (setter)Rx_set_max_gap, "Receiver.max_counter_gap",
     NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyMethodDef Rx_methods[] = {
    {"receive", (PyCFunction)Rx_receive, METH_O, "Receiver.receive(msg), in C."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject RxType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "hil_bench.bus._codecc.Rx",
    .tp_basicsize = sizeof(Rx),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "One Receiver's decoder (see codec.Receiver).",
    .tp_new = Rx_new,
    .tp_traverse = (traverseproc)Rx_traverse,
    .tp_clear = (inquiry)Rx_clear,
    .tp_dealloc = (destructor)Rx_dealloc,
    .tp_methods = Rx_methods,
    .tp_getset = Rx_getset,
};

/* -- module -------------------------------------------------------------------------------- */

static PyObject *py_crc8(PyObject *mod, PyObject *arg)
{
    Py_buffer b;
    if (PyObject_GetBuffer(arg, &b, PyBUF_SIMPLE) < 0)
        return NULL;
    uint8_t c = crc8((const uint8_t *)b.buf, b.len);
    PyBuffer_Release(&b);
    return PyLong_FromLong(c);
}

static PyMethodDef methods[] = {
    {"crc8", py_crc8, METH_O, "CRC-8/AUTOSAR of a bytes-like object (as e2e.crc8)."},
    {NULL, NULL, 0, NULL},
};

static int exec_module(PyObject *m)
{
    crc_init();
#define INTERN(var, text)                                                                     \
    if ((var) == NULL && ((var) = PyUnicode_InternFromString(text)) == NULL)                  \
        return -1;
    INTERN(s_clamped, "clamped")
    INTERN(s_counter, "counter")
    INTERN(s_arbitration_id, "arbitration_id")
    INTERN(s_is_extended_id, "is_extended_id")
    INTERN(s_is_remote_frame, "is_remote_frame")
    INTERN(s_is_error_frame, "is_error_frame")
    INTERN(s_is_fd, "is_fd")
    INTERN(s_data, "data")
    INTERN(s_timestamp, "timestamp")
#undef INTERN
    if (one == NULL && (one = PyLong_FromLong(1)) == NULL)
        return -1;
    if (fifteen == NULL && (fifteen = PyLong_FromLong(15)) == NULL)
        return -1;
    if (PyType_Ready(&TxType) < 0 || PyType_Ready(&RxType) < 0)
        return -1;
    if (PyModule_AddObjectRef(m, "Tx", (PyObject *)&TxType) < 0 ||
        PyModule_AddObjectRef(m, "Rx", (PyObject *)&RxType) < 0)
        return -1;
    return 0;
}

static PyModuleDef_Slot slots[] = {
    {Py_mod_exec, exec_module},
    {0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_codecc",
    "Sender.encode and Receiver.receive in C, driven by codec._plan_table.", 0, methods,
    slots, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__codecc(void)
{
    return PyModuleDef_Init(&module);
}
