/*
 * fmi2_glue.c: the FMI 2.0 Co-Simulation adapter of swreg's native FMUs (swreg, MIT licence).
 *
 * One model file (plant.c, regulator.c or switching.c) supplies the equations through swreg_model.h; the
 * instance core (swreg_instance.c) supplies values, steps and FMU states; this file supplies the FMI 2.0
 * signatures, the FMI 2.0 state machine and the logger.  No global mutable state.
 *
 * Faults never crash the host.  Each is logged through the logger callback and answered with:
 *   fmi2Warning  a get of outputs while no mode is in force (they read 0); a regulator step of k >= 2 samples
 *                (the note is logged once per instance: another controller than the certified one);
 *   fmi2Error    a step that cannot be carried out at all (FMI 2.0.5, fmi2DoStep): a size that does not end on
 *                the sample grid, NaN, inf, <= 0, more than 10^7 samples, a start that is not the FMU's time, no
 *                mode in force, a non-finite input; a call in the wrong state, a set of a variable that is not
 *                settable now or out of its range, an unknown value reference, a bad FMU state (size, magic,
 *                GUID, checksum, or any field that a set or the initialization would refuse).  A refused call
 *                changes nothing and the instance stays usable.
 * fmi2Discard is returned only by the status queries that have nothing to report; fmi2Fatal never.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "swreg_model.h"
#include "swreg_instance.h"

#define SWREG_STATE_MAGIC 0x47455253u /* "SREG" */

typedef enum { PH_INSTANTIATED, PH_INITIALIZATION, PH_STEP, PH_TERMINATED, N_PHASES } Phase;

typedef struct {
    SwregCore core;
    int logging_on;
    char *name;
    fmi2CallbackFunctions cb;
} Instance;

/* ---------------------------------------------------------------------------------------------- */

static const char *category_of(fmi2Status status) {
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    default: return "logStatusError";
    }
}

/* The core's logger: the FMI 2.0 logger takes a printf format, so every '%' of the text is escaped. */
static void emit(void *owner, SwregStatus status, const char *text) {
    Instance *in = (Instance *)owner;
    char safe[1600];
    if (!in || !in->cb.logger) return;
    if (status == SWREG_OK && !in->logging_on) return;
    size_t o = 0;
    for (size_t i = 0; text[i] && o + 2 < sizeof safe; i++) {
        if (text[i] == '%') safe[o++] = '%';
        safe[o++] = text[i];
    }
    safe[o] = 0;
    in->cb.logger(in->cb.componentEnvironment, in->name, (fmi2Status)status, category_of((fmi2Status)status), safe);
}

static void *alloc(void *owner, size_t size) { return ((Instance *)owner)->cb.allocateMemory(1, size); }
static void release(void *owner, void *p) { ((Instance *)owner)->cb.freeMemory(p); }

static const SwregAdapter adapter = {N_PHASES, 0, -1, "Real", "Integer", emit, alloc, release};

static fmi2Status fail(Instance *in, const char *text) {
    return (fmi2Status)swreg_log(&in->core, SWREG_ERROR, "%s", text);
}

static const char *phase_name(int p) {
    switch (p) {
    case PH_INSTANTIATED: return "instantiated";
    case PH_INITIALIZATION: return "initialization mode";
    case PH_STEP: return "step mode (slave initialized)";
    default: return "terminated";
    }
}

static fmi2Status wrong_state(Instance *in, const char *function) {
    return (fmi2Status)swreg_log(&in->core, SWREG_ERROR, "%s is not allowed in the state %s", function,
                                 phase_name(in->core.d.phase));
}

#define INSTANCE(c)                                                                                              \
    Instance *in = (Instance *)(c);                                                                              \
    if (!in) return fmi2Error

#define PHASE (in->core.d.phase)

