/*
 * swreg_instance.h: the instance core of swreg's native FMUs, written once for FMI 2.0 and FMI 3.0
 * (swreg, MIT licence).  Include after swreg_model.h.
 *
 * The core owns what does not depend on the FMI version: the value store and its access rules, the dirty
 * flag of the outputs, the step (samples counted on the sample grid, its checks and its bound), the start
 * values, and the FMU state with its serialized form and its validation.  fmi2_glue.c and fmi3_glue.c are
 * thin adapters: the FMI signatures, their state machines (the phase is an int the core stores and range-
 * checks, never interprets), Event Mode, and the logger.  The core reports every fault through the
 * adapter's SwregLogger and answers with a SwregStatus, whose values are those of fmi2Status and fmi3Status.
 * No global mutable state: everything lives in the instance.
 */
#ifndef SWREG_INSTANCE_H
#define SWREG_INSTANCE_H

#include <stddef.h>

#include "swreg_model.h"

typedef enum { SWREG_OK = 0, SWREG_WARNING = 1, SWREG_DISCARD = 2, SWREG_ERROR = 3 } SwregStatus;

/* The work of one doStep is bounded: at most this many samples (refused beyond, with a log line). */
#define SWREG_MAX_STEP_SAMPLES 10000000LL
/* The sample counter never exceeds 2^52: t0 + k Ts stays exact in k, and k + steps cannot overflow. */
#define SWREG_MAX_SAMPLES 4503599627370496LL
/* Relative tolerance of "on the sample grid", in samples. */
#define SWREG_GRID_TOL 1e-9

/* SWREG_UNUSED(a, b, ...): the adapter's functions that the FMU does not provide take arguments they never read;
   passing them to this empty function says so in one line (-Wunused-parameter) and compiles to nothing. */
static inline void swreg_unused(int none, ...) { (void)none; }
#define SWREG_UNUSED(...) swreg_unused(0, __VA_ARGS__)

typedef void (*SwregLogger)(void *owner, SwregStatus status, const char *text);
/* The adapter's memory functions (FMI 2.0: the importer's callbacks; FMI 3.0: malloc and free). */
typedef void *(*SwregAlloc)(void *owner, size_t size);
typedef void (*SwregFree)(void *owner, void *p);

/* What an FMU state holds: everything get/set/serialize must restore. */
typedef struct {
    ModelState st;
    int phase;          /* the adapter's state-machine phase, 0 .. n_phases - 1 */
    double t0;          /* start time */
    int stop_defined;   /* the importer gave a stop time */
    double stop;
    int pending;        /* discrete outputs changed in Step Mode; they are published in the next Event Mode */
    double held[N_VARS]; /* the published values of the discrete outputs (hold_discrete only) */
} SwregSnapshot;

typedef struct {
    SwregSnapshot d;
    int dirty;               /* outputs must be recomputed */
    int output_fault;        /* the outputs were computed without a mode (they read 0): note says why */
    int warned_multi_sample; /* the multi-sample note was logged (once per instance) */
    int hold_discrete;       /* Integer outputs change only when published (FMI 3.0 with eventModeUsed) */
    int n_phases;
    int time_vr;             /* value reference of the independent variable time, or -1 */
    unsigned vr_offset;      /* value reference of the first model variable */
    const char *type_name[2]; /* "Real"/"Integer" or "Float64"/"Int32" */
    SwregLogger log;
    SwregAlloc alloc;
    SwregFree release;
    void *owner;
    char note[256];
    char msg[512];
} SwregCore;

/* What an adapter gives its core: its conventions and its callbacks. */
typedef struct {
    int n_phases;
    unsigned vr_offset;
    int time_vr;
    const char *real_name, *integer_name;
    SwregLogger log;
    SwregAlloc alloc;
    SwregFree release;
} SwregAdapter;

/* Set up a core (zeroed first) for `owner` with the adapter's conventions, then the start values. */
SWREG_INTERNAL void swreg_core_init(SwregCore *c, const SwregAdapter *a, void *owner);

/* Every variable back to its start value, the internal state from the parameters, counters to 0; phase 0. */
SWREG_INTERNAL void swreg_reset(SwregCore *c);

/* Log `status` with a printf-formatted text through the adapter's logger. */
SWREG_INTERNAL SwregStatus swreg_log(SwregCore *c, SwregStatus status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* The internal state from the parameters, the sample counter to 0 (Enter/Exit Initialization Mode). */
SWREG_INTERNAL void swreg_initialize(SwregCore *c);

/* The FMU's time t0 + samples Ts. */
SWREG_INTERNAL double swreg_time(const SwregCore *c);

/* fmiGet of `n` value references of `type` into reals (Real) or ints (Integer). */
SWREG_INTERNAL SwregStatus swreg_get(SwregCore *c, const char *fn, const unsigned vr[], size_t n, SwregType type,
                                     double *reals, int *ints);

/* fmiSet of `n` value references; `initialized` false while fixed parameters may still be set.  A refused call
   changes nothing. */
SWREG_INTERNAL SwregStatus swreg_set(SwregCore *c, const char *fn, const unsigned vr[], size_t n, SwregType type,
                                     const double *reals, const int *ints, int initialized, const char *exit_init);

/* fmiDoStep from `t` over `h` (the phase is checked by the adapter).  *published is set to 0 when discrete
   outputs changed and wait for the next Event Mode (hold_discrete), else 1.  *reached (when not NULL) is the
   FMU's time after the call: t + h after a step that may end between samples, else t0 + samples Ts. */
SWREG_INTERNAL SwregStatus swreg_do_step(SwregCore *c, const char *fn, double t, double h, int *published,
                                         double *reached);

/* Publish the discrete outputs (FMI 3.0 fmi3UpdateDiscreteStates). */
SWREG_INTERNAL void swreg_publish(SwregCore *c);

/* FMU state: validate a snapshot as a set would; restore one (validated; refused snapshots change nothing). */
SWREG_INTERNAL SwregStatus swreg_check_snapshot(SwregCore *c, const char *fn, const SwregSnapshot *s);
SWREG_INTERNAL SwregStatus swreg_restore(SwregCore *c, const char *fn, const void *state);

/* fmiGetFMUstate (into *state, allocated when NULL) and fmiFreeFMUstate. */
SWREG_INTERNAL SwregStatus swreg_get_state(SwregCore *c, const char *fn, void **state);
SWREG_INTERNAL SwregStatus swreg_free_state(SwregCore *c, void **state);

/* Serialized FMU state: header (magic, size, GUID, checksum of the payload) and the snapshot.  Deserialize
   validates everything and writes a new state into *state (reusing *state when `reuse` and it is not NULL). */
SWREG_INTERNAL SwregStatus swreg_serialized_size(SwregCore *c, const char *fn, size_t *size);
SWREG_INTERNAL SwregStatus swreg_serialize(SwregCore *c, const char *fn, unsigned magic, const void *state,
                                           unsigned char *out, size_t size);
SWREG_INTERNAL SwregStatus swreg_deserialize(SwregCore *c, const char *fn, unsigned magic, const unsigned char *in,
                                             size_t size, void **state, int reuse);

#endif
