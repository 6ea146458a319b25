/* Eq. 58 integrated by SUNDIALS CVODE (variable-order BDF, the method of ode15s that the paper used)
 * with the compiled kernel as its right-hand side and Jacobian: no Python call inside an advance.
 *
 * The state is x = [q, dq] (2n). The inputs are held (Sec. 5.1): tau(t) = tau_cmd + A p_limited(t), where
 * p_limited moves from p_ref (its value at t_ref) toward the command p_cmd at `rate` bar/s (0: no limit),
 * as simulation.HeldInputs defines it; forces F at the section tips are held with them. One CVODE run
 * lasts as long as the inputs stay the same; the states asked for in between come from its interpolant
 * (CV_NORMAL), so the trajectory depends only on where the inputs change, not on how often it is read. New inputs or a new state restart it.
 */
#include "solver.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "platform.h"
#include "sundials_api.h"

#define BAR 1e5   /* Pa per bar */

struct ca_solver {
    ca_model *model;
    int n, central;
    double rtol, atol, first_step;
    long max_steps;
    double *area, *tau_cmd, *p_cmd, *p_ref, *tau, *F, *Jq, *Jdq;
    double t_ref, rate;
    double t, *x;               /* the state, at time t */
    SUNContext ctx;
    void *mem;
    N_Vector y;
    SUNMatrix A;
    SUNLinearSolver LS;
    int live;                   /* CVODE holds a run that started from (t_start, x_start) */
    long stats[CA_N_STATS];     /* counts of the runs that ended */
    char error[512];            /* SUNDIALS' last error message */
    char message[1024];         /* why the last advance failed */
};

double ca_limited_pressure(double dt, double p_start, double p_cmd, double rate)
{
    if (rate == 0.0 || dt >= fabs(p_cmd - p_start) / rate) return p_cmd;
    return p_cmd >= p_start ? fmin(p_start + rate * dt, p_cmd) : fmax(p_start - rate * dt, p_cmd);
}

static void held_force(const ca_solver *s, double t, double *tau)
{
    const double dt = fmax(t - s->t_ref, 0.0);
    for (int k = 0; k < s->n; k++)
        tau[k] = s->tau_cmd[k] + s->area[k] * BAR * ca_limited_pressure(dt, s->p_ref[k], s->p_cmd[k], s->rate);
}

static int rhs(double t, N_Vector y, N_Vector ydot, void *user_data)
{
    ca_solver *s = user_data;
    const double *x = N_VGetArrayPointer(y);
    double *f = N_VGetArrayPointer(ydot);
    const int n = s->n;
    held_force(s, t, s->tau);
    memcpy(f, x + n, sizeof(double) * n);
    return ca_forward_dynamics(s->model, x, x + n, s->tau, s->F, f + n) ? 1 : 0;   /* 1: recoverable, step cut */
}

/* J = [[0, I], [d ddq/dq, d ddq/d dq]], column-major as SUNDIALS' dense matrix holds it. */
static int jacobian(double t, N_Vector y, N_Vector fy, SUNMatrix Jac, void *user_data, N_Vector tmp1,
                    N_Vector tmp2, N_Vector tmp3)
{
    (void)tmp1; (void)tmp2; (void)tmp3;
    ca_solver *s = user_data;
    const double *x = N_VGetArrayPointer(y), *f = N_VGetArrayPointer(fy);
    const int n = s->n, m = 2 * n;
    held_force(s, t, s->tau);
    if (ca_state_jacobian(s->model, x, x + n, s->tau, s->F, f + n, s->central, s->Jq, s->Jdq)) return 1;
    double *J = SUNDenseMatrix_Data(Jac);
    memset(J, 0, sizeof(double) * (size_t)m * m);
    for (int j = 0; j < n; j++) {
        J[(size_t)(n + j) * m + j] = 1.0;
        for (int k = 0; k < n; k++) {
            J[(size_t)j * m + n + k] = s->Jq[k * n + j];
            J[(size_t)(n + j) * m + n + k] = s->Jdq[k * n + j];
        }
    }
    return 0;
}

