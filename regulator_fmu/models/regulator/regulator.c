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

#include "swreg_model.h"
#include "swreg_switched.h"

const char *model_multi_sample_note(void) {
    return "the error e and sigma are held over every controller update of the step (u is not fed back in "
           "between); a loop closed at k*Ts, k >= 2, is another controller than the certified one, which is "
           "designed for communication at every sample Ts";
}

void model_initialize(ModelState *st) {
    for (int j = 0; j < NR; j++) st->s[j] = st->v[VR_xr0 + j];
    st->samples = 0;
}

int model_outputs(ModelState *st, char *msg, size_t len) {
    int i = swreg_active_mode(st);
    const double *xr = st->s, *e = st->v + VR_e;
    st->v[VR_Ts] = SWREG_TS;
    if (i == 0) return swreg_outputs_without_mode(st, VR_u, NU, msg, len);
    for (int j = 0; j < NU; j++) {
        const double *l = swreg_L + ((size_t)(i - 1) * NU + j) * NR;
        const double *kk = swreg_K + ((size_t)(i - 1) * NU + j) * NP;
        double acc = 0.0;
        for (int c = 0; c < NR; c++) acc += l[c] * xr[c];
        for (int c = 0; c < NP; c++) acc += kk[c] * e[c];
        st->v[VR_u + j] = acc;
    }
    return 0;
}

int model_step(ModelState *st, long long steps, char *msg, size_t len) {
    int i = swreg_active_mode(st);
    if (swreg_check_step(st, i, VR_e, NP, msg, len)) return 1;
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
