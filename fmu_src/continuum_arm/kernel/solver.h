/* SUNDIALS CVODE on Eq. 58 with the compiled kernel (solver.c). */
#ifndef CONTINUUM_ARM_SOLVER_H
#define CONTINUUM_ARM_SOLVER_H

#include "kernel.h"

/* ca_solver_stats: steps, right-hand sides, Jacobians, Newton iterations, Newton convergence failures,
 * error-test failures, linear-solver setups, solver runs (restarts included). */
#define CA_N_STATS 8

typedef struct ca_solver ca_solver;

/* The rate-limited pressure (bar) dt >= 0 after the limiter's output was p_start, the command p_cmd
 * held, at `rate` bar/s (0: no limit): actuation.limited_pressure. */
double ca_limited_pressure(double dt, double p_start, double p_cmd, double rate);

/* A BDF solver on the model (which must outlive it); area (n) in m^2, rate in bar/s (0: no limit).
 * max_steps: CVODE steps allowed within one advance; central: the Jacobian by central differences
 * instead of forward ones (ca_state_jacobian). NULL on failure. */
ca_solver *ca_solver_new(ca_model *model, const double *area, double rate, double rtol, double atol,
                         double first_step, long max_steps, int central);
void ca_solver_free(ca_solver *s);
/* Jump to the state x = [q, dq] at time t; the next advance starts a new run there. */
void ca_solver_set_state(ca_solver *s, double t, const double *x);
/* Hold new inputs from now on (tau_cmd in N, p_cmd and p_ref in bar, p_ref the limiter output at t_ref,
 * F the forces at the section tips, N x 3 in N, see ca_forward_dynamics). */
void ca_solver_set_inputs(ca_solver *s, double t_ref, const double *tau_cmd, const double *p_cmd,
                          const double *p_ref, const double *F);
/* Drop the live run; the next advance starts a new one from the current state. */
void ca_solver_restart(ca_solver *s);
/* Integrate to t1 >= t and write x(t1) (2n). 0 on success; otherwise the state stays at the last good
 * time and ca_solver_message says why. */
int ca_solver_advance(ca_solver *s, double t1, double *x_out);
const char *ca_solver_message(const ca_solver *s);
void ca_solver_stats(ca_solver *s, long *out);

#endif
