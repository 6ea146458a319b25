/* The benchmark's C host (bench_fmus.py compiles it with the kernel, the CVODE driver and the C slave).
 *
 *   bench_host fmu UNPACKED_FMU MODEL_ID STEP STOP EVENTS
 *   bench_host pair UNPACKED_FMU MODEL_ID MODEL_FILE STEP STOP EVENTS
 *
 * EVENTS is a text file of lines "t vr value": from time t on, the input of value reference vr holds
 * value (the inputs tau[k], p[k], tip[i].F*, whose value references are the same in both kinds of FMU).
 * The host steps from 0 to STOP in steps of STEP, setting the inputs due at a communication point
 * before the step from it.
 *
 * fmu: dlopens binaries/linux64/MODEL_ID.so as a native FMI host does, instantiates, initializes and
 * steps; every doStep is timed alone. Prints one line
 *   load_first_ms L step_us S steps N rss_kb R hwm_kb H status W
 * L: from before dlopen to the end of the first doStep; S: the mean time of the other doSteps; R, H: the
 * process's resident memory at the end and its peak; W: the worst status of the calls.
 *
 * pair: the same, and beside it, step by step, the same integration without an FMU around it: a C
 * slave (slave.h) made from MODEL_FILE and initialized, whose CVODE solver is then driven directly
 * (ca_solver_set_inputs when an input changes, ca_solver_advance per step), each advance timed alone.
 * The two alternate which goes first at each step, so that both see the same machine. The line ends
 * with "raw_step_us S'": S - S' is what a doStep costs beyond its integration. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "slave.h"

typedef void *fmi2Component;
typedef struct {
    void (*logger)(void *, const char *, int, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, int);
    void *componentEnvironment;
} Callbacks;

typedef struct {
    double t;
    uint32_t vr;
    double value;
} event;

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int read_events(const char *path, event **out)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        fprintf(stderr, "bench_host: cannot read %s\n", path);
        exit(2);
    }
    int count = 0, cap = 64;
    event *e = malloc(sizeof(event) * cap);
    while (fscanf(f, "%lf %u %lf", &e[count].t, &e[count].vr, &e[count].value) == 3)
        if (++count == cap) e = realloc(e, sizeof(event) * (cap *= 2));
    fclose(f);
    *out = e;
    return count;
}

static long status_kb(const char *key)
{
    FILE *f = fopen("/proc/self/status", "r");
    char line[256];
    long value = -1;
    while (f && fgets(line, sizeof line, f))
        if (strncmp(line, key, strlen(key)) == 0) value = strtol(line + strlen(key), NULL, 10);
    if (f) fclose(f);
    return value;
}

static void fmu_logger(void *env, const char *name, int status, const char *category, const char *format, ...)
{
    (void)env, (void)name, (void)category, (void)format;
    if (status > 1) fprintf(stderr, "bench_host: the FMU logged status %d\n", status);
}

static int worst(int a, int b) { return a > b ? a : b; }

static void *symbol(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "bench_host: the FMU has no %s\n", name);
        exit(2);
    }
    return f;
}

typedef fmi2Component (*Instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int);
typedef int (*Setup)(fmi2Component, int, double, int, double);
typedef int (*NoArgument)(fmi2Component);
typedef int (*SetReal)(fmi2Component, const uint32_t *, size_t, const double *);
typedef int (*DoStep)(fmi2Component, double, double, int);

/* An FMU instance stepped through its fmi2 functions. */
typedef struct {
    fmi2Component c;
    NoArgument terminate;
    SetReal set_real;
    DoStep do_step;
    void (*free_instance)(fmi2Component);
    int status;   /* the worst status so far */
} fmu;

static int fmu_open(fmu *f, const char *dir, const char *id)
{
    char path[4096], uri[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "bench_host: %s\n", dlerror());
        return 2;
    }
    Instantiate instantiate = (Instantiate)symbol(lib, "fmi2Instantiate");
    Setup setup = (Setup)symbol(lib, "fmi2SetupExperiment");
    NoArgument enter = (NoArgument)symbol(lib, "fmi2EnterInitializationMode");
    NoArgument exit_init = (NoArgument)symbol(lib, "fmi2ExitInitializationMode");
    f->terminate = (NoArgument)symbol(lib, "fmi2Terminate");
    f->set_real = (SetReal)symbol(lib, "fmi2SetReal");
    f->do_step = (DoStep)symbol(lib, "fmi2DoStep");
    f->free_instance = (void (*)(fmi2Component))symbol(lib, "fmi2FreeInstance");
    static const Callbacks callbacks = {fmu_logger, calloc, free, NULL, NULL};
    f->c = instantiate("bench", 1, "", uri, &callbacks, 0, 0);
    if (!f->c) {
        fprintf(stderr, "bench_host: fmi2Instantiate returned NULL\n");
        return 2;
    }
    f->status = setup(f->c, 0, 0.0, 0, 0.0);
    f->status = worst(f->status, enter(f->c));
    f->status = worst(f->status, exit_init(f->c));
    return 0;
}

static void fmu_set(fmu *f, const event *e) { f->status = worst(f->status, f->set_real(f->c, &e->vr, 1, &e->value)); }

static double fmu_step(fmu *f, double t, double h)
{
    const double t0 = now();
    f->status = worst(f->status, f->do_step(f->c, t, h, 1));
    return now() - t0;
}

