/*
 * fmi2_glue.c: the FMI 2.0 Co-Simulation functions shared by swreg's native FMUs (swreg, MIT licence).
 *
 * One model file (plant.c, regulator.c or switching.c) supplies the equations through swreg_model.h;
 * this file supplies the FMI state machine, value access, faults, FMU state and serialization.
 * No global mutable state: every instance carries its own data, so many instances live in one process.
 *
 * Faults never crash the host.  Each is logged through the logger callback and answered with:
 *   fmi2Discard  a step that is not a positive multiple of Ts, a sigma outside the modes, a non-finite
 *                input (the step is refused, the state unchanged, the instance usable);
 *   fmi2Error    a call in the wrong state (doStep before initialization or after terminate, ...),
 *                a set of a variable that is not settable in the current state, an unknown value
 *                reference, a non-finite initial state, an invalid sigma_when_unset, a bad FMU state.
 * fmi2Fatal is never returned.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "swreg_model.h"
#include "swreg_glue.h"

#define SWREG_STATE_MAGIC 0x47455253u /* "SREG" */

typedef enum { PH_INSTANTIATED, PH_INITIALIZATION, PH_STEP, PH_TERMINATED } Phase;

typedef struct {
    ModelState st;
    Phase phase;
    double t0;
} Snapshot;

typedef struct {
    Snapshot d;
    int dirty; /* outputs must be recomputed */
    int logging_on;
    char *name;
    fmi2CallbackFunctions cb;
    char msg[512];
} Instance;


/* ---------------------------------------------------------------------------------------------- */

static void logmsg(Instance *in, fmi2Status status, const char *category, const char *fmt, ...) {
    char text[768], safe[1600];
    va_list ap;
    if (!in || !in->cb.logger) return;
    if (status == fmi2OK && !in->logging_on) return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    /* the logger takes a printf format: escape every '%' of the text */
    size_t o = 0;
    for (size_t i = 0; text[i] && o + 2 < sizeof safe; i++) {
        if (text[i] == '%') safe[o++] = '%';
        safe[o++] = text[i];
    }
    safe[o] = 0;
    in->cb.logger(in->cb.componentEnvironment, in->name, status, category, safe);
}

static fmi2Status fail(Instance *in, const char *text) {
    logmsg(in, fmi2Error, "logStatusError", "%s", text);
    return fmi2Error;
}

static const char *phase_name(Phase p) {
    switch (p) {
    case PH_INSTANTIATED: return "instantiated";
    case PH_INITIALIZATION: return "initialization mode";
    case PH_STEP: return "step mode (slave initialized)";
    default: return "terminated";
    }
}

static fmi2Status wrong_state(Instance *in, const char *function) {
    logmsg(in, fmi2Error, "logStatusError", "%s is not allowed in the state %s", function, phase_name(in->d.phase));
    return fmi2Error;
}

static void refresh(Instance *in) {
    if (in->dirty) {
        model_outputs(&in->d.st);
        in->dirty = 0;
    }
}

static void set_starts(Instance *in) {
    for (int vr = 0; vr < N_VARS; vr++) in->d.st.v[vr] = swreg_variables[vr].start;
    model_initialize(&in->d.st);
    in->dirty = 1;
}

#define INSTANCE(c, fn)                                                                                          \
    Instance *in = (Instance *)(c);                                                                              \
    if (!in) return fmi2Error;                                                                                   \
    (void)(fn)

