/* A generic FMI 2.0 co-simulation layer over a model table (fmi2_model.h), in the manner of the
 * Modelica Association's Reference-FMUs: one table of the states each function is allowed in, checked
 * on entry; the arguments checked, each refusal logged in one line naming the function and the
 * argument; the model's statuses and messages passed to the host. Compiled against the FMI 2.0 headers
 * that ship with fmpy, with -DCA_FMI2_MODEL=<the model's table>, -fvisibility=hidden: only the fmi2
 * functions are exported.
 *
 * Departures from the strictest reading of the FMI 2.0 state machine, chosen so that a host sees what
 * the pythonfmu FMU gives it: fmi2GetReal is allowed in the instantiated state too (the start values
 * and the start pose); a doStep that returns fmi2Discard leaves the instance ready for another step
 * from the same time (the model keeps its state and outputs at the last good time); a model's
 * fmi2Error (a refused value, refused parameters at the end of initialization) does not end the
 * instance, its later calls say why. The GUID is not checked (the model file is: slave.h).
 */
#include <ctype.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi2_model.h"
#include "platform.h"

#ifndef CA_FMI2_MODEL
#error "compile with -DCA_FMI2_MODEL=<the model's ca_fmi2_model table>"
#endif
extern const ca_fmi2_model CA_FMI2_MODEL;
static const ca_fmi2_model *const MODEL = &CA_FMI2_MODEL;

/* The states of an instance, as bits of the masks below. */
typedef enum {
    INSTANTIATED = 1 << 0,
    INITIALIZATION = 1 << 1,
    STEP_COMPLETE = 1 << 2,
    TERMINATED = 1 << 3,
    ERROR = 1 << 4,
    FATAL = 1 << 5,
} state;

/* Where each function may be called. */
#define ANY_BUT_FATAL (INSTANTIATED | INITIALIZATION | STEP_COMPLETE | TERMINATED | ERROR)
#define MASK_fmi2SetDebugLogging ANY_BUT_FATAL
#define MASK_fmi2FreeInstance (ANY_BUT_FATAL | FATAL)
#define MASK_fmi2SetupExperiment INSTANTIATED
#define MASK_fmi2EnterInitializationMode INSTANTIATED
#define MASK_fmi2ExitInitializationMode INITIALIZATION
#define MASK_fmi2Terminate STEP_COMPLETE
#define MASK_fmi2Reset ANY_BUT_FATAL
#define MASK_fmi2GetReal ANY_BUT_FATAL
#define MASK_fmi2SetReal (INSTANTIATED | INITIALIZATION | STEP_COMPLETE)
#define MASK_fmi2FMUstate ANY_BUT_FATAL
#define MASK_fmi2DoStep STEP_COMPLETE
#define MASK_fmi2CancelStep STEP_COMPLETE
#define MASK_fmi2GetStatus (STEP_COMPLETE | TERMINATED | ERROR)
#define MASK_fmi2Derivatives (INITIALIZATION | STEP_COMPLETE)

typedef struct {
    fmi2CallbackFunctions functions;   /* a copy: a host may free its struct after fmi2Instantiate */
    char *name;
    int logging_on;
    state state;
    void *model;
} instance;

/* The FMU state objects of fmi2GetFMUstate: the model's serialized state. */
typedef struct {
    size_t size;
    unsigned char *bytes;
} fmu_state;

static const char *const CATEGORY[] = {"logStatusOK", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                       "logStatusFatal"};

static void forward(void *env, int status, const char *message)
{
    instance *c = env;
    if (status == fmi2OK && !c->logging_on) return;
    if (!c->functions.logger) return;
    c->functions.logger(c->functions.componentEnvironment, c->name, (fmi2Status)status,
                        CATEGORY[status >= 0 && status <= fmi2Fatal ? status : fmi2Error], "%s", message);
}

static fmi2Status refuse(instance *c, const char *format, ...)
{
    char line[512];
    va_list args;
    va_start(args, format);
    vsnprintf(line, sizeof line, format, args);
    va_end(args);
    forward(c, fmi2Error, line);
    return fmi2Error;
}

static const char *state_name(state s)
{
    switch (s) {
    case INSTANTIATED: return "instantiated";
    case INITIALIZATION: return "initialization mode";
    case STEP_COMPLETE: return "step complete";
    case TERMINATED: return "terminated";
    case ERROR: return "error";
    default: return "fatal";
    }
}

