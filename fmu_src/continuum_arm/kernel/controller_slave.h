/* The tracking controller's FMI 2.0 co-simulation slave in plain C: tip position in, the arm's pressure
 * commands out, along a closed path tabulated in its model file (continuum_arm/control/tracking.py designs it).
 * The standalone controller FMU runs it under fmi2.c; Python (ctypes) can drive it through these
 * functions as the other slaves'.
 *
 * The law. The path is a table of n_points rows at the phases phi_j = j / n_points of one lap, each
 * row: the target r_j (3, m, task frame), the static pressures P0_j that hold the tip at r_j at rest
 * (the inverse statics, control.pressures_along), and the inverse dynamics of moving along the path,
 * as pressures per unit of the lap rate w (laps/s): P1_j (bar s, the damping D dq/dphi, Eq. 58) and
 * P2_j (bar s^2, M d2q/dphi2 + C(q, dq/dphi) dq/dphi), all divided by the actuator areas. Rows are
 * interpolated linearly in the phase, periodically. With tau = t - t0 - t_hold, the phase is
 * phi(t) = frequency * max(tau, 0) and its rate w = frequency once tau >= 0 (0 during the hold, while
 * the arm settles on the first row from the straight pose). The feedforward is
 *   p_ff(t) = P0(phi) + dynamics * (w P1(phi) + w^2 P2(phi)),
 * and from tau >= 0 on, the feedback through the gain Gp (n x 3, bar/m: the pseudo-inverse of the
 * static gain d tip/d p of the linear model at the path's centre, control.linearize):
 *   p = p_ff + Gp (Kp e + Ki I),  e = r(phi) - tip,  I = the integral of e.
 * A doStep(t, h) reads the tip inputs at t (the arm's outputs at t, exchanged by the master), so e is
 * e(t); it integrates I over the step with e held, and its outputs are the commands for the next step,
 * [t + h, t + 2h], with e(t) and the feedforward of the middle of that step, p_ff(t + 3h/2) (a command
 * held over a step lags by half a step: 0.25 mm on the 25 mm circle at 0.1 Hz and h = 1/32 s, were
 * p_ff taken at t + h), and the target r at t + h. The commands are clipped to [0, p_max] and, when
 * rate_limit > 0, moved by at most rate_limit h per step from the last ones (from 0 at the start, as
 * the arm's own rate limiter starts: the arm's limiter then never binds beyond this one). Anti-windup by
 * clamping: when a command is clipped or rate-limited, I keeps its value of the last step. Each episode
 * of clipping and each episode of the rate limit binding (consecutive steps) is logged once, when it
 * starts, as a warning naming the time, the pressures and their commanded values.
 *
 * The model file (CA_CONTROLLER_FILE in the FMU's resources; control/tracking.py `controller_model_file`),
 * little-endian:
 *   char magic[8] = CA_CONTROLLER_MAGIC; uint32 format = CA_CONTROLLER_FORMAT; uint32 n (pressures);
 *   uint32 n_points; uint32 n_variables (= n + 13);
 *   n_variables times: uint8 causality, name and unit (NUL-terminated), float64 start;
 *   n_points times: float64 r[3], P0[n], P1[n], P2[n];  float64 Gp[n][3];
 *   uint64 check: FNV-1a of every byte before it.
 * The variables, in value-reference order: inputs tip.x, tip.y, tip.z (m); outputs p[1] .. p[n] (bar),
 * target.x, target.y, target.z (m); parameters frequency (Hz), t_hold (s), Kp (1), Ki (1/s), p_max
 * (bar), rate_limit (bar/s), dynamics (1).
 *
 * The FMU state: the envelope of slave_common.h (magic CA_CONTROLLER_STATE_MAGIC) around: uint32 mode,
 * initialized, clipping, limiting; float64 start time, time; every variable's value; float64 I[3];
 * uint32 length and the text of the refusal.
 */
#ifndef CONTINUUM_ARM_CONTROLLER_SLAVE_H
#define CONTINUUM_ARM_CONTROLLER_SLAVE_H

#include <stddef.h>
#include <stdint.h>

#include "fmi2_model.h"

#define CA_CONTROLLER_FILE "continuum_arm_controller.bin"   /* in the FMU's resources */
#define CA_CONTROLLER_MAGIC "CACTRLR"                       /* 7 characters and the NUL: 8 bytes */
#define CA_CONTROLLER_FORMAT 1
#define CA_CONTROLLER_STATE_MAGIC "CACSTAT"
#define CA_CONTROLLER_STATE_FORMAT 1

typedef struct ca_controller ca_controller;

/* An instance made from the `size` bytes of a model file (copied); NULL when they are not one, the reason
 * logged first. It starts in CA_INSTANTIATED with the start values and the outputs of the start time 0. */
ca_controller *ca_controller_new(const void *file, size_t size, ca_fmi2_log_fn log, void *env);
ca_controller *ca_controller_new_from_file(const char *path, ca_fmi2_log_fn log, void *env);
void ca_controller_free(ca_controller *c);
int ca_controller_reset(ca_controller *c);

int ca_controller_mode(const ca_controller *c);
double ca_controller_time(const ca_controller *c);

/* fmi2GetReal, fmi2SetReal and the other types' refusal: the shared rules (slave_common.h). */
int ca_controller_get_real(ca_controller *c, const uint32_t *vr, size_t n, double *values);
int ca_controller_set_real(ca_controller *c, const uint32_t *vr, size_t n, const double *values);
int ca_controller_not_real(ca_controller *c, const char *function, const uint32_t *vr, size_t n, const char *type);

int ca_controller_setup_experiment(ca_controller *c, double start_time);
int ca_controller_enter_initialization(ca_controller *c);

/* fmi2ExitInitializationMode: validate the parameters (frequency, t_hold, Kp, Ki, rate_limit finite
 * and >= 0; p_max finite and > 0; dynamics 0 or 1; the start time finite), every problem in one error
 * message naming the variable, its value and the rule, CA_ERROR and every later doStep discarded; else
 * the outputs of the start time. */
int ca_controller_exit_initialization(ca_controller *c);

/* fmi2DoStep(t, h): the law above. CA_OK, or CA_DISCARD with an error line, state and outputs kept at t
 * (refused parameters, not initialized, h not finite > 0, t not the end of the last step, a non-finite
 * tip input). */
int ca_controller_do_step(ca_controller *c, double t, double h);
int ca_controller_terminate(ca_controller *c);

size_t ca_controller_state_size(const ca_controller *c);
int ca_controller_get_state(ca_controller *c, void *buffer, size_t size);
int ca_controller_set_state(ca_controller *c, const void *buffer, size_t size);
int ca_controller_check_state(ca_controller *c, const void *buffer, size_t size);

/* This slave as the model of fmi2.c (fmi2_model.h). */
extern const ca_fmi2_model ca_controller_fmi2_model;

#endif
