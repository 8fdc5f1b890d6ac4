/*
 * swreg_instance.c: the version-independent instance core of swreg's native FMUs (swreg, MIT licence).
 * See swreg_instance.h for the contract; the FMI 2.0 and 3.0 adapters are fmi2_glue.c and fmi3_glue.c.
 */
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "swreg_instance.h"

/* The header of a serialized FMU state; the checksum (64-bit FNV-1a) covers the payload after it. */
typedef struct {
    uint32_t magic;
    uint32_t size;
    char guid[64];
    uint64_t checksum;
} SwregStateHeader;

static uint64_t checksum(const unsigned char *p, size_t n) {
    uint64_t h = 14695981039346656037ULL;
    for (size_t k = 0; k < n; k++) {
        h ^= p[k];
        h *= 1099511628211ULL;
    }
    return h;
}

void swreg_core_init(SwregCore *c, const SwregAdapter *a, void *owner) {
    memset(c, 0, sizeof *c);
    c->log = a->log;
    c->alloc = a->alloc;
    c->release = a->release;
    c->owner = owner;
    c->n_phases = a->n_phases;
    c->vr_offset = a->vr_offset;
    c->time_vr = a->time_vr;
    c->type_name[SWREG_REAL] = a->real_name;
    c->type_name[SWREG_INTEGER] = a->integer_name;
    swreg_reset(c);
}

SwregStatus swreg_log(SwregCore *c, SwregStatus status, const char *fmt, ...) {
    char text[768];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    if (c->log) c->log(c->owner, status, text);
    return status;
}

void swreg_reset(SwregCore *c) {
    memset(&c->d, 0, sizeof c->d);
    for (int vr = 0; vr < N_VARS; vr++) c->d.st.v[vr] = swreg_variables[vr].start;
    swreg_initialize(c);
}

void swreg_initialize(SwregCore *c) {
    model_initialize(&c->d.st);
    c->d.pending = 0;
    c->dirty = 1;
}

double swreg_time(const SwregCore *c) { return c->d.t0 + (double)c->d.st.samples * SWREG_TS; }

/* Recompute the outputs if an input, a parameter or the state changed since they were computed. */
static void refresh(SwregCore *c) {
    if (!c->dirty) return;
    c->note[0] = 0;
    c->output_fault = model_outputs(&c->d.st, c->note, sizeof c->note);
    c->dirty = 0;
}

static int is_discrete_output(int k) {
    return swreg_variables[k].type == SWREG_INTEGER && swreg_variables[k].causality == SWREG_OUTPUT;
}

/* The model index of value reference `vr` of `type`, or -1 with a log line. */
static int index_of(SwregCore *c, const char *fn, unsigned vr, SwregType type) {
    unsigned k = vr - c->vr_offset;
    if (vr < c->vr_offset || k >= (unsigned)N_VARS || swreg_variables[k].type != type) {
        swreg_log(c, SWREG_ERROR, "%s: no %s variable has the value reference %u", fn, c->type_name[type], vr);
        return -1;
    }
    return (int)k;
}

SwregStatus swreg_get(SwregCore *c, const char *fn, const unsigned vr[], size_t n, SwregType type, double *reals,
                      int *ints) {
    if (n == 0) return SWREG_OK;
    if (!vr || (type == SWREG_REAL ? !reals : !ints)) return swreg_log(c, SWREG_ERROR, "%s: null argument", fn);
    refresh(c);
    int fault = 0;
    for (size_t j = 0; j < n; j++) {
        if (type == SWREG_REAL && c->time_vr >= 0 && vr[j] == (unsigned)c->time_vr) {
            reals[j] = swreg_time(c);
            continue;
        }
        int k = index_of(c, fn, vr[j], type);
        if (k < 0) return SWREG_ERROR;
        double value = c->d.pending && is_discrete_output(k) ? c->d.held[k] : c->d.st.v[k];
        if (type == SWREG_REAL) reals[j] = value;
        else ints[j] = (int)value; /* Integers are stored exactly and validated on every way in */
        fault |= c->output_fault && swreg_variables[k].causality == SWREG_OUTPUT;
    }
    if (fault) return swreg_log(c, SWREG_WARNING, "%s: %s", fn, c->note);
    return SWREG_OK;
}

/* Whether `value` may be stored in variable `k` now: outputs and calculated parameters never, fixed parameters
   only before initialization ends, Integers only as int values, and only values the model accepts. */