/* CVODE's linear systems, (I - gamma J) x = b with J = [[0, I], [Jq, Jdq]] (`jacobian`), solved through
 * the Schur complement of their identity block: in A = I - gamma J as CVODE forms it, A11 = I and
 * A12 = -gamma I, so x1 = b1 + gamma x2 and S x2 = b2 - A21 b1 with S = A22 + gamma A21 (n x n), factored
 * once a setup (LU with partial pivoting): an n x n factorization and solve instead of CVODE's dense
 * 2n x 2n ones. A SUNDIALS linear solver of its own (sundials_api.h); `probe` checks its operations at
 * creation, A = NULL in setup and solve marking the calls of SUNDIALS' dispatchers. */
typedef struct {
    int n, probe;
    double gamma, *S, *y;    /* S: the LU factors of the Schur complement, row-major; y: n doubles */
    int *pivot;
} schur_t;

static int schur_type(SUNLinearSolver LS) { (void)LS; return SUNLINEARSOLVER_DIRECT; }

static int schur_initialize(SUNLinearSolver LS)
{
    ((schur_t *)LS->content)->probe |= 1;
    return 0;
}

static int schur_setup(SUNLinearSolver LS, SUNMatrix A)
{
    schur_t *c = LS->content;
    if (!A) { c->probe |= 2; return 0; }
    const int n = c->n, m = 2 * n;
    const double *a = SUNDenseMatrix_Data(A);                 /* column-major, a[col * m + row] */
    c->gamma = -a[(size_t)n * m];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            c->S[i * n + j] = a[(size_t)(n + j) * m + n + i] + c->gamma * a[(size_t)j * m + n + i];
    for (int k = 0; k < n; k++) {                             /* Doolittle, partial pivoting */
        int p = k;
        for (int i = k + 1; i < n; i++)
            if (fabs(c->S[i * n + k]) > fabs(c->S[p * n + k])) p = i;
        c->pivot[k] = p;
        if (!(c->S[p * n + k] != 0.0)) return SUNLS_LUFACT_FAIL;
        if (p != k)
            for (int j = 0; j < n; j++) {
                const double t = c->S[k * n + j];
                c->S[k * n + j] = c->S[p * n + j];
                c->S[p * n + j] = t;
            }
        for (int i = k + 1; i < n; i++) {
            const double l = c->S[i * n + k] /= c->S[k * n + k];
            for (int j = k + 1; j < n; j++) c->S[i * n + j] -= l * c->S[k * n + j];
        }
    }
    return 0;
}

static int schur_solve(SUNLinearSolver LS, SUNMatrix A, N_Vector x, N_Vector b, double tol)
{
    (void)tol;
    schur_t *c = LS->content;
    if (!A) { c->probe |= 4; return 0; }
    const int n = c->n, m = 2 * n;
    const double *a = SUNDenseMatrix_Data(A), *bb = N_VGetArrayPointer(b);
    double *xx = N_VGetArrayPointer(x), *y = c->y;
    memcpy(y, bb + n, sizeof(double) * n);                     /* y = b2 - A21 b1, column by column */
    for (int j = 0; j < n; j++)
        for (int i = 0; i < n; i++) y[i] -= a[(size_t)j * m + n + i] * bb[j];
    for (int k = 0; k < n; k++) {                             /* the pivots, L, then U */
        const double t = y[k];
        y[k] = y[c->pivot[k]];
        y[c->pivot[k]] = t;
    }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < i; j++) y[i] -= c->S[i * n + j] * y[j];
    for (int i = n - 1; i >= 0; i--) {
        for (int j = i + 1; j < n; j++) y[i] -= c->S[i * n + j] * y[j];
        y[i] /= c->S[i * n + i];
    }
    for (int i = 0; i < n; i++) {
        xx[n + i] = y[i];
        xx[i] = bb[i] + c->gamma * y[i];
    }
    return 0;
}

static int schur_free(SUNLinearSolver LS)
{
    if (!LS) return 0;
    if (LS->content) free(((schur_t *)LS->content)->S);
    free(LS->content);
    LS->content = NULL;
    SUNLinSolFreeEmpty(LS);
    return 0;
}

/* The solver for n (2n states), NULL if out of memory or if SUNDIALS dispatches its operations to other
 * places than sundials_api.h declares. */
