/* An FMI 2.0 co-simulation host that replays a script of calls, for tests/fmu/test_windows.py: the same
 * source is compiled for Linux (cc) and for Windows (MinGW-w64, run under Wine), so that one script run
 * on binaries/linux64/<id>.so and on binaries/win64/<id>.dll gives two transcripts to compare.
 *
 *   fmi2_replay LIBRARY < SCRIPT        (compiled with -I fmpy/c-code, the FMI 2.0 headers)
 *
 * LIBRARY is loaded as a host loads an FMU's binary (dlopen; on Windows LoadLibraryA of the full path,
 * with no change of the DLL search path). One command a line; each prints one line "= NAME STATUS ..."
 * (STATUS the fmi2Status, or OK/NULL for instantiate), and every message of the FMU is printed as
 * "log STATUS MESSAGE" (its line breaks as "\n"):
 *
 *   instantiate NAME RESOURCE_URI     fmi2Instantiate (co-simulation, logging on)
 *   setup T0 | enter | exit | terminate | reset | free
 *   set VR=VALUE ...                  fmi2SetReal
 *   get VR ...                        fmi2GetReal: "= get S V1 V2 ..." (%.17g)
 *   getinteger VR                     fmi2GetInteger (of a Real: refused)
 *   step T H                          fmi2DoStep
 *   time                              fmi2GetRealStatus(fmi2LastSuccessfulTime): "= time S T"
 *   getstate K | setstate K | freestate K        FMU state slot K (0..7)
 *   serialize K                       fmi2SerializeFMUstate of slot K into buffer K: "= serialize S SIZE"
 *   deserialize K                     fmi2DeSerializeFMUstate of buffer K into slot K
 *   damage K OFFSET                   flip the bits of byte OFFSET of buffer K (not an FMI call)
 *   truncate K SIZE                   keep the first SIZE bytes of buffer K (not an FMI call)
 *
 * Exit status 0 when the script ran (whatever the FMU's statuses), 2 when the host could not.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
typedef HMODULE library;
static library open_library(const char *path) { return LoadLibraryA(path); }
static void *symbol(library lib, const char *name) { return (void *)GetProcAddress(lib, name); }
static void close_library(library lib) { FreeLibrary(lib); }
#else
#include <dlfcn.h>
typedef void *library;
static library open_library(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *symbol(library lib, const char *name) { return dlsym(lib, name); }
static void close_library(library lib) { dlclose(lib); }
#endif

#include "fmi2FunctionTypes.h"   /* fmpy's FMI 2.0 headers (-I) */

#define SLOTS 8
#define MAX_VALUES 4096

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String format, ...)
{
    (void)env, (void)name, (void)category;
    char message[8192];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    printf("log %d ", status);
    for (const char *p = message; *p; p++) {
        if (*p == '\n') fputs("\\n", stdout);
        else putchar(*p);
    }
    putchar('\n');
}

/* The fmi2 functions the script calls, looked up once. */
typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit;
    fmi2TerminateTYPE *terminate;
    fmi2ResetTYPE *reset;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2GetIntegerTYPE *get_integer;
    fmi2DoStepTYPE *do_step;
    fmi2GetRealStatusTYPE *get_real_status;
    fmi2GetFMUstateTYPE *get_state;
    fmi2SetFMUstateTYPE *set_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2SerializedFMUstateSizeTYPE *state_size;
    fmi2SerializeFMUstateTYPE *serialize;
    fmi2DeSerializeFMUstateTYPE *deserialize;
} api;

static int look_up(library lib, const char *name, void **slot)
{
    *slot = symbol(lib, name);
    if (!*slot) fprintf(stderr, "fmi2_replay: no %s in the library\n", name);
    return *slot != NULL;
}

static int load_api(library lib, api *f)
{
    return look_up(lib, "fmi2Instantiate", (void **)&f->instantiate) &&
           look_up(lib, "fmi2FreeInstance", (void **)&f->free_instance) &&
           look_up(lib, "fmi2SetupExperiment", (void **)&f->setup) &&
           look_up(lib, "fmi2EnterInitializationMode", (void **)&f->enter) &&
           look_up(lib, "fmi2ExitInitializationMode", (void **)&f->exit) &&
           look_up(lib, "fmi2Terminate", (void **)&f->terminate) && look_up(lib, "fmi2Reset", (void **)&f->reset) &&
           look_up(lib, "fmi2SetReal", (void **)&f->set_real) && look_up(lib, "fmi2GetReal", (void **)&f->get_real) &&
           look_up(lib, "fmi2GetInteger", (void **)&f->get_integer) &&
           look_up(lib, "fmi2DoStep", (void **)&f->do_step) &&
           look_up(lib, "fmi2GetRealStatus", (void **)&f->get_real_status) &&
           look_up(lib, "fmi2GetFMUstate", (void **)&f->get_state) &&
           look_up(lib, "fmi2SetFMUstate", (void **)&f->set_state) &&
           look_up(lib, "fmi2FreeFMUstate", (void **)&f->free_state) &&
           look_up(lib, "fmi2SerializedFMUstateSize", (void **)&f->state_size) &&
           look_up(lib, "fmi2SerializeFMUstate", (void **)&f->serialize) &&
           look_up(lib, "fmi2DeSerializeFMUstate", (void **)&f->deserialize);
}

typedef struct {
    fmi2Byte *bytes;
    size_t size;
} buffer;

