/* A native FMI 2.0 host that tries to break the standalone FMU, for tests/fmu/test_standalone_hardened.py
 * (compiled by the test, with the FMU's C sources, under AddressSanitizer and UndefinedBehaviorSanitizer).
 *
 * fmi2_fuzz_host BINARY RESOURCES OTHER_RESOURCES WORKDIR N_IN N_OUT N_PAR SEQUENCES CALLS SEED PARTS
 *
 * RESOURCES is the FMU's resources folder, OTHER_RESOURCES that of another FMU of the same binary (an arm
 * of another number of sections), WORKDIR a folder for damaged model files. The value references are
 * those of variables.py: N_IN inputs (tau, p, tip forces), then N_OUT outputs, then N_PAR parameters.
 * PARTS, a comma-separated list of these parts (or "all"), says which to run:
 *
 *   sequences: SEQUENCES random sequences of CALLS FMI calls, in and out of the FMI 2.0 co-simulation
 *     state machine, each checked against the status that state machine gives (fmi2.c: a call where it
 *     is not allowed is fmi2Error; a doStep with a bad argument, a non-finite input or refused
 *     parameters is fmi2Discard), never fmi2Fatal, and a log line for every status but fmi2OK;
 *   arguments: a NULL component for every function, NULL arrays, nvr = 0, unknown value references,
 *     wrong types, non-finite values, bad fmi2Instantiate arguments, a callbacks struct freed after
 *     fmi2Instantiate;
 *   states: FMU state buffers that are empty, truncated, padded, flipped at every byte, random, of the
 *     other FMU, or crafted with an intact check (fields out of range): each refused with fmi2Error and a
 *     message, the instance unchanged;
 *   restore: a state serialized and restored into a fresh instance (also one initialized with other
 *     parameters, and a terminated one) steps on bitwise as the instance it was taken from;
 *   models: model files empty, truncated, flipped, and crafted with an intact check: refused with a message.
 *
 * Prints "FAIL line L: ..." for every check that fails and last "checks C failures F"; exit code 0 when
 * F = 0, 1 otherwise, 2 when the host itself failed. */
#define _GNU_SOURCE
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <sys/stat.h>

#include "fmi2_api.h"

#define MAX_VARIABLES 4096
#define POOL 4              /* FMU states kept by a random sequence */
#define H (1.0 / 32.0)      /* s, the communication step */

static fmi2_api api;
static char uri[4096], other_uri[4096];
static const char *resources, *workdir;
static int n_in, n_out, n_par, n_var, n;   /* n actuators */
static double starts[MAX_VARIABLES];   /* the start values, read from a fresh instance */
static int checks, failures;
static uint64_t rng_state;

/* ------------------------------------------------------------------------------------ checking */

static uint64_t next_random(void)   /* xorshift64* */
{
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return rng_state * 2685821657736338717ULL;
}

static int below(int k) { return (int)(next_random() % (uint64_t)k); }
static double uniform(double a, double b) { return a + (b - a) * (double)(next_random() >> 11) / 9007199254740992.0; }

typedef struct {
    fmi2Component c;
    fmi2_log_box log;
    fmi2CallbackFunctions functions;
} instance;

#define NO_INSTANCE ((instance *)NULL)   /* a call with a NULL component: no instance to log through */

static void fail(int line, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    printf("FAIL line %d: ", line);
    vprintf(format, args);
    printf("\n");
    va_end(args);
    failures++;
}

#define CHECK(condition, ...) do { checks++; if (!(condition)) fail(__LINE__, __VA_ARGS__); } while (0)

/* A call's status against the expected one: never fmi2Fatal, a new log line unless fmi2OK (when there
 * is an instance to log through), and `text` in it when given. */
static void verdict(int line, const char *call, const instance *in, int before, int expected, int got, const char *text)
{
    checks++;
    const int logged = in ? in->log.count > before : 1;
    const char *last = in && in->log.count ? in->log.last : "";
    if (got == expected && got != fmi2Fatal && (got == fmi2OK || logged) && (!text || (logged && strstr(last, text))))
        return;
    fail(line, "%s: status %d, expected %d; %s; last message: %s%s%s", call, got, expected,
         logged ? "logged" : "no log line", last, text ? "; expected a message with: " : "", text ? text : "");
}