/* ---------------------------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    INSTANCE(c, "fmi2SetDebugLogging");
    (void)nCategories;
    (void)categories;
    in->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    Instance probe;
    memset(&probe, 0, sizeof probe);
    probe.cb = *functions;
    probe.name = (char *)(instanceName ? instanceName : "?");
    if (!instanceName || !instanceName[0]) {
        logmsg(&probe, fmi2Error, "logStatusError", "fmi2Instantiate: the instance name is empty");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        logmsg(&probe, fmi2Error, "logStatusError", "fmi2Instantiate: this FMU supports Co-Simulation only");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        logmsg(&probe, fmi2Error, "logStatusError", "fmi2Instantiate: GUID %s does not match this FMU (%s)",
               fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    Instance *in = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    if (!in) {
        logmsg(&probe, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory");
        return NULL;
    }
    memset(in, 0, sizeof *in);
    in->cb = *functions;
    size_t len = strlen(instanceName) + 1;
    in->name = (char *)functions->allocateMemory(len, 1);
    if (!in->name) {
        functions->freeMemory(in);
        logmsg(&probe, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory");
        return NULL;
    }
    memcpy(in->name, instanceName, len);
    in->logging_on = loggingOn ? 1 : 0;
    in->d.phase = PH_INSTANTIATED;
    set_starts(in);
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in) return;
    fmi2CallbackFreeMemory release = in->cb.freeMemory;
    release(in->name);
    release(in);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    INSTANCE(c, "fmi2SetupExperiment");
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (in->d.phase != PH_INSTANTIATED) return wrong_state(in, "fmi2SetupExperiment");
    if (!isfinite(startTime)) return fail(in, "fmi2SetupExperiment: the start time is not finite");
    in->d.t0 = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    INSTANCE(c, "fmi2EnterInitializationMode");
    if (in->d.phase != PH_INSTANTIATED) return wrong_state(in, "fmi2EnterInitializationMode");
    in->d.phase = PH_INITIALIZATION;
    model_initialize(&in->d.st);
    in->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    INSTANCE(c, "fmi2ExitInitializationMode");
    if (in->d.phase != PH_INITIALIZATION) return wrong_state(in, "fmi2ExitInitializationMode");
    model_initialize(&in->d.st);
    in->d.phase = PH_STEP;
    in->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    INSTANCE(c, "fmi2Terminate");
    if (in->d.phase != PH_STEP) return wrong_state(in, "fmi2Terminate");
    in->d.phase = PH_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    INSTANCE(c, "fmi2Reset");
    in->d.phase = PH_INSTANTIATED;
    in->d.t0 = 0.0;
    set_starts(in);
    return fmi2OK;
}

/* --- values ----------------------------------------------------------------------------------- */

static fmi2Status check_vr(Instance *in, const char *fn, fmi2ValueReference vr, SwregType type) {
    if (vr >= (fmi2ValueReference)N_VARS || swreg_variables[vr].type != type) {
        logmsg(in, fmi2Error, "logStatusError", "%s: no %s variable has the value reference %u", fn,
               type == SWREG_REAL ? "Real" : "Integer", (unsigned)vr);
        return fmi2Error;
    }
    return fmi2OK;
}

static fmi2Status get_values(Instance *in, const char *fn, const fmi2ValueReference vr[], size_t nvr,
                             SwregType type, fmi2Real *reals, fmi2Integer *ints) {
    if (nvr == 0) return fmi2OK;
    if (!vr || (!reals && !ints)) { logmsg(in, fmi2Error, "logStatusError", "%s: null argument", fn); return fmi2Error; }
    if (in->d.phase == PH_INSTANTIATED) return wrong_state(in, fn);
    refresh(in);
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(in, fn, vr[k], type) != fmi2OK) return fmi2Error;
        double value = in->d.st.v[vr[k]];
        if (reals) reals[k] = value;
        else ints[k] = (fmi2Integer)value;
    }
    return fmi2OK;
}

