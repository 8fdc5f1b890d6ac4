/*
 * fault_host.c: drives one of swreg's native FMI 2.0 FMUs through wrong calls and bad arguments, checking that
 * each is answered with the expected status and a logged message, never a crash.  Built and run (optionally under
 * valgrind) by tests/test_fmu.py.   Usage: fault_host UNZIPDIR MODEL_IDENTIFIER GUID VR_REAL_INPUT VR_REAL_OUTPUT
 * VR_REAL_PARAMETER VR_CALCULATED_PARAMETER VR_SIGMA
 * Prints one line per check, "ok NAME" or "FAIL NAME ...", and exits 1 when any check failed.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static int failures = 0, logged = 0;
static char last[1024];

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    (void)name;
    (void)status;
    (void)category;
    va_list ap;
    va_start(ap, message);
    vsnprintf(last, sizeof last, message, ap);
    va_end(ap);
    logged++;
}

static void check(const char *name, int status, int expected, int must_log, int before) {
    int ok = status == expected && (!must_log || logged > before);
    printf("%s %s (status %d, expected %d)%s%s\n", ok ? "ok" : "FAIL", name, status, expected,
           must_log ? ": " : "", must_log ? last : "");
    if (!ok) failures++;
}

#define LOAD(T, name) T name = (T)dlsym(lib, #name)

/* A serialized state is an 80-byte header (magic, size, GUID[64], 64-bit FNV-1a checksum of the payload) and the
   payload, which starts with the variables' values as doubles by value reference: forge one field, with a valid
   checksum, so that the field validation (not the checksum) must refuse it. */
static void forge(fmi2Byte *blob, size_t size, size_t vr, double value) {
    uint64_t h = 14695981039346656037ULL;
    memcpy(blob + 80 + 8 * vr, &value, sizeof value);
    for (size_t i = 80; i < size; i++) {
        h ^= (unsigned char)blob[i];
        h *= 1099511628211ULL;
    }
    memcpy(blob + 72, &h, sizeof h);
}

