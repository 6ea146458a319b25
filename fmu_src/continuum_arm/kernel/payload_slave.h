/* The payload's FMI 2.0 co-simulation slave in plain C: a point mass hanging from the arm's tip on a
 * linear spring-damper (continuum_arm/model/payload.py): the held tip inputs, the exact step, the parameter
 * validation at the end of initialization, the refusal of a doStep (non-finite inputs, wrong times),
 * the outputs and the FMU state. Both payload FMUs run it: the standalone one under fmi2.c, the
 * pythonfmu one through continuum_arm/fmu/slave.py.
 *
 * Everything in the task frame {O}, SI units. With the tip at x_tip (velocity v_tip) and the mass at
 * x_m (velocity v_m), the spring of rest length L_r hanging along -z (d0 = (0, 0, -L_r)):
 *   F = k (x_m - x_tip - d0) + c (v_m - v_tip)    (the force on the tip; on the mass -F)
 *   m dv_m/dt = m g - F.
 * A doStep of h moves the tip on as x_tip + v_tip t (a first-order hold) and steps the mass exactly:
 * the deviation e = x_m - rest(x_tip + v_tip t), rest(x) = x + d0 + m g / k, obeys e'' = -(k/m) e -
 * (c/m) e', whose propagator exp(A h) over (e, e') is written in closed form (ca_payload_propagator).
 * The force output at a communication point t is that with the mass state at t and the tip where the
 * held inputs put it at t.
 *
 * No FMI header is needed: fmi2.c (compiled with -DCA_FMI2_MODEL=ca_payload_fmi2_model) and Python
 * (ctypes, continuum_arm.kernel.binding) drive an instance through these functions. An instance holds
 * everything that changes; nothing is global.
 *
 * The model file: the payload's values are not compiled in; an instance is made from the bytes of the
 * file the builder writes into the FMU's resources (CA_PAYLOAD_FILE; continuum_arm/fmu/standalone.py
 * `payload_model_file` writes it), little-endian:
 *   char magic[8] = CA_PAYLOAD_MAGIC; uint32 format = CA_PAYLOAD_FORMAT; uint32 n_variables;
 *   n_variables times: uint8 causality (CA_INPUT, CA_OUTPUT, CA_PARAMETER), name and unit (each
 *     NUL-terminated), float64 start (that of an output is not used);
 *   uint64 check: FNV-1a of every byte before it.
 * The variables are those of continuum_arm/fmu/payload_slave.py `VARIABLES`, in value-reference order
 * (CA_PAYLOAD_VARIABLES of them: tip.x .. tip.vz in; F.x .. mass.vz out; m, k, c, rest_length, g[1..3],
 * mass0_at_rest, mass0.x .. mass0.vz parameters); the names and units of the messages come from the file.
 *
 * The FMU state: the envelope of slave_common.h (magic CA_PAYLOAD_STATE_MAGIC, format
 * CA_PAYLOAD_STATE_FORMAT, the check of the model file) around: uint32 mode, uint32 initialized;
 * float64 start time, time; every variable's value; float64 mass position[3], velocity[3]; uint32
 * length and the text of the refusal. ca_payload_set_state takes only a buffer of the same format and
 * model file, of the size it states, with its check intact, and restores it into any instance of that
 * FMU, a freshly made one included: it steps on exactly (bitwise) as the instance it was taken from.
 *
 * Statuses are those of fmi2Status (fmi2_model.h); every message goes through the log callback, one
 * call per message.
 */
#ifndef CONTINUUM_ARM_PAYLOAD_SLAVE_H
#define CONTINUUM_ARM_PAYLOAD_SLAVE_H

#include <stddef.h>
#include <stdint.h>

#include "fmi2_model.h"

#define CA_PAYLOAD_FILE "continuum_arm_payload.bin"   /* in the FMU's resources */
#define CA_PAYLOAD_MAGIC "CAPAYLD"                    /* 7 characters and the NUL: 8 bytes */
#define CA_PAYLOAD_FORMAT 1
#define CA_PAYLOAD_STATE_MAGIC "CAPSTAT"
#define CA_PAYLOAD_STATE_FORMAT 1
#define CA_PAYLOAD_VARIABLES 29

typedef struct ca_payload ca_payload;

