/* A minimal native FMI 2.0 co-simulation host for tests/hosts/test_native_hosts.py (compiled by the test).
 *
 * fmi2_host FMU_DIR MODEL_ID CYCLES STEPS STEP INPUT_VR INPUT_VALUE OUTPUT_VR
 *
 * FMU_DIR is an unpacked FMU. Each cycle dlopens binaries/linux64/MODEL_ID.so, instantiates, sets the
 * input, initializes, makes STEPS steps of STEP s, reads the output, terminates, frees and dlcloses,
 * all in this one process, which links no Python. After each cycle it prints one line:
 *
 *   cycle I instantiate OK|NULL status S output V threads T rss_kb R libpython P interpreters N path L
 *
 * S is the worst fmi2Status of the cycle's calls, T the threads of the process, R its resident memory,
 * P the number of distinct libpythonX.Y shared libraries mapped (L the first, or -), N the Python
 * interpreters alive
 * (PyInterpreterState_Head/Next, -1 when no Python is loaded). Log messages of the FMU are printed as
 * "log STATUS MESSAGE". Exit code 0 unless the host itself failed (no FMU binary, a missing function).
 * The FMU's GUID is not checked by its binary, so none is passed. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef int fmi2Status; /* fmi2OK 0 ... fmi2Fatal 4 */
typedef struct {
    void (*logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} Callbacks;

typedef fmi2Component (*Instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int);
typedef void (*FreeInstance)(fmi2Component);
typedef fmi2Status (*SetupExperiment)(fmi2Component, int, double, double, int, double);
typedef fmi2Status (*NoArgument)(fmi2Component);
typedef fmi2Status (*SetReal)(fmi2Component, const fmi2ValueReference *, size_t, const double *);
typedef fmi2Status (*GetReal)(fmi2Component, const fmi2ValueReference *, size_t, double *);
typedef fmi2Status (*DoStep)(fmi2Component, double, double, int);

static void logger(void *env, const char *name, fmi2Status status, const char *category, const char *format, ...)
{
    (void)env, (void)name, (void)category;
    va_list args;
    va_start(args, format);
    printf("log %d ", status);
    vprintf(format, args);
    printf("\n");
    va_end(args);
    fflush(stdout);
}

static long status_field(const char *key)
{
    FILE *f = fopen("/proc/self/status", "r");
    char line[256];
    long value = -1;
    size_t n = strlen(key);
    while (f && fgets(line, sizeof line, f))
        if (strncmp(line, key, n) == 0) value = strtol(line + n, NULL, 10);
    if (f) fclose(f);
    return value;
}

/* Distinct shared libpythonX.Y mapped into this process; the first in first[]. */
static int libpython_count(char *first, size_t size)
{
    FILE *f = fopen("/proc/self/maps", "r");
    char line[4096], seen[16][1024];
    int count = 0;
    while (f && fgets(line, sizeof line, f)) {
        char *path = strchr(line, '/');
        if (path == NULL) continue;
        path[strcspn(path, "\n")] = '\0';
        const char *base = strrchr(path, '/') + 1;
        if (strncmp(base, "libpython", 9) != 0 || base[9] < '0' || base[9] > '9') continue;
        int known = 0;
        for (int i = 0; i < count; i++) known |= strcmp(seen[i], path) == 0;
        if (!known && count < 16) snprintf(seen[count++], sizeof seen[0], "%s", path);
    }
    if (f) fclose(f);
    snprintf(first, size, "%s", count ? seen[0] : "-");
    return count;
}

static int interpreter_count(void)
{
    void *(*head)(void) = (void *(*)(void))dlsym(RTLD_DEFAULT, "PyInterpreterState_Head");
    void *(*next)(void *) = (void *(*)(void *))dlsym(RTLD_DEFAULT, "PyInterpreterState_Next");
    if (head == NULL || next == NULL) return -1;
    int n = 0;
    for (void *i = head(); i != NULL; i = next(i)) n++;
    return n;
}

#define NEED(type, name)                                                                                   \
    type name = (type)dlsym(lib, #name);                                                                   \
    if (name == NULL) {                                                                                    \
        fprintf(stderr, "no %s in %s\n", #name, path);                                                     \
        return 2;                                                                                          \
    }
#define WORST(call)                                                                                        \
    do {                                                                                                   \
        fmi2Status s_ = (call);                                                                            \
        if (s_ > worst) worst = s_;                                                                        \
    } while (0)

int main(int argc, char **argv)
{
    if (argc != 9) {
        fprintf(stderr, "usage: %s FMU_DIR MODEL_ID CYCLES STEPS STEP INPUT_VR INPUT_VALUE OUTPUT_VR\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1], *id = argv[2];
    int cycles = atoi(argv[3]), steps = atoi(argv[4]);
    double h = atof(argv[5]), input = atof(argv[7]);
    fmi2ValueReference in_vr = (fmi2ValueReference)atoi(argv[6]), out_vr = (fmi2ValueReference)atoi(argv[8]);
    char path[4096], resources[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    Callbacks callbacks = {logger, calloc, free, NULL, NULL};

    for (int cycle = 1; cycle <= cycles; cycle++) {
        void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (lib == NULL) {
            fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
            return 2;
        }
        NEED(Instantiate, fmi2Instantiate)
        NEED(FreeInstance, fmi2FreeInstance)
        NEED(SetupExperiment, fmi2SetupExperiment)
        NEED(NoArgument, fmi2EnterInitializationMode)
        NEED(NoArgument, fmi2ExitInitializationMode)
        NEED(NoArgument, fmi2Terminate)
        NEED(SetReal, fmi2SetReal)
        NEED(GetReal, fmi2GetReal)
        NEED(DoStep, fmi2DoStep)
        fmi2Status worst = 0;
        double output = 0.0 / 0.0;
        fmi2Component c = fmi2Instantiate("arm", 1 /* fmi2CoSimulation */, "", resources, &callbacks, 0, 1);
        if (c != NULL) {
            WORST(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0));
            WORST(fmi2SetReal(c, &in_vr, 1, &input));
            WORST(fmi2EnterInitializationMode(c));
            WORST(fmi2ExitInitializationMode(c));
            for (int k = 0; k < steps && worst <= 1; k++) WORST(fmi2DoStep(c, k * h, h, 1));
            WORST(fmi2GetReal(c, &out_vr, 1, &output));
            WORST(fmi2Terminate(c));
            fmi2FreeInstance(c);
        }
        if (dlclose(lib) != 0) {
            fprintf(stderr, "dlclose: %s\n", dlerror());
            return 2;
        }
        char libpython[1024];
        int n_libpython = libpython_count(libpython, sizeof libpython);
        printf("cycle %d instantiate %s status %d output %.17g threads %ld rss_kb %ld libpython %d interpreters %d "
               "path %s\n", cycle, c ? "OK" : "NULL", worst, output, status_field("Threads:"), status_field("VmRSS:"),
               n_libpython, interpreter_count(), libpython);
        fflush(stdout);
    }
    return 0;
}