int main(int argc, char **argv) {
    if (argc != 9) return 2;
    char path[4096], uri[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { printf("FAIL dlopen %s\n", dlerror()); return 1; }
    LOAD(fmi2InstantiateTYPE *, fmi2Instantiate);
    LOAD(fmi2FreeInstanceTYPE *, fmi2FreeInstance);
    LOAD(fmi2SetupExperimentTYPE *, fmi2SetupExperiment);
    LOAD(fmi2EnterInitializationModeTYPE *, fmi2EnterInitializationMode);
    LOAD(fmi2ExitInitializationModeTYPE *, fmi2ExitInitializationMode);
    LOAD(fmi2TerminateTYPE *, fmi2Terminate);
    LOAD(fmi2GetRealTYPE *, fmi2GetReal);
    LOAD(fmi2SetRealTYPE *, fmi2SetReal);
    LOAD(fmi2SetIntegerTYPE *, fmi2SetInteger);
    LOAD(fmi2SetBooleanTYPE *, fmi2SetBoolean);
    LOAD(fmi2DoStepTYPE *, fmi2DoStep);
    LOAD(fmi2GetFMUstateTYPE *, fmi2GetFMUstate);
    LOAD(fmi2FreeFMUstateTYPE *, fmi2FreeFMUstate);
    LOAD(fmi2DeSerializeFMUstateTYPE *, fmi2DeSerializeFMUstate);
    LOAD(fmi2SerializedFMUstateSizeTYPE *, fmi2SerializedFMUstateSize);
    LOAD(fmi2SerializeFMUstateTYPE *, fmi2SerializeFMUstate);
    LOAD(fmi2SetFMUstateTYPE *, fmi2SetFMUstate);
    LOAD(fmi2GetDirectionalDerivativeTYPE *, fmi2GetDirectionalDerivative);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
    fmi2ValueReference in = (fmi2ValueReference)atoi(argv[4]), out = (fmi2ValueReference)atoi(argv[5]);
    fmi2ValueReference par = (fmi2ValueReference)atoi(argv[6]), calc = (fmi2ValueReference)atoi(argv[7]);
    fmi2ValueReference sigma = (fmi2ValueReference)atoi(argv[8]), bad = 100000;
    int regulator = strcmp(argv[2], "swreg_regulator") == 0;
    double v = 1.0, nan = NAN;
    int b;

    b = logged;
    fmi2Component none = fmi2Instantiate("x", fmi2CoSimulation, "{wrong-guid}", uri, &cb, 0, 0);
    check("wrong GUID gives no instance", none == NULL, 1, 1, b);
    b = logged;
    none = fmi2Instantiate("x", fmi2ModelExchange, argv[3], uri, &cb, 0, 0);
    check("model exchange gives no instance", none == NULL, 1, 1, b);
    none = fmi2Instantiate("", fmi2CoSimulation, argv[3], uri, &cb, 0, 0);
    check("empty instance name gives no instance", none == NULL, 1, 0, 0);
    check("null component is an error", fmi2DoStep(NULL, 0.0, 0.1, 1), fmi2Error, 0, 0);

    fmi2Component c = fmi2Instantiate("fault", fmi2CoSimulation, argv[3], uri, &cb, 0, 0);
    if (!c) { printf("FAIL instantiate\n"); return 1; }
    b = logged; check("getReal before initialization", fmi2GetReal(c, &out, 1, &v), fmi2Error, 1, b);
    b = logged; check("doStep before initialization", fmi2DoStep(c, 0.0, 0.1, 1), fmi2Error, 1, b);
    b = logged; check("exit before enter initialization", fmi2ExitInitializationMode(c), fmi2Error, 1, b);
    fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0);
    fmi2EnterInitializationMode(c);
    b = logged; check("NaN initial state", fmi2SetReal(c, &par, 1, &nan), fmi2Error, 1, b);
    check("exit initialization", fmi2ExitInitializationMode(c), fmi2OK, 0, 0);
    b = logged; check("set of an output", fmi2SetReal(c, &out, 1, &v), fmi2Error, 1, b);
    b = logged; check("set of Ts", fmi2SetReal(c, &calc, 1, &v), fmi2Error, 1, b);
    b = logged; check("set of a parameter after initialization", fmi2SetReal(c, &par, 1, &v), fmi2Error, 1, b);
    b = logged; check("unknown value reference", fmi2GetReal(c, &bad, 1, &v), fmi2Error, 1, b);
    b = logged; check("null value array", fmi2GetReal(c, &out, 1, NULL), fmi2Error, 1, b);
    fmi2Boolean t = fmi2True;
    b = logged; check("a Boolean that does not exist", fmi2SetBoolean(c, &in, 1, &t), fmi2Error, 1, b);
    b = logged; check("directional derivative", fmi2GetDirectionalDerivative(c, &out, 1, &in, 1, &v, &v), fmi2Error, 1, b);
    double bad_steps[] = {0.0, -0.1, 0.15, NAN, INFINITY, -INFINITY, 1e300, 1e6 + 0.1, (1e12 - 1) * 0.1};
    for (size_t k = 0; k < sizeof bad_steps / sizeof bad_steps[0]; k++) {
        b = logged;
        check("a step that can never succeed is an error", fmi2DoStep(c, 0.0, bad_steps[k], 1), fmi2Error, 1, b);
    }
    b = logged; check("a step from another time", fmi2DoStep(c, 0.5, 0.1, 1), fmi2Error, 1, b);
    b = logged; check("a sliver on the grid is an OK no-op", fmi2DoStep(c, 0.0, 1e-14, 1), fmi2OK, 0, b);
    check("... and logs nothing", logged == b, 1, 0, 0);
    fmi2Integer s9 = 9, s1 = 1;
    b = logged; check("sigma outside 0..N", fmi2SetInteger(c, &sigma, 1, &s9), fmi2Error, 1, b);
    b = logged; check("NaN input", fmi2SetReal(c, &in, 1, &nan), fmi2OK, 0, b);
    b = logged; check("step with a NaN input", fmi2DoStep(c, 0.0, 0.1, 1), fmi2Error, 1, b);
    v = 0.0;
    fmi2SetReal(c, &in, 1, &v);
    check("a good step after the refusals", fmi2DoStep(c, 0.0, 0.1, 1), fmi2OK, 0, 0);
    fmi2SetInteger(c, &sigma, 1, &s1);
    b = logged;
    check("a step of 2 Ts: a warning from the regulator, OK from the plant", fmi2DoStep(c, 0.1, 0.2, 1),
          regulator ? fmi2Warning : fmi2OK, regulator, b);
    b = logged;
    check("... logged once", fmi2DoStep(c, 0.3, 0.2, 1), regulator ? fmi2Warning : fmi2OK, 0, 0);
    check("... logged once (no second line)", logged == b, 1, 0, 0);
    fmi2Byte junk[16] = {0};
    fmi2FMUstate s = NULL;
    b = logged; check("deserialize junk", fmi2DeSerializeFMUstate(c, junk, sizeof junk, &s), fmi2Error, 1, b);
    fmi2GetFMUstate(c, &s);
    size_t size = 0;
    fmi2SerializedFMUstateSize(c, s, &size);
    fmi2Byte *blob = malloc(size);
    fmi2SerializeFMUstate(c, s, blob, size);
    fmi2FMUstate s2 = NULL;
    check("deserialize a valid state", fmi2DeSerializeFMUstate(c, blob, size, &s2), fmi2OK, 0, 0);
    fmi2FMUstate s3 = NULL;
    blob[100] ^= 0x04;
    b = logged;
    check("deserialize a flipped payload bit", fmi2DeSerializeFMUstate(c, blob, size, &s3), fmi2Error, 1, b);
    blob[100] ^= 0x04;
    double forged[] = {NAN, 1e300, 9.0, -1.0, 1.5};
    for (size_t k = 0; k < sizeof forged / sizeof forged[0]; k++) {
        fmi2Byte *copy = malloc(size);
        memcpy(copy, blob, size);
        forge(copy, size, sigma, forged[k]);
        b = logged;
        check("deserialize a forged sigma with a valid checksum", fmi2DeSerializeFMUstate(c, copy, size, &s3),
              fmi2Error, 1, b);
        free(copy);
    }
    fmi2Byte *copy = malloc(size);
    memcpy(copy, blob, size);
    forge(copy, size, out, INFINITY); /* an output: recomputed, but a state must hold finite values */
    b = logged; check("deserialize an infinite output", fmi2DeSerializeFMUstate(c, copy, size, &s3), fmi2Error, 1, b);
    free(copy);
    blob[0] ^= 0x55;
    b = logged; check("deserialize a corrupted header", fmi2DeSerializeFMUstate(c, blob, size, &s3), fmi2Error, 1, b);
    check("the refusals left no state", s3 == NULL, 1, 0, 0);
    check("set a state", fmi2SetFMUstate(c, s2), fmi2OK, 0, 0);
    b = logged; check("set a null state", fmi2SetFMUstate(c, NULL), fmi2Error, 1, b);
    fmi2FreeFMUstate(c, &s);
    fmi2FreeFMUstate(c, &s2);
    free(blob);
    check("terminate", fmi2Terminate(c), fmi2OK, 0, 0);
    b = logged; check("doStep after terminate", fmi2DoStep(c, 0.1, 0.1, 1), fmi2Error, 1, b);
    b = logged; check("terminate twice", fmi2Terminate(c), fmi2Error, 1, b);
    fmi2FreeInstance(c);
    fmi2FreeInstance(NULL);
    dlclose(lib);
    printf("%d failed\n", failures);
    return failures ? 1 : 0;
}
