/*
 * swreg_glue.h: what the FMI 2.0 and FMI 3.0 glues share, independent of the FMI version (swreg, MIT licence).
 * Include after swreg_model.h.  Each function returns 0 when all is well, else nonzero with the message of the
 * refusal in msg; the glue answers with the status its FMI version asks for.
 */
#ifndef SWREG_GLUE_H
#define SWREG_GLUE_H

#include <math.h>
#include <stdio.h>
#include <string.h>

#define SWREG_MAX_STEPS 1000000000000LL

/* The number of samples in a communication step h: a positive multiple of Ts (relative tolerance 1e-9). */
static inline int swreg_step_count(double h, long long *steps, char *msg, size_t len) {
    double k = h / SWREG_TS;
    int ok = isfinite(k) && k >= 0.5 && k < (double)SWREG_MAX_STEPS;
    *steps = 0;
    if (ok) {
        *steps = (long long)(k + 0.5);
        double dk = k - (double)*steps;
        ok = *steps >= 1 && (dk < 0 ? -dk : dk) <= 1e-9 * (k > 1.0 ? k : 1.0);
    }
    if (!ok) snprintf(msg, len, "step size %g s is not a positive multiple of the sampling time Ts = %g s; step refused",
                      h, SWREG_TS);
    return !ok;
}

/* Whether `value` may be stored in variable `vr` now: outputs and calculated parameters never, fixed parameters
   only before initialization ends (`initialized` false), and only values the model accepts. */
static inline int swreg_set_refusal(const ModelState *st, int vr, double value, int initialized,
                                    const char *exit_init, char *msg, size_t len) {
    const SwregVariable *var = &swreg_variables[vr];
    if (var->causality == SWREG_OUTPUT || var->causality == SWREG_CALCULATED_PARAMETER) {
        snprintf(msg, len, "%s is %s and cannot be set", var->name,
                 var->causality == SWREG_OUTPUT ? "an output" : "a calculated parameter");
        return 1;
    }
    if (var->causality == SWREG_PARAMETER) {
        if (initialized) {
            snprintf(msg, len, "%s is a fixed parameter; it can be set only before %s", var->name, exit_init);
            return 1;
        }
        return model_check_parameter(st, vr, value, msg, len);
    }
    return 0;
}

/* The header of a serialized FMU state: a magic number, the size of the state, and the FMU's GUID. */
typedef struct {
    unsigned int magic;
    unsigned int size;
    char guid[64];
} SwregStateHeader;

/* Write header and `size` bytes of state into `out` (which holds sizeof(SwregStateHeader) + size bytes). */
static inline void swreg_serialize(unsigned int magic, const void *state, size_t size, unsigned char *out) {
    SwregStateHeader h;
    memset(&h, 0, sizeof h);
    h.magic = magic;
    h.size = (unsigned int)size;
    strncpy(h.guid, MODEL_GUID, sizeof h.guid - 1);
    memcpy(out, &h, sizeof h);
    memcpy(out + sizeof h, state, size);
}

/* Check a serialized state of `bytes` bytes and copy its `size` bytes of state into `state`. */
static inline int swreg_deserialize(unsigned int magic, const unsigned char *in, size_t bytes, void *state,
                                    size_t size, char *msg, size_t len) {
    SwregStateHeader h;
    if (bytes != sizeof h + size) {
        snprintf(msg, len, "the serialized state has the wrong size");
        return 1;
    }
    memcpy(&h, in, sizeof h);
    if (h.magic != magic || h.size != size || strncmp(h.guid, MODEL_GUID, sizeof h.guid) != 0) {
        snprintf(msg, len, "the serialized state is not a state of this FMU");
        return 1;
    }
    memcpy(state, in + sizeof h, size);
    return 0;
}

#endif
