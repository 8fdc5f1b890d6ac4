/*
 * fuzz_host.c: drives one of swreg's native FMUs (its sources compiled into this executable, normally under
 * -fsanitize=address,undefined) through random calls: random call sequences in every state, NaN/inf/huge
 * values on every value reference (valid or not), random step sizes (on the grid, slivers, NaN, huge), FMU
 * states got, set, serialized, bit-flipped, byte-randomized, truncated and deserialized (half of them with the
 * checksum made valid again, so the field validation is reached).  Built and run by benchmarks/fuzz_fmu.py.
 *
 * Usage: fuzz_host CALLS SEED        Build with -DSWREG_FUZZ_FMI3 for an FMI 3.0 FMU.
 * Prints "calls N ok N warning N discard N error N fatal N" and exits 0; a crash or a sanitizer report is the
 * failure the script counts.  An FMU answering fmi*Fatal is counted too (it never should).
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "swreg_model.h"

#ifdef SWREG_FUZZ_FMI3
#include "fmi3Functions.h"
#define VR_OFFSET 2u
#else
#include "fmi2Functions.h"
#define VR_OFFSET 0u
#endif

static uint64_t rng_state;

static uint64_t next(void) { /* xorshift64* */
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return rng_state * 2685821657736338717ULL;
}

static unsigned below(unsigned n) { return (unsigned)(next() % n); }

static double any_value(void) {
    static const double special[] = {0.0, -0.0, 1.0, -1.0, 2.0, 3.0, 9.0, 1e300, -1e300, 1e-300, 2147483648.0,
                                     -2147483649.0, 0.5};
    switch (below(5)) {
    case 0: return NAN;
    case 1: return below(2) ? INFINITY : -INFINITY;
    case 2: return special[below(sizeof special / sizeof special[0])];
    case 3: return (double)(int)below(5);
    default: return ((double)(int64_t)next()) / 9.2e18 * pow(10.0, (double)below(20) - 5.0);
    }
}

static double any_step(double t, double *h) {
    static const double k[] = {1, 1, 1, 2, 3, 10, 100, 1e7 + 1, 1e12 - 1, 0.5, 1.5, 0, -1}; /* 1e7 + 1: refused */
    double ts = SWREG_TS;
    switch (below(6)) {
    case 0: *h = NAN; break;
    case 1: *h = below(2) ? INFINITY : 1e300; break;
    case 2: *h = 1e-14 * (double)below(3); break; /* slivers */
    case 3: *h = any_value(); break;
    default: *h = k[below(sizeof k / sizeof k[0])] * ts;
    }
    return below(8) ? t : t + (below(2) ? ts : any_value()); /* mostly the FMU's own time */
}

static uint64_t fnv(const unsigned char *p, size_t n) {
    uint64_t h = 14695981039346656037ULL;
    for (size_t i = 0; i < n; i++) {
        h ^= p[i];
        h *= 1099511628211ULL;
    }
    return h;
}

/* the checksum sits in the 80-byte header (magic, size, GUID[64], checksum): recompute it over the payload */
static void fix_checksum(unsigned char *blob, size_t size) {
    if (size <= 80) return;
    uint64_t h = fnv(blob + 80, size - 80);
    memcpy(blob + 72, &h, sizeof h);
}

static void mutate(unsigned char *blob, size_t size) {
    unsigned n = 1 + below(8);
    for (unsigned j = 0; j < n; j++) {
        size_t at = below((unsigned)size);
        switch (below(3)) {
        case 0: blob[at] ^= (unsigned char)(1u << below(8)); break;
        case 1: blob[at] = (unsigned char)next(); break;
        default: { /* a whole double of the payload replaced by a special value */
            double v = any_value();
            size_t off = 80 + 8 * (size_t)below((unsigned)((size - 80) / 8));
            if (off + 8 <= size) memcpy(blob + off, &v, 8);
        }
        }
    }
    if (below(2)) fix_checksum(blob, size);
}

static long counts[5];
static long calls;

static void count(int status) {
    calls++;
    if (status >= 0 && status <= 4) counts[status]++;
}

#ifdef SWREG_FUZZ_FMI3
static void log_message(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    (void)status;
    (void)category;
    (void)message;
}
#else
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    (void)name;
    (void)status;
    (void)category;
    (void)message;
}
#endif

