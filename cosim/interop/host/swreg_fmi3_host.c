/*
 * swreg_fmi3_host: a minimal non-Python FMI 3.0 co-simulation host for swreg's FMUs (swreg, MIT licence).
 *
 * It loads the plant and regulator FMUs (already extracted) through the FMI 3.0 C API
 * (binaries/<platform>/<modelIdentifier>.<ext> of the platform it is built for), instantiates them with eventModeUsed = true and
 * runs the paper's loop in Event Mode, a calling sequence FMI 3.0 allows:
 *   at each sample: fmi3EnterEventMode (from the second sample on), set sigma, get e, set the regulator's
 *   e, get u, set the plant's u, fmi3UpdateDiscreteStates (again while an FMU asks for it),
 *   fmi3EnterStepMode, fmi3DoStep
 * and prints one line per sample: k, then e[1..p] with 17 significant digits.
 *
 * Usage: swreg_fmi3_host CONFIG   (the config of swreg_host.h, written by cosim.interop.c_host.write_host_config)
 * Build (the files ship in swreg as cosim/interop/host/):
 *   gcc -O2 -o swreg_fmi3_host swreg_fmi3_host.c -ldl
 *   zig cc -target aarch64-linux-gnu.2.17 -O2 -o swreg_fmi3_host swreg_fmi3_host.c   (any platform of swreg_host.h)
 */
#define _POSIX_C_SOURCE 200809L
#define SWREG_HOST_NAME "swreg_fmi3_host"
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* The FMI 3.0 types this host needs, declared as the standard defines them. */
typedef void *fmi3Instance;
typedef void *fmi3InstanceEnvironment;
typedef uint32_t fmi3ValueReference;
typedef double fmi3Float64;
typedef int32_t fmi3Int32;
typedef bool fmi3Boolean;
typedef const char *fmi3String;
typedef enum { fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal } fmi3Status;
typedef void (*LogMessage)(fmi3InstanceEnvironment, fmi3Status, fmi3String, fmi3String);
typedef void (*IntermediateUpdate)(fmi3InstanceEnvironment, fmi3Float64, fmi3Boolean, fmi3Boolean, fmi3Boolean,
                                   fmi3Boolean, fmi3Boolean *, fmi3Float64 *);

typedef fmi3Instance (*Instantiate)(fmi3String, fmi3String, fmi3String, fmi3Boolean, fmi3Boolean, fmi3Boolean,
                                    fmi3Boolean, const fmi3ValueReference *, size_t, fmi3InstanceEnvironment,
                                    LogMessage, IntermediateUpdate);
typedef fmi3Status (*EnterInit)(fmi3Instance, fmi3Boolean, fmi3Float64, fmi3Float64, fmi3Boolean, fmi3Float64);
typedef fmi3Status (*Simple)(fmi3Instance);
typedef void (*FreeInstance)(fmi3Instance);
typedef fmi3Status (*GetFloat64)(fmi3Instance, const fmi3ValueReference *, size_t, fmi3Float64 *, size_t);
typedef fmi3Status (*SetFloat64)(fmi3Instance, const fmi3ValueReference *, size_t, const fmi3Float64 *, size_t);
typedef fmi3Status (*SetInt32)(fmi3Instance, const fmi3ValueReference *, size_t, const fmi3Int32 *, size_t);
typedef fmi3Status (*Update)(fmi3Instance, fmi3Boolean *, fmi3Boolean *, fmi3Boolean *, fmi3Boolean *, fmi3Boolean *,
                             fmi3Float64 *);
typedef fmi3Status (*DoStep)(fmi3Instance, fmi3Float64, fmi3Float64, fmi3Boolean, fmi3Boolean *, fmi3Boolean *,
                             fmi3Boolean *, fmi3Float64 *);

typedef struct {
    void *lib;
    fmi3Instance c;
    const char *name;
    Simple exit_init, enter_event, enter_step, terminate;
    FreeInstance free_instance;
    GetFloat64 get;
    SetFloat64 set;
    SetInt32 set_int;
    Update update;
    DoStep do_step;
} Fmu;

#include "swreg_host.h"

#define MAX_ITERATIONS 50

static void log_message(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    const char *name = env ? (const char *)env : "?";
    if (status == fmi3OK) return;
    fprintf(stderr, "[%s] %s (%s): %s\n", name, category ? category : "", status >= fmi3Error ? "error" : "warning",
            message);
}

static void check(fmi3Status status, const Fmu *f, const char *call) {
    if (status > fmi3Warning) {
        fprintf(stderr, "swreg_fmi3_host: %s %s failed (status %d)\n", f->name, call, (int)status);
        exit(1);
    }
}