/* The slot number of the next token, -1 (and a message) when it is not 0..SLOTS-1. */
static int slot_of(const char *token)
{
    const int k = token ? atoi(token) : -1;
    if (k < 0 || k >= SLOTS) fprintf(stderr, "fmi2_replay: slot %s: expected 0..%d\n", token ? token : "-", SLOTS - 1);
    return k >= 0 && k < SLOTS ? k : -1;
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: %s LIBRARY < SCRIPT\n", argv[0]);
        return 2;
    }
    library lib = open_library(argv[1]);
    if (!lib) {
        fprintf(stderr, "fmi2_replay: cannot load %s\n", argv[1]);
        return 2;
    }
    api f;
    if (!load_api(lib, &f)) return 2;
    const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = NULL;
    fmi2FMUstate states[SLOTS] = {0};
    buffer buffers[SLOTS] = {{0}};
    static fmi2ValueReference vr[MAX_VALUES];
    static double values[MAX_VALUES];
    char line[1 << 16];
    while (fgets(line, sizeof line, stdin)) {
        char *command = strtok(line, " \t\r\n");
        if (!command) continue;
        int status = 0;
        if (strcmp(command, "instantiate") == 0) {
            const char *name = strtok(NULL, " \t\r\n"), *uri = strtok(NULL, " \t\r\n");
            c = f.instantiate(name ? name : "", fmi2CoSimulation, "", uri ? uri : "", &callbacks, fmi2False, fmi2True);
            printf("= instantiate %s\n", c ? "OK" : "NULL");
            fflush(stdout);
            continue;
        }
        if (!c) {
            fprintf(stderr, "fmi2_replay: %s without an instance\n", command);
            return 2;
        }
        if (strcmp(command, "free") == 0) {
            for (int k = 0; k < SLOTS; k++)
                if (states[k]) f.free_state(c, &states[k]);
            f.free_instance(c);
            c = NULL;
        } else if (strcmp(command, "setup") == 0) {
            status = f.setup(c, 0, 0.0, strtod(strtok(NULL, " \t\r\n"), NULL), 0, 0.0);
        } else if (strcmp(command, "enter") == 0) {
            status = f.enter(c);
        } else if (strcmp(command, "exit") == 0) {
            status = f.exit(c);
        } else if (strcmp(command, "terminate") == 0) {
            status = f.terminate(c);
        } else if (strcmp(command, "reset") == 0) {
            status = f.reset(c);
        } else if (strcmp(command, "set") == 0 || strcmp(command, "get") == 0 || strcmp(command, "getinteger") == 0) {
            size_t n = 0;
            for (char *t; n < MAX_VALUES && (t = strtok(NULL, " \t\r\n")); n++) {
                char *end;
                vr[n] = (fmi2ValueReference)strtoul(t, &end, 10);
                if (*end == '=') values[n] = strtod(end + 1, NULL);
            }
            if (command[0] == 's') {
                status = f.set_real(c, vr, n, values);
            } else if (strcmp(command, "get") == 0) {
                status = f.get_real(c, vr, n, values);
                printf("= get %d", status);
                for (size_t k = 0; k < n; k++) printf(" %.17g", values[k]);
                printf("\n");
                fflush(stdout);
                continue;
            } else {
                fmi2Integer integers[MAX_VALUES];
                status = f.get_integer(c, vr, n, integers);
            }
        } else if (strcmp(command, "step") == 0) {
            const double t = strtod(strtok(NULL, " \t\r\n"), NULL), h = strtod(strtok(NULL, " \t\r\n"), NULL);
            status = f.do_step(c, t, h, 0);
        } else if (strcmp(command, "time") == 0) {
            double t = NAN;
            status = f.get_real_status(c, fmi2LastSuccessfulTime, &t);
            printf("= time %d %.17g\n", status, t);
            fflush(stdout);
            continue;
        } else {
            const int k = slot_of(strtok(NULL, " \t\r\n"));
            if (k < 0) return 2;
            buffer *b = &buffers[k];
            if (strcmp(command, "getstate") == 0) {
                status = f.get_state(c, &states[k]);
            } else if (strcmp(command, "setstate") == 0) {
                status = f.set_state(c, states[k]);
            } else if (strcmp(command, "freestate") == 0) {
                status = f.free_state(c, &states[k]);
            } else if (strcmp(command, "serialize") == 0) {
                size_t size = 0;
                status = f.state_size(c, states[k], &size);
                if (status == 0) {
                    free(b->bytes);
                    b->bytes = malloc(size ? size : 1);
                    b->size = size;
                    status = f.serialize(c, states[k], b->bytes, size);
                }
                printf("= serialize %d %zu\n", status, b->size);
                fflush(stdout);
                continue;
            } else if (strcmp(command, "deserialize") == 0) {
                status = f.deserialize(c, b->bytes, b->size, &states[k]);
            } else if (strcmp(command, "damage") == 0) {
                const size_t at = strtoul(strtok(NULL, " \t\r\n"), NULL, 10);
                if (at < b->size) b->bytes[at] = (fmi2Byte)~b->bytes[at];
            } else if (strcmp(command, "truncate") == 0) {
                const size_t size = strtoul(strtok(NULL, " \t\r\n"), NULL, 10);
                if (size < b->size) b->size = size;
            } else {
                fprintf(stderr, "fmi2_replay: unknown command %s\n", command);
                return 2;
            }
        }
        printf("= %s %d\n", command, status);
        fflush(stdout);
    }
    if (c) f.free_instance(c);
    for (int k = 0; k < SLOTS; k++) free(buffers[k].bytes);
    close_library(lib);
    return 0;
}
