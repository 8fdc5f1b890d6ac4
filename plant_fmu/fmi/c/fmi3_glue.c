/*
 * fmi3_glue.c: the FMI 3.0 Co-Simulation functions shared by swreg's native FMUs (swreg, MIT licence).
 *
 * The counterpart of fmi2_glue.c: one model file (plant.c, regulator.c or switching.c) supplies the
 * equations through swreg_model.h; this file supplies the FMI 3.0 state machine (Instantiated,
 * Initialization Mode, Event Mode, Step Mode, Terminated), value access, faults, FMU state and
 * serialization.  No global mutable state: every instance carries its own data.
 *
 * Semantics (hasEventMode = true, no Clocks):
 *   - value references are the variables' 1-based positions in ModelVariables: time is 1, the model's
 *     variable of index k is k + 2;
 *   - the Float64 outputs are declared continuous (FMI 3.0.2 lets them change in Step Mode); they are
 *     computed on read from the internal state at the current sample and the inputs as they are now;
 *   - the Int32 outputs (the switching FMU's sigma) are discrete: with eventModeUsed, a value that the
 *     step changed stays held, fmi3DoStep answers eventHandlingNeeded = true, and the new value is
 *     published by fmi3UpdateDiscreteStates in Event Mode (FMI 3.0.2, variability = discrete: "If Event
 *     Mode is used, the value of the variable may only change in Event Mode");
 *   - fmi3DoStep of h advances the samples from the FMU's time to t + h rounded to the sample grid, with
 *     the inputs held (as in FMI 2.0); it never returns early.  With the parameter steps_between_samples = 1
 *     a step may end between samples: it advances the samples of the grid points in (t, t + h], and a
 *     discrete output that changed is still published in the next Event Mode (eventHandlingNeeded = true
 *     at the step's end, up to one step after its sample instant).
 *
 * Faults never crash the host.  Each is logged through logMessage (when logging is on, as FMI 3.0
 * requires) and answered as the FMI 2.0 adapter answers it: fmi3Warning for outputs read with no mode in
 * force and for a regulator step of k >= 2 samples; fmi3Error for a step that cannot be carried out (an
 * illegal argument, FMI 3.0.2 section 2.2.3: "When detecting illegal arguments ... the FMU must return
 * fmi3Error"), a step past the stop time, a call in the wrong state, a refused set, an unknown value
 * reference, a wrong number of values, a bad FMU state, a function this FMU does not provide.  A refused
 * call changes nothing and the instance stays usable.  fmi3Fatal is never returned.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "swreg_model.h"
#include "swreg_instance.h"

#define SWREG_STATE_MAGIC 0x33524753u /* "SGR3" */
#define VR_TIME 1u   /* the independent variable, first in ModelVariables */
#define VR_OFFSET 2u /* the value reference of the model's variable of index 0 */

typedef enum { PH_INSTANTIATED, PH_INITIALIZATION, PH_EVENT, PH_STEP, PH_TERMINATED, N_PHASES } Phase;

enum { CAT_WARNING = 1, CAT_DISCARD = 2, CAT_ERROR = 4, CAT_ALL = 7 };

