/*
 * swreg_host.h: what swreg's FMI 2.0 and FMI 3.0 C hosts share (swreg, MIT licence): loading an FMU's binary
 * (LoadLibrary/GetProcAddress on Windows, dlopen/dlsym elsewhere), the binary folders of the platform the host
 * is built for, a monotonic clock, the config parser, and the closed loop (host_main).
 *
 * Define SWREG_HOST_NAME (the program's name, for messages) before including this file.  The host's main is
 * host_main (the loop below); the host defines, for its FMI version, the type Fmu (before including this file) and
 * host_open, host_exchange, host_step and host_close.
 *
 * CONFIG is a text file of "key values..." lines (written by cosim.interop.c_host.write_host_config):
 *   plant_dir DIR / plant_id ID / plant_guid GUID   (extracted FMU folder, modelIdentifier, guid or token)
 *   reg_dir DIR / reg_id ID / reg_guid GUID
 *   p P / m M / ts TS
 *   plant_sigma VR / plant_e VR.. / plant_u VR..
 *   reg_sigma VR / reg_e VR.. / reg_u VR..
 *   sigma S0 S1 ... (one mode per sample)
 *   timing 1       (optional: print only the last sample, then "ns_per_sample X" for the loop alone)
 */
#ifndef SWREG_HOST_H
#define SWREG_HOST_H

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
#else
#include <dlfcn.h>
#include <time.h>
#endif

/* The folder under binaries/ (FMI 2.0 and FMI 3.0) and the library extension of this build's platform. */
#if defined(_WIN32) && (defined(__x86_64__) || defined(_M_X64))
#define SWREG_FMI2_PLATFORM "win64"
#define SWREG_FMI3_PLATFORM "x86_64-windows"
#define SWREG_LIB_EXT ".dll"
#elif defined(__APPLE__) && (defined(__aarch64__) || defined(__arm64__))
#define SWREG_FMI2_PLATFORM "aarch64-darwin"
#define SWREG_FMI3_PLATFORM "aarch64-darwin"
#define SWREG_LIB_EXT ".dylib"
#elif defined(__APPLE__) && defined(__x86_64__)
#define SWREG_FMI2_PLATFORM "darwin64"
#define SWREG_FMI3_PLATFORM "x86_64-darwin"
#define SWREG_LIB_EXT ".dylib"
#elif defined(__linux__) && defined(__aarch64__)
#define SWREG_FMI2_PLATFORM "aarch64-linux"
#define SWREG_FMI3_PLATFORM "aarch64-linux"
#define SWREG_LIB_EXT ".so"
#elif defined(__linux__) && defined(__x86_64__)
#define SWREG_FMI2_PLATFORM "linux64"
#define SWREG_FMI3_PLATFORM "x86_64-linux"
#define SWREG_LIB_EXT ".so"
#else
#error "swreg's C hosts know the binary folders of x86-64 and aarch64 Linux and macOS, and x86-64 Windows"
#endif

#define MAXV 64
#define MAXK 1000000

static void die(const char *what, const char *detail) {
    fprintf(stderr, SWREG_HOST_NAME ": %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
    exit(2);
}

/* Load binaries/<platform>/<id><ext> of the extracted FMU in dir; dies with the loader's message. */
static void *host_load_library(const char *dir, const char *platform, const char *id) {
    char path[4500]; /* a HostFmu folder, id and the platform fit */
    snprintf(path, sizeof path, "%s/binaries/%s/%s%s", dir, platform, id, SWREG_LIB_EXT);
#ifdef _WIN32
    HMODULE lib = LoadLibraryA(path);
    if (!lib) {
        char msg[4600];
        snprintf(msg, sizeof msg, "%s (error %lu)", path, (unsigned long)GetLastError());
        die("cannot load the FMU binary", msg);
    }
    return (void *)lib;
#else
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) die("cannot load the FMU binary (a pythonfmu FMU needs libpython preloaded: see swreg doctor)", dlerror());
    return lib;
#endif
}

/* The address of the FMI function `name` in `lib`; dies when it is missing. */
static void *sym(void *lib, const char *name) {
#ifdef _WIN32
    void *f = (void *)(uintptr_t)GetProcAddress((HMODULE)lib, name);
#else
    void *f = dlsym(lib, name);
#endif
    if (!f) die("missing FMI function", name);
    return f;
}

/* Nanoseconds of a monotonic clock. */
static double host_now_ns(void) {
#ifdef _WIN32
    LARGE_INTEGER count, freq;
    QueryPerformanceCounter(&count);
    QueryPerformanceFrequency(&freq);
    return (double)count.QuadPart * 1e9 / (double)freq.QuadPart;
#else
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
#endif
}

/* One FMU of the config: extracted folder, modelIdentifier, guid (FMI 3.0: instantiation token), value refs. */
typedef struct {
    char dir[4096], id[256], guid[256];
    uint32_t sigma[MAXV], e[MAXV], u[MAXV];
} HostFmu;