static int set_refusal(const SwregCore *c, int k, double value, int initialized, const char *exit_init, char *msg,
                       size_t len) {
    const SwregVariable *var = &swreg_variables[k];
    if (var->causality == SWREG_OUTPUT || var->causality == SWREG_CALCULATED_PARAMETER) {
        snprintf(msg, len, "%s is %s and cannot be set", var->name,
                 var->causality == SWREG_OUTPUT ? "an output" : "a calculated parameter");
        return 1;
    }
    if (var->causality == SWREG_PARAMETER && initialized) {
        snprintf(msg, len, "%s is a fixed parameter; it can be set only before %s", var->name, exit_init);
        return 1;
    }
    if (k == VR_steps_between_samples) { /* the core's own parameter: the step policy */
        if (value == 0.0 || value == 1.0) return 0;
        snprintf(msg, len, "steps_between_samples = %.17g is neither 0 (steps end on the sample grid) nor 1 (steps "
                 "may end between samples)", value);
        return 1;
    }
    if (var->causality == SWREG_PARAMETER ? model_check_parameter(&c->d.st, k, value, msg, len)
                                          : model_check_input(&c->d.st, k, value, msg, len))
        return 1;
    if (var->type == SWREG_INTEGER && !(value >= INT_MIN && value <= INT_MAX && value == floor(value))) {
        snprintf(msg, len, "%s = %g is not an Integer value", var->name, value);
        return 1;
    }
    return 0;
}

SwregStatus swreg_set(SwregCore *c, const char *fn, const unsigned vr[], size_t n, SwregType type, const double *reals,
                      const int *ints, int initialized, const char *exit_init) {
    if (n == 0) return SWREG_OK;
    if (!vr || (type == SWREG_REAL ? !reals : !ints)) return swreg_log(c, SWREG_ERROR, "%s: null argument", fn);
    for (size_t j = 0; j < n; j++) { /* validate everything first: a refused call changes nothing */
        if (type == SWREG_REAL && c->time_vr >= 0 && vr[j] == (unsigned)c->time_vr)
            return swreg_log(c, SWREG_ERROR, "%s: time is the independent variable and cannot be set", fn);
        int k = index_of(c, fn, vr[j], type);
        if (k < 0) return SWREG_ERROR;
        double value = type == SWREG_REAL ? reals[j] : (double)ints[j];
        if (set_refusal(c, k, value, initialized, exit_init, c->msg, sizeof c->msg))
            return swreg_log(c, SWREG_ERROR, "%s: %s", fn, c->msg);
    }
    int parameters = 0;
    for (size_t j = 0; j < n; j++) {
        int k = (int)(vr[j] - c->vr_offset);
        c->d.st.v[k] = type == SWREG_REAL ? reals[j] : (double)ints[j];
        parameters |= swreg_variables[k].causality == SWREG_PARAMETER;
    }
    if (parameters) model_initialize(&c->d.st); /* parameters set before initialization define the start */
    c->dirty = 1;
    return SWREG_OK;
}

static int state_is_finite(const ModelState *st) {
    for (int j = 0; j < N_STATE; j++)
        if (!isfinite(st->s[j])) return 0;
    return 1;
}

/* The samples of a step from t over h, counted against the FMU's own counter; 0 when all is well, else 1 with
   the message in c->msg.  With steps_between_samples = 0 the step must start on the FMU's sample and end on the
   sample grid (t + h rounded to it, so that a sliver is a no-op); with 1 it may start and end anywhere in the
   sample intervals, and the samples are those of the grid points in (t, t + h] (again within rounding). */
/* The step policy, the core's own parameter: 1 when a step may end between samples. */
static int steps_between(const SwregCore *c) { return c->d.st.v[VR_steps_between_samples] != 0.0; }

static int step_samples(SwregCore *c, double t, double h, long long *steps) {
    double now = (double)c->d.st.samples;
    double start = (t - c->d.t0) / SWREG_TS, end = (t + h - c->d.t0) / SWREG_TS;
    double tol = SWREG_GRID_TOL * (fabs(end) > 1.0 ? fabs(end) : 1.0);
    int between = steps_between(c);
    *steps = 0;
    if (!(isfinite(h) && h > 0 && isfinite(t))) {
        snprintf(c->msg, sizeof c->msg, "step size %g s from t = %g s is not a positive finite time; step refused",
                 h, t);
        return 1;
    }
    if (between ? !(floor(start + tol) == now) : !(fabs(start - now) <= tol)) {
        snprintf(c->msg, sizeof c->msg,
                 "the step starts at t = %.17g s, but the FMU is at t = %.17g s (sample %lld%s); step refused", t,
                 swreg_time(c), c->d.st.samples, between ? ", up to the next sample" : "");
        return 1;
    }
    if (!(end - now < (double)SWREG_MAX_STEP_SAMPLES + 0.5)) {
        snprintf(c->msg, sizeof c->msg, "step size %g s is %g samples of Ts = %g s, more than the %lld samples one "
                 "step may advance; step refused (step in shorter pieces)", h, end - now, SWREG_TS,
                 SWREG_MAX_STEP_SAMPLES);
        return 1;
    }
    double k_end = between ? floor(end + tol) : floor(end + 0.5);
    if (!between && !(fabs(end - k_end) <= tol)) {
        snprintf(c->msg, sizeof c->msg, "step size %g s from t = %g s is not a positive multiple of the sampling time "
                 "Ts = %g s (it does not end on the sample grid); step refused (a step may end between samples only "
                 "with the parameter steps_between_samples = 1)", h, t, SWREG_TS);
        return 1;
    }
    if (c->d.stop_defined) {
        double slack = SWREG_GRID_TOL * (fabs(c->d.stop) > 1.0 ? fabs(c->d.stop) : 1.0);
        double to = between ? t + h : c->d.t0 + k_end * SWREG_TS;
        if (to > c->d.stop + slack) {
            snprintf(c->msg, sizeof c->msg, "the step to t = %g s goes past the stop time %g s; step refused", to,
                     c->d.stop);
            return 1;
        }
    }
    *steps = (long long)k_end - c->d.st.samples; /* in 0 .. SWREG_MAX_STEP_SAMPLES: the checks above bound it */
    if (*steps < 0) *steps = 0;
    if (c->d.st.samples + *steps > SWREG_MAX_SAMPLES) {
        snprintf(c->msg, sizeof c->msg, "the sample counter would pass 2^52 samples; step refused");
        return 1;
    }
    return 0;
}

