/*
 * swreg_switched.h: what the switched models (plant.c, regulator.c) share: the mode in force, the checks of
 * their parameters and inputs, and their outputs without a mode (swreg, MIT licence).  Include after
 * swreg_model.h, in the one model file of an FMU: it defines that model's model_check_parameter and
 * model_check_input.
 */
#ifndef SWREG_SWITCHED_H
#define SWREG_SWITCHED_H

#include <math.h>
#include <stdio.h>
#include <string.h>

/* The mode in force: sigma, or sigma_when_unset while sigma is 0 (when that names a mode); 0 when none.  The
   values are compared as doubles first, so no out-of-range value is ever cast. */
static inline int swreg_active_mode(const ModelState *st) {
    double sigma = st->v[VR_sigma], unset = st->v[VR_sigma_when_unset];
    if (sigma >= 1 && sigma <= N_MODES) return (int)sigma;
    if (sigma == 0 && unset >= 1 && unset <= N_MODES) return (int)unset;
    return 0;
}

/* The reason no mode is in force (for the outputs' warning and the refused step). */
static inline void swreg_no_mode(const ModelState *st, char *msg, size_t len) {
    double sigma = st->v[VR_sigma];
    if (sigma == 0)
        snprintf(msg, len, "sigma = 0 (unset) and sigma_when_unset = 0 (off): no mode is in force (modes 1..%d)",
                 N_MODES);
    else
        snprintf(msg, len, "sigma = %.17g is outside the modes 1..%d", sigma, N_MODES);
}

/* sigma may be set to 0 (unset) or a mode 1..N; every other input may hold any value (a step refuses
   non-finite ones). */
static inline int swreg_check_mode_input(int vr, double value, char *msg, size_t len) {
    if (vr == VR_sigma && !(value >= 0 && value <= N_MODES)) {
        snprintf(msg, len, "sigma = %.17g is outside 0..%d (0: unset, else a mode); the value is refused", value,
                 N_MODES);
        return 1;
    }
    return 0;
}

/* sigma_when_unset must be 0 (off) or a mode; every other parameter is an initial state and must be finite. */
static inline int swreg_check_switched_parameter(int vr, double value, char *msg, size_t len) {
    if (vr == VR_sigma_when_unset) {
        if (!(value >= 0 && value <= N_MODES)) {
            snprintf(msg, len, "sigma_when_unset = %.17g is outside 0..%d (0: off, else a mode)", value, N_MODES);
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

/* No mode in force: the `count` outputs from `first` read 0 (finite), and the reason goes to msg; returns 1. */
static inline int swreg_outputs_without_mode(ModelState *st, int first, int count, char *msg, size_t len) {
    for (int j = 0; j < count; j++) st->v[first + j] = 0.0;
    swreg_no_mode(st, msg, len);
    size_t used = strlen(msg);
    snprintf(msg + used, len - used, "; the outputs read 0");
    return 1;
}

int model_check_parameter(const ModelState *st, int vr, double value, char *msg, size_t len) {
    (void)st;
    return swreg_check_switched_parameter(vr, value, msg, len);
}

int model_check_input(const ModelState *st, int vr, double value, char *msg, size_t len) {
    (void)st;
    return swreg_check_mode_input(vr, value, msg, len);
}

/* 0 when a mode is in force and every input of the group [first, first + count) is finite; else 1 with the
   message of the refused step. */
static inline int swreg_check_step(const ModelState *st, int mode, int first, int count, char *msg, size_t len) {
    if (mode == 0) {
        char why[200];
        swreg_no_mode(st, why, sizeof why);
        snprintf(msg, len, "%s; step refused", why);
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
