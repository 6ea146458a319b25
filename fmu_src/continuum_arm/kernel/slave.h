/* The arm's FMI 2.0 co-simulation slave in plain C, over the kernel (kernel.h) and the CVODE driver
 * (solver.h): the held inputs with their rounding rule, the rate limiter, the step budget, the range
 * guards and the domain refusal, the call-sequence rules of a doStep, the outputs and the FMU state.
 *
 * No FMI header is needed: fmi2.c (the FMI layer of the standalone FMU) and Python (ctypes, through
 * continuum_arm.kernel._native) both drive an instance through these functions. An instance holds everything
 * that changes; nothing is global, so instances on different threads never meet (one instance is not
 * for concurrent use).
 *
 * The model file. An instance is made from the bytes of the file the builder writes into the FMU's
 * resources (CA_MODEL_FILE; continuum_arm/fmu/standalone.py writes it), little-endian:
 *   char magic[8] = CA_MODEL_MAGIC; uint32 format = CA_MODEL_FORMAT;
 *   uint32 n_sections, order, n_variables, n_mono;
 *   n_variables times: uint8 causality (CA_INPUT, CA_OUTPUT, CA_PARAMETER), name and unit (each
 *     NUL-terminated), float64 start (that of an output is not used);
 *   int32 exponents[n_mono][4];
 *   three row sets R1, Rm, RI, each: int32 indptr[CA_REDUCED_ROWS + 1], int32 indices[nnz],
 *     float64 data[nnz] (nnz = indptr[CA_REDUCED_ROWS]);
 *   uint64 check: FNV-1a of every byte before it.
 * The variables are those of continuum_arm/fmu/variables.py, `variables(n_sections)`, in value-reference
 * order; the slave reads the layout of that table (inputs, outputs, parameters, block by block) from
 * n_sections and takes the names and units of its messages from the file. R1 + m Rm + Ixx RI is the
 * reduced table of a section of mass m and slice inertia Ixx (binding.reduced_tables at v = 0,
 * binding.at_v_zero, is affine in them), over the monomials `exponents`.
 *
 * Statuses are those of fmi2Status: CA_OK 0, CA_WARNING 1, CA_DISCARD 2, CA_ERROR 3, CA_FATAL 4.
 * Every message goes through the log callback given at creation, one call per message; every refusal
 * logs one line naming the call, the variable or argument, its value and what was expected. Both FMUs
 * pass these messages on: the standalone one through fmi2.c, the pythonfmu one through its slave
 * (continuum_arm/fmu/slave.py, one call of these functions per FMI callback).
 *
 * The FMU state. ca_slave_get_state writes everything that decides the future into a byte buffer:
 *   char magic[8] = CA_STATE_MAGIC; uint32 format = CA_STATE_FORMAT; uint32 size (of the whole buffer);
 *   uint64 model (the check of the model file the instance was made from); then the mode, the start
 *   time, every input and parameter value, the outputs, the refusal (its text), the range guards'
 *   excursions and, once initialized, the solver's time, state and held inputs; uint64 check: FNV-1a
 *   of every byte before it.
 * ca_slave_set_state accepts only a buffer of the same format and model file, of the size it states,
 * with its check intact, and then restores it into any instance of that FMU, a freshly made one
 * included: it steps on exactly (bitwise) as the instance the state was taken from.
 */
#ifndef CONTINUUM_ARM_SLAVE_H
#define CONTINUUM_ARM_SLAVE_H

#include <stddef.h>
#include <stdint.h>

#include "fmi2_model.h"
#include "kernel.h"
#include "solver.h"

#define CA_MODEL_FILE "continuum_arm_model.bin"   /* in the FMU's resources */
#define CA_MODEL_MAGIC "CAMODEL"                  /* 7 characters and the NUL: 8 bytes */
#define CA_MODEL_FORMAT 1
#define CA_STATE_MAGIC "CASTATE"
#define CA_STATE_FORMAT 1

/* One message: env as given to ca_slave_new, status a CA_ status, message one NUL-terminated line
 * (or a few, for a list of problems), valid during the call only. */
typedef ca_fmi2_log_fn ca_log_fn;

typedef struct ca_slave ca_slave;

/* An instance made from the `size` bytes of a model file (copied; the caller keeps its buffer).
 * NULL when the bytes are not a model file of this format (truncated, garbled, another format) or
 * memory runs out; the reason is logged first (CA_ERROR). The instance starts in CA_INSTANTIATED with
 * the start values, start time 0 and the outputs of the start pose at rest (NaN tips, and a warning,
 * when the start parameters give no model). */
ca_slave *ca_slave_new(const void *model, size_t size, ca_log_fn log, void *env);

/* ca_slave_new on the content of the file `path` (its reading failure logged, NULL). */
ca_slave *ca_slave_new_from_file(const char *path, ca_log_fn log, void *env);

void ca_slave_free(ca_slave *s);

/* Back to the state ca_slave_new left it in (fmi2Reset): start values, start time 0, no solver. */
int ca_slave_reset(ca_slave *s);