static SwregStatus advance(SwregCore *c, const char *fn, double t, double h, int *published) {
    long long steps;
    *published = !c->d.pending;
    if (step_samples(c, t, h, &steps)) return swreg_log(c, SWREG_ERROR, "%s: %s", fn, c->msg);
    if (steps == 0) return SWREG_OK; /* a sliver, or a step short of the next sample: nothing to compute */
    if (c->hold_discrete && !c->d.pending) {
        refresh(c);
        for (int k = 0; k < N_VARS; k++)
            if (is_discrete_output(k)) c->d.held[k] = c->d.st.v[k];
    }
    ModelState before = c->d.st;
    if (model_step(&c->d.st, steps, c->msg, sizeof c->msg)) {
        c->d.st = before;
        return swreg_log(c, SWREG_ERROR, "%s: %s", fn, c->msg);
    }
    if (!state_is_finite(&c->d.st)) {
        c->d.st = before;
        return swreg_log(c, SWREG_ERROR, "%s: the internal state would overflow to a non-finite value in the step from "
                         "t = %g s; step refused", fn, t);
    }
    c->dirty = 1;
    SwregStatus status = SWREG_OK;
    const char *note = model_multi_sample_note();
    if (steps >= 2 && note) {
        status = SWREG_WARNING;
        if (!c->warned_multi_sample) swreg_log(c, SWREG_WARNING, "%s: a step of %lld samples: %s", fn, steps, note);
        c->warned_multi_sample = 1;
    }
    if (c->hold_discrete) {
        refresh(c);
        for (int k = 0; k < N_VARS; k++)
            if (is_discrete_output(k) && c->d.st.v[k] != c->d.held[k]) c->d.pending = 1;
        *published = !c->d.pending;
    }
    return status;
}

SwregStatus swreg_do_step(SwregCore *c, const char *fn, double t, double h, int *published, double *reached) {
    SwregStatus status = advance(c, fn, t, h, published);
    if (reached) *reached = status <= SWREG_WARNING && steps_between(c) ? t + h : swreg_time(c);
    return status;
}

void swreg_publish(SwregCore *c) { c->d.pending = 0; }

SwregStatus swreg_check_snapshot(SwregCore *c, const char *fn, const SwregSnapshot *s) {
    const char *bad = NULL;
    if (!(s->phase >= 0 && s->phase < c->n_phases)) bad = "its phase is not a state of the FMU";
    else if (!isfinite(s->t0)) bad = "its start time is not finite";
    else if (!(s->stop_defined == 0 || s->stop_defined == 1) || !(s->pending == 0 || s->pending == 1) ||
             (s->pending && !c->hold_discrete))
        bad = "a flag is neither 0 nor 1, or not allowed in this instance";
    else if (s->stop_defined && !(isfinite(s->stop) && s->stop >= s->t0)) bad = "its stop time is not after its start";
    else if (!(s->st.samples >= 0 && s->st.samples <= SWREG_MAX_SAMPLES)) bad = "its sample counter is out of range";
    else if (!state_is_finite(&s->st)) bad = "its internal state is not finite";
    if (bad) return swreg_log(c, SWREG_ERROR, "%s: the FMU state is corrupt: %s; refused", fn, bad);
    for (int k = 0; k < N_VARS; k++) {
        const SwregVariable *var = &swreg_variables[k];
        double value = s->st.v[k];
        int refused = 0;
        if (var->causality == SWREG_OUTPUT || var->causality == SWREG_CALCULATED_PARAMETER) {
            double held = s->held[k];
            refused = !isfinite(value) || !isfinite(held) ||
                      (var->type == SWREG_INTEGER && !(held >= INT_MIN && held <= INT_MAX && held == floor(held)));
            if (refused) snprintf(c->msg, sizeof c->msg, "%s = %g is not a finite value", var->name, value);
        } else {
            refused = set_refusal(c, k, value, 0, "", c->msg, sizeof c->msg);
        }
        if (refused) return swreg_log(c, SWREG_ERROR, "%s: the FMU state is corrupt: %s; refused", fn, c->msg);
    }
    return SWREG_OK;
}