static SUNLinearSolver schur_new(int n, SUNContext ctx)
{
    SUNLinearSolver LS = SUNLinSolNewEmpty(ctx);
    if (!LS) return NULL;
    if (LS->sunctx != ctx || !LS->ops) return NULL;           /* another layout: not ours to fill (or free) */
    LS->ops->gettype = schur_type;
    LS->ops->initialize = schur_initialize;
    LS->ops->setup = schur_setup;
    LS->ops->solve = schur_solve;
    LS->ops->free = schur_free;
    schur_t *c = calloc(1, sizeof *c);
    LS->content = c;
    if (c) {
        c->n = n;
        c->S = malloc(sizeof(double) * ((size_t)n * n + n) + sizeof(int) * (size_t)n);
    }
    if (!c || !c->S) { schur_free(LS); return NULL; }
    c->y = c->S + (size_t)n * n;
    c->pivot = (int *)(c->y + n);
    if (SUNLinSolGetType(LS) != SUNLINEARSOLVER_DIRECT || SUNLinSolInitialize(LS) || SUNLinSolSetup(LS, NULL)
        || SUNLinSolSolve(LS, NULL, NULL, NULL, 0.0) || c->probe != 7) {
        schur_free(LS);
        return NULL;
    }
    return LS;
}

static void keep_error(int line, const char *func, const char *file, const char *msg, SUNErrCode code,
                       void *user_data, SUNContext ctx)
{
    (void)line; (void)file; (void)code; (void)ctx;
    ca_solver *s = user_data;
    snprintf(s->error, sizeof s->error, "%s: %s", func ? func : "CVODE", msg ? msg : "");
}

/* The counts of the live run (zeros if none): steps, right-hand sides, Jacobians, Newton iterations,
 * Newton convergence failures, error-test failures, linear-solver setups, runs. */
static void run_counts(ca_solver *s, long *v)
{
    memset(v, 0, sizeof(long) * CA_N_STATS);
    if (!s->live) return;
    CVodeGetNumSteps(s->mem, &v[0]);
    CVodeGetNumRhsEvals(s->mem, &v[1]);
    CVodeGetNumJacEvals(s->mem, &v[2]);
    CVodeGetNumNonlinSolvIters(s->mem, &v[3]);
    CVodeGetNumNonlinSolvConvFails(s->mem, &v[4]);
    CVodeGetNumErrTestFails(s->mem, &v[5]);
    CVodeGetNumLinSolvSetups(s->mem, &v[6]);
    v[7] = 1;
}

/* Fold the counts of the live run into s->stats and drop it. */
static void end_run(ca_solver *s)
{
    long v[CA_N_STATS];
    run_counts(s, v);
    for (int k = 0; k < CA_N_STATS; k++) s->stats[k] += v[k];
    s->live = 0;
}

/* Steps allowed between two of CVODE's Jacobians (its msbj): its default, 51, for the prototype (n = 9),
 * growing as n^2 (a Jacobian costs 2n right-hand sides, each growing with n). Measured: on 3 s of the
 * 10-section arm 51 steps gave 308 Jacobians and 1.3x real time, 566 gave 2.1x for 5 % more steps. For
 * the prototype a longer interval is not a gain on every run: 200 steps saved 7 % of planar_bending's
 * instructions (153 Jacobians instead of 482 in 12 s, 3.5 % more steps) but took random_forces (126 input
 * changes in 10 s) from 23 424 steps to 28 616, as the older matrices failed more Newton iterations. */
static long jacobian_interval(int n) { return (long)fmax(51.0, nearbyint(51.0 * pow(n / 9.0, 2.0))); }