/* The interface: the number of variables (value references 0 .. n - 1), the number of sections, and
 * one variable's causality (CA_INPUT, CA_OUTPUT, CA_PARAMETER; -1 for an unknown value reference) and
 * name (NULL for an unknown one). */
uint32_t ca_slave_n_variables(const ca_slave *s);
int32_t ca_slave_n_sections(const ca_slave *s);
int ca_slave_causality(const ca_slave *s, uint32_t vr);
const char *ca_slave_name(const ca_slave *s, uint32_t vr);
int ca_slave_mode(const ca_slave *s);   /* CA_INSTANTIATED ... CA_TERMINATED (fmi2_model.h) */

/* fmi2GetReal: the values of n variables (an input or parameter: its value; an output: the last
 * computed one). An unknown value reference gets NaN and an error line; the others are read.
 * Returns the worst status. */
int ca_slave_get_real(ca_slave *s, const uint32_t *vr, size_t n, double *values);

/* fmi2SetReal: store n values, validated when initialization ends (parameters) or at the next doStep
 * (inputs). Refused with an error line each, the others stored: an unknown value reference, an output,
 * a parameter after the end of initialization. Returns the worst status. */
int ca_slave_set_real(ca_slave *s, const uint32_t *vr, size_t n, const double *values);

/* The getters and setters of the other types (fmi2GetInteger ... fmi2SetString, `function` their name,
 * `type` "Integer", "Boolean" or "String"): every variable is a Real, so the call is refused with an
 * error line (CA_NOT_REAL_FORMAT of fmi2_model.h, as fmi2.c refuses them) and CA_ERROR; n = 0 is CA_OK. */
int ca_slave_not_real(ca_slave *s, const char *function, const uint32_t *vr, size_t n, const char *type);

/* fmi2SetupExperiment: the start time (checked when initialization ends). */
int ca_slave_setup_experiment(ca_slave *s, double start_time);

/* fmi2EnterInitializationMode. */
int ca_slave_enter_initialization(ca_slave *s);

/* fmi2ExitInitializationMode: validate every parameter (the rules of continuum_arm/model/parameters.py and
 * of the slave's own: q0, dq0, rtol, atol, p_max, max_steps, the start time), build the model and the
 * solver at the start time, and compute the outputs. On a problem, every problem is logged in one
 * error message naming each variable, its value and the rule, the refusal is kept (every later doStep
 * is discarded with it) and CA_ERROR returned. The mode is CA_STEPPING either way. */
int ca_slave_exit_initialization(ca_slave *s);

/* fmi2DoStep(t, h): hold the inputs (a change within rounding, INPUT_RTOL relative, keeps the held
 * value and the running solver), integrate to t + h, check the ranges, compute the outputs.
 * CA_OK (warnings of the range guards logged, CA_WARNING lines), or CA_DISCARD with an error line and
 * the state and outputs kept at t: the parameters were refused, not initialized, h not a finite number
 * > 0, t not the end of the last step (within 1e-9 relative), a non-finite input, the solver failed or
 * used up its max_steps (the message gives the likely cause), or the state left the domain of the modal
 * kinematics. A discarded step leaves the instance ready for another doStep from t. */
int ca_slave_do_step(ca_slave *s, double t, double h);

/* fmi2Terminate. */
int ca_slave_terminate(ca_slave *s);

/* The time the state is at (fmi2LastSuccessfulTime): the solver's, or the start time before it. */
double ca_slave_time(const ca_slave *s);

/* The FMU state (see the top of this file). ca_slave_state_size: the bytes ca_slave_get_state writes
 * now. ca_slave_get_state writes them into `buffer` (`size` bytes, at least that many) and restarts the
 * live solver run at the current state (so that running on, and restoring then running the same
 * inputs, give the same numbers bitwise); CA_ERROR if the buffer is too small. ca_slave_set_state
 * restores a state; a buffer that is truncated, garbled, of another format or of another FMU is refused
 * with an error line naming what is wrong, the instance unchanged. */
size_t ca_slave_state_size(const ca_slave *s);
int ca_slave_get_state(ca_slave *s, void *buffer, size_t size);
int ca_slave_set_state(ca_slave *s, const void *buffer, size_t size);
/* The checks of ca_slave_set_state alone (fmi2DeSerializeFMUstate): CA_OK, or CA_ERROR and the line. */
int ca_slave_check_state(ca_slave *s, const void *buffer, size_t size);

/* The kernel model of the instance's current parameters (built at instantiation from the start values,
 * rebuilt when initialization ends with other ones), NULL if there is none; owned by the instance. For
 * tests that compare it with the model Python builds. */
ca_model *ca_slave_model(ca_slave *s);

/* The CVODE solver of the instance once initialized (NULL before), owned by it. For the benchmark that
 * measures a doStep beside the integration it runs (bench_host.c). */
ca_solver *ca_slave_solver(ca_slave *s);

/* This slave as the model of fmi2.c (fmi2_model.h): the standalone FMU compiles fmi2.c with
 * -DCA_FMI2_MODEL=ca_arm_fmi2_model. */
extern const ca_fmi2_model ca_arm_fmi2_model;

#endif