SwregStatus swreg_restore(SwregCore *c, const char *fn, const void *state) {
    if (!state) return swreg_log(c, SWREG_ERROR, "%s: null FMU state", fn);
    if (swreg_check_snapshot(c, fn, (const SwregSnapshot *)state) != SWREG_OK) return SWREG_ERROR;
    c->d = *(const SwregSnapshot *)state;
    c->dirty = 1;
    return SWREG_OK;
}

SwregStatus swreg_get_state(SwregCore *c, const char *fn, void **state) {
    if (!state) return swreg_log(c, SWREG_ERROR, "%s: null argument", fn);
    SwregSnapshot *s = *state ? (SwregSnapshot *)*state : (SwregSnapshot *)c->alloc(c->owner, sizeof *s);
    if (!s) return swreg_log(c, SWREG_ERROR, "%s: out of memory", fn);
    *s = c->d;
    *state = s;
    return SWREG_OK;
}

SwregStatus swreg_free_state(SwregCore *c, void **state) {
    if (state && *state) {
        c->release(c->owner, *state);
        *state = NULL;
    }
    return SWREG_OK;
}

SwregStatus swreg_serialized_size(SwregCore *c, const char *fn, size_t *size) {
    if (!size) return swreg_log(c, SWREG_ERROR, "%s: null argument", fn);
    *size = sizeof(SwregStateHeader) + sizeof(SwregSnapshot);
    return SWREG_OK;
}

SwregStatus swreg_serialize(SwregCore *c, const char *fn, unsigned magic, const void *state, unsigned char *out,
                            size_t size) {
    SwregStateHeader h;
    const size_t need = sizeof h + sizeof(SwregSnapshot);
    if (!state || !out) return swreg_log(c, SWREG_ERROR, "%s: null argument", fn);
    if (size < need)
        return swreg_log(c, SWREG_ERROR, "%s: the buffer of %lu bytes is smaller than the serialized size %lu", fn,
                         (unsigned long)size, (unsigned long)need);
    memset(&h, 0, sizeof h);
    h.magic = magic;
    h.size = (uint32_t)sizeof(SwregSnapshot);
    strncpy(h.guid, MODEL_GUID, sizeof h.guid - 1);
    memcpy(out + sizeof h, state, sizeof(SwregSnapshot));
    h.checksum = checksum(out + sizeof h, sizeof(SwregSnapshot));
    memcpy(out, &h, sizeof h);
    return SWREG_OK;
}

SwregStatus swreg_deserialize(SwregCore *c, const char *fn, unsigned magic, const unsigned char *in, size_t size,
                              void **state, int reuse) {
    SwregStateHeader h;
    SwregSnapshot tmp;
    const size_t need = sizeof h + sizeof tmp;
    if (!in || !state) return swreg_log(c, SWREG_ERROR, "%s: null argument", fn);
    if (size != need)
        return swreg_log(c, SWREG_ERROR, "%s: the serialized state has %lu bytes, not %lu", fn, (unsigned long)size,
                         (unsigned long)need);
    memcpy(&h, in, sizeof h);
    if (h.magic != magic || h.size != sizeof tmp || memchr(h.guid, 0, sizeof h.guid) == NULL ||
        strcmp(h.guid, MODEL_GUID) != 0)
        return swreg_log(c, SWREG_ERROR, "%s: the serialized state is not a state of this FMU", fn);
    if (h.checksum != checksum(in + sizeof h, sizeof tmp))
        return swreg_log(c, SWREG_ERROR, "%s: the serialized state is corrupt (checksum mismatch)", fn);
    memcpy(&tmp, in + sizeof h, sizeof tmp);
    if (swreg_check_snapshot(c, fn, &tmp) != SWREG_OK) return SWREG_ERROR;
    SwregSnapshot *s = reuse && *state ? (SwregSnapshot *)*state : (SwregSnapshot *)c->alloc(c->owner, sizeof *s);
    if (!s) return swreg_log(c, SWREG_ERROR, "%s: out of memory", fn);
    *s = tmp;
    *state = s;
    return SWREG_OK;
}
