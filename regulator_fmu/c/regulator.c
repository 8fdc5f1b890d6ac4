/*
 * regulator.c: the equations of swreg's regulator FMU (swreg, MIT licence).  The FMI glue is in
 * fmi2_glue.c / fmi3_glue.c.
 *
 *   u(k) = L_i xr(k) + K_i e(k),   xr(k+1) = N_i xr(k) + M_i e(k),      i = sigma(k)
 *
 * Internal state s = xr.  While sigma is 0 the parameter sigma_when_unset (when 1..N) is the mode.
 * Matrices are row-major per mode, generated into model_data.c.
 */
#include <math.h>
#include <stdio.h>

#include "swreg_model.h"

static int active_mode(const ModelState *st) {
    int sigma = (int)st->v[VR_sigma];
    int unset = (int)st->v[VR_sigma_when_unset];
    if (sigma == 0 && unset >= 1 && unset <= N_MODES) return unset;
    return sigma;
}

int model_check_parameter(const ModelState *st, int vr, double value, char *msg, size_t len) {
    (void)st;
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

void model_initialize(ModelState *st) {
    for (int j = 0; j < NR; j++) st->s[j] = st->v[VR_xr0 + j];
    st->samples = 0;
}

void model_outputs(ModelState *st) {
    int i = active_mode(st);
    const double *xr = st->s, *e = st->v + VR_e;
    for (int j = 0; j < NU; j++) {
        if (i < 1 || i > N_MODES) {
            st->v[VR_u + j] = NAN;
            continue;
        }
        const double *l = swreg_L + ((size_t)(i - 1) * NU + j) * NR;
        const double *kk = swreg_K + ((size_t)(i - 1) * NU + j) * NP;
        double acc = 0.0;
        for (int c = 0; c < NR; c++) acc += l[c] * xr[c];
        for (int c = 0; c < NP; c++) acc += kk[c] * e[c];
        st->v[VR_u + j] = acc;
    }
    st->v[VR_Ts] = SWREG_TS;
}

int model_step(ModelState *st, long long steps, char *msg, size_t len) {
    int i = active_mode(st);
    if (i < 1 || i > N_MODES) {
        snprintf(msg, len, "sigma = %d is outside the modes 1..%d; step refused", (int)st->v[VR_sigma], N_MODES);
        return 1;
    }
    for (int j = 0; j < NP; j++) {
        if (!isfinite(st->v[VR_e + j])) {
            snprintf(msg, len, "non-finite input %s = %g; step refused", swreg_variables[VR_e + j].name,
                     st->v[VR_e + j]);
            return 1;
        }
    }
    const double *N = swreg_N + (size_t)(i - 1) * NR * NR, *M = swreg_M + (size_t)(i - 1) * NR * NP;
    const double *e = st->v + VR_e;
    double *xr = st->s;
    double xn[NR + 1]; /* +1: valid C for an empty state */
    for (long long k = 0; k < steps; k++) {
        for (int r = 0; r < NR; r++) {
            double acc = 0.0;
            for (int c = 0; c < NR; c++) acc += N[r * NR + c] * xr[c];
            for (int c = 0; c < NP; c++) acc += M[r * NP + c] * e[c];
            xn[r] = acc;
        }
        for (int r = 0; r < NR; r++) xr[r] = xn[r];
    }
    st->samples += steps;
    return 0;
}
