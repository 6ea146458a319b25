/* Linux loader of the continuum-arm FMU: binaries/linux64/<modelIdentifier>.so.
 *
 * Compiled by continuum_arm.fmu.builder at build time (cc -shared). pythonfmu's binary (shipped beside
 * this one as libpythonfmu-export.so) does not link libpython and starts Python with whatever `python3`
 * is first on PATH, so on its own it loads only in a process that already holds a libpython. This
 * loader makes the FMU self-contained:
 *
 * - In a process that already has Python (fmpy, libcosimpy, ecospy: a Python host, shared or statically
 *   linked interpreter), it uses that interpreter and loads no second libpython.
 * - In a native host (no Python in the process) it loads the libpython recorded at build time with
 *   RTLD_GLOBAL, initializes it as the recorded interpreter (program name = the recorded executable, so
 *   a venv's pyvenv.cfg, sys.prefix and site-packages are found as when that python runs), and releases
 *   the GIL. Then pythonfmu finds Python initialized and neither initializes nor finalizes it.
 * - The interpreter it started lives as long as the process: it is never finalized. pythonfmu finalizes
 *   the Python it started from a C++ static destructor; its binary holds STB_GNU_UNIQUE symbols, so
 *   glibc never unloads it and that destructor runs in exit(), after the static destructors of the
 *   extension modules' libraries loaded later (LLVM in llvmlite, scipy's C++ modules): the final
 *   garbage collection then frees objects into torn-down C++ state and corrupts the heap. A reloaded
 *   FMU finds the interpreter running and uses it (numpy cannot be imported into a re-initialized one).
 * - After a call that returned fmi2Fatal (pythonfmu's answer to a Python exception in a callback, e.g.
 *   an unknown value reference), the instance refuses every call, and fmi2FreeInstance does not pass it
 *   on: pythonfmu's handle_py_exception already released the instance's Python objects (the slave class,
 *   the slave, its log list: cleanPyObject) without forgetting them, and its destructor would release
 *   them a second time, an over-release that corrupts the heap (a segfault at the next collection or at
 *   exit). The C++ instance is left allocated instead.
 * - pythonfmu releases its PyState (a global std::shared_ptr) twice at exit: its static destructor, run
 *   by exit(), frees the control block, then its __attribute__((destructor)) onLibraryUnload, run later
 *   by _dl_fini, assigns nullptr to the destroyed shared_ptr and decrements the freed block: a write
 *   into freed memory that corrupts the heap (valgrind: "Invalid read ... finalizePythonInterpreter",
 *   then an abort "free(): corrupted unsorted chunks" in a later destructor, 2 runs of 5 in one case).
 *   So the loader registers, after loading pythonfmu's binary (hence run before that static
 *   destructor), a handler that calls pythonfmu's finalizePythonInterpreter() once: the shared_ptr is
 *   then empty, and the two later releases find nothing to release. It runs at exit or when the host
 *   unloads the loader; it never finalizes Python (pythonfmu never started it).
 * - When the recorded Python is missing (the FMU was moved to another machine), fmi2Instantiate logs
 *   what is missing, where it looked and how to fix it, and returns a stand-in instance on which every
 *   call returns fmi2Error: no crash, no hang.
 *
 * - pythonfmu passes the FMU's log messages to the host only while the host has debug logging on, so
 *   a host that did not ask for it would never see a warning or an error. The loader gives pythonfmu
 *   its own logger (`relay`) with debug logging always on, and relays to the host's logger every
 *   message of status fmi2Warning or worse, the others only while the host asked for debug logging
 *   (fmi2Instantiate's loggingOn, fmi2SetDebugLogging). pythonfmu passes each message as the format
 *   argument; the relay passes it through "%s", so a '%' in a message cannot upset the host.
 * - The getters and setters, fmi2ExitInitializationMode and fmi2SetFMUstate of pythonfmu return fmi2OK
 *   whatever the slave logged; the slave logs an error for a call that FMI 2.0 refuses (an unknown value
 *   reference, a variable of another type, setting an output, or a fixed parameter after initialization,
 *   parameters refused at the end of initialization, a state buffer that is not one of this FMU), and the
 *   loader returns fmi2Error for such a call during which an error was logged, as the standalone FMU
 *   (kernel/fmi2.c) does.
 *
 * The recorded interpreter is in resources/python_env.txt (key=value lines, written by the builder).
 * Every fmi2 function is forwarded to pythonfmu's binary; the component is a small wrapper. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

/* FMI 2.0 types (fmi2TypesPlatform.h, fmi2FunctionTypes.h of the standard, written out). */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
#define fmi2True 1
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);
typedef struct {
    const fmi2CallbackLogger logger;
    const fmi2CallbackAllocateMemory allocateMemory;
    const fmi2CallbackFreeMemory freeMemory;
    const fmi2StepFinished stepFinished;
    const fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))