static fmi2Status set_values(Instance *in, const char *fn, const fmi2ValueReference vr[], size_t nvr,
                             SwregType type, const fmi2Real *reals, const fmi2Integer *ints) {
    if (nvr == 0) return fmi2OK;
    if (!vr || (!reals && !ints)) { logmsg(in, fmi2Error, "logStatusError", "%s: null argument", fn); return fmi2Error; }
    if (in->d.phase == PH_TERMINATED) return wrong_state(in, fn);
    /* validate everything first: a refused call changes nothing */
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(in, fn, vr[k], type) != fmi2OK) return fmi2Error;
        double value = reals ? reals[k] : (double)ints[k];
        if (swreg_set_refusal(&in->d.st, (int)vr[k], value, in->d.phase == PH_STEP, "fmi2ExitInitializationMode",
                              in->msg, sizeof in->msg)) {
            logmsg(in, fmi2Error, "logStatusError", "%s: %s", fn, in->msg);
            return fmi2Error;
        }
    }
    int parameters = 0;
    for (size_t k = 0; k < nvr; k++) {
        in->d.st.v[vr[k]] = reals ? reals[k] : (double)ints[k];
        parameters |= swreg_variables[vr[k]].causality == SWREG_PARAMETER;
    }
    if (parameters) model_initialize(&in->d.st); /* parameters set before initialization define the start */
    in->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    INSTANCE(c, "fmi2GetReal");
    return get_values(in, "fmi2GetReal", vr, nvr, SWREG_REAL, value, NULL);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    INSTANCE(c, "fmi2GetInteger");
    return get_values(in, "fmi2GetInteger", vr, nvr, SWREG_INTEGER, NULL, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    INSTANCE(c, "fmi2SetReal");
    return set_values(in, "fmi2SetReal", vr, nvr, SWREG_REAL, value, NULL);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    INSTANCE(c, "fmi2SetInteger");
    return set_values(in, "fmi2SetInteger", vr, nvr, SWREG_INTEGER, NULL, value);
}

static fmi2Status no_such_type(Instance *in, const char *fn, size_t nvr, const char *type) {
    if (nvr == 0) return fmi2OK;
    logmsg(in, fmi2Error, "logStatusError", "%s: this FMU has no %s variables", fn, type);
    return fmi2Error;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    INSTANCE(c, "fmi2GetBoolean");
    (void)vr;
    (void)value;
    return no_such_type(in, "fmi2GetBoolean", nvr, "Boolean");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    INSTANCE(c, "fmi2GetString");
    (void)vr;
    (void)value;
    return no_such_type(in, "fmi2GetString", nvr, "String");
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    INSTANCE(c, "fmi2SetBoolean");
    (void)vr;
    (void)value;
    return no_such_type(in, "fmi2SetBoolean", nvr, "Boolean");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    INSTANCE(c, "fmi2SetString");
    (void)vr;
    (void)value;
    return no_such_type(in, "fmi2SetString", nvr, "String");
}

