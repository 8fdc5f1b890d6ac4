/*
 * swreg_switched.h: what the switched models (plant.c, regulator.c) share: the mode in force and the
 * checks of their parameters (swreg, MIT licence).  Include after swreg_model.h.
 */
#ifndef SWREG_SWITCHED_H
#define SWREG_SWITCHED_H

#include <math.h>
#include <stdio.h>

/* The mode in force: sigma, or sigma_when_unset while sigma is 0 (when that names a mode). */
static inline int swreg_active_mode(const ModelState *st) {
    int sigma = (int)st->v[VR_sigma];
    int unset = (int)st->v[VR_sigma_when_unset];
    if (sigma == 0 && unset >= 1 && unset <= N_MODES) return unset;
    return sigma;
}

/* sigma_when_unset must be 0 (off) or a mode; every other parameter is an initial state and must be finite. */
static inline int swreg_check_switched_parameter(int vr, double value, char *msg, size_t len) {
    if (vr == VR_sigma_when_unset) {
        if (value < 0 || value > N_MODES) {
            snprintf(msg, len, "sigma_when_unset = %d is outside 0..%d (0: off, else a mode)", (int)value, N_MODES);
            return 1;
        }
        return 0;
    }
    if (!isfinite(value)) {
        snprintf(msg, len, "%s = %g: initial states must be finite numbers", swreg_variables[vr].name, value);
        return 1;
    }
    return 0;
}

/* 0 when the mode in force is valid and every input of the group [first, first + count) is finite; else 1 with
   the message of the refused step. */
static inline int swreg_check_step(const ModelState *st, int mode, int first, int count, char *msg, size_t len) {
    if (mode < 1 || mode > N_MODES) {
        snprintf(msg, len, "sigma = %d is outside the modes 1..%d; step refused", (int)st->v[VR_sigma], N_MODES);
        return 1;
    }
    for (int j = 0; j < count; j++) {
        if (!isfinite(st->v[first + j])) {
            snprintf(msg, len, "non-finite input %s = %g; step refused", swreg_variables[first + j].name,
                     st->v[first + j]);
            return 1;
        }
    }
    return 0;
}

#endif