/* The entry checks: a component, and a state the function is allowed in. */
#define ENTER(function, mask)                                                                              \
    instance *c = component;                                                                               \
    if (!c) return fmi2Error;                                                                              \
    if (!(c->state & (mask)))                                                                              \
        return refuse(c, #function ": not allowed in the state %s (FMI 2.0 co-simulation state machine)",  \
                      state_name(c->state))

#define NOT_NULL(function, argument)                                                                       \
    if (!(argument)) return refuse(c, #function ": argument " #argument " = NULL: expected a pointer")

/* The state that follows a model's mode (after fmi2SetFMUstate, fmi2Reset). */
static state state_of_mode(int mode)
{
    switch (mode) {
    case CA_INSTANTIATED: return INSTANTIATED;
    case CA_INITIALIZATION: return INITIALIZATION;
    case CA_TERMINATED: return TERMINATED;
    default: return STEP_COMPLETE;
    }
}

/* A model's status, and the state it leads to: `next`, or FATAL on fmi2Fatal. */
static fmi2Status after(instance *c, int status, state next)
{
    c->state = status == fmi2Fatal ? FATAL : next;
    return (fmi2Status)status;
}

/* ------------------------------------------------------------------------------------ common */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    ENTER(fmi2SetDebugLogging, MASK_fmi2SetDebugLogging);
    if (nCategories > 0) NOT_NULL(fmi2SetDebugLogging, categories);
    c->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

/* The local path of a file: URI (file:///p, file:/p, file://localhost/p), percent escapes decoded, with
 * `file` appended; NULL for another scheme or host. */
static char *local_path(const char *uri, const char *file)
{
    const char *p;
    if (strncmp(uri, "file:///", 8) == 0) p = uri + 7;
    else if (strncmp(uri, "file://localhost/", 17) == 0) p = uri + 16;
    else if (strncmp(uri, "file:/", 6) == 0 && uri[6] != '/') p = uri + 5;
    else return NULL;
    char *out = malloc(strlen(p) + strlen(file) + 2);
    if (!out) return NULL;
    char *o = out;
    for (; *p; p++) {
        if (p[0] == '%' && isxdigit((unsigned char)p[1]) && isxdigit((unsigned char)p[2])) {
            const char hex[3] = {p[1], p[2], '\0'};
            *o++ = (char)strtol(hex, NULL, 16);
            p += 2;
        } else {
            *o++ = *p;
        }
    }
    if (o > out && o[-1] != '/') *o++ = '/';
    strcpy(o, file);
    ca_native_path(out);
    return out;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    (void)fmuGUID;
    (void)visible;
    if (!functions) return NULL;
    instance *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->functions = *functions;
    c->logging_on = loggingOn != fmi2False;
    c->state = INSTANTIATED;
    const char *name = instanceName ? instanceName : "";
    c->name = malloc(strlen(name) + 1);
    if (!c->name) { free(c); return NULL; }
    strcpy(c->name, name);
    char *path = NULL, why[512];
    if (!instanceName || !*instanceName) {
        refuse(c, "fmi2Instantiate: argument instanceName = %s: expected a non-empty name", instanceName ? "\"\"" : "NULL");
    } else if (fmuType != fmi2CoSimulation) {
        refuse(c, "fmi2Instantiate: argument fmuType = %d: this FMU implements co-simulation only (fmi2CoSimulation = %d)",
               (int)fmuType, (int)fmi2CoSimulation);
    } else if (!fmuResourceLocation) {
        refuse(c, "fmi2Instantiate: argument fmuResourceLocation = NULL: expected the file: URI of the FMU's resources");
    } else if (!(path = local_path(fmuResourceLocation, MODEL->resource_file))) {
        refuse(c, "fmi2Instantiate: argument fmuResourceLocation = %s: expected a file: URI of a local folder",
               fmuResourceLocation);
    } else if (!ca_platform_ready(why, sizeof why)) {
        refuse(c, "fmi2Instantiate: %s", why);
    } else {
        c->model = MODEL->instantiate(path, forward, c);
    }
    free(path);
    if (!c->model) {
        free(c->name);
        free(c);
        return NULL;
    }
    return c;
}

void fmi2FreeInstance(fmi2Component component)
{
    instance *c = component;
    if (!c) return;
    MODEL->free_instance(c->model);
    free(c->name);
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component component, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    ENTER(fmi2SetupExperiment, MASK_fmi2SetupExperiment);
    return after(c, MODEL->setup_experiment(c->model, startTime), INSTANTIATED);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component component)
{
    ENTER(fmi2EnterInitializationMode, MASK_fmi2EnterInitializationMode);
    return after(c, MODEL->enter_initialization(c->model), INITIALIZATION);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component component)
{
    ENTER(fmi2ExitInitializationMode, MASK_fmi2ExitInitializationMode);
    return after(c, MODEL->exit_initialization(c->model), STEP_COMPLETE);
}

fmi2Status fmi2Terminate(fmi2Component component)
{
    ENTER(fmi2Terminate, MASK_fmi2Terminate);
    return after(c, MODEL->terminate(c->model), TERMINATED);
}

fmi2Status fmi2Reset(fmi2Component component)
{
    ENTER(fmi2Reset, MASK_fmi2Reset);
    return after(c, MODEL->reset(c->model), INSTANTIATED);
}

/* ---------------------------------------------------------------------------------- variables */

#define VALUES(function, mask)                                                                             \
    ENTER(function, mask);                                                                                 \
    if (nvr == 0) return fmi2OK;                                                                           \
    NOT_NULL(function, vr);                                                                                \
    NOT_NULL(function, value)

fmi2Status fmi2GetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    VALUES(fmi2GetReal, MASK_fmi2GetReal);
    return (fmi2Status)MODEL->get_real(c->model, vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    VALUES(fmi2SetReal, MASK_fmi2SetReal);
    return (fmi2Status)MODEL->set_real(c->model, vr, nvr, value);
}

/* Every variable of these FMUs is a Real: the other types are refused. */
#define NOT_REAL(function, mask, type)                                                                     \
    VALUES(function, mask);                                                                                \
    return refuse(c, CA_NOT_REAL_FORMAT, #function, vr[0], nvr > 1 ? " (and the others)" : "", type)

fmi2Status fmi2GetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    NOT_REAL(fmi2GetInteger, MASK_fmi2GetReal, "Integer");
}

fmi2Status fmi2GetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    NOT_REAL(fmi2GetBoolean, MASK_fmi2GetReal, "Boolean");
}