#define EXPECT(in, expected, text, call)                                                                    \
    do {                                                                                                   \
        const int before_ = (in) ? (in)->log.count : 0;                                                    \
        const int got_ = (int)(call);                                                                      \
        verdict(__LINE__, #call, (in), before_, (expected), got_, (text));                                 \
    } while (0)

static instance *instantiate(const char *location, const char *name)
{
    instance *in = calloc(1, sizeof *in);
    if (!in) exit(2);
    in->functions = fmi2_callbacks(&in->log);
    in->c = api.Instantiate(name, fmi2CoSimulation, "", location, &in->functions, fmi2False, fmi2False);
    if (!in->c) {
        printf("cannot instantiate %s from %s: %s\n", name, location, in->log.last);
        exit(2);
    }
    return in;
}

static void release(instance *in)
{
    if (!in) return;
    api.FreeInstance(in->c);
    free(in);
}

static void initialize(instance *in)
{
    EXPECT(in, fmi2OK, NULL, api.SetupExperiment(in->c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    EXPECT(in, fmi2OK, NULL, api.EnterInitializationMode(in->c));
    EXPECT(in, fmi2OK, NULL, api.ExitInitializationMode(in->c));
}

static fmi2ValueReference vr_p(int k) { return (fmi2ValueReference)(n + k - 1); }   /* p[k] */

/* The inputs of planar_bending (Sec. 5.4) compressed into 1 s: p[9], p[5], p[1] switched on in turn. */
static void planar_inputs(instance *in, double t)
{
    const fmi2ValueReference vr[3] = {vr_p(1), vr_p(5), vr_p(9)};
    const double p[3] = {t >= 0.63 ? 5.0 : 0.0, t >= 0.27 ? 5.0 : 0.0, 6.0};
    EXPECT(in, fmi2OK, NULL, api.SetReal(in->c, vr, 3, p));
}

static void read_outputs(instance *in, double *out)
{
    fmi2ValueReference vr[MAX_VARIABLES];
    for (int k = 0; k < n_out; k++) vr[k] = (fmi2ValueReference)(n_in + k);
    EXPECT(in, fmi2OK, NULL, api.GetReal(in->c, vr, (size_t)n_out, out));
}

/* `count` planar steps from step `first`, the outputs after each into out (count x n_out). */
static void planar_steps(instance *in, int first, int count, double *out)
{
    for (int j = first; j < first + count; j++) {
        planar_inputs(in, j * H);
        EXPECT(in, fmi2OK, NULL, api.DoStep(in->c, j * H, H, fmi2True));
        read_outputs(in, out + (size_t)(j - first) * n_out);
    }
}

static double *outputs(int count)
{
    double *out = calloc((size_t)count * (size_t)n_out, sizeof(double));
    if (!out) exit(2);
    return out;
}

static int same(const double *a, const double *b, int count)
{
    return memcmp(a, b, sizeof(double) * (size_t)count * (size_t)n_out) == 0;
}

/* The serialized FMU state of an instance now (its size in *size). */
static fmi2Byte *serialized(instance *in, size_t *size)
{
    fmi2FMUstate state = NULL;
    EXPECT(in, fmi2OK, NULL, api.GetFMUstate(in->c, &state));
    EXPECT(in, fmi2OK, NULL, api.SerializedFMUstateSize(in->c, state, size));
    fmi2Byte *bytes = malloc(*size);
    if (!bytes) exit(2);
    EXPECT(in, fmi2OK, NULL, api.SerializeFMUstate(in->c, state, bytes, *size));
    EXPECT(in, fmi2OK, NULL, api.FreeFMUstate(in->c, &state));
    return bytes;
}

/* Restore serialized bytes into an instance: deserialize, set, free. */
static void restore(instance *in, const fmi2Byte *bytes, size_t size)
{
    fmi2FMUstate state = NULL;
    EXPECT(in, fmi2OK, NULL, api.DeSerializeFMUstate(in->c, bytes, size, &state));
    EXPECT(in, fmi2OK, NULL, api.SetFMUstate(in->c, state));
    EXPECT(in, fmi2OK, NULL, api.FreeFMUstate(in->c, &state));
}

static uint64_t fnv1a(const void *bytes, size_t size)
{
    const unsigned char *p = bytes;
    uint64_t h = 1469598103934665603ULL;
    for (size_t k = 0; k < size; k++) h = (h ^ p[k]) * 1099511628211ULL;
    return h;
}

/* Make the trailing check of a model file or state (FNV-1a of every byte before it) intact again. */
static void seal(void *bytes, size_t size)
{
    const uint64_t check = fnv1a(bytes, size - 8);
    memcpy((unsigned char *)bytes + size - 8, &check, 8);
}

/* ------------------------------------------------------------------------- random sequences */

enum { INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED };

/* What the host expects of an instance: its state, time, non-finite inputs and parameters. */
typedef struct {
    int state, refused;
    double t;
    unsigned char nan_input[MAX_VARIABLES], bad_param[MAX_VARIABLES];
} expectation;

static int any(const unsigned char *flags, int count)
{
    for (int k = 0; k < count; k++) if (flags[k]) return 1;
    return 0;
}

static void random_sequences(int sequences, int calls)
{
    static const char *const CALLS[] = {"setup", "enter", "exit", "step", "step", "step", "bad_step", "set_input",
                                        "set_param", "set_bad_param", "set_output", "set_unknown", "get",
                                        "get_unknown", "wrong_type", "terminate", "reset", "get_state",
                                        "set_state", "serialize", "logging", "time"};
    const int n_calls = (int)(sizeof CALLS / sizeof *CALLS);
    int counts[sizeof CALLS / sizeof *CALLS] = {0};
    static expectation e, saved[POOL];
    fmi2FMUstate pool[POOL];
    for (int seq = 0; seq < sequences; seq++) {
        instance *in = instantiate(uri, "sequence");
        memset(&e, 0, sizeof e);
        int pooled = 0;
        for (int call = 0; call < calls; call++) {
            const int pick = below(n_calls);
            const char *what = CALLS[pick];
            counts[pick]++;
            fmi2Component c = in->c;
            const int s = e.state;
            if (!strcmp(what, "setup")) {
                EXPECT(in, s == INSTANTIATED ? fmi2OK : fmi2Error, NULL,
                       api.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
            } else if (!strcmp(what, "enter")) {
                EXPECT(in, s == INSTANTIATED ? fmi2OK : fmi2Error, NULL, api.EnterInitializationMode(c));
                if (s == INSTANTIATED) e.state = INITIALIZATION;
            } else if (!strcmp(what, "exit")) {
                const int refused = any(e.bad_param, n_var);
                EXPECT(in, s != INITIALIZATION ? fmi2Error : refused ? fmi2Error : fmi2OK, NULL,
                       api.ExitInitializationMode(c));
                if (s == INITIALIZATION) { e.state = STEPPING; e.refused = refused; e.t = 0.0; }
            } else if (!strcmp(what, "step")) {
                const int discard = e.refused || any(e.nan_input, n_var);
                EXPECT(in, s != STEPPING ? fmi2Error : discard ? fmi2Discard : fmi2OK, NULL,
                       api.DoStep(c, e.t, 1.0 / 30.0, fmi2True));
                if (s == STEPPING && !discard) e.t += 1.0 / 30.0;
            } else if (!strcmp(what, "bad_step")) {   /* a wrong time or a step size not finite > 0 */
                const double t[] = {e.t + 1.0, e.t - 0.5, NAN, e.t, e.t, e.t, e.t};
                const double h[] = {H, H, H, 0.0, -H, NAN, INFINITY};
                const int k = below(7);
                EXPECT(in, s == STEPPING ? fmi2Discard : fmi2Error, NULL, api.DoStep(c, t[k], h[k], fmi2True));
            } else if (!strcmp(what, "set_input")) {
                const fmi2ValueReference vr = (fmi2ValueReference)below(n_in);
                const double values[] = {uniform(0.0, 5.0), uniform(0.0, 5.0), NAN, INFINITY, -INFINITY};
                const double value = values[below(5)];
                EXPECT(in, s == TERMINATED ? fmi2Error : fmi2OK, NULL, api.SetReal(c, &vr, 1, &value));
                if (s != TERMINATED) e.nan_input[vr] = !isfinite(value);
            } else if (!strcmp(what, "set_param") || !strcmp(what, "set_bad_param")) {
                const fmi2ValueReference vr = (fmi2ValueReference)(n_in + n_out + below(n_par));
                const int bad = !strcmp(what, "set_bad_param");
                const double value = bad ? (below(2) ? NAN : -INFINITY) : starts[vr];
                const int allowed = s == INSTANTIATED || s == INITIALIZATION;
                EXPECT(in, allowed ? fmi2OK : fmi2Error, NULL, api.SetReal(c, &vr, 1, &value));
                if (allowed) e.bad_param[vr] = (unsigned char)bad;
            } else if (!strcmp(what, "set_output")) {
                const fmi2ValueReference vr = (fmi2ValueReference)(n_in + below(n_out));
                const double value = 1.0;
                EXPECT(in, fmi2Error, NULL, api.SetReal(c, &vr, 1, &value));
            } else if (!strcmp(what, "set_unknown") || !strcmp(what, "get_unknown")) {
                const fmi2ValueReference unknown[] = {(fmi2ValueReference)n_var, (fmi2ValueReference)n_var + 7, 1000000,
                                                      0xFFFFFFFFu};
                const fmi2ValueReference vr = unknown[below(4)];
                double value = 1.0;
                if (what[0] == 's')
                    EXPECT(in, fmi2Error, s == TERMINATED ? "not allowed" : "no such variable",
                           api.SetReal(c, &vr, 1, &value));
                else EXPECT(in, fmi2Error, "no such variable", api.GetReal(c, &vr, 1, &value));
            } else if (!strcmp(what, "get")) {
                const fmi2ValueReference vr = (fmi2ValueReference)below(n_var);
                double value;
                EXPECT(in, fmi2OK, NULL, api.GetReal(c, &vr, 1, &value));
            } else if (!strcmp(what, "wrong_type")) {
                const fmi2ValueReference vr = (fmi2ValueReference)below(n_var);
                fmi2Integer i = 1;
                fmi2Boolean b = fmi2True;
                fmi2String str = "x";
                switch (below(6)) {
                case 0: EXPECT(in, fmi2Error, "Real", api.GetInteger(c, &vr, 1, &i)); break;
                case 1: EXPECT(in, fmi2Error, "Real", api.GetBoolean(c, &vr, 1, &b)); break;
                case 2: EXPECT(in, fmi2Error, "Real", api.GetString(c, &vr, 1, &str)); break;
                case 3: EXPECT(in, fmi2Error, NULL, api.SetInteger(c, &vr, 1, &i)); break;
                case 4: EXPECT(in, fmi2Error, NULL, api.SetBoolean(c, &vr, 1, &b)); break;
                default: EXPECT(in, fmi2Error, NULL, api.SetString(c, &vr, 1, &str)); break;
                }
            } else if (!strcmp(what, "terminate")) {
                EXPECT(in, s == STEPPING ? fmi2OK : fmi2Error, NULL, api.Terminate(c));
                if (s == STEPPING) e.state = TERMINATED;
            } else if (!strcmp(what, "reset")) {
                EXPECT(in, fmi2OK, NULL, api.Reset(c));
                memset(&e, 0, sizeof e);
            } else if (!strcmp(what, "get_state")) {
                /* a new state object while the pool has room; else one of the pool's, reused by
                 * fmi2GetFMUstate or freed (which sets it to NULL) and made anew */
                int slot;
                if (pooled < POOL) {
                    slot = pooled++;
                    pool[slot] = NULL;
                } else {
                    slot = below(POOL);
                    if (below(2)) EXPECT(in, fmi2OK, NULL, api.FreeFMUstate(c, &pool[slot]));
                }
                EXPECT(in, fmi2OK, NULL, api.GetFMUstate(c, &pool[slot]));
                saved[slot] = e;
            } else if (!strcmp(what, "set_state") && pooled) {
                const int slot = below(pooled);
                EXPECT(in, fmi2OK, NULL, api.SetFMUstate(c, pool[slot]));
                e = saved[slot];
            } else if (!strcmp(what, "serialize") && pooled) {
                /* the state object replaced by one deserialized from its bytes: a new one, or the same
                 * object reused by fmi2DeSerializeFMUstate */
                const int slot = below(pooled);
                size_t size = 0;
                EXPECT(in, fmi2OK, NULL, api.SerializedFMUstateSize(c, pool[slot], &size));
                fmi2Byte *bytes = malloc(size);
                if (!bytes) exit(2);
                EXPECT(in, fmi2OK, NULL, api.SerializeFMUstate(c, pool[slot], bytes, size));
                if (below(2)) {
                    EXPECT(in, fmi2OK, NULL, api.DeSerializeFMUstate(c, bytes, size, &pool[slot]));
                } else {
                    fmi2FMUstate copy = NULL;
                    EXPECT(in, fmi2OK, NULL, api.DeSerializeFMUstate(c, bytes, size, &copy));
                    EXPECT(in, fmi2OK, NULL, api.FreeFMUstate(c, &pool[slot]));
                    pool[slot] = copy;
                }
                free(bytes);
            } else if (!strcmp(what, "logging")) {
                EXPECT(in, fmi2OK, NULL, api.SetDebugLogging(c, (fmi2Boolean)below(2), 0, NULL));
            } else if (!strcmp(what, "time")) {
                fmi2Real t = -1.0;
                const int known = s == STEPPING || s == TERMINATED;
                EXPECT(in, known ? fmi2OK : fmi2Error, NULL, api.GetRealStatus(c, fmi2LastSuccessfulTime, &t));
                if (known) CHECK(t == e.t, "fmi2LastSuccessfulTime %.17g, expected %.17g", t, e.t);
            }
        }
        for (int k = 0; k < pooled; k++) EXPECT(in, fmi2OK, NULL, api.FreeFMUstate(in->c, &pool[k]));
        release(in);
    }
    for (int k = 0; k < n_calls; k++) CHECK(counts[k] > 0, "the call %s never came up", CALLS[k]);
}

/* -------------------------------------------------------------------------------- arguments */

/* Every function with a NULL component: fmi2Error (there is no instance to log through). */
static void null_component(void)
{
    fmi2ValueReference vr = 0;
    fmi2Real r = 0.0;
    fmi2Integer i = 0;
    fmi2Boolean b = fmi2False;
    fmi2String str = NULL;
    fmi2FMUstate state = NULL;
    fmi2Byte byte = 0;
    fmi2Status status;
    size_t size = 0;
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.SetDebugLogging(NULL, fmi2True, 0, NULL));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.SetupExperiment(NULL, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.EnterInitializationMode(NULL));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.ExitInitializationMode(NULL));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.Terminate(NULL));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.Reset(NULL));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.GetReal(NULL, &vr, 1, &r));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.GetInteger(NULL, &vr, 1, &i));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.GetBoolean(NULL, &vr, 1, &b));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.GetString(NULL, &vr, 1, &str));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.SetReal(NULL, &vr, 1, &r));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.SetInteger(NULL, &vr, 1, &i));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.SetBoolean(NULL, &vr, 1, &b));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.SetString(NULL, &vr, 1, &str));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.GetFMUstate(NULL, &state));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.SetFMUstate(NULL, state));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.FreeFMUstate(NULL, &state));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.SerializedFMUstateSize(NULL, state, &size));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.SerializeFMUstate(NULL, state, &byte, 1));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.DeSerializeFMUstate(NULL, &byte, 1, &state));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.GetDirectionalDerivative(NULL, &vr, 1, &vr, 1, &r, &r));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.SetRealInputDerivatives(NULL, &vr, 1, &i, &r));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.GetRealOutputDerivatives(NULL, &vr, 1, &i, &r));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.DoStep(NULL, 0.0, H, fmi2True));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.CancelStep(NULL));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.GetStatus(NULL, fmi2DoStepStatus, &status));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.GetRealStatus(NULL, fmi2LastSuccessfulTime, &r));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.GetIntegerStatus(NULL, fmi2DoStepStatus, &i));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.GetBooleanStatus(NULL, fmi2Terminated, &b));
    EXPECT(NO_INSTANCE, fmi2Error, NULL, api.GetStringStatus(NULL, fmi2PendingStatus, &str));
    api.FreeInstance(NULL);
    CHECK(!strcmp(api.GetVersion(), fmi2Version), "fmi2GetVersion: %s", api.GetVersion());
    CHECK(!strcmp(api.GetTypesPlatform(), fmi2TypesPlatform), "fmi2GetTypesPlatform: %s", api.GetTypesPlatform());
}