/* --- FMU state -------------------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    INSTANCE(c, "fmi2GetFMUstate");
    if (!FMUstate) return fail(in, "fmi2GetFMUstate: null argument");
    Snapshot *s = (Snapshot *)*FMUstate;
    if (!s) {
        s = (Snapshot *)in->cb.allocateMemory(1, sizeof(Snapshot));
        if (!s) return fail(in, "fmi2GetFMUstate: out of memory");
    }
    *s = in->d;
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    INSTANCE(c, "fmi2SetFMUstate");
    if (!FMUstate) return fail(in, "fmi2SetFMUstate: null FMU state");
    in->d = *(Snapshot *)FMUstate;
    in->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    INSTANCE(c, "fmi2FreeFMUstate");
    if (!FMUstate || !*FMUstate) return fmi2OK;
    in->cb.freeMemory(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    INSTANCE(c, "fmi2SerializedFMUstateSize");
    (void)FMUstate;
    if (!size) return fail(in, "fmi2SerializedFMUstateSize: null argument");
    *size = sizeof(SwregStateHeader) + sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    INSTANCE(c, "fmi2SerializeFMUstate");
    if (!FMUstate || !serializedState) return fail(in, "fmi2SerializeFMUstate: null argument");
    if (size < sizeof(SwregStateHeader) + sizeof(Snapshot))
        return fail(in, "fmi2SerializeFMUstate: the buffer is smaller than fmi2SerializedFMUstateSize");
    swreg_serialize(SWREG_STATE_MAGIC, FMUstate, sizeof(Snapshot), (unsigned char *)serializedState);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    INSTANCE(c, "fmi2DeSerializeFMUstate");
    Snapshot tmp;
    if (!serializedState || !FMUstate) return fail(in, "fmi2DeSerializeFMUstate: null argument");
    if (swreg_deserialize(SWREG_STATE_MAGIC, (const unsigned char *)serializedState, size, &tmp, sizeof tmp, in->msg,
                          sizeof in->msg)) {
        logmsg(in, fmi2Error, "logStatusError", "fmi2DeSerializeFMUstate: %s", in->msg);
        return fmi2Error;
    }
    if (tmp.phase < PH_INSTANTIATED || tmp.phase > PH_TERMINATED)
        return fail(in, "fmi2DeSerializeFMUstate: the serialized state is corrupt");
    Snapshot *s = (Snapshot *)in->cb.allocateMemory(1, sizeof(Snapshot));
    if (!s) return fail(in, "fmi2DeSerializeFMUstate: out of memory");
    *s = tmp;
    *FMUstate = s;
    return fmi2OK;
}

/* --- not provided (capability flags say so) ---------------------------------------------------- */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    INSTANCE(c, "fmi2GetDirectionalDerivative");
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return fail(in, "fmi2GetDirectionalDerivative is not provided (providesDirectionalDerivative=false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    INSTANCE(c, "fmi2SetRealInputDerivatives");
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fail(in, "fmi2SetRealInputDerivatives is not provided (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    INSTANCE(c, "fmi2GetRealOutputDerivatives");
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fail(in, "fmi2GetRealOutputDerivatives is not provided (maxOutputDerivativeOrder=0)");
}

/* --- stepping --------------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    INSTANCE(c, "fmi2DoStep");
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)currentCommunicationPoint;
    if (in->d.phase != PH_STEP) {
        logmsg(in, fmi2Error, "logStatusError", "fmi2DoStep is not allowed in the state %s%s",
               phase_name(in->d.phase),
               in->d.phase == PH_TERMINATED ? " (after fmi2Terminate)" : " (call fmi2ExitInitializationMode first)");
        return fmi2Error;
    }
    long long steps;
    if (swreg_step_count(communicationStepSize, &steps, in->msg, sizeof in->msg)) {
        logmsg(in, fmi2Discard, "logStatusDiscard", "%s", in->msg);
        return fmi2Discard;
    }
    if (model_step(&in->d.st, steps, in->msg, sizeof in->msg)) {
        logmsg(in, fmi2Discard, "logStatusDiscard", "%s", in->msg);
        return fmi2Discard;
    }
    in->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    INSTANCE(c, "fmi2CancelStep");
    return fail(in, "fmi2CancelStep: no asynchronous step is running (canRunAsynchronuously=false)");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    INSTANCE(c, "fmi2GetStatus");
    (void)s;
    (void)value;
    logmsg(in, fmi2Discard, "logStatusDiscard", "fmi2GetStatus: no asynchronous step is pending");
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    INSTANCE(c, "fmi2GetRealStatus");
    if (!value) return fail(in, "fmi2GetRealStatus: null argument");
    if (s == fmi2LastSuccessfulTime) {
        *value = in->d.t0 + (double)in->d.st.samples * SWREG_TS;
        return fmi2OK;
    }
    logmsg(in, fmi2Discard, "logStatusDiscard", "fmi2GetRealStatus: status kind %d is not available", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    INSTANCE(c, "fmi2GetIntegerStatus");
    (void)value;
    logmsg(in, fmi2Discard, "logStatusDiscard", "fmi2GetIntegerStatus: status kind %d is not available", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    INSTANCE(c, "fmi2GetBooleanStatus");
    if (!value) return fail(in, "fmi2GetBooleanStatus: null argument");
    if (s == fmi2Terminated) {
        *value = fmi2False; /* the FMU never asks to end the simulation */
        return fmi2OK;
    }
    logmsg(in, fmi2Discard, "logStatusDiscard", "fmi2GetBooleanStatus: status kind %d is not available", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    INSTANCE(c, "fmi2GetStringStatus");
    (void)value;
    logmsg(in, fmi2Discard, "logStatusDiscard", "fmi2GetStringStatus: status kind %d is not available", (int)s);
    return fmi2Discard;
}