/* ---------------------------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    INSTANCE(c);
    SWREG_UNUSED(nCategories, categories);
    in->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

static void log_probe(const char *name, const fmi2CallbackFunctions *functions, const char *text) {
    Instance probe;
    memset(&probe, 0, sizeof probe);
    probe.cb = *functions;
    probe.name = (char *)name;
    emit(&probe, SWREG_ERROR, text);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    const char *name = instanceName ? instanceName : "?";
    char text[256];
    SWREG_UNUSED(fmuResourceLocation, visible);
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    if (!instanceName || !instanceName[0]) {
        log_probe(name, functions, "fmi2Instantiate: the instance name is empty");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        log_probe(name, functions, "fmi2Instantiate: this FMU supports Co-Simulation only");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        snprintf(text, sizeof text, "fmi2Instantiate: GUID %s does not match this FMU (%s)",
                 fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        log_probe(name, functions, text);
        return NULL;
    }
    Instance *in = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    size_t len = strlen(instanceName) + 1;
    char *copy = in ? (char *)functions->allocateMemory(len, 1) : NULL;
    if (!copy) {
        if (in) functions->freeMemory(in);
        log_probe(name, functions, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memset(in, 0, sizeof *in);
    in->cb = *functions;
    in->name = copy;
    memcpy(in->name, instanceName, len);
    in->logging_on = loggingOn ? 1 : 0;
    swreg_core_init(&in->core, &adapter, in);
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in) return;
    fmi2CallbackFreeMemory free_memory = in->cb.freeMemory;
    free_memory(in->name);
    free_memory(in);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    INSTANCE(c);
    SWREG_UNUSED(toleranceDefined, tolerance, stopTimeDefined, stopTime);
    if (PHASE != PH_INSTANTIATED) return wrong_state(in, "fmi2SetupExperiment");
    if (!isfinite(startTime)) return fail(in, "fmi2SetupExperiment: the start time is not finite");
    in->core.d.t0 = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    INSTANCE(c);
    if (PHASE != PH_INSTANTIATED) return wrong_state(in, "fmi2EnterInitializationMode");
    PHASE = PH_INITIALIZATION;
    swreg_initialize(&in->core);
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    INSTANCE(c);
    if (PHASE != PH_INITIALIZATION) return wrong_state(in, "fmi2ExitInitializationMode");
    swreg_initialize(&in->core);
    PHASE = PH_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    INSTANCE(c);
    if (PHASE != PH_STEP) return wrong_state(in, "fmi2Terminate");
    PHASE = PH_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    INSTANCE(c);
    swreg_reset(&in->core);
    return fmi2OK;
}

/* --- values ----------------------------------------------------------------------------------- */

static fmi2Status get_values(Instance *in, const char *fn, const fmi2ValueReference vr[], size_t nvr,
                             SwregType type, fmi2Real *reals, fmi2Integer *ints) {
    if (nvr > 0 && PHASE == PH_INSTANTIATED) return wrong_state(in, fn);
    return (fmi2Status)swreg_get(&in->core, fn, vr, nvr, type, reals, ints);
}