/* fmi2Instantiate with bad arguments: NULL and a line naming the argument; good file: URIs of the
 * resources in other spellings; a callbacks struct the host frees after the call. Every location is a
 * heap copy of its exact length, so that AddressSanitizer sees a read beyond it. */
static void instantiate_arguments(void)
{
    fmi2_log_box box = {0};
    fmi2CallbackFunctions functions = fmi2_callbacks(&box);
    static const struct { const char *name; int type; const char *location, *text; } BAD[] = {
        {NULL, fmi2CoSimulation, "main", "instanceName"},
        {"", fmi2CoSimulation, "main", "instanceName"},
        {"arm", fmi2ModelExchange, "main", "co-simulation only"},
        {"arm", fmi2CoSimulation, NULL, "fmuResourceLocation = NULL"},
        {"arm", fmi2CoSimulation, "http://localhost/resources", "expected a file: URI"},
        {"arm", fmi2CoSimulation, "resources", "expected a file: URI"},
        {"arm", fmi2CoSimulation, "file:///no/such/folder/", "cannot read the model file"},
        {"arm", fmi2CoSimulation, "file:///no/such/folder%", "cannot read the model file"},
        {"arm", fmi2CoSimulation, "file:///no/such/folder%4", "cannot read the model file"},
        {"arm", fmi2CoSimulation, "file:///no/such/folder%zz", "cannot read the model file"},
        {"arm", fmi2CoSimulation, "file:///no/such/%2", "cannot read the model file"},
    };
    for (size_t k = 0; k < sizeof BAD / sizeof *BAD; k++) {
        const char *location = BAD[k].location && !strcmp(BAD[k].location, "main") ? uri : BAD[k].location;
        char *copy = location ? strdup(location) : NULL;
        const int before = box.count;
        fmi2Component c = api.Instantiate(BAD[k].name, (fmi2Type)BAD[k].type, "", copy, &functions, fmi2False,
                                          fmi2False);
        CHECK(!c && box.count > before && strstr(box.last, BAD[k].text),
              "fmi2Instantiate(%s, %d, %s): %s, expected NULL and a line with \"%s\", got: %s",
              BAD[k].name ? BAD[k].name : "NULL", BAD[k].type, location ? location : "NULL", c ? "an instance" : "NULL",
              BAD[k].text, box.count > before ? box.last : "no line");
        if (c) api.FreeInstance(c);
        free(copy);
    }
    CHECK(!api.Instantiate("arm", fmi2CoSimulation, "", uri, NULL, fmi2False, fmi2False), "no callbacks: an instance");
    fmi2CallbackFunctions silent = functions;
    silent.logger = NULL;
    CHECK(!api.Instantiate("arm", fmi2CoSimulation, "", "http://x/", &silent, fmi2False, fmi2False),
          "no logger: an instance");
    /* other spellings of the resources' URI: file:/path, file://localhost/path, a percent escape, no '/' at the end */
    char spelled[4][4200];
    snprintf(spelled[0], sizeof spelled[0], "file:%s", resources);
    snprintf(spelled[1], sizeof spelled[1], "file://localhost%s/", resources);
    snprintf(spelled[2], sizeof spelled[2], "file://%.*s%%%02X", (int)strlen(resources) - 1, resources,
             (unsigned char)resources[strlen(resources) - 1]);
    snprintf(spelled[3], sizeof spelled[3], "file://%s", resources);
    for (int k = 0; k < 4; k++) {
        char *copy = strdup(spelled[k]);
        fmi2Component c = api.Instantiate("arm", fmi2CoSimulation, "", copy, &functions, fmi2False, fmi2False);
        CHECK(c != NULL, "fmi2Instantiate from %s: NULL (%s)", spelled[k], box.last);
        api.FreeInstance(c);
        free(copy);
    }
    /* the callbacks struct freed after fmi2Instantiate: the FMU logs through what it was given then */
    fmi2CallbackFunctions *heap = malloc(sizeof *heap);
    if (!heap) exit(2);
    *heap = fmi2_callbacks(&box);
    fmi2Component c = api.Instantiate("arm", fmi2CoSimulation, "", uri, heap, fmi2False, fmi2False);
    memset(heap, 0, sizeof *heap);
    free(heap);
    CHECK(c != NULL, "fmi2Instantiate: NULL (%s)", box.last);
    const fmi2ValueReference unknown = (fmi2ValueReference)n_var;
    double value;
    const int before = box.count;
    CHECK(api.GetReal(c, &unknown, 1, &value) == fmi2Error && box.count == before + 1, "an unknown value reference "
          "after the callbacks struct was freed: no error line");
    api.FreeInstance(c);
}