int main(int argc, char **argv) {
    if (argc != 3) return 2;
    long target = atol(argv[1]);
    rng_state = (uint64_t)atoll(argv[2]) * 0x9E3779B97F4A7C15ULL + 1;
    unsigned nvr = N_VARS + VR_OFFSET + 2; /* a few invalid references too */
#ifdef SWREG_FUZZ_FMI3
    fmi3Instance c = fmi3InstantiateCoSimulation("fuzz", MODEL_GUID, NULL, fmi3False, fmi3True, below(2), fmi3False,
                                                 NULL, 0, NULL, log_message, NULL);
#else
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("fuzz", fmi2CoSimulation, MODEL_GUID, "", &cb, fmi2False, fmi2True);
#endif
    if (!c) return 3;
    void *saved = NULL;
    double t = 0.0;
    while (calls < target) {
        unsigned vr[3] = {below(nvr), below(nvr), below(nvr)};
        double reals[3] = {any_value(), any_value(), any_value()};
        size_t n = 1 + below(3);
        double h;
        switch (below(16)) {
#ifdef SWREG_FUZZ_FMI3
        case 0: count(fmi3EnterInitializationMode(c, fmi3False, 0.0, below(4) ? 0.0 : any_value(), below(3) == 0,
                                                  any_value())); break;
        case 1: count(fmi3ExitInitializationMode(c)); break;
        case 2: count(fmi3EnterStepMode(c)); break;
        case 3: count(fmi3EnterEventMode(c)); break;
        case 4: {
            fmi3Boolean a, b, d, e, f;
            fmi3Float64 next_time;
            count(fmi3UpdateDiscreteStates(c, &a, &b, &d, &e, &f, &next_time));
            break;
        }
        case 5: { int32_t ints[3] = {(int32_t)next(), (int32_t)below(4), (int32_t)below(4)};
            count(fmi3SetInt32(c, vr, n, ints, n)); break; }
        case 6: count(fmi3SetFloat64(c, vr, n, reals, n)); break;
        case 7: { int32_t ints[3]; count(fmi3GetInt32(c, vr, n, ints, n)); break; }
        case 8: { double out[3]; count(fmi3GetFloat64(c, vr, n, out, n));
            for (size_t j = 0; j < n; j++) (void)isfinite(out[j]); break; }
        case 9: case 10: {
            double tc = any_step(t, &h);
            fmi3Boolean ev, term, early;
            double last = 0.0;
            int s = fmi3DoStep(c, tc, h, fmi3False, &ev, &term, &early, &last);
            count(s);
            if (s <= fmi3Warning) t = last;
            break;
        }
        case 11: count(fmi3GetFMUState(c, &saved)); break;
        case 12: if (saved) count(fmi3SetFMUState(c, saved)); break;
        case 13: {
            if (!saved && fmi3GetFMUState(c, &saved) != fmi3OK) break;
            size_t size = 0;
            count(fmi3SerializedFMUStateSize(c, saved, &size));
            unsigned char *blob = (unsigned char *)malloc(size + 8);
            if (!blob) return 4;
            count(fmi3SerializeFMUState(c, saved, blob, size));
            size_t use = below(10) ? size : below((unsigned)size + 8);
            mutate(blob, size);
            fmi3FMUState got = NULL;
            int s = fmi3DeserializeFMUState(c, blob, use, &got);
            count(s);
            if (s == fmi3OK) {
                count(fmi3SetFMUState(c, got));
                double out[3];
                count(fmi3GetFloat64(c, vr, n, out, n));
            }
            fmi3FreeFMUState(c, &got);
            free(blob);
            break;
        }
        case 14: count(below(2) ? fmi3Terminate(c) : fmi3Reset(c)); t = 0.0; break;
        default: count(fmi3FreeFMUState(c, &saved)); break;
#else
        case 0: count(fmi2SetupExperiment(c, fmi2False, 0.0, below(4) ? 0.0 : any_value(), fmi2False, 0.0)); break;
        case 1: count(fmi2EnterInitializationMode(c)); break;
        case 2: count(fmi2ExitInitializationMode(c)); break;
        case 3: { fmi2Real v; count(fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &v)); break; }
        case 4: { fmi2Boolean b; count(fmi2GetBooleanStatus(c, fmi2Terminated, &b)); break; }
        case 5: { int ints[3] = {(int)next(), (int)below(4), (int)below(4)};
            count(fmi2SetInteger(c, vr, n, ints)); break; }
        case 6: count(fmi2SetReal(c, vr, n, reals)); break;
        case 7: { int ints[3]; count(fmi2GetInteger(c, vr, n, ints)); break; }
        case 8: { double out[3]; count(fmi2GetReal(c, vr, n, out)); break; }
        case 9: case 10: {
            double tc = any_step(t, &h);
            int s = fmi2DoStep(c, tc, h, fmi2False);
            count(s);
            if (s <= fmi2Warning) t = tc + h;
            break;
        }
        case 11: count(fmi2GetFMUstate(c, &saved)); break;
        case 12: if (saved) count(fmi2SetFMUstate(c, saved)); break;
        case 13: {
            if (!saved && fmi2GetFMUstate(c, &saved) != fmi2OK) break;
            size_t size = 0;
            count(fmi2SerializedFMUstateSize(c, saved, &size));
            unsigned char *blob = (unsigned char *)malloc(size + 8);
            if (!blob) return 4;
            count(fmi2SerializeFMUstate(c, saved, (fmi2Byte *)blob, size));
            size_t use = below(10) ? size : below((unsigned)size + 8);
            mutate(blob, size);
            fmi2FMUstate got = NULL;
            int s = fmi2DeSerializeFMUstate(c, (const fmi2Byte *)blob, use, &got);
            count(s);
            if (s == fmi2OK) {
                count(fmi2SetFMUstate(c, got));
                double out[3];
                count(fmi2GetReal(c, vr, n, out));
            }
            fmi2FreeFMUstate(c, &got);
            free(blob);
            break;
        }
        case 14: count(below(2) ? fmi2Terminate(c) : fmi2Reset(c)); t = 0.0; break;
        default: count(fmi2FreeFMUstate(c, &saved)); break;
#endif
        }
    }
#ifdef SWREG_FUZZ_FMI3
    fmi3FreeFMUState(c, &saved);
    fmi3FreeInstance(c);
#else
    fmi2FreeFMUstate(c, &saved);
    fmi2FreeInstance(c);
#endif
    printf("calls %ld ok %ld warning %ld discard %ld error %ld fatal %ld\n", calls, counts[0], counts[1], counts[2],
           counts[3], counts[4]);
    return counts[4] ? 5 : 0;
}
