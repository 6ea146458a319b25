/* A native FMI 2.0 host with threads, for tests/fmu/test_standalone_instances.py (compiled by the test):
 * do instances of the standalone FMU share anything?
 *
 * fmi2_threads_host BINARY RESOURCE_URI INSTANCES STOP STEPS ALONE VR_P1 VR_P5 VR_P9 VR_TAU OUT_FIRST OUT_COUNT
 *
 * Instance k runs the pressures of planar_bending (Sec. 5.4: p[9] = 6 bar from 0 s, p[5] = 5 bar from
 * 3.2 s, p[1] = 5 bar from 7.55 s of 12 s), compressed into STOP seconds and scaled by 1 - k / (2
 * INSTANCES), with a force of k / 2 N on the actuator of VR_TAU, so that no two instances run the same
 * numbers (the pressures are rate-limited alike at first), in STEPS doSteps; at the middle step it
 * takes its FMU state, serializes it, restores it from the bytes and frees it. After every step it reads
 * the OUT_COUNT outputs from value reference OUT_FIRST on. With ALONE 1, every instance runs alone
 * first (one at a time, in this thread); then all of them run at once, one thread each, released
 * together by a barrier once all are initialized. One line per instance:
 *
 *   instance K status S identical I checksum C
 *
 * S the worst fmi2Status of its calls, I 1 when the outputs of the threaded run are bitwise those of the
 * run alone (-1 without ALONE), C the FNV-1a hash of its threaded outputs. Exit code 0 when every instance is
 * identical with status 0, 1 otherwise, 2 when the host itself failed. */
#define _GNU_SOURCE
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>

#include "fmi2_api.h"

static fmi2_api api;
static const char *resources;
static int instances, steps, out_first, out_count;
static double stop;
static fmi2ValueReference in_vr[4];   /* p[1], p[5], p[9], the instance's tau */
static pthread_barrier_t barrier;

typedef struct {
    int index, threaded, status;
    double *outputs;   /* steps x out_count */
    fmi2_log_box log;
} run;

static void worst(run *r, fmi2Status status)
{
    if ((int)status > r->status) r->status = status;
}

/* The pressures of planar_bending at t, compressed into [0, stop) and scaled. */
/* The inputs of instance k at t: the pressures of planar_bending compressed into [0, stop) and scaled,
 * and its force. */
static void inputs(int k, double t, double *u)
{
    const double scale = 1.0 - k / (2.0 * instances);
    u[0] = t >= 7.55 / 12.0 * stop ? 5.0 * scale : 0.0;
    u[1] = t >= 3.2 / 12.0 * stop ? 5.0 * scale : 0.0;
    u[2] = 6.0 * scale;
    u[3] = 0.5 * k;
}

static void round_trip_state(run *r, fmi2Component c)
{
    fmi2FMUstate state = NULL, copy = NULL;
    size_t size = 0;
    worst(r, api.GetFMUstate(c, &state));
    worst(r, api.SerializedFMUstateSize(c, state, &size));
    fmi2Byte *bytes = malloc(size ? size : 1);
    if (!bytes) { worst(r, fmi2Fatal); return; }
    worst(r, api.SerializeFMUstate(c, state, bytes, size));
    worst(r, api.DeSerializeFMUstate(c, bytes, size, &copy));
    worst(r, api.SetFMUstate(c, copy));
    worst(r, api.FreeFMUstate(c, &copy));
    worst(r, api.FreeFMUstate(c, &state));
    free(bytes);
}