/* The outputs now are `before`, bitwise (the state was kept). */
static void kept(instance *in, const double *before, int line)
{
    double *now = outputs(1);
    read_outputs(in, now);
    checks++;
    if (!same(now, before, 1)) fail(line, "the outputs changed after a refused call");
    free(now);
}

/* Bad arguments to a live instance: refused with fmi2Error (fmi2Discard for a doStep) and a line. */
static void instance_arguments(void)
{
    instance *in = instantiate(uri, "arguments");
    fmi2Component c = in->c;
    fmi2Integer i = 0;
    fmi2Boolean b = fmi2True;
    fmi2String str = NULL;
    fmi2Real r = 0.0;
    fmi2Status status;
    fmi2FMUstate state = NULL;
    fmi2Byte byte = 0;
    size_t size = 0;
    EXPECT(in, fmi2Error, "not allowed in the state instantiated", api.DoStep(c, 0.0, H, fmi2True));
    EXPECT(in, fmi2Error, "not allowed", api.ExitInitializationMode(c));
    EXPECT(in, fmi2Error, "not allowed", api.Terminate(c));
    EXPECT(in, fmi2Error, "not allowed", api.GetRealStatus(c, fmi2LastSuccessfulTime, &r));
    initialize(in);
    EXPECT(in, fmi2Error, "not allowed in the state step complete", api.SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0));
    EXPECT(in, fmi2Error, "not allowed", api.EnterInitializationMode(c));
    EXPECT(in, fmi2Error, "not allowed", api.ExitInitializationMode(c));
    /* NULL arrays with nvr > 0; nvr = 0 */
    fmi2ValueReference vr[4] = {vr_p(1), (fmi2ValueReference)n_var, vr_p(2), 0xFFFFFFFFu};
    double v[4] = {7.0, 7.0, 7.0, 7.0};
    EXPECT(in, fmi2Error, "argument vr = NULL", api.GetReal(c, NULL, 1, v));
    EXPECT(in, fmi2Error, "argument value = NULL", api.GetReal(c, vr, 1, NULL));
    EXPECT(in, fmi2Error, "argument vr = NULL", api.SetReal(c, NULL, 1, v));
    EXPECT(in, fmi2Error, "argument value = NULL", api.SetReal(c, vr, 1, NULL));
    EXPECT(in, fmi2Error, "argument vr = NULL", api.GetInteger(c, NULL, 2, &i));
    EXPECT(in, fmi2Error, "argument value = NULL", api.SetString(c, vr, 1, NULL));
    EXPECT(in, fmi2OK, NULL, api.GetReal(c, NULL, 0, NULL));
    EXPECT(in, fmi2OK, NULL, api.SetReal(c, NULL, 0, NULL));
    EXPECT(in, fmi2OK, NULL, api.GetBoolean(c, NULL, 0, NULL));
    /* unknown value references among known ones: an error line each, NaN for them, the others read */
    double single[2];
    EXPECT(in, fmi2OK, NULL, api.GetReal(c, &vr[0], 1, &single[0]));
    EXPECT(in, fmi2OK, NULL, api.GetReal(c, &vr[2], 1, &single[1]));
    int before = in->log.count;
    EXPECT(in, fmi2Error, "value reference 4294967295: no such variable", api.GetReal(c, vr, 4, v));
    CHECK(in->log.count == before + 2, "%d lines for two unknown value references", in->log.count - before);
    CHECK(v[0] == single[0] && v[2] == single[1] && isnan(v[1]) && isnan(v[3]),
          "getReal of known and unknown: %g %g %g %g", v[0], v[1], v[2], v[3]);
    const double set[2] = {2.5, 1.0};
    EXPECT(in, fmi2Error, "no such variable", api.SetReal(c, vr, 2, set));
    EXPECT(in, fmi2OK, NULL, api.GetReal(c, vr, 1, v));
    CHECK(v[0] == 2.5, "p[1] = %g after a setReal with an unknown value reference, expected 2.5", v[0]);
    const fmi2ValueReference output = (fmi2ValueReference)n_in, parameter = (fmi2ValueReference)(n_in + n_out);
    EXPECT(in, fmi2Error, "is an output", api.SetReal(c, &output, 1, set));
    EXPECT(in, fmi2Error, "is a fixed parameter", api.SetReal(c, &parameter, 1, set));
    /* wrong types */
    EXPECT(in, fmi2Error, "is a Real, not an Integer", api.GetInteger(c, vr, 1, &i));
    EXPECT(in, fmi2Error, "is a Real, not an Boolean", api.GetBoolean(c, vr, 1, &b));
    EXPECT(in, fmi2Error, "is a Real, not an String", api.GetString(c, vr, 1, &str));
    EXPECT(in, fmi2Error, "is a Real, not an Integer", api.SetInteger(c, vr, 1, &i));
    EXPECT(in, fmi2Error, "is a Real, not an Boolean", api.SetBoolean(c, vr, 1, &b));
    EXPECT(in, fmi2Error, "is a Real, not an String", api.SetString(c, vr, 1, &str));
    /* non-finite inputs and bad step arguments: discarded, the state and outputs kept */
    double *now = outputs(1);
    read_outputs(in, now);
    const double nan_value = NAN, inf_value = -INFINITY, good = 1.0;
    EXPECT(in, fmi2OK, NULL, api.SetReal(c, vr, 1, &nan_value));
    EXPECT(in, fmi2Discard, "p[1] = nan", api.DoStep(c, 0.0, H, fmi2True));
    kept(in, now, __LINE__);
    EXPECT(in, fmi2OK, NULL, api.SetReal(c, vr, 1, &inf_value));
    EXPECT(in, fmi2Discard, "p[1] = -inf", api.DoStep(c, 0.0, H, fmi2True));
    EXPECT(in, fmi2OK, NULL, api.SetReal(c, vr, 1, &good));
    static const double T[] = {0.0, 0.0, 0.0, 0.0, NAN, 1.0, -H}, STEP[] = {0.0, -H, NAN, INFINITY, H, H, H};
    for (int k = 0; k < 7; k++) {
        EXPECT(in, fmi2Discard, k < 4 ? "step size h" : "currentCommunicationPoint",
               api.DoStep(c, T[k], STEP[k], fmi2True));
        kept(in, now, __LINE__);
    }
    EXPECT(in, fmi2OK, NULL, api.GetRealStatus(c, fmi2LastSuccessfulTime, &r));
    CHECK(r == 0.0, "fmi2LastSuccessfulTime %g after refused steps, expected 0", r);
    EXPECT(in, fmi2OK, NULL, api.DoStep(c, 0.0, H, fmi2True));
    free(now);
    /* status queries, what is not offered, debug logging */
    EXPECT(in, fmi2Error, "no status of this kind", api.GetStatus(c, fmi2DoStepStatus, &status));
    EXPECT(in, fmi2Error, "argument value = NULL", api.GetStatus(c, fmi2DoStepStatus, NULL));
    EXPECT(in, fmi2Error, "expected fmi2LastSuccessfulTime", api.GetRealStatus(c, fmi2DoStepStatus, &r));
    EXPECT(in, fmi2Error, "argument value = NULL", api.GetRealStatus(c, fmi2LastSuccessfulTime, NULL));
    EXPECT(in, fmi2Error, "no integer status", api.GetIntegerStatus(c, fmi2DoStepStatus, &i));
    EXPECT(in, fmi2OK, NULL, api.GetBooleanStatus(c, fmi2Terminated, &b));
    CHECK(b == fmi2False, "fmi2Terminated: %d", b);
    EXPECT(in, fmi2Error, "expected fmi2Terminated", api.GetBooleanStatus(c, fmi2DoStepStatus, &b));
    EXPECT(in, fmi2Error, "never returns fmi2Pending", api.GetStringStatus(c, fmi2PendingStatus, &str));
    EXPECT(in, fmi2Error, "no step is running", api.CancelStep(c));
    EXPECT(in, fmi2Error, "not provided", api.GetDirectionalDerivative(c, vr, 1, vr, 1, &r, &r));
    EXPECT(in, fmi2Error, "not provided", api.SetRealInputDerivatives(c, vr, 1, &i, &r));
    EXPECT(in, fmi2Error, "not provided", api.GetRealOutputDerivatives(c, vr, 1, &i, &r));
    EXPECT(in, fmi2Error, "argument categories = NULL", api.SetDebugLogging(c, fmi2True, 1, NULL));
    /* NULL arguments of the FMU state functions */
    EXPECT(in, fmi2Error, "argument FMUstate = NULL", api.GetFMUstate(c, NULL));
    EXPECT(in, fmi2Error, "argument FMUstate = NULL", api.SetFMUstate(c, NULL));
    EXPECT(in, fmi2Error, "argument FMUstate = NULL", api.FreeFMUstate(c, NULL));
    EXPECT(in, fmi2Error, "argument FMUstate = NULL", api.SerializedFMUstateSize(c, NULL, &size));
    EXPECT(in, fmi2Error, "argument FMUstate = NULL", api.SerializeFMUstate(c, NULL, &byte, 1));
    EXPECT(in, fmi2OK, NULL, api.GetFMUstate(c, &state));
    EXPECT(in, fmi2Error, "argument size = NULL", api.SerializedFMUstateSize(c, state, NULL));
    EXPECT(in, fmi2OK, NULL, api.SerializedFMUstateSize(c, state, &size));
    fmi2Byte *bytes = malloc(size);
    if (!bytes) exit(2);
    EXPECT(in, fmi2Error, "argument serializedState = NULL", api.SerializeFMUstate(c, state, NULL, size));
    EXPECT(in, fmi2Error, "expected at least", api.SerializeFMUstate(c, state, bytes, size - 1));
    EXPECT(in, fmi2OK, NULL, api.SerializeFMUstate(c, state, bytes, size));
    EXPECT(in, fmi2Error, "argument serializedState = NULL", api.DeSerializeFMUstate(c, NULL, size, &state));
    EXPECT(in, fmi2Error, "argument FMUstate = NULL", api.DeSerializeFMUstate(c, bytes, size, NULL));
    EXPECT(in, fmi2OK, NULL, api.FreeFMUstate(c, &state));
    CHECK(state == NULL, "fmi2FreeFMUstate left the pointer set");
    EXPECT(in, fmi2OK, NULL, api.FreeFMUstate(c, &state));   /* freeing NULL: nothing to do */
    free(bytes);
    /* after fmi2Terminate */
    EXPECT(in, fmi2OK, NULL, api.Terminate(c));
    EXPECT(in, fmi2Error, "not allowed in the state terminated", api.Terminate(c));
    EXPECT(in, fmi2Error, "not allowed", api.DoStep(c, H, H, fmi2True));
    EXPECT(in, fmi2Error, "not allowed", api.SetReal(c, vr, 1, &good));
    EXPECT(in, fmi2OK, NULL, api.GetReal(c, vr, 1, v));
    /* a non-finite parameter: refused when initialization ends, naming it; every doStep discarded; reset */
    EXPECT(in, fmi2OK, NULL, api.Reset(c));
    EXPECT(in, fmi2OK, NULL, api.SetReal(c, &parameter, 1, &nan_value));
    EXPECT(in, fmi2OK, NULL, api.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    EXPECT(in, fmi2OK, NULL, api.EnterInitializationMode(c));
    EXPECT(in, fmi2Error, "= nan: expected a finite number", api.ExitInitializationMode(c));
    EXPECT(in, fmi2Discard, "parameters refused", api.DoStep(c, 0.0, H, fmi2True));
    EXPECT(in, fmi2OK, NULL, api.Reset(c));
    initialize(in);
    EXPECT(in, fmi2OK, NULL, api.DoStep(c, 0.0, H, fmi2True));
    release(in);
}

