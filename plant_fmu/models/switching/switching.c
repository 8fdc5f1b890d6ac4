/*
 * switching.c: the equations of swreg's switching-signal FMU (swreg, MIT licence).  The FMI glue is in
 * fmi2_glue.c / fmi3_glue.c.
 *
 *   sigma(k) = table[min(k, samples - 1)]   (the last mode is held after the table)
 *
 * The table is generated into model_data.c.  No internal state beyond the sample counter.
 */
#include <stdio.h>

#include "swreg_model.h"

int model_check_parameter(const ModelState *st, int vr, double value, char *msg, size_t len) {
    (void)st;
    (void)value;
    snprintf(msg, len, "%s cannot be set", swreg_variables[vr].name);
    return 1;
}

int model_check_input(const ModelState *st, int vr, double value, char *msg, size_t len) {
    (void)st;
    (void)value;
    snprintf(msg, len, "%s is not an input", swreg_variables[vr].name);
    return 1;
}

const char *model_multi_sample_note(void) { return NULL; /* the table is read at the sample reached */ }

void model_initialize(ModelState *st) {
    st->s[0] = 0.0;
    st->samples = 0;
}

int model_outputs(ModelState *st, char *msg, size_t len) {
    (void)msg;
    (void)len;
    long long k = st->samples < 0 ? 0 : st->samples < N_TABLE ? st->samples : N_TABLE - 1;
    st->v[VR_sigma] = (double)swreg_table[k];
    st->v[VR_samples] = (double)N_TABLE;
    st->v[VR_Ts] = SWREG_TS;
    return 0;
}

int model_step(ModelState *st, long long steps, char *msg, size_t len) {
    (void)msg;
    (void)len;
    st->samples += steps;
    return 0;
}
