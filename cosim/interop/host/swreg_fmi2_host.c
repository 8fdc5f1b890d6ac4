/*
 * swreg_fmi_host: a minimal non-Python FMI 2.0 co-simulation host for swreg's FMUs.
 *
 * It loads the plant and regulator FMUs (already extracted) through the FMI 2.0 C API
 * (dlopen of binaries/linux64/<modelIdentifier>.so), runs the closed loop
 * "read e(k), set the regulator's e, read u(k), set the plant's u, step both" and prints
 * one line per sample: k, then e[1..p] with 17 significant digits.
 *
 * Usage: swreg_fmi_host CONFIG
 * CONFIG is a text file of "key values..." lines (written by the tests or by hand):
 *   plant_dir DIR / plant_id ID / plant_guid GUID   (extracted FMU folder, modelIdentifier, guid)
 *   reg_dir DIR / reg_id ID / reg_guid GUID
 *   p P / m M / ts TS
 *   plant_sigma VR / plant_e VR.. / plant_u VR..
 *   reg_sigma VR / reg_e VR.. / reg_u VR..
 *   sigma S0 S1 ... (one mode per sample)
 *   timing 1       (optional: print only the last sample, then "ns_per_sample X" for the loop alone)
 * pythonfmu FMUs need libpython preloaded and PYTHONHOME/PYTHONPATH set: see `swreg doctor`.
 * Build: gcc -O2 -o swreg_fmi_host swreg_fmi_host.c -ldl  (the file ships in swreg as cosim/host/)
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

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

#define MAXV 64
#define MAXK 1000000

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

static void die(const char *what, const char *detail) {
    fprintf(stderr, "swreg_fmi_host: %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
    exit(2);
}

static void *sym(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) die("missing FMI function", name);
    return f;
}

static void load(Fmu *f, const char *dir, const char *id, const char *guid, const char *instance) {
    char path[4096], uri[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) die("cannot load the FMU binary (a pythonfmu FMU needs libpython preloaded: see swreg doctor)", dlerror());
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
    f->c = f->instantiate(instance, fmi2CoSimulation, guid, uri, &cb, 0, 1);
    if (!f->c) die("fmi2Instantiate failed for", dir);
    if (f->setup(f->c, 0, 0.0, 0.0, 0, 0.0) > fmi2Warning) die("fmi2SetupExperiment failed for", dir);
    if (f->enter_init(f->c) > fmi2Warning || f->exit_init(f->c) > fmi2Warning) die("initialization failed for", dir);
}

static int read_list(char *rest, fmi2ValueReference *out) {
    int n = 0;
    for (char *t = strtok(rest, " \t\n"); t && n < MAXV; t = strtok(NULL, " \t\n")) out[n++] = (fmi2ValueReference)atol(t);
    return n;
}

int main(int argc, char **argv) {
    if (argc != 2) die("usage: swreg_fmi_host CONFIG", NULL);
    FILE *cfg = fopen(argv[1], "r");
    if (!cfg) die("cannot open", argv[1]);
    char pdir[4096] = "", pid[256] = "", pguid[256] = "", rdir[4096] = "", rid[256] = "", rguid[256] = "";
    int p = 0, m = 0, K = 0, timing = 0;
    double ts = 0.0;
    fmi2ValueReference ps[1], pe[MAXV], pu[MAXV], rs[1], re[MAXV], ru[MAXV];
    int *sigma = malloc(sizeof(int) * MAXK);
    static char line[1 << 22];
    while (fgets(line, sizeof line, cfg)) {
        char key[64];
        int off = 0;
        if (sscanf(line, "%63s %n", key, &off) != 1) continue;
        char *rest = line + off;
        rest[strcspn(rest, "\n")] = 0;
        if (!strcmp(key, "plant_dir")) strncpy(pdir, rest, sizeof pdir - 1);
        else if (!strcmp(key, "plant_id")) strncpy(pid, rest, sizeof pid - 1);
        else if (!strcmp(key, "plant_guid")) strncpy(pguid, rest, sizeof pguid - 1);
        else if (!strcmp(key, "reg_dir")) strncpy(rdir, rest, sizeof rdir - 1);
        else if (!strcmp(key, "reg_id")) strncpy(rid, rest, sizeof rid - 1);
        else if (!strcmp(key, "reg_guid")) strncpy(rguid, rest, sizeof rguid - 1);
        else if (!strcmp(key, "p")) p = atoi(rest);
        else if (!strcmp(key, "m")) m = atoi(rest);
        else if (!strcmp(key, "ts")) ts = atof(rest);
        else if (!strcmp(key, "timing")) timing = atoi(rest);
        else if (!strcmp(key, "plant_sigma")) read_list(rest, ps);
        else if (!strcmp(key, "plant_e")) read_list(rest, pe);
        else if (!strcmp(key, "plant_u")) read_list(rest, pu);
        else if (!strcmp(key, "reg_sigma")) read_list(rest, rs);
        else if (!strcmp(key, "reg_e")) read_list(rest, re);
        else if (!strcmp(key, "reg_u")) read_list(rest, ru);
        else if (!strcmp(key, "sigma")) {
            for (char *t = strtok(rest, " \t"); t && K < MAXK; t = strtok(NULL, " \t")) sigma[K++] = atoi(t);
        } else die("unknown key in the config", key);
    }
    fclose(cfg);
    if (p <= 0 || m <= 0 || p > MAXV || m > MAXV || ts <= 0 || K == 0) die("incomplete config", argv[1]);

    Fmu plant, reg;
    load(&plant, pdir, pid, pguid, "plant");
    load(&reg, rdir, rid, rguid, "regulator");
    double e[MAXV], u[MAXV];
    struct timespec t_start, t_end;
    clock_gettime(CLOCK_MONOTONIC, &t_start);
    for (int k = 0; k < K; k++) {
        double t = k * ts; /* from the integer counter, never accumulated */
        fmi2Integer s = sigma[k];
        if (plant.set_integer(plant.c, ps, 1, &s) > fmi2Warning || reg.set_integer(reg.c, rs, 1, &s) > fmi2Warning)
            die("fmi2SetInteger(sigma) failed", NULL);
        if (plant.get_real(plant.c, pe, p, e) > fmi2Warning) die("fmi2GetReal(e) failed", NULL);
        if (reg.set_real(reg.c, re, p, e) > fmi2Warning) die("fmi2SetReal(e) failed", NULL);
        if (reg.get_real(reg.c, ru, m, u) > fmi2Warning) die("fmi2GetReal(u) failed", NULL);
        if (plant.set_real(plant.c, pu, m, u) > fmi2Warning) die("fmi2SetReal(u) failed", NULL);
        if (!timing || k == K - 1) {
            printf("%d", k);
            for (int j = 0; j < p; j++) printf(" %.17g", e[j]);
            printf("\n");
        }
        if (plant.do_step(plant.c, t, ts, 1) > fmi2Warning || reg.do_step(reg.c, t, ts, 1) > fmi2Warning) {
            fprintf(stderr, "swreg_fmi_host: fmi2DoStep refused at sample %d\n", k);
            return 1;
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &t_end);
    if (timing)
        printf("ns_per_sample %.3f\n",
               ((double)(t_end.tv_sec - t_start.tv_sec) * 1e9 + (double)(t_end.tv_nsec - t_start.tv_nsec)) / K);
    plant.terminate(plant.c);
    reg.terminate(reg.c);
    plant.free_instance(plant.c);
    reg.free_instance(reg.c);
    free(sigma);
    return 0;
}