/* --------------------------------------------------------------------------------- FMU states */

/* A state buffer refused by fmi2DeSerializeFMUstate with fmi2Error and a line holding `text`; the
 * buffer is a heap copy of its exact size. */
static void refused_state(instance *in, const fmi2Byte *bytes, size_t size, const char *text, int line)
{
    fmi2Byte *copy = malloc(size ? size : 1);
    if (!copy) exit(2);
    memcpy(copy, bytes, size);
    fmi2FMUstate state = NULL;
    const int before = in->log.count;
    const int got = api.DeSerializeFMUstate(in->c, copy, size, &state);
    verdict(line, "fmi2DeSerializeFMUstate", in, before, fmi2Error, got, text);
    checks++;
    if (state) {
        fail(line, "a refused state buffer of %zu bytes gave a state object", size);
        api.FreeFMUstate(in->c, &state);
    }
    free(copy);
}

/* Offsets of the FMU state (slave.h): magic 8, format, size, model check 8, mode, start time 8, the
 * values, the refusal's length and text, the guards' excursions (2n), solver flag, ... */
#define STATE_FORMAT 8
#define STATE_SIZE 12
#define STATE_MODEL 16
#define STATE_MODE 24
static size_t state_refused_at(void) { return 36 + 8 * (size_t)n_var; }