ca_solver *ca_solver_new(ca_model *model, const double *area, double rate, double rtol, double atol,
                         double first_step, long max_steps, int central)
{
    ca_solver *s = calloc(1, sizeof *s);
    if (!s) return NULL;
    const int n = ca_model_dof(model);
    s->model = model;
    s->n = n;
    s->rtol = rtol;
    s->atol = atol;
    s->first_step = first_step;
    s->max_steps = max_steps;
    s->central = central;
    s->rate = rate;
    double *buf = calloc((size_t)8 * n + 2 * (size_t)n * n, sizeof(double));   /* F: n = 3N */
    s->area = buf;
    if (!buf || SUNContext_Create(0, &s->ctx) != 0) { ca_solver_free(s); return NULL; }
    s->tau_cmd = buf + n;
    s->p_cmd = buf + 2 * n;
    s->p_ref = buf + 3 * n;
    s->tau = buf + 4 * n;
    s->x = buf + 5 * n;                                   /* 2n */
    s->F = buf + 7 * n;
    s->Jq = buf + 8 * n;
    s->Jdq = s->Jq + (size_t)n * n;
    memcpy(s->area, area, sizeof(double) * n);
    SUNContext_ClearErrHandlers(s->ctx);
    SUNContext_PushErrHandler(s->ctx, keep_error, s);
    s->y = N_VNew_Serial(2 * n, s->ctx);
    s->A = SUNDenseMatrix(2 * n, 2 * n, s->ctx);
    s->mem = CVodeCreate(CV_BDF, s->ctx);
    if (!s->y || !s->A || !s->mem) { ca_solver_free(s); return NULL; }
    s->LS = schur_new(n, s->ctx);
    if (!s->LS || CVodeInit(s->mem, rhs, 0.0, s->y) || CVodeSetUserData(s->mem, s)
        || CVodeSStolerances(s->mem, rtol, atol) || CVodeSetLinearSolver(s->mem, s->LS, s->A)
        || CVodeSetJacFn(s->mem, jacobian) || CVodeSetMaxNumSteps(s->mem, max_steps)
        || CVodeSetJacEvalFrequency(s->mem, jacobian_interval(n))) {
        ca_solver_free(s);
        return NULL;
    }
    return s;
}

void ca_solver_free(ca_solver *s)
{
    if (!s) return;
    if (s->mem) CVodeFree(&s->mem);
    if (s->LS) SUNLinSolFree(s->LS);
    if (s->A) SUNMatDestroy(s->A);
    if (s->y) N_VDestroy(s->y);
    if (s->ctx) SUNContext_Free(&s->ctx);
    free(s->area);
    free(s);
}

void ca_solver_set_state(ca_solver *s, double t, const double *x)
{
    end_run(s);
    s->t = t;
    memcpy(s->x, x, sizeof(double) * 2 * s->n);
}

void ca_solver_set_inputs(ca_solver *s, double t_ref, const double *tau_cmd, const double *p_cmd,
                          const double *p_ref, const double *F)
{
    end_run(s);
    s->t_ref = t_ref;
    memcpy(s->tau_cmd, tau_cmd, sizeof(double) * s->n);
    memcpy(s->p_cmd, p_cmd, sizeof(double) * s->n);
    memcpy(s->p_ref, p_ref, sizeof(double) * s->n);
    memcpy(s->F, F, sizeof(double) * s->n);
}

void ca_solver_restart(ca_solver *s) { end_run(s); }

int ca_solver_advance(ca_solver *s, double t1, double *x_out)
{
    const int m = 2 * s->n;
    s->message[0] = '\0';
    if (!(t1 >= s->t)) {
        snprintf(s->message, sizeof s->message, "t1 = %.17g: expected a time >= the current time %.17g", t1, s->t);
        return -1;
    }
    if (t1 > s->t) {
        if (!s->live) {
            memcpy(N_VGetArrayPointer(s->y), s->x, sizeof(double) * m);
            if (CVodeReInit(s->mem, s->t, s->y) || CVodeSetInitStep(s->mem, s->first_step)) {
                snprintf(s->message, sizeof s->message, "CVODE could not restart at t = %.6g s: %s", s->t, s->error);
                return -1;
            }
            s->live = 1;
        }
        double tret = s->t;
        s->error[0] = '\0';
        const int flag = CVode(s->mem, t1, s->y, &tret, CV_NORMAL);
        const double *y = N_VGetArrayPointer(s->y);
        int finite = 1;
        for (int k = 0; k < m; k++) finite &= isfinite(y[k]);
        if (flag < 0 || !finite) {
            char *name = CVodeGetReturnFlagName(flag);
            snprintf(s->message, sizeof s->message, "the CVODE solver failed at t = %.6g s on the way to %.6g s: %s%s%s",
                     tret, t1, flag < 0 && name ? name : "non-finite state", s->error[0] ? ": " : "", s->error);
            ca_sundials_free(name);   /* allocated by SUNDIALS, on its C run time's heap */
            end_run(s);
            return flag < 0 ? flag : -1;
        }
        memcpy(s->x, y, sizeof(double) * m);
        s->t = t1;
    }
    memcpy(x_out, s->x, sizeof(double) * m);
    return 0;
}

const char *ca_solver_message(const ca_solver *s) { return s->message; }

void ca_solver_stats(ca_solver *s, long *out)
{
    run_counts(s, out);
    for (int k = 0; k < CA_N_STATS; k++) out[k] += s->stats[k];
}