/* An instance made from the `size` bytes of a model file (copied). NULL when they are not a model file
 * of this format and layout, or memory runs out; the reason logged first (CA_ERROR). It starts in
 * CA_INSTANTIATED with the start values, start time 0, the mass at mass0.* and the outputs of that. */
ca_payload *ca_payload_new(const void *file, size_t size, ca_fmi2_log_fn log, void *env);
ca_payload *ca_payload_new_from_file(const char *path, ca_fmi2_log_fn log, void *env);
void ca_payload_free(ca_payload *p);

/* Back to the state ca_payload_new left it in (fmi2Reset). */
int ca_payload_reset(ca_payload *p);

/* The interface: value references 0 .. ca_payload_n_variables - 1, a variable's causality (-1 for an
 * unknown value reference) and name (NULL for an unknown one), the mode (fmi2_model.h). */
uint32_t ca_payload_n_variables(const ca_payload *p);
int ca_payload_causality(const ca_payload *p, uint32_t vr);
const char *ca_payload_name(const ca_payload *p, uint32_t vr);
int ca_payload_mode(const ca_payload *p);

/* fmi2GetReal, fmi2SetReal: as the arm's (slave.h); values are validated when initialization ends
 * (parameters) or at the next doStep (inputs). */
int ca_payload_get_real(ca_payload *p, const uint32_t *vr, size_t n, double *values);
int ca_payload_set_real(ca_payload *p, const uint32_t *vr, size_t n, const double *values);

/* The getters and setters of the other types: refused as the arm's (slave.h ca_slave_not_real). */
int ca_payload_not_real(ca_payload *p, const char *function, const uint32_t *vr, size_t n, const char *type);

int ca_payload_setup_experiment(ca_payload *p, double start_time);
int ca_payload_enter_initialization(ca_payload *p);

/* fmi2ExitInitializationMode: validate the parameters (m > 0, k > 0, c >= 0, rest_length >= 0, g
 * finite: payload.py PayloadParameters; mass0_at_rest 0 or 1; the start of the mass finite: the tip
 * inputs for mass0_at_rest = 1, mass0.* for 0; the start time finite), place the mass (at rest below
 * the tip inputs, or at mass0.*) and compute the outputs. On a problem every problem is logged in one
 * error message naming each variable, its value and the rule, the refusal kept for every later doStep
 * and CA_ERROR returned. The mode is CA_STEPPING either way. */
int ca_payload_exit_initialization(ca_payload *p);

/* fmi2DoStep(t, h): the exact step with the tip inputs held, then the outputs. CA_OK, or CA_DISCARD
 * with an error line and the state and outputs kept at t: the parameters were refused, not
 * initialized, h not a finite number > 0, t not the end of the last step (1e-9 relative), a
 * non-finite input. */
int ca_payload_do_step(ca_payload *p, double t, double h);
int ca_payload_terminate(ca_payload *p);

/* The time the mass state is at (fmi2LastSuccessfulTime). */
double ca_payload_time(const ca_payload *p);

/* The FMU state (see above): its size now, get (CA_ERROR if the buffer is too small), set, and the
 * checks of set alone (fmi2DeSerializeFMUstate); a refused buffer leaves the instance unchanged. */
size_t ca_payload_state_size(const ca_payload *p);
int ca_payload_get_state(ca_payload *p, void *buffer, size_t size);
int ca_payload_set_state(ca_payload *p, const void *buffer, size_t size);
int ca_payload_check_state(ca_payload *p, const void *buffer, size_t size);

/* exp(A h) of e'' = -stiffness e - damping e' (A = [[0, 1], [-stiffness, -damping]], stiffness > 0,
 * damping >= 0, h >= 0) as phi[4] = {phi00, phi01, phi10, phi11}, acting on (e, e'). With beta =
 * damping / 2 and w^2 = stiffness - beta^2 (Cayley-Hamilton: (A + beta I)^2 = -w^2 I):
 *   exp(A h) = exp(-beta h) (C I + S (A + beta I)),  C = cos(w h), S = sin(w h) / w   (w^2 > 0),
 * cosh and sinh of |w| h for w^2 < 0, C = 1, S = h at w^2 = 0. */
void ca_payload_propagator(double stiffness, double damping, double h, double phi[4]);

/* This slave as the model of fmi2.c (fmi2_model.h). */
extern const ca_fmi2_model ca_payload_fmi2_model;

#endif