static int fmu_close(fmu *f)
{
    f->status = worst(f->status, f->terminate(f->c));
    f->free_instance(f->c);
    return f->status;
}

static void raw_log(void *env, int status, const char *message)
{
    (void)env;
    if (status > 1) fprintf(stderr, "bench_host: the slave logged: %s\n", message);
}

/* The integration of a doStep alone: the CVODE solver of an initialized C slave, driven directly. */
typedef struct {
    ca_slave *s;
    ca_solver *solver;
    int n;
    double *input;     /* the inputs as the events set them, in value-reference order (tau, p, tip forces) */
    double *p_cmd;     /* the pressure commands held since t_ref */
    double *p_start;   /* the rate limiter's output at t_ref */
    double *x;
    double rate, t_ref;
    int changed;
} raw;

static int raw_open(raw *r, const char *model_file)
{
    r->s = ca_slave_new_from_file(model_file, raw_log, NULL);
    if (!r->s || ca_slave_setup_experiment(r->s, 0.0) || ca_slave_enter_initialization(r->s) ||
        ca_slave_exit_initialization(r->s)) {
        fprintf(stderr, "bench_host: the C slave could not be initialized from %s\n", model_file);
        return 2;
    }
    r->solver = ca_slave_solver(r->s);
    r->n = 3 * ca_slave_n_sections(r->s);
    r->input = calloc(3 * r->n, sizeof(double));   /* n tau, n p, 3 force components per section tip */
    r->p_cmd = calloc(r->n, sizeof(double));
    r->p_start = calloc(r->n, sizeof(double));
    r->x = malloc(sizeof(double) * 2 * r->n);
    r->rate = NAN, r->t_ref = 0.0, r->changed = 0;
    for (uint32_t vr = 0; vr < ca_slave_n_variables(r->s); vr++)
        if (strcmp(ca_slave_name(r->s, vr), "pressure_rate") == 0) ca_slave_get_real(r->s, &vr, 1, &r->rate);
    return 0;
}

static int raw_set(raw *r, const event *e)
{
    if (e->vr >= (uint32_t)(3 * r->n)) {
        fprintf(stderr, "bench_host: value reference %u is not an input\n", e->vr);
        return 2;
    }
    r->input[e->vr] = e->value;
    r->changed = 1;
    return 0;
}

static double raw_step(raw *r, double t, double h)
{
    const double t0 = now();
    const int n = r->n;
    if (r->changed) {   /* hold the new inputs from t on, the limiter starting where it is at t */
        for (int j = 0; j < n; j++) r->p_start[j] = ca_limited_pressure(t - r->t_ref, r->p_start[j], r->p_cmd[j], r->rate);
        memcpy(r->p_cmd, r->input + n, sizeof(double) * n);
        r->t_ref = t;
        ca_solver_set_inputs(r->solver, r->t_ref, r->input, r->p_cmd, r->p_start, r->input + 2 * n);
        r->changed = 0;
    }
    if (ca_solver_advance(r->solver, t + h, r->x)) {
        fprintf(stderr, "bench_host: %s\n", ca_solver_message(r->solver));
        exit(2);
    }
    return now() - t0;
}

static void raw_close(raw *r)
{
    free(r->input), free(r->p_cmd), free(r->p_start), free(r->x);
    ca_slave_free(r->s);
}

int main(int argc, char **argv)
{
    const int alone = argc == 7 && strcmp(argv[1], "fmu") == 0, pair = argc == 8 && strcmp(argv[1], "pair") == 0;
    if (!alone && !pair) {
        fprintf(stderr, "usage: bench_host fmu UNPACKED_FMU MODEL_ID STEP STOP EVENTS\n"
                        "       bench_host pair UNPACKED_FMU MODEL_ID MODEL_FILE STEP STOP EVENTS\n");
        return 2;
    }
    const int a = pair ? 5 : 4;   /* where STEP is */
    const double h = atof(argv[a]), stop = atof(argv[a + 1]);
    const long steps = lround(stop / h);
    event *e;
    const int count = read_events(argv[a + 2], &e);
    const double start = now();
    fmu f;
    raw r;
    if (fmu_open(&f, argv[2], argv[3]) || (pair && raw_open(&r, argv[4]))) return 2;
    double first = 0.0, fmu_time = 0.0, raw_time = 0.0;
    int next = 0;
    for (long k = 0; k < steps; k++) {
        const double t = k * h;
        for (; next < count && e[next].t <= t + 1e-9 * h; next++) {
            fmu_set(&f, &e[next]);
            if (pair && raw_set(&r, &e[next])) return 2;
        }
        /* in a pair, the two alternate which goes first: neither always finds the caches warm */
        if (pair && k % 2) raw_time += raw_step(&r, t, h);
        const double dt = fmu_step(&f, t, h);
        if (k == 0)
            first = now() - start;
        else
            fmu_time += dt;
        if (pair && !(k % 2)) raw_time += raw_step(&r, t, h);
    }
    const long rss = status_kb("VmRSS:"), hwm = status_kb("VmHWM:");
    const int status = fmu_close(&f);
    printf("load_first_ms %.4f step_us %.4f steps %ld rss_kb %ld hwm_kb %ld status %d", first * 1e3,
           steps > 1 ? fmu_time / (steps - 1) * 1e6 : 0.0, steps, rss, hwm, status);
    if (pair) {
        printf(" raw_step_us %.4f", raw_time / steps * 1e6);
        raw_close(&r);
    }
    printf("\n");
    free(e);
    return 0;
}
