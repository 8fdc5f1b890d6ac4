/*
 * plant.c: the equations of swreg's plant FMU, a discrete-time linear switching plant with its
 * exosystem (swreg, MIT licence).  The FMI glue is in fmi2_glue.c / fmi3_glue.c.
 *
 *   e(k) = Eg_i xg(k) - C_i x(k),  y(k) = C_i x(k),  r(k) = Eg_i xg(k)
 *   x(k+1) = A_i x(k) + B_i u(k) + D_i xg(k),  xg(k+1) = Ag_i xg(k),      i = sigma(k)
 *
 * Internal state s = [x; xg].  While sigma is 0 the parameter sigma_when_unset (when 1..N) is the mode.
 * Matrices are row-major per mode, generated into model_data.c.
 */
#include <math.h>

#include "swreg_model.h"
#include "swreg_switched.h"

/* e, y, r are consecutive groups (plant_interface): the outputs without a mode are one range */
typedef char swreg_outputs_are_consecutive[(VR_y == VR_e + NP && VR_r == VR_y + NP) ? 1 : -1];

const char *model_multi_sample_note(void) { return NULL; /* exact: the sampled plant with its input held */ }

void model_initialize(ModelState *st) {
    for (int j = 0; j < NX; j++) st->s[j] = st->v[VR_x0 + j];
    for (int j = 0; j < NG; j++) st->s[NX + j] = st->v[VR_xg0 + j];
    st->samples = 0;
}

int model_outputs(ModelState *st, char *msg, size_t len) {
    int i = swreg_active_mode(st);
    const double *x = st->s, *xg = st->s + NX;
    st->v[VR_Ts] = SWREG_TS;
    if (i == 0) return swreg_outputs_without_mode(st, VR_e, 3 * NP, msg, len);
    for (int j = 0; j < NP; j++) {
        const double *c = swreg_C + ((size_t)(i - 1) * NP + j) * NX;
        const double *eg = swreg_Eg + ((size_t)(i - 1) * NP + j) * NG;
        double y = 0.0, r = 0.0;
        for (int l = 0; l < NX; l++) y += c[l] * x[l];
        for (int l = 0; l < NG; l++) r += eg[l] * xg[l];
        st->v[VR_y + j] = y;
        st->v[VR_r + j] = r;
        st->v[VR_e + j] = r - y;
    }
    return 0;
}

int model_step(ModelState *st, long long steps, char *msg, size_t len) {
    int i = swreg_active_mode(st);
    if (swreg_check_step(st, i, VR_u, NU, msg, len)) return 1;
    const double *A = swreg_A + (size_t)(i - 1) * NX * NX, *B = swreg_B + (size_t)(i - 1) * NX * NU;
    const double *D = swreg_D + (size_t)(i - 1) * NX * NG, *Ag = swreg_Ag + (size_t)(i - 1) * NG * NG;
    const double *u = st->v + VR_u;
    double *x = st->s, *xg = st->s + NX;
    double xn[NX + 1], xgn[NG + 1]; /* +1: valid C for empty groups */
    for (long long k = 0; k < steps; k++) {
        for (int r = 0; r < NX; r++) {
            double acc = 0.0;
            for (int l = 0; l < NX; l++) acc += A[r * NX + l] * x[l];
            for (int l = 0; l < NU; l++) acc += B[r * NU + l] * u[l];
            for (int l = 0; l < NG; l++) acc += D[r * NG + l] * xg[l];
            xn[r] = acc;
        }
        for (int r = 0; r < NG; r++) {
            double acc = 0.0;
            for (int l = 0; l < NG; l++) acc += Ag[r * NG + l] * xg[l];
            xgn[r] = acc;
        }
        for (int r = 0; r < NX; r++) x[r] = xn[r];
        for (int r = 0; r < NG; r++) xg[r] = xgn[r];
    }
    st->samples += steps;
    return 0;
}
