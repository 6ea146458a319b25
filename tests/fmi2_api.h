/* What the suite's C hosts of the standalone FMU share (fmi2_threads_host.c, fmi2_fuzz_host.c): every
 * FMI 2.0 function of a binary, loaded by dlopen into one table, and a logger that counts the messages
 * of an instance and keeps its last one. Compiled against the FMI 2.0 headers that ship with fmpy. */
#ifndef CONTINUUM_ARM_TESTS_FMI2_API_H
#define CONTINUUM_ARM_TESTS_FMI2_API_H

#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define FMI2_FUNCTIONS(X)                                                                                   \
    X(GetTypesPlatform) X(GetVersion) X(SetDebugLogging) X(Instantiate) X(FreeInstance) X(SetupExperiment) \
    X(EnterInitializationMode) X(ExitInitializationMode) X(Terminate) X(Reset) X(GetReal) X(GetInteger)    \
    X(GetBoolean) X(GetString) X(SetReal) X(SetInteger) X(SetBoolean) X(SetString) X(GetFMUstate)          \
    X(SetFMUstate) X(FreeFMUstate) X(SerializedFMUstateSize) X(SerializeFMUstate) X(DeSerializeFMUstate)   \
    X(GetDirectionalDerivative) X(SetRealInputDerivatives) X(GetRealOutputDerivatives) X(DoStep)           \
    X(CancelStep) X(GetStatus) X(GetRealStatus) X(GetIntegerStatus) X(GetBooleanStatus) X(GetStringStatus)

typedef struct {
#define FMI2_FIELD(name) fmi2##name##TYPE *name;
    FMI2_FUNCTIONS(FMI2_FIELD)
#undef FMI2_FIELD
} fmi2_api;

/* Load every function of the binary at `path` (kept loaded); 0, or 1 with the reason on stderr. */
static int fmi2_api_load(fmi2_api *api, const char *path)
{
    void *library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!library) {
        fprintf(stderr, "cannot load %s: %s\n", path, dlerror());
        return 1;
    }
#define FMI2_LOAD(name)                                                                                     \
    *(void **)&api->name = dlsym(library, "fmi2" #name);                                                   \
    if (!api->name) {                                                                                      \
        fprintf(stderr, "%s has no function fmi2" #name "\n", path);                                       \
        return 1;                                                                                          \
    }
    FMI2_FUNCTIONS(FMI2_LOAD)
#undef FMI2_LOAD
    return 0;
}

/* The messages of one instance (its componentEnvironment): how many, the last one and its status. */
typedef struct {
    int count, status;
    char last[4096];
} fmi2_log_box;

static void fmi2_log_box_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                                fmi2String category, fmi2String message, ...)
{
    (void)name, (void)category;
    fmi2_log_box *box = env;
    va_list args;
    va_start(args, message);
    vsnprintf(box->last, sizeof box->last, message, args);
    va_end(args);
    box->count++;
    box->status = status;
}

/* The callbacks of an instance that logs into `box`. */
static fmi2CallbackFunctions fmi2_callbacks(fmi2_log_box *box)
{
    fmi2CallbackFunctions functions = {fmi2_log_box_logger, calloc, free, NULL, box};
    return functions;
}

#endif