fmi2Status fmi2GetString(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    NOT_REAL(fmi2GetString, MASK_fmi2GetReal, "String");
}

fmi2Status fmi2SetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    NOT_REAL(fmi2SetInteger, MASK_fmi2SetReal, "Integer");
}

fmi2Status fmi2SetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    NOT_REAL(fmi2SetBoolean, MASK_fmi2SetReal, "Boolean");
}

fmi2Status fmi2SetString(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    NOT_REAL(fmi2SetString, MASK_fmi2SetReal, "String");
}

/* ---------------------------------------------------------------------------------- FMU state */

/* A state object holding `size` bytes (reusing *existing when given), NULL when memory runs out. */
static fmu_state *state_object(fmu_state *existing, size_t size)
{
    fmu_state *st = existing ? existing : calloc(1, sizeof *st);
    if (!st) return NULL;
    unsigned char *bytes = realloc(st->bytes, size ? size : 1);
    if (!bytes) {
        if (!existing) free(st);
        return NULL;
    }
    st->bytes = bytes;
    st->size = size;
    return st;
}

fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate *FMUstate)
{
    ENTER(fmi2GetFMUstate, MASK_fmi2FMUstate);
    NOT_NULL(fmi2GetFMUstate, FMUstate);
    fmu_state *st = state_object(*FMUstate, MODEL->state_size(c->model));
    if (!st) return refuse(c, "fmi2GetFMUstate: out of memory");
    const int status = MODEL->get_state(c->model, st->bytes, st->size);
    if (status > fmi2Warning && !*FMUstate) {
        free(st->bytes);
        free(st);
        return (fmi2Status)status;
    }
    *FMUstate = st;
    return (fmi2Status)status;
}

fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate FMUstate)
{
    ENTER(fmi2SetFMUstate, MASK_fmi2FMUstate);
    NOT_NULL(fmi2SetFMUstate, FMUstate);
    const fmu_state *st = FMUstate;
    const int status = MODEL->set_state(c->model, st->bytes, st->size);
    if (status <= fmi2Warning) c->state = state_of_mode(MODEL->mode(c->model));
    return (fmi2Status)status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate *FMUstate)
{
    ENTER(fmi2FreeFMUstate, MASK_fmi2FMUstate);
    NOT_NULL(fmi2FreeFMUstate, FMUstate);
    fmu_state *st = *FMUstate;
    if (st) {
        free(st->bytes);
        free(st);
    }
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate FMUstate, size_t *size)
{
    ENTER(fmi2SerializedFMUstateSize, MASK_fmi2FMUstate);
    NOT_NULL(fmi2SerializedFMUstateSize, FMUstate);
    NOT_NULL(fmi2SerializedFMUstateSize, size);
    *size = ((const fmu_state *)FMUstate)->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    ENTER(fmi2SerializeFMUstate, MASK_fmi2FMUstate);
    NOT_NULL(fmi2SerializeFMUstate, FMUstate);
    NOT_NULL(fmi2SerializeFMUstate, serializedState);
    const fmu_state *st = FMUstate;
    if (size < st->size)
        return refuse(c, "fmi2SerializeFMUstate: argument size = %zu: expected at least the %zu bytes of "
                      "fmi2SerializedFMUstateSize", size, st->size);
    memcpy(serializedState, st->bytes, st->size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component component, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    ENTER(fmi2DeSerializeFMUstate, MASK_fmi2FMUstate);
    NOT_NULL(fmi2DeSerializeFMUstate, serializedState);
    NOT_NULL(fmi2DeSerializeFMUstate, FMUstate);
    const int status = MODEL->check_state(c->model, serializedState, size);
    if (status > fmi2Warning) return (fmi2Status)status;
    fmu_state *st = state_object(*FMUstate, size);
    if (!st) return refuse(c, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(st->bytes, serializedState, size);
    *FMUstate = st;
    return fmi2OK;
}

/* ------------------------------------------------------------------------- what is not offered */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component component, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    ENTER(fmi2GetDirectionalDerivative, MASK_fmi2Derivatives);
    return refuse(c, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative is false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    ENTER(fmi2SetRealInputDerivatives, MASK_fmi2Derivatives);
    return refuse(c, "fmi2SetRealInputDerivatives: not provided (canInterpolateInputs is false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    ENTER(fmi2GetRealOutputDerivatives, MASK_fmi2Derivatives);
    return refuse(c, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder is 0)");
}

/* -------------------------------------------------------------------------------- stepping */

fmi2Status fmi2DoStep(fmi2Component component, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(fmi2DoStep, MASK_fmi2DoStep);
    return after(c, MODEL->do_step(c->model, currentCommunicationPoint, communicationStepSize), STEP_COMPLETE);
}

fmi2Status fmi2CancelStep(fmi2Component component)
{
    ENTER(fmi2CancelStep, MASK_fmi2CancelStep);
    return refuse(c, "fmi2CancelStep: no step is running (fmi2DoStep of this FMU never returns fmi2Pending)");
}

fmi2Status fmi2GetStatus(fmi2Component component, const fmi2StatusKind s, fmi2Status *value)
{
    ENTER(fmi2GetStatus, MASK_fmi2GetStatus);
    NOT_NULL(fmi2GetStatus, value);
    return refuse(c, "fmi2GetStatus: argument s = %d: no status of this kind (fmi2DoStep never returns fmi2Pending)",
                  (int)s);
}

fmi2Status fmi2GetRealStatus(fmi2Component component, const fmi2StatusKind s, fmi2Real *value)
{
    ENTER(fmi2GetRealStatus, MASK_fmi2GetStatus);
    NOT_NULL(fmi2GetRealStatus, value);
    if (s != fmi2LastSuccessfulTime)
        return refuse(c, "fmi2GetRealStatus: argument s = %d: expected fmi2LastSuccessfulTime (%d)", (int)s,
                      (int)fmi2LastSuccessfulTime);
    *value = MODEL->time(c->model);
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component component, const fmi2StatusKind s, fmi2Integer *value)
{
    ENTER(fmi2GetIntegerStatus, MASK_fmi2GetStatus);
    NOT_NULL(fmi2GetIntegerStatus, value);
    return refuse(c, "fmi2GetIntegerStatus: argument s = %d: no integer status is defined", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component component, const fmi2StatusKind s, fmi2Boolean *value)
{
    ENTER(fmi2GetBooleanStatus, MASK_fmi2GetStatus);
    NOT_NULL(fmi2GetBooleanStatus, value);
    if (s != fmi2Terminated)
        return refuse(c, "fmi2GetBooleanStatus: argument s = %d: expected fmi2Terminated (%d)", (int)s,
                      (int)fmi2Terminated);
    *value = fmi2False;   /* the model never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component component, const fmi2StatusKind s, fmi2String *value)
{
    ENTER(fmi2GetStringStatus, MASK_fmi2GetStatus);
    NOT_NULL(fmi2GetStringStatus, value);
    return refuse(c, "fmi2GetStringStatus: argument s = %d: fmi2DoStep never returns fmi2Pending", (int)s);
}