#define REAL_BINARY "libpythonfmu-export.so" /* pythonfmu's binary, beside this file */
#define ENV_FILE "python_env.txt"            /* in resources/, written by the builder */
#define ENV_FORMAT "1"                       /* layout version of ENV_FILE */
#define LOG_CATEGORY "logStatusError"        /* one of pythonfmu's log categories */
#define MAGIC 0x43415246u                    /* marks a wrapper made by this loader */
#define MESSAGE_SIZE 8192

/* The Python C API functions used here, looked up at run time (no Python headers needed). */
typedef int (*Py_IsInitialized_t)(void);
typedef const char *(*Py_GetVersion_t)(void);
typedef wchar_t *(*Py_DecodeLocale_t)(const char *, size_t *);
typedef void (*Py_SetProgramName_t)(const wchar_t *);
typedef void (*Py_InitializeEx_t)(int);
typedef void *(*PyEval_SaveThread_t)(void);

/* pythonfmu's fmi2 functions. */
#define FMI2_FUNCTIONS(X)                                                                                   \
    X(fmi2Instantiate, fmi2Component, (fmi2String, fmi2Type, fmi2String, fmi2String,                       \
                                       const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean))            \
    X(fmi2FreeInstance, void, (fmi2Component))                                                              \
    X(fmi2SetDebugLogging, fmi2Status, (fmi2Component, fmi2Boolean, size_t, const fmi2String[]))            \
    X(fmi2SetupExperiment, fmi2Status, (fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real)) \
    X(fmi2EnterInitializationMode, fmi2Status, (fmi2Component))                                             \
    X(fmi2ExitInitializationMode, fmi2Status, (fmi2Component))                                              \
    X(fmi2Terminate, fmi2Status, (fmi2Component))                                                           \
    X(fmi2Reset, fmi2Status, (fmi2Component))                                                               \
    X(fmi2GetReal, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]))             \
    X(fmi2GetInteger, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Integer[]))       \
    X(fmi2GetBoolean, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Boolean[]))       \
    X(fmi2GetString, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t, fmi2String[]))         \
    X(fmi2SetReal, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]))       \
    X(fmi2SetInteger, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t, const fmi2Integer[])) \
    X(fmi2SetBoolean, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t, const fmi2Boolean[])) \
    X(fmi2SetString, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t, const fmi2String[]))   \
    X(fmi2GetFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate *))                                         \
    X(fmi2SetFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate))                                           \
    X(fmi2FreeFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate *))                                        \
    X(fmi2SerializedFMUstateSize, fmi2Status, (fmi2Component, fmi2FMUstate, size_t *))                      \
    X(fmi2SerializeFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate, fmi2Byte[], size_t))                 \
    X(fmi2DeSerializeFMUstate, fmi2Status, (fmi2Component, const fmi2Byte[], size_t, fmi2FMUstate *))       \
    X(fmi2GetDirectionalDerivative, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t,         \
                                                 const fmi2ValueReference[], size_t, const fmi2Real[],     \
                                                 fmi2Real[]))                                               \
    X(fmi2SetRealInputDerivatives, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t,          \
                                                const fmi2Integer[], const fmi2Real[]))                    \
    X(fmi2GetRealOutputDerivatives, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t,         \
                                                 const fmi2Integer[], fmi2Real[]))                         \
    X(fmi2DoStep, fmi2Status, (fmi2Component, fmi2Real, fmi2Real, fmi2Boolean))                             \
    X(fmi2CancelStep, fmi2Status, (fmi2Component))                                                          \
    X(fmi2GetStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2Status *))                       \
    X(fmi2GetRealStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2Real *))                     \
    X(fmi2GetIntegerStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2Integer *))               \
    X(fmi2GetBooleanStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2Boolean *))               \
    X(fmi2GetStringStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2String *))

#define DECLARE(name, ret, args) ret(*name) args;
static struct { FMI2_FUNCTIONS(DECLARE) } real;
#undef DECLARE

