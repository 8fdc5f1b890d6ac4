/*
 * swreg_fmi_host: a minimal non-Python FMI 2.0 co-simulation host for swreg's FMUs.
 *
 * It loads the plant and regulator FMUs (already extracted) through the FMI 2.0 C API
 * (binaries/<platform>/<modelIdentifier>.<ext> of the platform it is built for), runs the closed loop
 * "read e(k), set the regulator's e, read u(k), set the plant's u, step both" and prints
 * one line per sample: k, then e[1..p] with 17 significant digits.
 *
 * Usage: swreg_fmi_host CONFIG   (the config of swreg_host.h, written by cosim.interop.c_host.write_host_config)
 * pythonfmu FMUs need libpython preloaded and PYTHONHOME/PYTHONPATH set: see `swreg doctor`.
 * Build (the files ship in swreg as cosim/interop/host/):
 *   gcc -O2 -o swreg_fmi_host swreg_fmi2_host.c -ldl
 *   zig cc -target x86_64-windows-gnu -O2 -o swreg_fmi_host.exe swreg_fmi2_host.c   (any platform of swreg_host.h)
 */
#define _POSIX_C_SOURCE 200809L
#define SWREG_HOST_NAME "swreg_fmi_host"
#include <stdarg.h>
#include <stddef.h>

/* The FMI 2.0 types this host needs, declared as the standard defines them. */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef struct {
    void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*Instantiate)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                                     fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*SetupExperiment)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
typedef fmi2Status (*Simple)(fmi2Component);
typedef void (*FreeInstance)(fmi2Component);
typedef fmi2Status (*GetReal)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
typedef fmi2Status (*SetReal)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Real *);
typedef fmi2Status (*SetInteger)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Integer *);
typedef fmi2Status (*DoStep)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);

typedef struct {
    void *lib;
    fmi2Component c;
    Instantiate instantiate;
    SetupExperiment setup;
    Simple enter_init, exit_init, terminate;
    FreeInstance free_instance;
    GetReal get_real;
    SetReal set_real;
    SetInteger set_integer;
    DoStep do_step;
} Fmu;

#include "swreg_host.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    if (status == fmi2OK) return;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s] %s (%s): ", name, category, status >= fmi2Error ? "error" : "warning");
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

static void host_open(Fmu *f, const HostFmu *h, const char *instance) {
    const char *dir = h->dir;
    char uri[4200];
    f->lib = host_load_library(dir, SWREG_FMI2_PLATFORM, h->id);
    f->instantiate = (Instantiate)sym(f->lib, "fmi2Instantiate");
    f->setup = (SetupExperiment)sym(f->lib, "fmi2SetupExperiment");
    f->enter_init = (Simple)sym(f->lib, "fmi2EnterInitializationMode");
    f->exit_init = (Simple)sym(f->lib, "fmi2ExitInitializationMode");
    f->terminate = (Simple)sym(f->lib, "fmi2Terminate");
    f->free_instance = (FreeInstance)sym(f->lib, "fmi2FreeInstance");
    f->get_real = (GetReal)sym(f->lib, "fmi2GetReal");
    f->set_real = (SetReal)sym(f->lib, "fmi2SetReal");
    f->set_integer = (SetInteger)sym(f->lib, "fmi2SetInteger");
    f->do_step = (DoStep)sym(f->lib, "fmi2DoStep");
    static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    f->c = f->instantiate(instance, fmi2CoSimulation, h->guid, uri, &cb, 0, 1);
    if (!f->c) die("fmi2Instantiate failed for", dir);
    if (f->setup(f->c, 0, 0.0, 0.0, 0, 0.0) > fmi2Warning) die("fmi2SetupExperiment failed for", dir);
    if (f->enter_init(f->c) > fmi2Warning || f->exit_init(f->c) > fmi2Warning) die("initialization failed for", dir);
}

static void host_exchange(Fmu *plant, Fmu *reg, const HostConfig *c, int k, double *e, double *u) {
    fmi2Integer s = c->sigma[k];
    if (plant->set_integer(plant->c, c->plant.sigma, 1, &s) > fmi2Warning ||
        reg->set_integer(reg->c, c->reg.sigma, 1, &s) > fmi2Warning)
        die("fmi2SetInteger(sigma) failed", NULL);
    if (plant->get_real(plant->c, c->plant.e, c->p, e) > fmi2Warning) die("fmi2GetReal(e) failed", NULL);
    if (reg->set_real(reg->c, c->reg.e, c->p, e) > fmi2Warning) die("fmi2SetReal(e) failed", NULL);
    if (reg->get_real(reg->c, c->reg.u, c->m, u) > fmi2Warning) die("fmi2GetReal(u) failed", NULL);
    if (plant->set_real(plant->c, c->plant.u, c->m, u) > fmi2Warning) die("fmi2SetReal(u) failed", NULL);
}

static int host_step(Fmu *plant, Fmu *reg, const HostConfig *c, int k) {
    double t = k * c->ts; /* from the integer counter, never accumulated */
    if (plant->do_step(plant->c, t, c->ts, 1) > fmi2Warning || reg->do_step(reg->c, t, c->ts, 1) > fmi2Warning) {
        fprintf(stderr, "swreg_fmi_host: fmi2DoStep refused at sample %d\n", k);
        return 1;
    }
    return 0;
}

static void host_close(Fmu *f) {
    f->terminate(f->c);
    f->free_instance(f->c);
}

int main(int argc, char **argv) { return host_main(argc, argv); }