typedef struct {
    HostFmu plant, reg;
    int p, m, K, timing;
    double ts;
    int *sigma; /* K modes, malloc'ed */
} HostConfig;

static void read_list(char *rest, uint32_t *out) {
    int n = 0;
    for (char *t = strtok(rest, " \t\n"); t && n < MAXV; t = strtok(NULL, " \t\n")) out[n++] = (uint32_t)atol(t);
}

/* Read the config file `path` into c; dies with a message on anything incomplete or unknown. */
static void host_read_config(const char *path, HostConfig *c) {
    static char line[1 << 22];
    FILE *cfg = fopen(path, "r");
    if (!cfg) die("cannot open", path);
    memset(c, 0, sizeof *c);
    c->sigma = malloc(sizeof(int) * MAXK);
    if (!c->sigma) die("out of memory", NULL);
    while (fgets(line, sizeof line, cfg)) {
        char key[64];
        int off = 0;
        if (sscanf(line, "%63s %n", key, &off) != 1) continue;
        char *rest = line + off;
        rest[strcspn(rest, "\r\n")] = 0;
        HostFmu *f = !strncmp(key, "plant_", 6) ? &c->plant : !strncmp(key, "reg_", 4) ? &c->reg : NULL;
        const char *field = f == &c->plant ? key + 6 : f == &c->reg ? key + 4 : key;
        if (f && !strcmp(field, "dir")) strncpy(f->dir, rest, sizeof f->dir - 1);
        else if (f && !strcmp(field, "id")) strncpy(f->id, rest, sizeof f->id - 1);
        else if (f && !strcmp(field, "guid")) strncpy(f->guid, rest, sizeof f->guid - 1);
        else if (f && !strcmp(field, "sigma")) read_list(rest, f->sigma);
        else if (f && !strcmp(field, "e")) read_list(rest, f->e);
        else if (f && !strcmp(field, "u")) read_list(rest, f->u);
        else if (!f && !strcmp(key, "p")) c->p = atoi(rest);
        else if (!f && !strcmp(key, "m")) c->m = atoi(rest);
        else if (!f && !strcmp(key, "ts")) c->ts = atof(rest);
        else if (!f && !strcmp(key, "timing")) c->timing = atoi(rest);
        else if (!f && !strcmp(key, "sigma")) {
            for (char *t = strtok(rest, " \t"); t && c->K < MAXK; t = strtok(NULL, " \t")) c->sigma[c->K++] = atoi(t);
        } else die("unknown key in the config", key);
    }
    fclose(cfg);
    if (c->p <= 0 || c->m <= 0 || c->p > MAXV || c->m > MAXV || c->ts <= 0 || c->K == 0) die("incomplete config", path);
}

/* The host's start: the command line "NAME CONFIG" and the config it names, read into c. */
static void host_start(int argc, char **argv, HostConfig *c) {
    if (argc != 2) die("usage: " SWREG_HOST_NAME " CONFIG", NULL);
    host_read_config(argv[1], c);
}

/* The line of sample k: k, then e[1..p] with 17 significant digits (with timing, the last sample's only). */
static void host_print_sample(const HostConfig *c, int k, const double *e) {
    if (c->timing && k != c->K - 1) return;
    printf("%d", k);
    for (int j = 0; j < c->p; j++) printf(" %.17g", e[j]);
    printf("\n");
}

/* What each host defines for its FMI version. */
/* Load, instantiate and initialize the FMU h of the config as f; dies on a failure. */
static void host_open(Fmu *f, const HostFmu *h, const char *instance);
/* Sample k before the output line: sigma to both, e from the plant to the regulator, u from it to the plant. */
static void host_exchange(Fmu *plant, Fmu *reg, const HostConfig *c, int k, double *e, double *u);
/* Sample k after the output line: both FMUs step from t = k ts over ts; 0, or the exit code of a refusal. */
static int host_step(Fmu *plant, Fmu *reg, const HostConfig *c, int k);
/* Terminate and free the instance. */
static void host_close(Fmu *f);

/* The closed loop of both hosts: "host CONFIG" prints one line a sample: k, then e[1..p] (17 digits). */
static int host_main(int argc, char **argv) {
    HostConfig c;
    Fmu plant, reg;
    double e[MAXV], u[MAXV];
    host_start(argc, argv, &c);
    host_open(&plant, &c.plant, "plant");
    host_open(&reg, &c.reg, "regulator");
    double t_start = host_now_ns();
    for (int k = 0; k < c.K; k++) {
        host_exchange(&plant, &reg, &c, k, e, u);
        host_print_sample(&c, k, e);
        int rc = host_step(&plant, &reg, &c, k);
        if (rc) return rc;
    }
    if (c.timing) printf("ns_per_sample %.3f\n", (host_now_ns() - t_start) / c.K);
    host_close(&plant);
    host_close(&reg);
    free(c.sigma);
    return 0;
}

#endif