typedef struct {
    SwregCore core;
    int categories; /* enabled log categories (CAT_*) */
    int event_mode_used;
    char *name;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Instance;

#define PHASE (in->core.d.phase)

/* ---------------------------------------------------------------------------------------------- */

static const char *category_of(fmi3Status status, int *bit) {
    switch (status) {
    case fmi3Warning: *bit = CAT_WARNING; return "logStatusWarning";
    case fmi3Discard: *bit = CAT_DISCARD; return "logStatusDiscard";
    default: *bit = CAT_ERROR; return "logStatusError";
    }
}

/* The core's logger: only enabled categories are logged (FMI 3.0); '#' escapes value references in FMI 3.0
   messages, so a literal '#' is written "##". */
static void emit(void *owner, SwregStatus status, const char *text) {
    Instance *in = (Instance *)owner;
    char safe[1600];
    int bit;
    if (!in || !in->log) return;
    const char *category = category_of((fmi3Status)status, &bit);
    if (!(in->categories & bit)) return;
    size_t o = 0;
    for (size_t i = 0; text[i] && o + 2 < sizeof safe; i++) {
        if (text[i] == '#') safe[o++] = '#';
        safe[o++] = text[i];
    }
    safe[o] = 0;
    in->log(in->env, (fmi3Status)status, category, safe);
}

#define logmsg(in, status, ...) ((fmi3Status)swreg_log(&(in)->core, (SwregStatus)(status), __VA_ARGS__))

static void *alloc(void *owner, size_t size) {
    (void)owner;
    return malloc(size);
}

static void release(void *owner, void *p) {
    (void)owner;
    free(p);
}

static const SwregAdapter adapter = {N_PHASES, VR_OFFSET, (int)VR_TIME, "Float64", "Int32", emit, alloc, release};

static fmi3Status fail(Instance *in, const char *text) {
    logmsg(in, fmi3Error, "%s", text);
    return fmi3Error;
}

static const char *phase_name(int p) {
    switch (p) {
    case PH_INSTANTIATED: return "Instantiated";
    case PH_INITIALIZATION: return "Initialization Mode";
    case PH_EVENT: return "Event Mode";
    case PH_STEP: return "Step Mode";
    default: return "Terminated";
    }
}

static fmi3Status wrong_state(Instance *in, const char *function) {
    logmsg(in, fmi3Error, "%s is not allowed in the state %s", function, phase_name(PHASE));
    return fmi3Error;
}

#define INSTANCE(c)                                                                                              \
    Instance *in = (Instance *)(c);                                                                              \
    if (!in) return fmi3Error

/* ---------------------------------------------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    INSTANCE(c);
    static const char *const names[] = {"logStatusWarning", "logStatusDiscard", "logStatusError"};
    if (nCategories == 0) {
        in->categories = loggingOn ? CAT_ALL : 0;
        return fmi3OK;
    }
    if (!categories) return fail(in, "fmi3SetDebugLogging: null categories");
    int mask = 0;
    for (size_t k = 0; k < nCategories; k++) {
        int bit = 0;
        for (int j = 0; j < 3; j++)
            if (categories[k] && strcmp(categories[k], names[j]) == 0) bit = 1 << j;
        if (!bit) {
            logmsg(in, fmi3Error, "fmi3SetDebugLogging: unknown log category %s",
                   categories[k] ? categories[k] : "(null)");
            return fmi3Error;
        }
        mask |= bit;
    }
    in->categories = loggingOn ? (in->categories | mask) : (in->categories & ~mask);
    return fmi3OK;
}

static void log_probe(const char *name, fmi3InstanceEnvironment env, fmi3LogMessageCallback log, fmi3Boolean on,
                      const char *text) {
    Instance probe;
    memset(&probe, 0, sizeof probe);
    probe.name = (char *)name;
    probe.env = env;
    probe.log = log;
    probe.categories = on ? CAT_ALL : 0;
    emit(&probe, SWREG_ERROR, text);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    const char *name = instanceName ? instanceName : "?";
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed; /* the FMU never returns early, whatever the importer allows */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate; /* providesIntermediateUpdate = false: the callback is never called */
    if (!instanceName || !instanceName[0]) {
        log_probe(name, instanceEnvironment, logMessage, loggingOn,
                  "fmi3InstantiateCoSimulation: the instance name is empty");
        return NULL;
    }
    if (!instantiationToken || strcmp(instantiationToken, MODEL_GUID) != 0) {
        char text[256];
        snprintf(text, sizeof text, "fmi3InstantiateCoSimulation: instantiation token %s does not match this FMU (%s)",
                 instantiationToken ? instantiationToken : "(null)", MODEL_GUID);
        log_probe(name, instanceEnvironment, logMessage, loggingOn, text);
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        log_probe(name, instanceEnvironment, logMessage, loggingOn,
                  "fmi3InstantiateCoSimulation: no variable has intermediateUpdate = true");
        return NULL;
    }
    Instance *in = (Instance *)calloc(1, sizeof(Instance));
    if (!in) {
        log_probe(name, instanceEnvironment, logMessage, loggingOn, "fmi3InstantiateCoSimulation: out of memory");
        return NULL;
    }
    size_t len = strlen(instanceName) + 1;
    in->name = (char *)malloc(len);
    if (!in->name) {
        free(in);
        log_probe(name, instanceEnvironment, logMessage, loggingOn, "fmi3InstantiateCoSimulation: out of memory");
        return NULL;
    }
    memcpy(in->name, instanceName, len);
    in->env = instanceEnvironment;
    in->log = logMessage;
    in->categories = loggingOn ? CAT_ALL : 0;
    in->event_mode_used = eventModeUsed ? 1 : 0;
    swreg_core_init(&in->core, &adapter, in);
    in->core.hold_discrete = in->event_mode_used; /* discrete outputs change in Event Mode only */
    return in;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    SWREG_UNUSED(instantiationToken, resourcePath, visible);
    log_probe(instanceName ? instanceName : "?", instanceEnvironment, logMessage, loggingOn,
              "fmi3InstantiateModelExchange: this FMU supports Co-Simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    SWREG_UNUSED(instantiationToken, resourcePath, visible, clockUpdate, lockPreemption, unlockPreemption);
    log_probe(instanceName ? instanceName : "?", instanceEnvironment, logMessage, loggingOn,
              "fmi3InstantiateScheduledExecution: this FMU supports Co-Simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) {
    Instance *in = (Instance *)c;
    if (!in) return;
    free(in->name);
    free(in);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    INSTANCE(c);
    SWREG_UNUSED(toleranceDefined, tolerance);
    if (PHASE != PH_INSTANTIATED) return wrong_state(in, "fmi3EnterInitializationMode");
    if (!isfinite(startTime)) return fail(in, "fmi3EnterInitializationMode: the start time is not finite");
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime))
        return fail(in, "fmi3EnterInitializationMode: the stop time is not a finite time after the start time");
    in->core.d.t0 = startTime;
    in->core.d.stop_defined = stopTimeDefined ? 1 : 0;
    in->core.d.stop = stopTimeDefined ? stopTime : 0.0;
    PHASE = PH_INITIALIZATION;
    swreg_initialize(&in->core);
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    INSTANCE(c);
    if (PHASE != PH_INITIALIZATION) return wrong_state(in, "fmi3ExitInitializationMode");
    swreg_initialize(&in->core);
    PHASE = in->event_mode_used ? PH_EVENT : PH_STEP; /* FMI 3.0: Event Mode when eventModeUsed */
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    INSTANCE(c);
    if (!in->event_mode_used)
        return fail(in, "fmi3EnterEventMode: the instance was created with eventModeUsed = false");
    if (PHASE != PH_STEP) return wrong_state(in, "fmi3EnterEventMode");
    PHASE = PH_EVENT;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    INSTANCE(c);
    if (PHASE != PH_EVENT) return wrong_state(in, "fmi3EnterStepMode");
    PHASE = PH_STEP;
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    INSTANCE(c);
    if (PHASE != PH_EVENT) return wrong_state(in, "fmi3UpdateDiscreteStates");
    /* the sample transition happens in fmi3DoStep; here the discrete outputs it changed are published */
    swreg_publish(&in->core);
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance c) {
    INSTANCE(c);
    if (PHASE != PH_STEP && PHASE != PH_EVENT) return wrong_state(in, "fmi3Terminate");
    PHASE = PH_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance c) {
    INSTANCE(c);
    swreg_reset(&in->core);
    return fmi3OK;
}