static pthread_mutex_t setup_lock = PTHREAD_MUTEX_INITIALIZER;
static void *real_handle;      /* pythonfmu's binary, loaded at the first fmi2Instantiate */
static char setup_error[MESSAGE_SIZE]; /* why Python or pythonfmu could not be set up, "" if they were */

typedef struct {
    unsigned magic;
    fmi2Component real;              /* pythonfmu's component; NULL in a stand-in instance */
    const fmi2CallbackFunctions *cb; /* the host's callbacks (FMI: valid until fmi2FreeInstance) */
    fmi2CallbackFunctions *own;      /* those pythonfmu gets: the host's, the logger `relay` */
    int host_debug;                  /* the host asked for debug logging */
    int errors_logged;               /* errors relayed during the current call */
    char *name;
    char *why;                       /* stand-in: why the FMU cannot run */
    int fatal;                       /* a call returned fmi2Fatal: pythonfmu released the instance */
} Wrapper;

/* ---------------------------------------------------------------------------------------- messages */

static void log_message(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status, const char *text)
{
    if (cb == NULL || cb->logger == NULL) return;
    /* The logger takes a printf format: pass the text through "%s". */
    cb->logger(cb->componentEnvironment, name ? name : "", status, LOG_CATEGORY, "%s", text);
}

static void append(char *buffer, size_t size, const char *format, ...)
{
    size_t used = strlen(buffer);
    if (used + 1 >= size) return;
    va_list args;
    va_start(args, format);
    vsnprintf(buffer + used, size - used, format, args);
    va_end(args);
}

/* ------------------------------------------------------------------------- the recorded interpreter */

typedef struct {
    char format[16];
    char version[32];     /* "3.11" */
    char executable[PATH_MAX];
    char libpython[PATH_MAX];
    char stdlib[PATH_MAX];
    char prefix[PATH_MAX];
    char built_with[PATH_MAX]; /* the command that built the FMU, for the message */
} PythonEnv;

static const char *self_directory(char *out, size_t size)
{
    Dl_info info;
    if (!dladdr((void *)&self_directory, &info) || info.dli_fname == NULL) return NULL;
    snprintf(out, size, "%s", info.dli_fname);
    char *slash = strrchr(out, '/');
    if (slash == NULL) return NULL;
    *slash = '\0';
    return out;
}

static int read_env(const char *path, PythonEnv *env, char *error, size_t size)
{
    FILE *f = fopen(path, "r");
    memset(env, 0, sizeof *env);
    if (f == NULL) {
        snprintf(error, size, "cannot read %s (%s): the FMU is incomplete; rebuild it with continuum-arm build",
                 path, strerror(errno));
        return -1;
    }
    char line[PATH_MAX + 64];
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = '\0';
        char *eq = strchr(line, '=');
        if (eq == NULL) continue;
        *eq = '\0';
        const char *key = line, *value = eq + 1;
#define FIELD(k) if (strcmp(key, #k) == 0) snprintf(env->k, sizeof env->k, "%s", value);
        FIELD(format) FIELD(version) FIELD(executable) FIELD(libpython) FIELD(stdlib) FIELD(prefix)
        FIELD(built_with)
#undef FIELD
    }
    fclose(f);
    if (strcmp(env->format, ENV_FORMAT) != 0 || env->executable[0] == '\0') {
        snprintf(error, size, "%s: format %s, expected %s with an executable; rebuild the FMU", path,
                 env->format[0] ? env->format : "(none)", ENV_FORMAT);
        return -1;
    }
    return 0;
}

