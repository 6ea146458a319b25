/* The part of the SUNDIALS 7 C API (CVODE, serial N_Vector, dense matrix, the linear solver object) that
 * solver.c calls, declared from the SUNDIALS documentation. The libraries are those that scikit-sundae
 * ships (continuum_arm/kernel/binding.py loads them, globally, before this project's library).
 *
 * sunindextype is a build option of SUNDIALS (32 or 64 bits; scikit-sundae 1.2.0 uses 32). Indices are
 * passed here as int64_t, which is right for either on x86-64 and arm64: the callee reads the low half
 * of the register, and no function declared here returns an index. sunrealtype is double, SUNComm int
 * (SUNDIALS without MPI).
 */
#ifndef CONTINUUM_ARM_SUNDIALS_API_H
#define CONTINUUM_ARM_SUNDIALS_API_H

#include <stdint.h>

typedef struct _SUNContext *SUNContext;
typedef struct _generic_N_Vector *N_Vector;
typedef struct _generic_SUNMatrix *SUNMatrix;
typedef struct _generic_SUNLinearSolver *SUNLinearSolver;
typedef int SUNComm;
typedef int SUNErrCode;

typedef void (*SUNErrHandlerFn)(int line, const char *func, const char *file, const char *msg,
                                SUNErrCode err_code, void *err_user_data, SUNContext sunctx);
typedef int (*CVRhsFn)(double t, N_Vector y, N_Vector ydot, void *user_data);
typedef int (*CVLsJacFn)(double t, N_Vector y, N_Vector fy, SUNMatrix Jac, void *user_data,
                         N_Vector tmp1, N_Vector tmp2, N_Vector tmp3);

#define CV_BDF 2
#define CV_NORMAL 1
#define CV_SUCCESS 0

int SUNContext_Create(SUNComm comm, SUNContext *sunctx);
int SUNContext_Free(SUNContext *sunctx);
int SUNContext_ClearErrHandlers(SUNContext sunctx);
int SUNContext_PushErrHandler(SUNContext sunctx, SUNErrHandlerFn err_fn, void *err_user_data);

N_Vector N_VNew_Serial(int64_t vec_length, SUNContext sunctx);
double *N_VGetArrayPointer(N_Vector v);
void N_VDestroy(N_Vector v);

SUNMatrix SUNDenseMatrix(int64_t M, int64_t N, SUNContext sunctx);
double *SUNDenseMatrix_Data(SUNMatrix A);
void SUNMatDestroy(SUNMatrix A);

int SUNLinSolFree(SUNLinearSolver S);

/* A linear solver of one's own (solver.c's): SUNLinSolNewEmpty's object, its operations filled in, as
 * SUNDIALS 7.9 (scikit-sundae 1.2.0) lays them out (read from its libsundials_core: a second pointer
 * after the content, then the operations, in the order of sundials_linearsolver.h). solver.c checks the
 * layout at run time (the context where it should be, the operations called through SUNDIALS'
 * dispatching functions below) before it uses the solver. */
struct _generic_SUNLinearSolver_Ops {   /* those solver.c leaves NULL as void pointers */
    int (*gettype)(SUNLinearSolver);
    void *getid, *setatimes, *setpreconditioner, *setscalingvectors, *setoptions, *setzeroguess;
    int (*initialize)(SUNLinearSolver);
    int (*setup)(SUNLinearSolver, SUNMatrix);
    int (*solve)(SUNLinearSolver, SUNMatrix, N_Vector, N_Vector, double);
    void *numiters, *resnorm, *lastflag, *space, *resid;
    int (*free)(SUNLinearSolver);
};
struct _generic_SUNLinearSolver {
    void *content, *reserved;
    struct _generic_SUNLinearSolver_Ops *ops;
    SUNContext sunctx;
};
#define SUNLINEARSOLVER_DIRECT 0
#define SUNLS_LUFACT_FAIL 808   /* recoverable: CVODE cuts the step */

SUNLinearSolver SUNLinSolNewEmpty(SUNContext sunctx);
void SUNLinSolFreeEmpty(SUNLinearSolver S);
int SUNLinSolGetType(SUNLinearSolver S);
int SUNLinSolInitialize(SUNLinearSolver S);
int SUNLinSolSetup(SUNLinearSolver S, SUNMatrix A);
int SUNLinSolSolve(SUNLinearSolver S, SUNMatrix A, N_Vector x, N_Vector b, double tol);

void *CVodeCreate(int lmm, SUNContext sunctx);
int CVodeInit(void *cvode_mem, CVRhsFn f, double t0, N_Vector y0);
int CVodeReInit(void *cvode_mem, double t0, N_Vector y0);
int CVodeSStolerances(void *cvode_mem, double reltol, double abstol);
int CVodeSetUserData(void *cvode_mem, void *user_data);
int CVodeSetLinearSolver(void *cvode_mem, SUNLinearSolver LS, SUNMatrix A);
int CVodeSetJacFn(void *cvode_mem, CVLsJacFn jac);
int CVodeSetMaxNumSteps(void *cvode_mem, long int mxsteps);
int CVodeSetInitStep(void *cvode_mem, double hin);
int CVodeSetJacEvalFrequency(void *cvode_mem, long int msbj);
int CVode(void *cvode_mem, double tout, N_Vector yout, double *tret, int itask);
int CVodeGetNumSteps(void *cvode_mem, long int *nsteps);
int CVodeGetNumRhsEvals(void *cvode_mem, long int *nfevals);
int CVodeGetNumJacEvals(void *cvode_mem, long int *njevals);
int CVodeGetNumNonlinSolvIters(void *cvode_mem, long int *nniters);
int CVodeGetNumNonlinSolvConvFails(void *cvode_mem, long int *nncfails);
int CVodeGetNumErrTestFails(void *cvode_mem, long int *netfails);
int CVodeGetNumLinSolvSetups(void *cvode_mem, long int *nlinsetups);
char *CVodeGetReturnFlagName(long int flag);
void CVodeFree(void **cvode_mem);

#endif
