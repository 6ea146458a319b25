/* What fmi2.c, the generic FMI 2.0 co-simulation layer, needs of a model: a table of functions over an
 * opaque instance. The arm's slave (slave.h) provides one; a model of another FMU (a payload's) can
 * provide its own and be compiled with the same fmi2.c (-DCA_FMI2_MODEL=<its table>).
 *
 * fmi2.c owns the FMI call sequence (which function is allowed in which state), the argument checks
 * (NULL pointers, the value types) and the translation to the host's callbacks; the model owns its
 * variables (it refuses an unknown value reference itself), its rules and its messages. Every function
 * returns a status with the values of fmi2Status (0 OK, 1 warning, 2 discard, 3 error, 4 fatal) and
 * reports through `log`, one message per call.
 */
#ifndef CONTINUUM_ARM_FMI2_MODEL_H
#define CONTINUUM_ARM_FMI2_MODEL_H

#include <stddef.h>
#include <stdint.h>

/* Modes of an instance: the FMI 2.0 co-simulation states a model keeps itself (restored with its
 * FMU state, so fmi2.c follows it after fmi2SetFMUstate). */
enum { CA_INSTANTIATED = 0, CA_INITIALIZATION = 1, CA_STEPPING = 2, CA_TERMINATED = 3 };

/* Statuses (the values of fmi2Status). */
enum { CA_OK = 0, CA_WARNING = 1, CA_DISCARD = 2, CA_ERROR = 3, CA_FATAL = 4 };

/* Causalities of a model's variables (and of its model file). */
enum { CA_INPUT = 0, CA_OUTPUT = 1, CA_PARAMETER = 2 };

typedef void (*ca_fmi2_log_fn)(void *env, int status, const char *message);

/* The refusal of a getter or setter of another type than Real (every variable of these FMUs is a Real):
 * printf arguments: the function (e.g. "fmi2GetInteger"), the first value reference (unsigned), " (and
 * the others)" or "", the type ("Integer", "Boolean", "String"). */
#define CA_NOT_REAL_FORMAT "%s: value reference %u%s: every variable of this FMU is a Real, not an %s"

typedef struct {
    /* The file in the FMU's resources folder the model is made from (e.g. "continuum_arm_model.bin"). */
    const char *resource_file;
    /* A new instance from that file (its path), NULL on failure (logged). */
    void *(*instantiate)(const char *path, ca_fmi2_log_fn log, void *env);
    void (*free_instance)(void *instance);
    int (*reset)(void *instance);
    int (*setup_experiment)(void *instance, double start_time);
    int (*enter_initialization)(void *instance);
    int (*exit_initialization)(void *instance);
    int (*do_step)(void *instance, double t, double h);
    int (*terminate)(void *instance);
    int (*get_real)(void *instance, const uint32_t *vr, size_t n, double *values);
    int (*set_real)(void *instance, const uint32_t *vr, size_t n, const double *values);
    double (*time)(const void *instance);      /* fmi2LastSuccessfulTime */
    int (*mode)(const void *instance);         /* CA_INSTANTIATED ... CA_TERMINATED */
    size_t (*state_size)(const void *instance);
    int (*get_state)(void *instance, void *buffer, size_t size);
    int (*set_state)(void *instance, const void *buffer, size_t size);
    int (*check_state)(void *instance, const void *buffer, size_t size);   /* set_state's checks alone */
} ca_fmi2_model;

/* Define the table `name` of a slave whose functions are prefix_new_from_file, prefix_free, prefix_reset,
 * prefix_setup_experiment, ... prefix_check_state (as slave.h, payload_slave.h declare them), made from
 * the resource `file`: one entry per function, each calling it on the instance. */
#define CA_FMI2_MODEL_OF(name, prefix, file)                                                                \
    static void *name##_instantiate(const char *path, ca_fmi2_log_fn log, void *env)                         \
    {                                                                                                        \
        return prefix##_new_from_file(path, log, env);                                                       \
    }                                                                                                        \
    static void name##_free(void *s) { prefix##_free(s); }                                                   \
    static int name##_reset(void *s) { return prefix##_reset(s); }                                           \
    static int name##_setup(void *s, double t0) { return prefix##_setup_experiment(s, t0); }                 \
    static int name##_enter(void *s) { return prefix##_enter_initialization(s); }                            \
    static int name##_exit(void *s) { return prefix##_exit_initialization(s); }                              \
    static int name##_step(void *s, double t, double h) { return prefix##_do_step(s, t, h); }                \
    static int name##_terminate(void *s) { return prefix##_terminate(s); }                                   \
    static int name##_get(void *s, const uint32_t *vr, size_t n, double *v)                                  \
    {                                                                                                        \
        return prefix##_get_real(s, vr, n, v);                                                               \
    }                                                                                                        \
    static int name##_set(void *s, const uint32_t *vr, size_t n, const double *v)                            \
    {                                                                                                        \
        return prefix##_set_real(s, vr, n, v);                                                               \
    }                                                                                                        \
    static double name##_time(const void *s) { return prefix##_time(s); }                                    \
    static int name##_mode(const void *s) { return prefix##_mode(s); }                                       \
    static size_t name##_state_size(const void *s) { return prefix##_state_size(s); }                        \
    static int name##_get_state(void *s, void *b, size_t n) { return prefix##_get_state(s, b, n); }          \
    static int name##_set_state(void *s, const void *b, size_t n) { return prefix##_set_state(s, b, n); }    \
    static int name##_check_state(void *s, const void *b, size_t n)                                          \
    {                                                                                                        \
        return prefix##_check_state(s, b, n);                                                                \
    }                                                                                                        \
    const ca_fmi2_model name = {file, name##_instantiate, name##_free, name##_reset, name##_setup, name##_enter, \
                                name##_exit, name##_step, name##_terminate, name##_get, name##_set, name##_time,  \
                                name##_mode, name##_state_size, name##_get_state, name##_set_state,            \
                                name##_check_state}

#endif