static int is_file(const char *path)
{
    struct stat st;
    return path[0] != '\0' && stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static void how_to_fix(char *error, size_t size, const PythonEnv *env)
{
    append(error, size,
           ". The FMU runs in the Python it was built for, %s (Python %s, environment %s), when its host "
           "has no Python of its own. To fix: install Python %s with the FMU's resources/requirements.txt "
           "there, or rebuild the FMU on this machine for a Python that is here: `continuum-arm build "
           "--python /path/to/python` (%s; a venv's bin/python selects the venv), then `pythonfmu deploy -f "
           "FMU` with that Python installs the packages the FMU needs",
           env->executable, env->version, env->prefix, env->version,
           env->built_with[0] ? env->built_with : "see the FMU's README");
}

/* Start the recorded interpreter in this process (libpython loaded RTLD_GLOBAL); 0 on success. */
static int start_python(const PythonEnv *env, void *libpython, char *error, size_t size)
{
    Py_GetVersion_t get_version = (Py_GetVersion_t)dlsym(libpython, "Py_GetVersion");
    Py_DecodeLocale_t decode = (Py_DecodeLocale_t)dlsym(libpython, "Py_DecodeLocale");
    Py_SetProgramName_t set_program = (Py_SetProgramName_t)dlsym(libpython, "Py_SetProgramName");
    Py_InitializeEx_t initialize = (Py_InitializeEx_t)dlsym(libpython, "Py_InitializeEx");
    PyEval_SaveThread_t save_thread = (PyEval_SaveThread_t)dlsym(libpython, "PyEval_SaveThread");
    if (!get_version || !decode || !set_program || !initialize || !save_thread) {
        snprintf(error, size, "%s lacks Py_SetProgramName, Py_InitializeEx or PyEval_SaveThread", env->libpython);
        return -1;
    }
    /* "3.11.7 (main, ...)": the same major.minor as recorded, or the stdlib and packages do not fit. */
    const char *version = get_version();
    size_t n = strlen(env->version);
    if (strncmp(version, env->version, n) != 0 || (version[n] != '.' && version[n] != ' ')) {
        snprintf(error, size, "the Python in this process is %.20s, but the FMU was built for Python %s",
                 version, env->version);
        return -1;
    }
    /* Py_InitializeEx aborts the process when it finds no standard library: look first. */
    char os_py[PATH_MAX + 8];
    snprintf(os_py, sizeof os_py, "%s/os.py", env->stdlib);
    if (!is_file(os_py)) {
        snprintf(error, size, "the standard library of %s is missing (no %s/os.py)", env->executable,
                 env->stdlib);
        return -1;
    }
    /* As if `executable` ran: sys.prefix and site-packages of its venv (pyvenv.cfg beside it). Kept for
     * the process's lifetime, as Python requires. */
    wchar_t *program = decode(env->executable, NULL);
    if (program == NULL) {
        snprintf(error, size, "cannot decode the path %s", env->executable);
        return -1;
    }
    set_program(program);
    /* As `python -E`: the host's PYTHONPATH or PYTHONHOME (meant for another Python, perhaps) must not
     * change the recorded interpreter. A legacy global, read by Py_InitializeEx up to Python 3.13 at least. */
    int *ignore_environment = (int *)dlsym(libpython, "Py_IgnoreEnvironmentFlag");
    if (ignore_environment != NULL) *ignore_environment = 1;
    initialize(0); /* 0: leave the host's signal handlers alone */
    save_thread(); /* release the GIL: pythonfmu takes it with PyGILState_Ensure in every call */
    return 0;
}

/* Empty pythonfmu's PyState shared_ptr before its static destructor runs (see the top of this file). */
static void (*release_pystate)(void);
static void release_pystate_once(void)
{
    void (*release)(void) = release_pystate;
    release_pystate = NULL;
    if (release != NULL) release();
}

/* Make sure Python is in the process and pythonfmu's binary is loaded; "" in setup_error if so. */
static void setup(void)
{
    char dir[PATH_MAX], path[PATH_MAX + 64];
    PythonEnv env;
    if (real_handle != NULL) return;
    setup_error[0] = '\0';
    if (self_directory(dir, sizeof dir) == NULL) {
        snprintf(setup_error, sizeof setup_error, "cannot find the FMU's binary folder (dladdr failed)");
        return;
    }
    snprintf(path, sizeof path, "%s/../../resources/" ENV_FILE, dir);
    if (read_env(path, &env, setup_error, sizeof setup_error) != 0) return;

    Py_IsInitialized_t is_initialized = (Py_IsInitialized_t)dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (is_initialized == NULL) {
        /* A native host: load the recorded libpython for everyone (pythonfmu's binary needs its symbols). */
        if (!is_file(env.executable)) {
            snprintf(setup_error, sizeof setup_error, "cannot start Python: the interpreter %s is not on this "
                     "machine", env.executable);
            how_to_fix(setup_error, sizeof setup_error, &env);
            return;
        }
        void *libpython = is_file(env.libpython) ? dlopen(env.libpython, RTLD_NOW | RTLD_GLOBAL) : NULL;
        if (libpython == NULL) {
            snprintf(setup_error, sizeof setup_error, "cannot start Python: cannot load its shared library %s "
                     "(%s)", env.libpython[0] ? env.libpython : "(none recorded: the interpreter has none)",
                     is_file(env.libpython) ? dlerror() : "no such file");
            how_to_fix(setup_error, sizeof setup_error, &env);
            return;
        }
        if (start_python(&env, libpython, setup_error, sizeof setup_error) != 0) {
            how_to_fix(setup_error, sizeof setup_error, &env);
            return; /* libpython stays loaded: unloading a library that may have run code is not safe */
        }
    } else if (!is_initialized()) {
        /* libpython is linked into the host but not started: start it as the recorded interpreter. */
        Dl_info info;
        void *libpython = dladdr((void *)is_initialized, &info) ? dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD)
                                                                : NULL;
        if (libpython == NULL || start_python(&env, libpython, setup_error, sizeof setup_error) != 0) {
            if (setup_error[0] == '\0')
                snprintf(setup_error, sizeof setup_error, "cannot find the libpython of this process");
            how_to_fix(setup_error, sizeof setup_error, &env);
            return;
        }
    } /* else: the host's own Python (a Python host), whichever build it is */

    snprintf(path, sizeof path, "%s/" REAL_BINARY, dir);
    void *handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (handle == NULL) {
        snprintf(setup_error, sizeof setup_error, "cannot load pythonfmu's binary %s: %s", path, dlerror());
        return;
    }
#define RESOLVE(name, ret, args)                                                                             \
    real.name = (ret(*) args)dlsym(handle, #name);                                                           \
    if (real.name == NULL) {                                                                                 \
        snprintf(setup_error, sizeof setup_error, "%s has no function %s", path, #name);                     \
        return;                                                                                              \
    }
    FMI2_FUNCTIONS(RESOLVE)
#undef RESOLVE
    release_pystate = (void (*)(void))dlsym(handle, "finalizePythonInterpreter");
    /* Registered after pythonfmu's binary (and its static destructors) was loaded: runs before them at
     * exit, or when this loader is unloaded (atexit in a shared library). */
    if (release_pystate != NULL && atexit(release_pystate_once) != 0) release_pystate = NULL;
    real_handle = handle;
}

__attribute__((destructor)) static void unload(void)
{
    if (real_handle != NULL) dlclose(real_handle); /* pythonfmu's binary stays: it is marked NODELETE */
}

/* ------------------------------------------------------------------------------------ fmi2 functions */

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

/* pythonfmu's logger (see the top of this file); env is the instance's Wrapper. */
static void relay(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                  fmi2String message, ...)
{
    Wrapper *w = env;
    if (w == NULL || w->magic != MAGIC) return;
    if (status >= fmi2Error) w->errors_logged++;
    if (status < fmi2Warning && !w->host_debug) return;
    if (w->cb != NULL && w->cb->logger != NULL)
        w->cb->logger(w->cb->componentEnvironment, name, status, category ? category : LOG_CATEGORY, "%s",
                      message ? message : "");
}

static char *copy(const char *s)
{
    char *out = malloc(strlen(s ? s : "") + 1);
    if (out) strcpy(out, s ? s : "");
    return out;
}

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Wrapper *w = calloc(1, sizeof *w);
    if (w == NULL) return NULL;
    w->magic = MAGIC;
    w->cb = functions;
    w->name = copy(instanceName);
    pthread_mutex_lock(&setup_lock);
    setup();
    char why[MESSAGE_SIZE];
    snprintf(why, sizeof why, "%s", setup_error);
    pthread_mutex_unlock(&setup_lock);
    if (why[0] != '\0') {
        /* A stand-in: every later call returns fmi2Error. Errors are logged whatever loggingOn says. */
        char message[MESSAGE_SIZE + 64];
        snprintf(message, sizeof message, "the FMU cannot run: %s", why);
        w->why = copy(message);
        log_message(functions, instanceName, fmi2Error, message);
        fprintf(stderr, "%s: %s\n", instanceName ? instanceName : "FMU", message);
        return w;
    }
    w->host_debug = loggingOn;
    if (functions != NULL) {
        const fmi2CallbackFunctions own = {relay, functions->allocateMemory, functions->freeMemory,
                                           functions->stepFinished, w};
        w->own = malloc(sizeof own);
        if (w->own != NULL) memcpy(w->own, &own, sizeof own);
    }
    w->real = w->own == NULL && functions != NULL
                  ? NULL
                  : real.fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, w->own, visible,
                                         fmi2True);
    if (w->real == NULL) {
        free(w->own);
        free(w->name);
        free(w);
        return NULL;
    }
    return w;
}

