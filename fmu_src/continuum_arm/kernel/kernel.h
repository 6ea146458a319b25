/* The compiled kernel of Eq. 58: the recursive dynamics of Algorithm 1 for an arm of N sections.
 *
 * Written code, built by setup.py into continuum_arm/kernel/_native*.so and driven from Python through ctypes
 * (continuum_arm/kernel/binding.py), and by the CVODE driver (solver.c) without Python in between.
 * Everything is in SI units; q[3 i + j] is actuator j of section i (0-based). Matrices are row-major.
 */
#ifndef CONTINUUM_ARM_KERNEL_H
#define CONTINUUM_ARM_KERNEL_H

#include <stdint.h>

/* Rows of a section's reduced table (binding.py builds them in this order; ca_model_new checks the count):
 * Ip 3, Ipk 9, Ipks 18, X 6, Y 27, Yks 81, Z 36, Zs 108, Rt 9, Rtk 27, Rtks 54, pt 3, ptk 9, ptks 18. */
#define CA_REDUCED_ROWS 408

typedef struct ca_model ca_model;

/* A model owns copies of everything it is given. params packs, in this order:
 * m[N], Ixx[N], RJ[N][9], pJ[N][3], g[3], B[N][9], c[N][3], Kmin[n], lmin[n], lmax[n], D[n], Kmax, mu
 * with n = 3N (B, c: w_i = B_i q_i + c_i, the section coordinates of the tables).
 * The reduced tables are CSR matrices over the monomials of `exponents` (n_mono x 4, in u, v, kappa, s),
 * one per section: indptr holds N * (CA_REDUCED_ROWS + 1) entries, each section's starting at 0. The
 * kernel evaluates them at v = 0 only (see kernel.c), so monomials in v may be left out. NULL on failure. */
ca_model *ca_model_new(int32_t n_sections, int32_t n_mono, const int32_t *exponents, const int32_t *indptr,
                       const int32_t *indices, const double *data, const double *params);
void ca_model_free(ca_model *model);
int32_t ca_model_dof(const ca_model *model);

/* Forces at the section tips, F (N x 3, N, task frame; NULL: none), enter Eq. 58 as the generalized force
 * tau_ext = sum_i J_i(q)^T F_i, J_i = d tip_i / dq (virtual work).
 *
 * ddq of Eq. 58: M ddq + C dq + D dq + K(l) l + G = tau + tau_ext. Returns 0, or 1 when M is not positive
 * definite. */
int32_t ca_forward_dynamics(ca_model *model, const double *q, const double *dq, const double *tau, const double *F,
                            double *ddq);

/* The terms of Eq. 58 in q-coordinates, each output optional (NULL): M (n x n), G (n, gravity, Eq. 55),
 * Cdq (n, Eq. 9; needs dq), elastic K(l) l (n, Eq. 56), tau_ext (n; needs F), tips (N x 3), P_g (Eq. 25).
 * Returns 0. */
int32_t ca_terms(ca_model *model, const double *q, const double *dq, const double *F, double *M, double *G,
                 double *Cdq, double *elastic, double *tau_ext, double *tips, double *P_g);

/* The section tips and their frames (docs/design.md, Conventions: after each joint), each output optional (NULL): tips
 * (N x 3), R (N x 3 x 3, the rotation of the modal kinematics, row-major), J (N x 3 x n, d tip_i / dq),
 * v (N x 3, J_i dq; needs dq). Returns 0. */
int32_t ca_tip_kinematics(ca_model *model, const double *q, const double *dq, double *tips, double *R, double *J,
                          double *v);

/* d ddq/dq and d ddq/d dq (n x n each) by finite differences of the compiled ddq: forward ones from
 * ddq0 = ddq(q, dq, tau, F) (2n evaluations), or with `central` central ones (6n evaluations, ~1e-7
 * relative): fourth order in q, second order in dq (exact: ddq is quadratic in dq).
 * Returns 0, or 1 when M is not positive definite at a perturbed state. */
int32_t ca_state_jacobian(ca_model *model, const double *q, const double *dq, const double *tau, const double *F,
                          const double *ddq0, int32_t central, double *J_q, double *J_dq);

#endif