static void *simulate(void *arg)
{
    run *r = arg;
    char name[32];
    snprintf(name, sizeof name, "arm%d", r->index);
    fmi2CallbackFunctions functions = fmi2_callbacks(&r->log);
    fmi2Component c = api.Instantiate(name, fmi2CoSimulation, "", resources, &functions, fmi2False, fmi2False);
    if (!c) worst(r, fmi2Fatal);
    else {
        worst(r, api.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        worst(r, api.EnterInitializationMode(c));
        worst(r, api.ExitInitializationMode(c));
    }
    if (r->threaded) pthread_barrier_wait(&barrier);
    if (!c) return NULL;
    const double h = stop / steps;
    fmi2ValueReference *out_vr = malloc(sizeof *out_vr * (size_t)out_count);
    if (!out_vr) { worst(r, fmi2Fatal); api.FreeInstance(c); return NULL; }
    for (int k = 0; k < out_count; k++) out_vr[k] = (fmi2ValueReference)(out_first + k);
    for (int j = 0; j < steps; j++) {
        double u[4];
        inputs(r->index, j * h, u);
        worst(r, api.SetReal(c, in_vr, 4, u));
        worst(r, api.DoStep(c, j * h, h, fmi2True));
        worst(r, api.GetReal(c, out_vr, (size_t)out_count, r->outputs + (size_t)j * out_count));
        if (j == steps / 2) round_trip_state(r, c);
    }
    worst(r, api.Terminate(c));
    api.FreeInstance(c);
    free(out_vr);
    return NULL;
}

static uint64_t fnv1a(const void *data, size_t n)
{
    const unsigned char *p = data;
    uint64_t h = 1469598103934665603ULL;
    for (size_t k = 0; k < n; k++) h = (h ^ p[k]) * 1099511628211ULL;
    return h;
}

int main(int argc, char **argv)
{
    if (argc != 13) {
        fprintf(stderr, "usage: %s BINARY RESOURCE_URI INSTANCES STOP STEPS ALONE VR_P1 VR_P5 VR_P9 VR_TAU OUT_FIRST "
                "OUT_COUNT\n", argv[0]);
        return 2;
    }
    resources = argv[2];
    instances = atoi(argv[3]);
    stop = atof(argv[4]);
    steps = atoi(argv[5]);
    const int with_alone = atoi(argv[6]);
    for (int k = 0; k < 4; k++) in_vr[k] = (fmi2ValueReference)atoi(argv[7 + k]);
    out_first = atoi(argv[11]);
    out_count = atoi(argv[12]);
    if (instances < 1 || steps < 1 || out_count < 1 || !(stop > 0.0) || fmi2_api_load(&api, argv[1])) return 2;
    const size_t values = (size_t)steps * (size_t)out_count;
    run *alone = calloc((size_t)instances, sizeof *alone), *together = calloc((size_t)instances, sizeof *together);
    pthread_t *threads = calloc((size_t)instances, sizeof *threads);
    if (!alone || !together || !threads || pthread_barrier_init(&barrier, NULL, (unsigned)instances)) return 2;
    for (int i = 0; i < instances; i++) {
        alone[i] = (run){.index = i, .threaded = 0, .outputs = calloc(values, sizeof(double))};
        together[i] = (run){.index = i, .threaded = 1, .outputs = calloc(values, sizeof(double))};
        if (!alone[i].outputs || !together[i].outputs) return 2;
    }
    for (int i = 0; i < instances && with_alone; i++) simulate(&alone[i]);
    for (int i = 0; i < instances; i++)
        if (pthread_create(&threads[i], NULL, simulate, &together[i])) return 2;
    for (int i = 0; i < instances; i++) pthread_join(threads[i], NULL);
    int failed = 0;
    for (int i = 0; i < instances; i++) {
        const int status = alone[i].status > together[i].status ? alone[i].status : together[i].status;
        const int identical =
            with_alone ? memcmp(alone[i].outputs, together[i].outputs, values * sizeof(double)) == 0 : -1;
        printf("instance %d status %d identical %d checksum %016llx\n", i, status, identical,
               (unsigned long long)fnv1a(together[i].outputs, values * sizeof(double)));
        if (status != fmi2OK)
            printf("  last message: %s\n", alone[i].log.count ? alone[i].log.last : together[i].log.last);
        failed |= status != fmi2OK || !identical;
        free(alone[i].outputs);
        free(together[i].outputs);
    }
    pthread_barrier_destroy(&barrier);
    free(alone);
    free(together);
    free(threads);
    return failed;
}