/* eventModeUsed: the FMU ends in Event Mode. */
static void host_open(Fmu *f, const HostFmu *h, const char *instance) {
    const char *dir = h->dir;
    char resources[4200];
    f->lib = host_load_library(dir, SWREG_FMI3_PLATFORM, h->id);
    f->name = instance;
    Instantiate instantiate = (Instantiate)sym(f->lib, "fmi3InstantiateCoSimulation");
    EnterInit enter_init = (EnterInit)sym(f->lib, "fmi3EnterInitializationMode");
    f->exit_init = (Simple)sym(f->lib, "fmi3ExitInitializationMode");
    f->enter_event = (Simple)sym(f->lib, "fmi3EnterEventMode");
    f->enter_step = (Simple)sym(f->lib, "fmi3EnterStepMode");
    f->terminate = (Simple)sym(f->lib, "fmi3Terminate");
    f->free_instance = (FreeInstance)sym(f->lib, "fmi3FreeInstance");
    f->get = (GetFloat64)sym(f->lib, "fmi3GetFloat64");
    f->set = (SetFloat64)sym(f->lib, "fmi3SetFloat64");
    f->set_int = (SetInt32)sym(f->lib, "fmi3SetInt32");
    f->update = (Update)sym(f->lib, "fmi3UpdateDiscreteStates");
    f->do_step = (DoStep)sym(f->lib, "fmi3DoStep");
    snprintf(resources, sizeof resources, "%s/resources/", dir);
    /* eventModeUsed = true, earlyReturnAllowed = false, no intermediate variables */
    f->c = instantiate(instance, h->guid, resources, false, true, true, false, NULL, 0, (void *)instance, log_message,
                       NULL);
    if (!f->c) die("fmi3InstantiateCoSimulation failed for", dir);
    check(enter_init(f->c, false, 0.0, 0.0, false, 0.0), f, "fmi3EnterInitializationMode");
    check(f->exit_init(f->c), f, "fmi3ExitInitializationMode"); /* -> Event Mode */
}

static int update(const Fmu *f) {
    fmi3Boolean again = false, terminate = false, nominals = false, values = false, next_defined = false;
    fmi3Float64 next = 0.0;
    check(f->update(f->c, &again, &terminate, &nominals, &values, &next_defined, &next), f,
          "fmi3UpdateDiscreteStates");
    if (terminate) die("an FMU asked to terminate the simulation", f->name);
    return again ? 1 : 0;
}

/* From the second sample on, Event Mode first; then the exchange again while an FMU asks for it. */
static void host_exchange(Fmu *plant, Fmu *reg, const HostConfig *c, int k, double *e, double *u) {
    fmi3Int32 s = c->sigma[k];
    if (k > 0) {
        check(plant->enter_event(plant->c), plant, "fmi3EnterEventMode");
        check(reg->enter_event(reg->c), reg, "fmi3EnterEventMode");
    }
    check(plant->set_int(plant->c, c->plant.sigma, 1, &s, 1), plant, "fmi3SetInt32(sigma)");
    check(reg->set_int(reg->c, c->reg.sigma, 1, &s, 1), reg, "fmi3SetInt32(sigma)");
    for (int it = 0;; it++) {
        check(plant->get(plant->c, c->plant.e, (size_t)c->p, e, (size_t)c->p), plant, "fmi3GetFloat64(e)");
        check(reg->set(reg->c, c->reg.e, (size_t)c->p, e, (size_t)c->p), reg, "fmi3SetFloat64(e)");
        check(reg->get(reg->c, c->reg.u, (size_t)c->m, u, (size_t)c->m), reg, "fmi3GetFloat64(u)");
        check(plant->set(plant->c, c->plant.u, (size_t)c->m, u, (size_t)c->m), plant, "fmi3SetFloat64(u)");
        int again = update(plant);
        again |= update(reg);
        if (!again) break;
        if (it + 1 >= MAX_ITERATIONS) die("the event iteration does not end", NULL);
    }
}

/* Step Mode, then fmi3DoStep; a refusal ends the host (check). */
static int host_step(Fmu *plant, Fmu *reg, const HostConfig *c, int k) {
    double t = k * c->ts; /* from the integer counter, never accumulated */
    check(plant->enter_step(plant->c), plant, "fmi3EnterStepMode");
    check(reg->enter_step(reg->c), reg, "fmi3EnterStepMode");
    fmi3Boolean event = false, stop = false, early = false;
    fmi3Float64 reached = 0.0;
    check(plant->do_step(plant->c, t, c->ts, true, &event, &stop, &early, &reached), plant, "fmi3DoStep");
    check(reg->do_step(reg->c, t, c->ts, true, &event, &stop, &early, &reached), reg, "fmi3DoStep");
    return 0;
}

static void host_close(Fmu *f) {
    f->terminate(f->c);
    f->free_instance(f->c);
}

int main(int argc, char **argv) { return host_main(argc, argv); }