static void put_u32(void *bytes, size_t at, uint32_t value) { memcpy((unsigned char *)bytes + at, &value, 4); }

static void state_buffers(void)
{
    instance *a = instantiate(uri, "a"), *b = instantiate(uri, "b"), *other = instantiate(other_uri, "other");
    double *out_a = outputs(4), *out_b = outputs(4);
    initialize(a);
    initialize(b);
    initialize(other);
    planar_steps(a, 0, 4, out_a);
    planar_steps(b, 0, 4, out_b);
    size_t size, size_b, size_other;
    fmi2Byte *bytes = serialized(a, &size);
    free(serialized(b, &size_b));   /* the same calls as a's (taking a state restarts the solver's run) */
    fmi2Byte *others = serialized(other, &size_other);
    CHECK(size > state_refused_at() + 8 && size_other != size, "state sizes %zu and %zu", size, size_other);
    /* empty, truncated, padded */
    const size_t cuts[] = {0, 1, 8, 23, 24, 31, 32, 40, size / 2, size - 9, size - 8, size - 1};
    for (size_t k = 0; k < sizeof cuts / sizeof *cuts; k++) refused_state(a, bytes, cuts[k], "truncated", __LINE__);
    fmi2Byte *work = calloc(size + 64, 1);
    if (!work) exit(2);
    memcpy(work, bytes, size);
    refused_state(a, work, size + 1, "truncated or padded", __LINE__);
    /* one bit flipped at every byte */
    for (size_t k = 0; k < size; k++) {
        memcpy(work, bytes, size);
        work[k] ^= (fmi2Byte)(1u << (k % 8));
        refused_state(a, work, size, NULL, __LINE__);
    }
    /* random bytes, with and without the magic in front */
    for (int k = 0; k < 64; k++) {
        const size_t length = (size_t)below((int)size + 64);
        for (size_t j = 0; j < length; j++) work[j] = (fmi2Byte)next_random();
        if (k % 2 && length >= 8) memcpy(work, bytes, 8);
        refused_state(a, work, length, NULL, __LINE__);
    }
    /* crafted, with the check made intact again: fields out of range */
    memcpy(work, bytes, size);
    put_u32(work, STATE_FORMAT, 99);
    seal(work, size);
    refused_state(a, work, size, "state format 99", __LINE__);
    memcpy(work, bytes, size);
    work[STATE_MODEL] ^= 1;
    seal(work, size);
    refused_state(a, work, size, "belongs to another FMU", __LINE__);
    memcpy(work, bytes, size);
    put_u32(work, STATE_MODE, 7);
    seal(work, size);
    refused_state(a, work, size, "malformed (mode 7", __LINE__);
    memcpy(work, bytes, size);
    put_u32(work, state_refused_at(), 0xFFFFFFFFu);
    seal(work, size);
    refused_state(a, work, size, "malformed", __LINE__);
    const size_t solver_at = state_refused_at() + 4 + 2 * (size_t)n;   /* no refusal text: a's parameters are good */
    for (uint32_t flag = 0; flag <= 2; flag += 2) {
        memcpy(work, bytes, size);
        put_u32(work, solver_at, flag);
        seal(work, size);
        refused_state(a, work, size, "malformed", __LINE__);
    }
    memcpy(work, bytes, size - 8);
    memset(work + size - 8, 0, 16);
    put_u32(work, STATE_SIZE, (uint32_t)size + 8);
    seal(work, size + 8);
    refused_state(a, work, size + 8, "malformed", __LINE__);
    /* of another FMU (another number of sections), as bytes and as a state object */
    refused_state(a, others, size_other, "belongs to another FMU", __LINE__);
    fmi2FMUstate foreign = NULL;
    EXPECT(other, fmi2OK, NULL, api.GetFMUstate(other->c, &foreign));
    EXPECT(a, fmi2Error, "belongs to another FMU", api.SetFMUstate(a->c, foreign));
    EXPECT(other, fmi2OK, NULL, api.FreeFMUstate(other->c, &foreign));
    /* after every refusal, a steps on as b, which had none */
    planar_steps(a, 4, 4, out_a);
    planar_steps(b, 4, 4, out_b);
    CHECK(same(out_a, out_b, 4), "refused state buffers changed the instance");
    free(work);
    free(bytes);
    free(others);
    free(out_a);
    free(out_b);
    release(a);
    release(b);
    release(other);
}