/* The wrapper of c if its pythonfmu instance can take calls; else NULL, the refusal logged and its
 * status in *refused: fmi2Error for a stand-in, fmi2Fatal after a fatal call. */
static Wrapper *unwrap(fmi2Component c, const char *function, fmi2Status *refused)
{
    Wrapper *w = (Wrapper *)c;
    *refused = fmi2Error;
    if (w == NULL || w->magic != MAGIC) return NULL;
    if (w->real == NULL || w->fatal) {
        char message[MESSAGE_SIZE + 128];
        if (w->fatal) *refused = fmi2Fatal;
        snprintf(message, sizeof message, "%s refused: %s", function,
                 w->fatal ? "an earlier call of this instance failed with fmi2Fatal; free the instance"
                          : "the FMU could not start Python (why and how to fix: the message of fmi2Instantiate)");
        log_message(w->cb, w->name, *refused, message);
        return NULL;
    }
    return w;
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    Wrapper *w = (Wrapper *)c;
    if (w == NULL || w->magic != MAGIC) return;
    /* After fmi2Fatal pythonfmu has released the Python objects already (see the top of this file). */
    if (w->real != NULL && !w->fatal) real.fmi2FreeInstance(w->real);
    w->magic = 0;
    free(w->own);
    free(w->name);
    free(w->why);
    free(w);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[])
{
    Wrapper *w = (Wrapper *)c;
    if (w != NULL && w->magic == MAGIC && w->real == NULL) return fmi2OK; /* nothing to set on a stand-in */
    fmi2Status refused;
    w = unwrap(c, "fmi2SetDebugLogging", &refused);
    if (w == NULL) return refused;
    w->host_debug = on;   /* pythonfmu keeps debug logging on: warnings and errors reach the host anyway */
    (void)n;
    (void)categories;
    return fmi2OK;
}