static fmi2Status set_values(Instance *in, const char *fn, const fmi2ValueReference vr[], size_t nvr,
                             SwregType type, const fmi2Real *reals, const fmi2Integer *ints) {
    if (nvr > 0 && PHASE == PH_TERMINATED) return wrong_state(in, fn);
    return (fmi2Status)swreg_set(&in->core, fn, vr, nvr, type, reals, ints, PHASE == PH_STEP,
                                 "fmi2ExitInitializationMode");
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    INSTANCE(c);
    return get_values(in, "fmi2GetReal", vr, nvr, SWREG_REAL, value, NULL);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    INSTANCE(c);
    return get_values(in, "fmi2GetInteger", vr, nvr, SWREG_INTEGER, NULL, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    INSTANCE(c);
    return set_values(in, "fmi2SetReal", vr, nvr, SWREG_REAL, value, NULL);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    INSTANCE(c);
    return set_values(in, "fmi2SetInteger", vr, nvr, SWREG_INTEGER, NULL, value);
}

static fmi2Status no_such_type(Instance *in, const char *fn, size_t nvr, const char *type) {
    if (nvr == 0) return fmi2OK;
    return (fmi2Status)swreg_log(&in->core, SWREG_ERROR, "%s: this FMU has no %s variables", fn, type);
}

#define NO_TYPE(fn, ctype, tname)                                                                                \
    fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, ctype value[]) {                  \
        INSTANCE(c);                                                                                             \
        SWREG_UNUSED(vr, value);                                                                                 \
        return no_such_type(in, #fn, nvr, tname);                                                                \
    }

NO_TYPE(fmi2GetBoolean, fmi2Boolean, "Boolean")
NO_TYPE(fmi2GetString, fmi2String, "String")
NO_TYPE(fmi2SetBoolean, const fmi2Boolean, "Boolean")
NO_TYPE(fmi2SetString, const fmi2String, "String")

/* --- FMU state -------------------------------------------------------------------------------- */

#define CORE(call) return (fmi2Status)(call)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    INSTANCE(c);
    CORE(swreg_get_state(&in->core, "fmi2GetFMUstate", FMUstate));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    INSTANCE(c);
    CORE(swreg_restore(&in->core, "fmi2SetFMUstate", FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    INSTANCE(c);
    CORE(swreg_free_state(&in->core, FMUstate));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    INSTANCE(c);
    (void)FMUstate;
    CORE(swreg_serialized_size(&in->core, "fmi2SerializedFMUstateSize", size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    INSTANCE(c);
    CORE(swreg_serialize(&in->core, "fmi2SerializeFMUstate", SWREG_STATE_MAGIC, FMUstate,
                         (unsigned char *)serializedState, size));
}

/* FMI 2.0 gives *FMUstate as an output only: a new state is always allocated */
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    INSTANCE(c);
    CORE(swreg_deserialize(&in->core, "fmi2DeSerializeFMUstate", SWREG_STATE_MAGIC,
                           (const unsigned char *)serializedState, size, FMUstate, 0));
}

/* --- not provided (capability flags say so) ---------------------------------------------------- */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    INSTANCE(c);
    SWREG_UNUSED(vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown, dvUnknown);
    return fail(in, "fmi2GetDirectionalDerivative is not provided (providesDirectionalDerivative=false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    INSTANCE(c);
    SWREG_UNUSED(vr, nvr, order, value);
    return fail(in, "fmi2SetRealInputDerivatives is not provided (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    INSTANCE(c);
    SWREG_UNUSED(vr, nvr, order, value);
    return fail(in, "fmi2GetRealOutputDerivatives is not provided (maxOutputDerivativeOrder=0)");
}

/* --- stepping --------------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    INSTANCE(c);
    int published;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (PHASE != PH_STEP)
        return (fmi2Status)swreg_log(&in->core, SWREG_ERROR, "fmi2DoStep is not allowed in the state %s%s",
                                     phase_name(PHASE), PHASE == PH_TERMINATED ? " (after fmi2Terminate)"
                                                        : " (call fmi2ExitInitializationMode first)");
    return (fmi2Status)swreg_do_step(&in->core, "fmi2DoStep", currentCommunicationPoint, communicationStepSize,
                                     &published, NULL);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    INSTANCE(c);
    return fail(in, "fmi2CancelStep: no asynchronous step is running (canRunAsynchronuously=false)");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    INSTANCE(c);
    SWREG_UNUSED(s, value);
    swreg_log(&in->core, SWREG_DISCARD, "fmi2GetStatus: no asynchronous step is pending");
    return fmi2Discard;
}

/* A status kind this FMU has nothing to report for: fmi2Discard. */
static fmi2Status no_status(Instance *in, const char *fn, fmi2StatusKind s) {
    swreg_log(&in->core, SWREG_DISCARD, "%s: status kind %d is not available", fn, (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    INSTANCE(c);
    if (!value) return fail(in, "fmi2GetRealStatus: null argument");
    if (s != fmi2LastSuccessfulTime) return no_status(in, "fmi2GetRealStatus", s);
    *value = swreg_time(&in->core);
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    INSTANCE(c);
    (void)value;
    return no_status(in, "fmi2GetIntegerStatus", s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    INSTANCE(c);
    if (!value) return fail(in, "fmi2GetBooleanStatus: null argument");
    if (s != fmi2Terminated) return no_status(in, "fmi2GetBooleanStatus", s);
    *value = fmi2False; /* the FMU never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    INSTANCE(c);
    (void)value;
    return no_status(in, "fmi2GetStringStatus", s);
}
