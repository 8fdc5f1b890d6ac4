/*
 * swreg_model.h: the interface between swreg's FMI glue (fmi2_glue.c, fmi3_glue.c) and one model file
 * (plant.c, regulator.c, switching.c).  Part of swreg (MIT licence).
 *
 * The glue (the instance core swreg_instance.c and the FMI adapters) owns the FMI state machine, the logger,
 * the value store and the FMU state; the model file holds only the equations.  Every variable's value lives
 * in ModelState.v, indexed by value reference
 * (Integers are stored exactly as doubles); the internal state (plant x then xg, regulator xr) in
 * ModelState.s.  The generated model_config.h gives the sizes, the value references of the variable
 * groups (VR_<group>, N_<group>) and declares the generated data (model_data.c).
 */
#ifndef SWREG_MODEL_H
#define SWREG_MODEL_H

#include <stddef.h>

#if defined(__GNUC__) && !defined(_WIN32)
#define SWREG_INTERNAL __attribute__((visibility("hidden")))
#else
#define SWREG_INTERNAL
#endif

typedef enum { SWREG_REAL = 0, SWREG_INTEGER = 1 } SwregType;
typedef enum { SWREG_PARAMETER = 0, SWREG_CALCULATED_PARAMETER = 1, SWREG_INPUT = 2, SWREG_OUTPUT = 3 } SwregCausality;

typedef struct {
    const char *name;
    SwregType type;
    SwregCausality causality;
    double start;
} SwregVariable;

#include "model_config.h"

typedef struct {
    double v[N_VARS];     /* every variable by value reference */
    double s[N_STATE];    /* internal state at the current sample */
    long long samples;    /* samples advanced since initialization */
} ModelState;

/* The generated variable table (model_data.c), one entry per value reference. */
extern SWREG_INTERNAL const SwregVariable swreg_variables[N_VARS];

/* Check a parameter value before it is stored; 0 when valid, else nonzero with a message in msg. */
SWREG_INTERNAL int model_check_parameter(const ModelState *st, int vr, double value, char *msg, size_t len);

/* Check an input value before it is stored (a set, or a restored FMU state); 0 when valid, else nonzero with a
   message in msg. */
SWREG_INTERNAL int model_check_input(const ModelState *st, int vr, double value, char *msg, size_t len);

/* Set the internal state from the parameters (initial states) and reset the sample counter. */
SWREG_INTERNAL void model_initialize(ModelState *st);

/* Compute every output (and calculated parameter) into st->v from the state and the inputs.  Outputs are always
   finite: 0 when no mode is in force, and then nonzero is returned with the reason in msg. */
SWREG_INTERNAL int model_outputs(ModelState *st, char *msg, size_t len);

/* Advance `steps` samples with the inputs held; 0 on success, else nonzero with a message in msg (the glue
   restores the state). */
SWREG_INTERNAL int model_step(ModelState *st, long long steps, char *msg, size_t len);

/* NULL when a step of several samples with the inputs held is what the model means (a sampled plant), else the
   note the glue logs once per instance and answers with a warning (the regulator: another controller). */
SWREG_INTERNAL const char *model_multi_sample_note(void);

#endif