/* Forwarders: the same arguments, the real component in place of the wrapper. CHECKED ones (see the top
 * of this file) return fmi2Error instead of fmi2OK when the slave logged an error during the call. */
#define FORWARD_AS(checked, name, params, args)                                                             \
    EXPORT fmi2Status name params                                                                            \
    {                                                                                                        \
        fmi2Status status;                                                                                   \
        Wrapper *w = unwrap(c, #name, &status);                                                              \
        if (w == NULL) return status;                                                                        \
        w->errors_logged = 0;                                                                                \
        status = real.name args;                                                                             \
        if (status == fmi2Fatal) w->fatal = 1;                                                               \
        if ((checked) && status == fmi2OK && w->errors_logged > 0) status = fmi2Error;                       \
        return status;                                                                                       \
    }
#define FORWARD(name, params, args) FORWARD_AS(0, name, params, args)
#define CHECKED(name, params, args) FORWARD_AS(1, name, params, args)

FORWARD(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                              fmi2Real t1), (w->real, td, tol, t0, sd, t1))
FORWARD(fmi2EnterInitializationMode, (fmi2Component c), (w->real))
CHECKED(fmi2ExitInitializationMode, (fmi2Component c), (w->real))
FORWARD(fmi2Terminate, (fmi2Component c), (w->real))
FORWARD(fmi2Reset, (fmi2Component c), (w->real))
CHECKED(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (w->real, vr, n, v))
CHECKED(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),
        (w->real, vr, n, v))
CHECKED(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),
        (w->real, vr, n, v))
CHECKED(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),
        (w->real, vr, n, v))
CHECKED(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]),
        (w->real, vr, n, v))
CHECKED(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
        (w->real, vr, n, v))
CHECKED(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
        (w->real, vr, n, v))
CHECKED(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
        (w->real, vr, n, v))
FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (w->real, s))
CHECKED(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (w->real, s))
FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (w->real, s))
FORWARD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size), (w->real, s, size))
FORWARD(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size), (w->real, s, b, size))
FORWARD(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s),
        (w->real, b, size, s))
FORWARD(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                       const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]),
        (w->real, u, nu, z, nz, dv, dz))
FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer order[], const fmi2Real v[]), (w->real, vr, n, order, v))
FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], fmi2Real v[]), (w->real, vr, n, order, v))
FORWARD(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior), (w->real, t, h, noPrior))
FORWARD(fmi2CancelStep, (fmi2Component c), (w->real))
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (w->real, k, v))
FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (w->real, k, v))
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (w->real, k, v))
FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (w->real, k, v))
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (w->real, k, v))