/* --- values ----------------------------------------------------------------------------------- */

static fmi3Status check_counts(Instance *in, const char *fn, const fmi3ValueReference vr[], size_t nvr,
                               const void *values, size_t nValues) {
    if (nvr > 0 && (!vr || !values)) return logmsg(in, fmi3Error, "%s: null argument", fn);
    if (nValues != nvr)
        return logmsg(in, fmi3Error, "%s: %u values for %u value references (all variables are scalars)", fn,
                      (unsigned)nValues, (unsigned)nvr);
    return fmi3OK;
}

static fmi3Status get_values(Instance *in, const char *fn, const fmi3ValueReference vr[], size_t nvr,
                             SwregType type, fmi3Float64 *reals, fmi3Int32 *ints, size_t nValues) {
    if (check_counts(in, fn, vr, nvr, reals ? (const void *)reals : (const void *)ints, nValues) != fmi3OK)
        return fmi3Error;
    /* also in Instantiated, where FMI 3.0 lets the importer read the start values */
    return (fmi3Status)swreg_get(&in->core, fn, vr, nvr, type, reals, ints);
}

static fmi3Status set_values(Instance *in, const char *fn, const fmi3ValueReference vr[], size_t nvr,
                             SwregType type, const fmi3Float64 *reals, const fmi3Int32 *ints, size_t nValues) {
    if (check_counts(in, fn, vr, nvr, reals ? (const void *)reals : (const void *)ints, nValues) != fmi3OK)
        return fmi3Error;
    if (nvr > 0 && PHASE == PH_TERMINATED) return wrong_state(in, fn);
    return (fmi3Status)swreg_set(&in->core, fn, vr, nvr, type, reals, ints, PHASE == PH_STEP || PHASE == PH_EVENT,
                                 "fmi3ExitInitializationMode");
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    INSTANCE(c);
    return get_values(in, "fmi3GetFloat64", vr, nvr, SWREG_REAL, values, NULL, nValues);
}

fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                        size_t nValues) {
    INSTANCE(c);
    return get_values(in, "fmi3GetInt32", vr, nvr, SWREG_INTEGER, NULL, values, nValues);
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 values[],
                          size_t nValues) {
    INSTANCE(c);
    return set_values(in, "fmi3SetFloat64", vr, nvr, SWREG_REAL, values, NULL, nValues);
}

fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 values[],
                        size_t nValues) {
    INSTANCE(c);
    return set_values(in, "fmi3SetInt32", vr, nvr, SWREG_INTEGER, NULL, values, nValues);
}

static fmi3Status no_such_type(Instance *in, const char *fn, size_t nvr, const char *type) {
    if (nvr == 0) return fmi3OK;
    logmsg(in, fmi3Error, "%s: this FMU has no %s variables", fn, type);
    return fmi3Error;
}

/* the types this FMU has no variables of: any value reference is an error */
#define NO_TYPE_GET(fn, ctype, tname)                                                                            \
    fmi3Status fn(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, ctype values[], size_t nValues) {   \
        INSTANCE(c);                                                                                             \
        SWREG_UNUSED(vr, values, nValues);                                                                       \
        return no_such_type(in, #fn, nvr, tname);                                                                \
    }
#define NO_TYPE_SET(fn, ctype, tname)                                                                            \
    fmi3Status fn(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const ctype values[],               \
                  size_t nValues) {                                                                              \
        INSTANCE(c);                                                                                             \
        SWREG_UNUSED(vr, values, nValues);                                                                       \
        return no_such_type(in, #fn, nvr, tname);                                                                \
    }

NO_TYPE_GET(fmi3GetFloat32, fmi3Float32, "Float32")
NO_TYPE_GET(fmi3GetInt8, fmi3Int8, "Int8")
NO_TYPE_GET(fmi3GetUInt8, fmi3UInt8, "UInt8")
NO_TYPE_GET(fmi3GetInt16, fmi3Int16, "Int16")
NO_TYPE_GET(fmi3GetUInt16, fmi3UInt16, "UInt16")
NO_TYPE_GET(fmi3GetUInt32, fmi3UInt32, "UInt32")
NO_TYPE_GET(fmi3GetInt64, fmi3Int64, "Int64")
NO_TYPE_GET(fmi3GetUInt64, fmi3UInt64, "UInt64")
NO_TYPE_GET(fmi3GetBoolean, fmi3Boolean, "Boolean")
NO_TYPE_GET(fmi3GetString, fmi3String, "String")
NO_TYPE_SET(fmi3SetFloat32, fmi3Float32, "Float32")
NO_TYPE_SET(fmi3SetInt8, fmi3Int8, "Int8")
NO_TYPE_SET(fmi3SetUInt8, fmi3UInt8, "UInt8")
NO_TYPE_SET(fmi3SetInt16, fmi3Int16, "Int16")
NO_TYPE_SET(fmi3SetUInt16, fmi3UInt16, "UInt16")
NO_TYPE_SET(fmi3SetUInt32, fmi3UInt32, "UInt32")
NO_TYPE_SET(fmi3SetInt64, fmi3Int64, "Int64")
NO_TYPE_SET(fmi3SetUInt64, fmi3UInt64, "UInt64")
NO_TYPE_SET(fmi3SetBoolean, fmi3Boolean, "Boolean")
NO_TYPE_SET(fmi3SetString, fmi3String, "String")

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    INSTANCE(c);
    SWREG_UNUSED(vr, valueSizes, values, nValues);
    return no_such_type(in, "fmi3GetBinary", nvr, "Binary");
}

fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    INSTANCE(c);
    SWREG_UNUSED(vr, valueSizes, values, nValues);
    return no_such_type(in, "fmi3SetBinary", nvr, "Binary");
}

fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    INSTANCE(c);
    SWREG_UNUSED(vr, values);
    return no_such_type(in, "fmi3GetClock", nvr, "Clock");
}

fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    INSTANCE(c);
    SWREG_UNUSED(vr, values);
    return no_such_type(in, "fmi3SetClock", nvr, "Clock");
}

/* --- FMU state -------------------------------------------------------------------------------- */

#define CORE(call) return (fmi3Status)(call)

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *FMUState) {
    INSTANCE(c);
    CORE(swreg_get_state(&in->core, "fmi3GetFMUState", FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState FMUState) {
    INSTANCE(c);
    if (FMUState && ((const SwregSnapshot *)FMUState)->phase == PH_EVENT && !in->event_mode_used)
        return fail(in, "fmi3SetFMUState: the state was taken in Event Mode; this instance has eventModeUsed = false");
    CORE(swreg_restore(&in->core, "fmi3SetFMUState", FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *FMUState) {
    INSTANCE(c);
    CORE(swreg_free_state(&in->core, FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState FMUState, size_t *size) {
    INSTANCE(c);
    (void)FMUState;
    CORE(swreg_serialized_size(&in->core, "fmi3SerializedFMUStateSize", size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size) {
    INSTANCE(c);
    CORE(swreg_serialize(&in->core, "fmi3SerializeFMUState", SWREG_STATE_MAGIC, FMUState,
                         (unsigned char *)serializedState, size));
}

/* a non-NULL *FMUState is a state returned before by this FMU (FMI 3.0): it is overwritten */
fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    INSTANCE(c);
    CORE(swreg_deserialize(&in->core, "fmi3DeserializeFMUState", SWREG_STATE_MAGIC,
                           (const unsigned char *)serializedState, size, FMUState, 1));
}

/* --- stepping --------------------------------------------------------------------------------- */

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    INSTANCE(c);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = swreg_time(&in->core);
    if (PHASE != PH_STEP) {
        logmsg(in, fmi3Error, "fmi3DoStep is not allowed in the state %s%s", phase_name(PHASE),
               PHASE == PH_EVENT ? " (call fmi3EnterStepMode first)"
               : PHASE == PH_TERMINATED ? " (after fmi3Terminate)"
                                               : " (call fmi3ExitInitializationMode first)");
        return fmi3Error;
    }
    int published;
    double reached;
    fmi3Status status = (fmi3Status)swreg_do_step(&in->core, "fmi3DoStep", currentCommunicationPoint,
                                                  communicationStepSize, &published, &reached);
    if (lastSuccessfulTime) *lastSuccessfulTime = reached;
    if (eventHandlingNeeded && status <= fmi3Warning) *eventHandlingNeeded = published ? fmi3False : fmi3True;
    return status;
}

/* --- not provided (capability flags say so) ---------------------------------------------------- */

#define NOT_PROVIDED(in, what) fail(in, what " is not provided by this FMU")

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    INSTANCE(c);
    SWREG_UNUSED(valueReference, nDependencies);
    return NOT_PROVIDED(in, "fmi3GetNumberOfVariableDependencies (the dependencies are in modelDescription.xml)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    INSTANCE(c);
    SWREG_UNUSED(dependent, elementIndicesOfDependent, independents, elementIndicesOfIndependents, dependencyKinds,
                 nDependencies);
    return NOT_PROVIDED(in, "fmi3GetVariableDependencies (the dependencies are in modelDescription.xml)");
}

/* fmi3GetDirectionalDerivative and fmi3GetAdjointDerivative: one signature, `flag` = false in modelDescription.xml */
#define NO_DERIVATIVES(fn, flag)                                                                                     \
    fmi3Status fn(fmi3Instance c, const fmi3ValueReference unknowns[], size_t nUnknowns,                             \
                  const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,         \
                  fmi3Float64 sensitivity[], size_t nSensitivity) {                                                  \
        INSTANCE(c);                                                                                                 \
        SWREG_UNUSED(unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity);                  \
        return NOT_PROVIDED(in, #fn " (" flag " = false)");                                                          \
    }

NO_DERIVATIVES(fmi3GetDirectionalDerivative, "providesDirectionalDerivatives")
NO_DERIVATIVES(fmi3GetAdjointDerivative, "providesAdjointDerivatives")

fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    INSTANCE(c);
    return NOT_PROVIDED(in, "fmi3EnterConfigurationMode (the FMU has no structural parameters)");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    INSTANCE(c);
    return NOT_PROVIDED(in, "fmi3ExitConfigurationMode (the FMU has no structural parameters)");
}

#define NO_CLOCKS(in, fn) fail(in, fn ": this FMU has no Clocks")

fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    INSTANCE(c);
    SWREG_UNUSED(vr, nvr, intervals, qualifiers);
    return NO_CLOCKS(in, "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    INSTANCE(c);
    SWREG_UNUSED(vr, nvr, counters, resolutions, qualifiers);
    return NO_CLOCKS(in, "fmi3GetIntervalFraction");
}

/* the Clock functions of one array, or of counters and resolutions */
#define NO_CLOCK_DECIMAL(fn, ctype)                                                                                  \
    fmi3Status fn(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, ctype values[]) {                       \
        INSTANCE(c);                                                                                                 \
        SWREG_UNUSED(vr, nvr, values);                                                                               \
        return NO_CLOCKS(in, #fn);                                                                                   \
    }
#define NO_CLOCK_FRACTION(fn, ctype)                                                                                 \
    fmi3Status fn(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, ctype counters[], ctype resolutions[]) {\
        INSTANCE(c);                                                                                                 \
        SWREG_UNUSED(vr, nvr, counters, resolutions);                                                                \
        return NO_CLOCKS(in, #fn);                                                                                   \
    }

NO_CLOCK_DECIMAL(fmi3GetShiftDecimal, fmi3Float64)
NO_CLOCK_DECIMAL(fmi3SetIntervalDecimal, const fmi3Float64)
NO_CLOCK_DECIMAL(fmi3SetShiftDecimal, const fmi3Float64)
NO_CLOCK_FRACTION(fmi3GetShiftFraction, fmi3UInt64)
NO_CLOCK_FRACTION(fmi3SetIntervalFraction, const fmi3UInt64)
NO_CLOCK_FRACTION(fmi3SetShiftFraction, const fmi3UInt64)

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    INSTANCE(c);
    return NOT_PROVIDED(in, "fmi3EvaluateDiscreteStates (providesEvaluateDiscreteStates = false)");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clockReference, fmi3Float64 activationTime) {
    INSTANCE(c);
    SWREG_UNUSED(clockReference, activationTime);
    return NOT_PROVIDED(in, "fmi3ActivateModelPartition (Scheduled Execution)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    INSTANCE(c);
    SWREG_UNUSED(vr, nvr, orders, values, nValues);
    return NOT_PROVIDED(in, "fmi3GetOutputDerivatives (maxOutputDerivativeOrder = 0)");
}

/* Model Exchange only: not allowed in Co-Simulation */
#define ME_ONLY(in, fn) fail(in, fn " belongs to Model Exchange; this FMU is Co-Simulation only")

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    INSTANCE(c);
    return ME_ONLY(in, "fmi3EnterContinuousTimeMode");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    INSTANCE(c);
    SWREG_UNUSED(noSetFMUStatePriorToCurrentPoint, enterEventMode, terminateSimulation);
    return ME_ONLY(in, "fmi3CompletedIntegratorStep");
}

fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) {
    INSTANCE(c);
    (void)time;
    return ME_ONLY(in, "fmi3SetTime");
}

/* the Model Exchange functions of the continuous states and event indicators: one array and its length */
#define ME_ONLY_ARRAY(fn, ctype)                                                                                 \
    fmi3Status fn(fmi3Instance c, ctype values[], size_t nValues) {                                              \
        INSTANCE(c);                                                                                             \
        SWREG_UNUSED(values, nValues);                                                                           \
        return ME_ONLY(in, #fn);                                                                                 \
    }

ME_ONLY_ARRAY(fmi3SetContinuousStates, const fmi3Float64)
ME_ONLY_ARRAY(fmi3GetContinuousStateDerivatives, fmi3Float64)
ME_ONLY_ARRAY(fmi3GetEventIndicators, fmi3Float64)
ME_ONLY_ARRAY(fmi3GetContinuousStates, fmi3Float64)
ME_ONLY_ARRAY(fmi3GetNominalsOfContinuousStates, fmi3Float64)

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *nEventIndicators) {
    INSTANCE(c);
    (void)nEventIndicators;
    return ME_ONLY(in, "fmi3GetNumberOfEventIndicators");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *nContinuousStates) {
    INSTANCE(c);
    (void)nContinuousStates;
    return ME_ONLY(in, "fmi3GetNumberOfContinuousStates");
}