/* A state restored into a fresh instance, one initialized with other parameters, a terminated one:
 * each steps on bitwise as the instance the state was taken from. A state taken before initialization
 * restored into a stepping instance: it initializes and steps as a fresh one. */
static void fresh_restore(void)
{
    enum { BEFORE = 10, AFTER = 10 };
    instance *a = instantiate(uri, "original");
    double *out_a = outputs(AFTER), *out = outputs(AFTER), *at = outputs(1), *restored = outputs(1);
    initialize(a);
    planar_steps(a, 0, BEFORE, out);
    size_t size;
    fmi2Byte *bytes = serialized(a, &size);
    read_outputs(a, at);
    planar_steps(a, BEFORE, AFTER, out_a);
    const fmi2ValueReference mass = (fmi2ValueReference)(n_in + n_out + 2 * n + 2);   /* section[1].m */
    for (int kind = 0; kind < 3; kind++) {
        static const char *const KIND[] = {"fresh", "initialized with another mass", "terminated"};
        instance *b = instantiate(uri, KIND[kind]);
        if (kind == 1) {
            const double heavier = 1.5 * starts[mass];
            EXPECT(b, fmi2OK, NULL, api.SetReal(b->c, &mass, 1, &heavier));
        }
        if (kind) {
            initialize(b);
            planar_steps(b, 0, 3, out);
        }
        if (kind == 2) EXPECT(b, fmi2OK, NULL, api.Terminate(b->c));
        restore(b, bytes, size);
        read_outputs(b, restored);
        CHECK(same(restored, at, 1), "%s instance: the restored outputs are not the original's", KIND[kind]);
        double m = 0.0;
        EXPECT(b, fmi2OK, NULL, api.GetReal(b->c, &mass, 1, &m));
        CHECK(m == starts[mass], "%s instance: mass %g after the restore, the state's is %g", KIND[kind], m,
              starts[mass]);
        planar_steps(b, BEFORE, AFTER, out);
        CHECK(same(out, out_a, AFTER), "%s instance: the steps after the restore are not the original's", KIND[kind]);
        release(b);
    }
    instance *fresh = instantiate(uri, "fresh"), *reference = instantiate(uri, "reference");
    fmi2Byte *unborn = serialized(fresh, &size);
    restore(a, unborn, size);
    initialize(a);
    planar_steps(a, 0, AFTER, out_a);
    initialize(reference);
    planar_steps(reference, 0, AFTER, out);
    CHECK(same(out, out_a, AFTER), "a state from before initialization: the run after it is not a fresh one's");
    free(unborn);
    free(bytes);
    free(out_a);
    free(out);
    free(at);
    free(restored);
    release(a);
    release(fresh);
    release(reference);
}

/* -------------------------------------------------------------------------------- model files */

static unsigned char *read_file(const char *path, size_t *size)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    *size = (size_t)ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *bytes = malloc(*size ? *size : 1);
    if (bytes && fread(bytes, 1, *size, f) != *size) { free(bytes); bytes = NULL; }
    fclose(f);
    return bytes;
}

/* Instantiate from a resources folder holding `bytes` as the model file: NULL and a line with `text`
 * (any line when NULL, or an instance when `may_load`: then it initializes and steps without a fatal). */
static void damaged_model(const unsigned char *bytes, size_t size, const char *text, int may_load, int line)
{
    static int cases;
    char folder[4200], path[4300], location[4300];
    snprintf(folder, sizeof folder, "%s/model%d", workdir, cases++);
    mkdir(folder, 0755);
    snprintf(path, sizeof path, "%s/continuum_arm_model.bin", folder);
    FILE *f = fopen(path, "wb");
    if (!f || fwrite(bytes, 1, size, f) != size) exit(2);
    fclose(f);
    snprintf(location, sizeof location, "file://%s/", folder);
    instance in = {0};
    in.functions = fmi2_callbacks(&in.log);
    in.c = api.Instantiate("damaged", fmi2CoSimulation, "", location, &in.functions, fmi2False, fmi2False);
    checks++;
    if (in.c && may_load) {
        api.SetupExperiment(in.c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        api.EnterInitializationMode(in.c);
        const int exit_status = api.ExitInitializationMode(in.c);
        const int step_status = api.DoStep(in.c, 0.0, H, fmi2True);
        if (exit_status == fmi2Fatal || step_status == fmi2Fatal) fail(line, "a model file that loaded: fmi2Fatal");
    } else if (in.c || !in.log.count || (text && !strstr(in.log.last, text))) {
        fail(line, "a damaged model file of %zu bytes: %s, expected NULL and a line with \"%s\"; got: %s", size,
             in.c ? "an instance" : "NULL", text ? text : "", in.log.count ? in.log.last : "no line");
    }
    api.FreeInstance(in.c);
}

static uint32_t get_u32(const unsigned char *bytes, size_t at)
{
    uint32_t v;
    memcpy(&v, bytes + at, 4);
    return v;
}

static void model_files(void)
{
    char path[4300];
    snprintf(path, sizeof path, "%s/continuum_arm_model.bin", resources);
    size_t size;
    unsigned char *model = read_file(path, &size), *work = model ? malloc(size + 16) : NULL;
    if (!work) { printf("cannot read %s\n", path); exit(2); }
    /* where the exponents and the first row set begin (slave.h: a header of 28 bytes, the variables) */
    size_t at = 28;
    for (uint32_t v = 0; v < get_u32(model, 20); v++) {
        at += 1;
        at += strlen((const char *)model + at) + 1;
        at += strlen((const char *)model + at) + 1;
        at += 8;
    }
    const size_t exponents = at, indptr = exponents + 16 * (size_t)get_u32(model, 24);
    damaged_model(model, 0, "not a model file", 0, __LINE__);
    char folder[4096], inner[4200], location[4200];   /* the model file a folder */
    snprintf(folder, sizeof folder, "%.4000s/folder_model", workdir);
    snprintf(inner, sizeof inner, "%s/continuum_arm_model.bin", folder);
    snprintf(location, sizeof location, "file://%s/", folder);
    mkdir(folder, 0755);
    mkdir(inner, 0755);
    instance in = {0};
    in.functions = fmi2_callbacks(&in.log);
    CHECK(!api.Instantiate("folder", fmi2CoSimulation, "", location, &in.functions, fmi2False, fmi2False)
          && strstr(in.log.last, "cannot read the model file"), "the model file a folder: %s", in.log.last);
    const size_t cuts[] = {8, 16, 27, size / 2, size - 8, size - 1};
    for (size_t k = 0; k < sizeof cuts / sizeof *cuts; k++) damaged_model(model, cuts[k], NULL, 0, __LINE__);
    for (int k = 0; k < 8; k++) {
        memcpy(work, model, size);
        work[below((int)size)] ^= 0x10;
        damaged_model(work, size, "damaged", 0, __LINE__);
    }
    /* crafted, with the check made intact again */
    struct { size_t at; uint32_t value; const char *text; } FIELDS[] = {
        {8, 2, "model file format 2"}, {12, 0, "model file of 0 sections"}, {20, 7, "with 7 variables"},
        {exponents, 0xFFFFFFFFu, "exponent"}, {exponents + 4, 0x7FFFFFFFu, "exponent"},
        {indptr, 5, "malformed"}, {indptr + 4, 0x80000000u, "malformed"},
    };
    for (size_t k = 0; k < sizeof FIELDS / sizeof *FIELDS; k++) {
        memcpy(work, model, size);
        put_u32(work, FIELDS[k].at, FIELDS[k].value);
        seal(work, size);
        damaged_model(work, size, FIELDS[k].text, 0, __LINE__);
    }
    memcpy(work, model, size);
    work[28] = 1;   /* the first variable, an input, made an output */
    seal(work, size);
    damaged_model(work, size, "causality 1", 0, __LINE__);
    memcpy(work, model, size - 108);
    memcpy(work + size - 108, model + size - 8, 8);
    seal(work, size - 100);
    damaged_model(work, size - 100, "truncated or malformed", 0, __LINE__);
    /* random bytes changed, the check made intact: refused, or loaded and run without a crash */
    for (int k = 0; k < 24; k++) {
        memcpy(work, model, size);
        work[below((int)size - 8)] = (unsigned char)next_random();
        seal(work, size);
        damaged_model(work, size, NULL, 1, __LINE__);
    }
    free(model);
    free(work);
}

/* --------------------------------------------------------------------------------------- main */

/* Whether `name` is among the comma-separated `parts` ("all": every one); counts those run. */
static int part(const char *parts, const char *name, int *ran)
{
    const size_t length = strlen(name);
    int found = !strcmp(parts, "all");
    for (const char *p = parts; !found && (p = strstr(p, name)); p += length)
        found = (p == parts || p[-1] == ',') && (p[length] == ',' || p[length] == '\0');
    *ran += found;
    return found;
}

int main(int argc, char **argv)
{
    if (argc != 12) {
        fprintf(stderr, "usage: %s BINARY RESOURCES OTHER_RESOURCES WORKDIR N_IN N_OUT N_PAR SEQUENCES CALLS SEED "
                "PARTS\n", argv[0]);
        return 2;
    }
    setvbuf(stdout, NULL, _IOLBF, 0);   /* every line out before a sanitizer ends the process */
    resources = argv[2];
    workdir = argv[4];
    snprintf(uri, sizeof uri, "file://%s/", resources);
    snprintf(other_uri, sizeof other_uri, "file://%s/", argv[3]);
    n_in = atoi(argv[5]);
    n_out = atoi(argv[6]);
    n_par = atoi(argv[7]);
    n_var = n_in + n_out + n_par;
    n = n_in / 3;
    const int sequences = atoi(argv[8]), calls = atoi(argv[9]);
    rng_state = strtoull(argv[10], NULL, 10) * 2654435761ULL + 1;
    if (n < 1 || n_out < 1 || n_par < 1 || n_var > MAX_VARIABLES || resources[0] != '/' || fmi2_api_load(&api, argv[1]))
        return 2;
    instance *fresh = instantiate(uri, "starts");
    fmi2ValueReference vr[MAX_VARIABLES];
    for (int k = 0; k < n_var; k++) vr[k] = (fmi2ValueReference)k;
    EXPECT(fresh, fmi2OK, NULL, api.GetReal(fresh->c, vr, (size_t)n_var, starts));
    release(fresh);
    const char *parts = argv[11];
    int ran = 0;
    if (part(parts, "arguments", &ran)) {
        null_component();
        instantiate_arguments();
        instance_arguments();
    }
    if (part(parts, "states", &ran)) state_buffers();
    if (part(parts, "restore", &ran)) fresh_restore();
    if (part(parts, "models", &ran)) model_files();
    if (part(parts, "sequences", &ran)) random_sequences(sequences, calls);
    if (!ran) {
        fprintf(stderr, "PARTS = %s: expected a comma-separated list of arguments, states, restore, models, "
                "sequences, or all\n", parts);
        return 2;
    }
    printf("checks %d failures %d\n", checks, failures);
    return failures ? 1 : 0;
}
