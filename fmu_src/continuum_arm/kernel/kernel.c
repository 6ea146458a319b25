/* The recursive equations of motion, Algorithm 1 of the paper (Sec. 3, Eq. 28-58), compiled.
 *
 * Section by section the scheme carries the pose of the section's base frame (Theta, Psi), its first
 * derivatives a_j = Psi_{,j}, A_j = Theta_{,j} with respect to the preceding joint variables (Eq. 28-31),
 * and their time derivatives along the velocity, ad_j = sum_s a_{j,s} dw_s and Ad_j = sum_s A_{j,s} dw_s:
 * the second derivatives of Eq. 32-33 contracted with the velocity as they are formed, which is all the
 * Coriolis force needs (O(n) per section instead of O(n^2)). Each section adds its share of M (Eq. 39-51),
 * of the two halves of C dw (Eq. 9 with Eq. 40-52, contracted) and of G (Eq. 55) from its xi-integrals
 * (Algebraic Identities 2 and 3), which `binding.py` reduces per section to the combinations used here:
 *
 *   X = m Ipp + Ixx IRR,  Y_k = m Ippk_k + Ixx IRRk_k,  Yks_ks = d Y_k / dw_s,
 *   S_jk = sym(m Iqq_jk + Ixx ISS_jk),  Ss_jks = d S_jk / dw_s   (only sym parts meet symmetric matrices)
 *
 * The cases, with U_j = A_j^T Theta and <X, Y> = sum(X * Y):
 *   Case 1 (prior j, k):  m [a_j.a_k + a_j.A_k Ip + A_j Ip.a_k] + <A_j, A_k X>
 *   Case 2 (prior j, local k):  m a_j.Theta Ip_k + <U_j, Y_k>
 *   Case 3 (local j, k):  <S_jk, Theta^T Theta>
 * The task-frame derivatives keep the scheme exact for the non-orthogonal truncated modal rotation (see
 * docs/model.md, "Where this departs from the paper"); the recursion runs in section coordinates
 * w = (u, v, s), affine in q.
 */
#include "kernel.h"

#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Offsets of the reduced table rows (see kernel.h). */
enum {
    R_IP = 0, R_IPK = 3, R_IPKS = 12, R_X = 30, R_Y = 36, R_YKS = 63, R_Z = 144, R_ZS = 180,
    R_RT = 288, R_RTK = 297, R_RTKS = 324, R_PT = 378, R_PTK = 381, R_PTKS = 390, R_END = 408
};
_Static_assert(R_END == CA_REDUCED_ROWS, "reduced table layout");

/* The hot functions compiled twice by GCC on x86-64 Linux, for any x86-64 CPU and for those with AVX2, the
 * loader picking one (an ifunc). Without FMA and without reassociation (ISO C, -ffp-contract=off) both do the
 * same operations in the same order: the same results to the bit, in fewer instructions with AVX2. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define HOT __attribute__((target_clones("avx2", "default")))
#else
#define HOT
#endif

static const int PAIR[3][3] = {{0, 1, 2}, {1, 3, 4}, {2, 4, 5}};   /* (j, k) -> index of j <= k */
#define EXP_MAX 700.0   /* largest argument passed to exp (as actuation.EXP_MAX) */

/* Up to LANES reduced rows of a section, evaluated together (`evaluate_tables`): the union of their
 * monomials, cols[0 .. n_cols) (indices into the monomials at v = 0, `fold_monomials`; an even count, an
 * odd one padded with the monomial 1 at coefficients zero), and for each of them the rows'
 * coefficients, coef[LANES p + lane] (zero where a row has no such term); offsets into the model's
 * chunk_cols and chunk_coef. A chunk short of LANES rows repeats its last row in the missing lanes.
 * Lane l's value goes to the double to[l] of tables_t, the first place of its row, and the n_copies
 * copies from `copies` on (in the model's) to the other places of the rows. Twelve lanes, three
 * AVX2 vectors: grouped (`group_rows`), the rows share most of their monomials twelve by twelve too,
 * and a column's index and monomial serve three times the rows of four lanes (measured: fewer
 * instructions and less time than 4, 8 or 16 lanes). */
enum { LANES = 12 };

typedef struct {
    int32_t n_cols, n_copies, to[LANES];
    int64_t cols, coef, copies;
} chunk_t;

/* A row's value copied to one of its other places in tables_t (a symmetric one): the chunk's lane
 * `from` goes to the double `to` of the struct. */
typedef struct {
    int32_t from, to;
} place_t;

/* The sets of rows a section's chunks come in, in this order: the frame chain's (Rt, Rtk,
 * pt, ptk: all the tips need), the rest. evaluate_tables evaluates the first `level` of them. */
enum { SET_FRAMES, SET_REST, N_SETS };

/* Section i's integrals at w, expanded from the reduced rows. */
typedef struct {
    double Ip[3], Ipk[3][3], Ipks[3][3][3], X[9], Y[3][9], Yks[3][3][9], S[3][3][9], Ss[3][3][3][9];
    double Rt[9], Rtk[3][9], Rtks[3][3][9], pt[3], ptk[3][3], ptks[3][3][3];
} tables_t;

#define N_SLOTS ((int)(sizeof(tables_t) / sizeof(double)))

struct ca_model {
    int32_t N, n, top_u, top_s;            /* the largest exponents of u and s at v = 0 (`fold_monomials`) */
    chunk_t *chunks;                       /* the tables' rows LANES at a time (`chunk_rows`), section i's */
    int32_t *chunk_at;                     /* set s from chunk_at[(N_SETS + 1) i + s] to the next entry */
                                           /* (sections of the same table share them, `same_rows`) */
    int32_t *chunk_cols;
    double *chunk_coef;
    place_t *copies;                       /* the chunks' copies of their rows' values */
    int16_t row_of[N_SLOTS];               /* the reduced row of each double of tables_t */
    tables_t *cache;                       /* each section's tables at cache_w (N of each), */
    double *cache_w;
    int32_t *cached;                       /* the level evaluated (`evaluate_tables`) */
    double *m, *Ixx, *RJ, *pJ, *g, *B, *c, *Kmin, *lmin, *lmax, *D, Kmax, mu;
    double *exp_span;                      /* exp(2 mu (lmax - lmin)) of each actuator, 0 if above exp(EXP_MAX) */
    /* workspace */
    double *mono, *powers, *values;
    double *a, *A, *ad, *Ad, *a2, *A2, *ad2, *Ad2, *b, *ab, *AX, *Mw, *Gw, *Fw, *Md, *grad;
    double *w, *Q, *Bp, *dw, *Mq, *rhs, *x1, *x2, *f1, *f2, *f3;
};

/* -- 3-vectors and row-major 3x3 matrices; outputs never alias inputs -- */
static inline double dot3(const double *x, const double *y) { return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]; }

static inline double frob(const double *X, const double *Y)
{
    double acc = 0.0;
    for (int i = 0; i < 9; i++) acc += X[i] * Y[i];
    return acc;
}

/* <S, G> of two symmetric matrices, S whole and G as its six entries (g = sym6(G)); the tables' S, Ss
 * are symmetric by construction (one row for both halves, place_rows) */
static inline double frob_sym(const double *S, const double *g)
{
    return S[0] * g[0] + S[4] * g[1] + S[8] * g[2] + S[1] * g[3] + S[2] * g[4] + S[5] * g[5];
}

static inline void sym6(const double *G, double *g)   /* the diagonal, then the off-diagonals doubled */
{
    const double six[6] = {G[0], G[4], G[8], 2.0 * G[1], 2.0 * G[2], 2.0 * G[5]};
    memcpy(g, six, sizeof six);
}

static inline void mv(const double *A, const double *x, double *out)     /* A x */
{
    for (int r = 0; r < 3; r++) out[r] = A[3 * r] * x[0] + A[3 * r + 1] * x[1] + A[3 * r + 2] * x[2];
}

static inline void mm(const double *A, const double *B, double *out)     /* A B */
{
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++)
            out[3 * r + c] = A[3 * r] * B[c] + A[3 * r + 1] * B[3 + c] + A[3 * r + 2] * B[6 + c];
}

static inline void mmt(const double *A, const double *B, double *out)    /* A B^T */
{
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++)
            out[3 * r + c] = A[3 * r] * B[3 * c] + A[3 * r + 1] * B[3 * c + 1] + A[3 * r + 2] * B[3 * c + 2];
}

static inline void mtm(const double *A, const double *B, double *out)    /* A^T B */
{
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++)
            out[3 * r + c] = A[r] * B[c] + A[3 + r] * B[3 + c] + A[6 + r] * B[6 + c];
}

/* Products with Q, a rotation about z (to_w: Q[2] = Q[5] = Q[6] = Q[7] = 0, Q[8] = 1), without its zeros */
static inline void ztm(const double *Q, const double *B, double *out)   /* Q^T B */
{
    for (int c = 0; c < 3; c++) {
        out[c] = Q[0] * B[c] + Q[3] * B[3 + c];
        out[3 + c] = Q[1] * B[c] + Q[4] * B[3 + c];
        out[6 + c] = B[6 + c];
    }
}

static inline void mz(const double *A, const double *Q, double *out)    /* A Q */
{
    for (int r = 0; r < 3; r++) {
        out[3 * r] = A[3 * r] * Q[0] + A[3 * r + 1] * Q[3];
        out[3 * r + 1] = A[3 * r] * Q[1] + A[3 * r + 1] * Q[4];
        out[3 * r + 2] = A[3 * r + 2];
    }
}

static inline void axpy(double s, const double *x, double *y, int len)  /* y += s x */
{
    for (int i = 0; i < len; i++) y[i] += s * x[i];
}

static inline void add_outer(double s, const double *x, const double *y, double *out)   /* out += s x y^T */
{
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) out[3 * r + c] += s * x[r] * y[c];
}

/* -- the model -- */
static void *copy_of(const void *src, size_t bytes)
{
    void *dst = malloc(bytes ? bytes : 1);
    if (dst && bytes) memcpy(dst, src, bytes);
    return dst;
}

/* Carve `base` (NULL: only count) into the model's arrays, in order; returns the doubles used. */
#define TAKE(field, count) do { if (base) M->field = base + used; used += (size_t)(count); } while (0)

/* The packed parameters of ca_model_new (kernel.h), Kmax and mu last. */
static size_t parameters(ca_model *M, double *base)
{
    const size_t N = M->N, n = M->n;
    size_t used = 0;
    TAKE(m, N);
    TAKE(Ixx, N);
    TAKE(RJ, 9 * N);
    TAKE(pJ, 3 * N);
    TAKE(g, 3);
    TAKE(B, 9 * N);
    TAKE(c, 3 * N);
    TAKE(Kmin, n);
    TAKE(lmin, n);
    TAKE(lmax, n);
    TAKE(D, n);
    return used + 2;   /* Kmax, mu */
}

/* The workspace of the kernel (M->top_u, M->top_s must be set). */
static size_t workspace(ca_model *M, double *base)
{
    const size_t N = M->N, n = M->n;
    size_t used = 0;
    TAKE(mono, (M->top_u + 1) * (M->top_s + 1));
    TAKE(exp_span, n);
    TAKE(powers, M->top_u + M->top_s + 2);
    TAKE(values, LANES);
    TAKE(a, 3 * n);
    TAKE(A, 9 * n);
    TAKE(ad, 3 * n);
    TAKE(Ad, 9 * n);
    TAKE(a2, 3 * n);
    TAKE(A2, 9 * n);
    TAKE(ad2, 3 * n);
    TAKE(Ad2, 9 * n);
    TAKE(b, 3 * n);
    TAKE(ab, 3 * n);
    TAKE(AX, 9 * n);
    TAKE(Mw, n * n);
    TAKE(Mq, n * n);
    TAKE(Gw, n);
    TAKE(Fw, n);
    TAKE(Md, n);
    TAKE(grad, n);
    TAKE(w, 3 * N);
    TAKE(Q, 9 * N);
    TAKE(Bp, 9 * N);
    TAKE(dw, n);
    TAKE(rhs, n);
    TAKE(x1, n);
    TAKE(x2, n);
    TAKE(f1, n);
    TAKE(f2, n);
    TAKE(f3, n);
    return used;
}
#undef TAKE

/* The reduced row of every double of tables_t (M->row_of), from the layout of the rows (the R_ offsets);
 * -1 if a place has no row. */
static int place_rows(ca_model *M)
{
    tables_t t;
    double *slot = (double *)&t;
    int16_t *row_of = M->row_of;
    for (int k = 0; k < N_SLOTS; k++) row_of[k] = -1;
    /* the reduced row of every place */
#define PUT(field, row) (row_of[(double *)&(field) - slot] = (int16_t)(row))
    for (int a = 0; a < 3; a++) {
        PUT(t.Ip[a], R_IP + a);
        PUT(t.pt[a], R_PT + a);
        for (int b = 0; b < 3; b++) {
            PUT(t.Ipk[a][b], R_IPK + 3 * a + b);
            PUT(t.ptk[a][b], R_PTK + 3 * a + b);
        }
    }
    for (int a = 0; a < 9; a++) {
        PUT(t.Rt[a], R_RT + a);
        PUT(t.X[a], R_X + PAIR[a / 3][a % 3]);
        for (int k = 0; k < 3; k++) {
            PUT(t.Y[k][a], R_Y + 9 * k + a);
            PUT(t.Rtk[k][a], R_RTK + 9 * k + a);
            for (int s = 0; s < 3; s++) PUT(t.Yks[k][s][a], R_YKS + 27 * k + 9 * s + a);
        }
    }
    for (int j = 0; j < 3; j++)
        for (int k = 0; k < 3; k++) {
            const int p = PAIR[j][k];
            for (int a = 0; a < 3; a++) {
                PUT(t.Ipks[j][k][a], R_IPKS + 3 * p + a);
                PUT(t.ptks[j][k][a], R_PTKS + 3 * p + a);
            }
            for (int rc = 0; rc < 9; rc++) PUT(t.Rtks[j][k][rc], R_RTKS + 9 * p + rc);
            for (int rc = 0; rc < 9; rc++) {
                const int q = PAIR[rc / 3][rc % 3];
                PUT(t.S[j][k][rc], R_Z + 6 * p + q);
                for (int s = 0; s < 3; s++) PUT(t.Ss[j][k][s][rc], R_ZS + 18 * p + 6 * s + q);
            }
        }
#undef PUT
    for (int k = 0; k < N_SLOTS; k++)
        if (row_of[k] < 0) return -1;   /* the layout is inconsistent */
    return 0;
}

/* The set (N_SETS) of row r: the frame chain's rows without their second derivatives, or the rest. */
static int row_set(int r)
{
    return (r >= R_RT && r < R_RTKS) || (r >= R_PT && r < R_PTKS) ? SET_FRAMES : SET_REST;
}

/* The monomials at v = 0, where the kernel evaluates the tables (`to_w`): there u^a v^b kappa^c s^d is
 * u^(a + 2 c) s^d (kappa = u^2 + v^2), or zero for b > 0. Sets M->top_u, M->top_s, their largest
 * exponents of u and s, and key_of[k], monomial k's key a (top_s + 1) + d as u^a s^d (-1: zero), the
 * order of the chunks' columns. */
static void fold_monomials(ca_model *M, int32_t n_mono, const int32_t *exponents, int32_t *key_of)
{
    for (int32_t k = 0; k < n_mono; k++) {
        const int32_t *e = exponents + 4 * k;
        if (e[1] > 0) continue;
        if (e[0] + 2 * e[2] > M->top_u) M->top_u = e[0] + 2 * e[2];
        if (e[3] > M->top_s) M->top_s = e[3];
    }
    for (int32_t k = 0; k < n_mono; k++) {
        const int32_t *e = exponents + 4 * k;
        key_of[k] = e[1] > 0 ? -1 : (e[0] + 2 * e[2]) * (M->top_s + 1) + e[3];
    }
}

/* A section's CSR rows (ip, idx, val over ca_model_new's monomials) over the monomials at v = 0
 * (key_of, `fold_monomials`), into fip, fidx, fval: the zero terms left out, each row's terms
 * sorted by monomial. */
static void fold_rows(const int32_t *key_of, const int32_t *ip, const int32_t *idx, const double *val,
                      int32_t *fip, int32_t *fidx, double *fval)
{
    int32_t used = 0;
    fip[0] = 0;
    for (int r = 0; r < CA_REDUCED_ROWS; r++) {
        for (int32_t p = ip[r]; p < ip[r + 1]; p++) {
            const int32_t g = key_of[idx[p]];
            if (g < 0) continue;
            int32_t k = used++;                          /* insertion into the row's sorted terms */
            for (; k > fip[r] && fidx[k - 1] > g; k--) {
                fidx[k] = fidx[k - 1];
                fval[k] = fval[k - 1];
            }
            fidx[k] = g;
            fval[k] = val[p];
        }
        fip[r + 1] = used;
    }
}

/* The index of the monomial of key g (`fold_monomials`) in the workspace's: by powers of s, u^a s^d at
 * d (top_u + 1) + a, each power's run formed by one loop (`evaluate_tables`). The monomial 1 is 0. */
static int32_t mono_index(const ca_model *M, int32_t g)
{
    return g % (M->top_s + 1) * (M->top_u + 1) + g / (M->top_s + 1);
}

/* The rows of set `set` with coefficients (CSR ip, idx) in the order of their chunks, LANES rows a
 * chunk (the last fewer), into order; returns their count. Greedy, so that the rows of a chunk share
 * most of their monomials: the longest row left, then one after another the rows adding the fewest
 * monomials to the chunk's (the longer first, then the first). in[] marks them: one zero per
 * monomial key (`fold_monomials`), zero again on return. */
static int group_rows(const int32_t *ip, const int32_t *idx, int set, char *in, int32_t *order)
{
    int32_t left[CA_REDUCED_ROWS];
    int n_left = 0, n = 0;
    for (int r = 0; r < CA_REDUCED_ROWS; r++)
        if (row_set(r) == set && ip[r + 1] > ip[r]) left[n_left++] = r;
    while (n_left > 0) {
        const int start = n;
        for (; n - start < LANES && n_left > 0; n++) {
            int best = 0;
            int32_t best_key = INT32_MAX, best_len = 0;
            for (int k = 0; k < n_left; k++) {
                const int r = left[k];
                const int32_t len = ip[r + 1] - ip[r];
                int32_t fresh = 0;
                for (int32_t p = ip[r]; p < ip[r + 1]; p++) fresh += !in[idx[p]];
                const int32_t key = n == start ? -len : fresh;
                if (key < best_key || (key == best_key && len > best_len)) {
                    best = k;
                    best_key = key;
                    best_len = len;
                }
            }
            order[n] = left[best];
            for (int32_t p = ip[order[n]]; p < ip[order[n] + 1]; p++) in[idx[p]] = 1;
            memmove(left + best, left + best + 1, sizeof(int32_t) * (size_t)(n_left - best - 1));
            n_left--;
        }
        for (int c = start; c < n; c++)
            for (int32_t p = ip[order[c]]; p < ip[order[c] + 1]; p++) in[idx[p]] = 0;
    }
    return n;
}

/* Section i's rows (`fold_rows`) in chunks of LANES (chunk_t, `group_rows` with its marks in[]),
 * appended to the model's set after set, with their copies to the other places of their rows (needs
 * M->row_of, `place_rows`). A row without coefficients has no place: its doubles stay at the zero the
 * cache starts with. used counts the columns, coefficients, chunks and copies taken so far. */
static void chunk_rows(ca_model *M, int i, const int32_t *ip, const int32_t *idx, const double *val, char *in,
                       int64_t *used)
{
    int32_t order[CA_REDUCED_ROWS], first[CA_REDUCED_ROWS];
    for (int k = N_SLOTS - 1; k >= 0; k--) first[M->row_of[k]] = k;   /* each row's first place */
    int32_t *chunk_at = M->chunk_at + (N_SETS + 1) * i, count = chunk_at[0] = (int32_t)used[2];
    for (int set = 0; set < N_SETS; set++) {
        const int n = group_rows(ip, idx, set, in, order);
        for (int c = 0; c < n; c += LANES, count++) {
            int32_t row[LANES], at[LANES] = {0};        /* merge the lanes' monomials */
            chunk_t *ch = M->chunks + count;
            *ch = (chunk_t){.n_cols = 0, .n_copies = 0, .cols = used[0], .coef = used[1], .copies = used[3]};
            for (int l = 0; l < LANES; l++) {
                row[l] = order[c + l < n ? c + l : n - 1];
                ch->to[l] = first[row[l]];
            }
            for (;;) {
                int32_t next = INT32_MAX;
                for (int l = 0; l < LANES; l++) {
                    const int r = row[l];
                    if (ip[r] + at[l] < ip[r + 1] && idx[ip[r] + at[l]] < next) next = idx[ip[r] + at[l]];
                }
                const int pad = next == INT32_MAX;
                if (pad && ch->n_cols % 2 == 0) break;
                M->chunk_cols[used[0]++] = pad ? 0 : mono_index(M, next);
                for (int l = 0; l < LANES; l++) {
                    const int r = row[l];
                    const int has = !pad && ip[r] + at[l] < ip[r + 1] && idx[ip[r] + at[l]] == next;
                    M->chunk_coef[used[1]++] = has ? val[ip[r] + at[l]++] : 0.0;
                }
                ch->n_cols++;
            }
            for (int l = 0; l < LANES && c + l < n; l++)   /* the other places of the lanes' rows */
                for (int k = 0; k < N_SLOTS; k++)
                    if (M->row_of[k] == row[l] && k != first[row[l]]) {
                        M->copies[used[3]++] = (place_t){l, k};
                        ch->n_copies++;
                    }
        }
        chunk_at[set + 1] = count;
    }
    used[2] = count;
}

/* Whether two sections' CSR rows (ca_model_new's) are the same, to the bit. */
static int same_rows(const int32_t *ip, const int32_t *idx, const double *val, const int32_t *ip2,
                     const int32_t *idx2, const double *val2)
{
    return !memcmp(ip, ip2, sizeof(int32_t) * (CA_REDUCED_ROWS + 1))
           && !memcmp(idx, idx2, sizeof(int32_t) * (size_t)ip[CA_REDUCED_ROWS])
           && !memcmp(val, val2, sizeof(double) * (size_t)ip[CA_REDUCED_ROWS]);
}

ca_model *ca_model_new(int32_t n_sections, int32_t n_mono, const int32_t *exponents, const int32_t *indptr,
                       const int32_t *indices, const double *data, const double *params)
{
    if (n_sections < 1 || n_mono < 1) return NULL;
    ca_model *M = calloc(1, sizeof *M);
    if (!M) return NULL;
    const int N = n_sections, n = 3 * n_sections, R = CA_REDUCED_ROWS;
    M->N = N;
    M->n = n;
    int64_t nnz = 0, widest = 1;   /* the coefficients of all sections, and the most of one */
    for (int i = 0; i < N; i++) {
        const int64_t k = indptr[(size_t)i * (R + 1) + R];
        nnz += k;
        if (k > widest) widest = k;
    }
    const int64_t chunks = (int64_t)N * (R / LANES + N_SETS);   /* each set of rows: a chunk short at most */
    int32_t *key_of = malloc(sizeof(int32_t) * (size_t)n_mono), *fip = malloc(sizeof(int32_t) * (R + 1));
    int32_t *fidx = malloc(sizeof(int32_t) * (size_t)widest);
    double *fval = malloc(sizeof(double) * (size_t)widest);
    int64_t *start_of = malloc(sizeof(int64_t) * (size_t)N);   /* where each section's coefficients begin */
    M->chunks = malloc(sizeof(chunk_t) * (size_t)chunks);
    M->chunk_at = malloc(sizeof(int32_t) * (size_t)((N_SETS + 1) * N));
    M->chunk_cols = malloc(sizeof(int32_t) * (size_t)(nnz + chunks));       /* a union has at most its */
    M->chunk_coef = malloc(sizeof(double) * LANES * (size_t)(nnz + chunks));   /* rows' monomials, and a pad */
    M->copies = malloc(sizeof(place_t) * (size_t)N * N_SLOTS);
    M->cache = calloc((size_t)N, sizeof(tables_t));   /* zero: the places of rows without coefficients */
    M->cache_w = malloc(sizeof(double) * 3 * (size_t)N);
    M->cached = calloc((size_t)N, sizeof(int32_t));
    const size_t n_params = parameters(M, NULL);
    double *p = copy_of(params, sizeof(double) * n_params);
    int ok = key_of && fip && fidx && fval && start_of && M->chunks && M->chunk_at && M->chunk_cols && M->chunk_coef
             && M->copies && M->cache && M->cache_w && M->cached && p && !place_rows(M);
    char *in = NULL;                       /* group_rows' marks */
    if (ok) {
        fold_monomials(M, n_mono, exponents, key_of);
        in = calloc((size_t)(M->top_u + 1) * (size_t)(M->top_s + 1), 1);
        ok = in != NULL;
    }
    if (ok) {
        int64_t used[4] = {0, 0, 0, 0}, start = 0;   /* columns, coefficients, chunks, copies */
        for (int i = 0; i < N; i++) {
            const int32_t *ip = indptr + (size_t)i * (R + 1);
            int j = 0;                                   /* an earlier section of the same table */
            while (j < i && !same_rows(ip, indices + start, data + start, indptr + (size_t)j * (R + 1),
                                       indices + start_of[j], data + start_of[j])) j++;
            start_of[i] = start;
            if (j < i) {                                 /* shares its chunks */
                memcpy(M->chunk_at + (N_SETS + 1) * i, M->chunk_at + (N_SETS + 1) * j, sizeof(int32_t) * (N_SETS + 1));
            } else {
                fold_rows(key_of, ip, indices + start, data + start, fip, fidx, fval);
                chunk_rows(M, i, fip, fidx, fval, in, used);
            }
            start += ip[R];
        }
        parameters(M, p);
        M->Kmax = p[n_params - 2];
        M->mu = p[n_params - 1];
    }
    free(key_of);
    free(fip);
    free(fidx);
    free(fval);
    free(start_of);
    free(in);
    if (!ok) {
        free(p);
        ca_model_free(M);
        return NULL;
    }
    double *s = calloc(workspace(M, NULL), sizeof(double));
    if (!s) { ca_model_free(M); return NULL; }
    workspace(M, s);
    for (int k = 0; k < M->n; k++) {
        const double span = 2.0 * M->mu * (M->lmax[k] - M->lmin[k]);
        M->exp_span[k] = span <= EXP_MAX ? exp(span) : 0.0;
    }
    return M;
}

void ca_model_free(ca_model *M)
{
    if (!M) return;
    free(M->chunks);
    free(M->chunk_at);
    free(M->chunk_cols);
    free(M->chunk_coef);
    free(M->copies);
    free(M->cache);
    free(M->cache_w);
    free(M->cached);
    free(M->m);      /* the packed parameters */
    free(M->mono);   /* the workspace */
    free(M);
}

int32_t ca_model_dof(const ca_model *M) { return M->n; }

/* -- the tables -- */

/* The reduced rows of section i at w = (u, 0, s) (`to_w`), the section's table times the monomials u^a s^b
 * (`fold_monomials`), put in their places in t: those of the first `level` sets of rows (N_SETS: every
 * row; the rest of t is left as it was). */
HOT static void evaluate_tables(ca_model *M, int i, const double *w, int level, tables_t *t)
{
    double *pu = M->powers, *ps = M->powers + M->top_u + 1, *mono = M->mono;
    pu[0] = ps[0] = 1.0;
    for (int d = 1; d <= M->top_u; d++) pu[d] = pu[d - 1] * w[0];
    for (int d = 1; d <= M->top_s; d++) ps[d] = ps[d - 1] * w[2];
    for (int b = 0; b <= M->top_s; b++)
        for (int a = 0; a <= M->top_u; a++) mono[b * (M->top_u + 1) + a] = pu[a] * ps[b];
    double *slot = (double *)t, *value = M->values;
    const int32_t *chunk_at = M->chunk_at + (N_SETS + 1) * i;
    const chunk_t *ch = M->chunks + chunk_at[0], *end = M->chunks + chunk_at[level];
    for (; ch < end; ch++) {                             /* LANES rows at a time, a monomial after another */
        const int32_t *cols = M->chunk_cols + ch->cols;
        const double *coef = M->chunk_coef + ch->coef;
        double a[LANES] = {0.0}, b[LANES] = {0.0};          /* even and odd monomials: */
        for (int32_t p = 0; p < ch->n_cols; p += 2, coef += 2 * LANES) {   /* two chains of additions */
            const double m0 = mono[cols[p]], m1 = mono[cols[p + 1]];
            for (int l = 0; l < LANES; l++) {
                a[l] += coef[l] * m0;
                b[l] += coef[LANES + l] * m1;
            }
        }
        for (int l = 0; l < LANES; l++) value[l] = a[l] + b[l];
        for (int l = 0; l < LANES; l++) slot[ch->to[l]] = value[l];
        const place_t *c = M->copies + ch->copies;
        for (int32_t q = 0; q < ch->n_copies; q++) slot[c[q].to] = value[c[q].from];
    }
}

/* -- the recursion -- */

/* Section i's share of (dM/dt) dw (into Md) and of d(dw^T M dw)/dw (into grad), the two halves of
 * C dw = Md - grad / 2 (Eq. 9): every entry of dM/dw that Eq. 40-52 give is contracted with the velocity
 * before it is formed. P = 3 i prior variables; c_k = Theta Ip_k; gram = sym6(Theta^T Theta). */
HOT static void coriolis_terms(ca_model *M, const tables_t *t, int P, double mi, const double *Th,
                               const double *gram, const double (*c)[3])
{
    const double *d = M->dw, *dl = M->dw + P;
    double *Md = M->Md, *grad = M->grad;
    for (int j = 0; j < 3; j++)                          /* Case 3, local s (S_jk symmetric in j, k) */
        for (int k = j; k < 3; k++)
            for (int s = 0; s < 3; s++) {
                const double v = frob_sym(t->Ss[j][k][s], gram);
                Md[P + j] += v * dl[k] * dl[s];
                if (k == j) {
                    grad[P + s] += v * dl[j] * dl[k];
                    continue;
                }
                Md[P + k] += v * dl[j] * dl[s];
                grad[P + s] += 2.0 * v * dl[j] * dl[k];
            }
    if (P == 0) return;
    const double *a = M->a, *A = M->A, *had = M->ad, *hAd = M->Ad;
    double beta[3] = {0}, Ad[9] = {0}, hdd[3] = {0}, Hdd[9] = {0};
    for (int j = 0; j < P; j++) {                        /* the velocity contracted over the prior variables */
        axpy(d[j], a + 3 * j, beta, 3);
        axpy(d[j], A + 9 * j, Ad, 9);
        axpy(d[j], had + 3 * j, hdd, 3);
        axpy(d[j], hAd + 9 * j, Hdd, 9);
    }
    double ipd[3] = {0}, Yd[9] = {0}, ipk_d[3][3] = {{0}}, Yk_d[3][9] = {{0}}, Yd_s[3][9] = {{0}}, Sd[3][9] = {{0}};
    for (int s = 0; s < 3; s++) {                        /* ... and over the local ones */
        axpy(dl[s], t->Ipk[s], ipd, 3);
        axpy(dl[s], t->Y[s], Yd, 9);
        for (int k = 0; k < 3; k++) {
            axpy(dl[s], t->Ipks[k][s], ipk_d[k], 3);
            axpy(dl[s], t->Yks[k][s], Yk_d[k], 9);
            axpy(dl[k], t->Yks[k][s], Yd_s[s], 9);       /* Y_ks is not symmetric in k, s */
            axpy(dl[s], t->S[k][s], Sd[k], 9);
        }
    }
    double ipdd[3] = {0}, Ydd[9] = {0}, Zdd[9] = {0};   /* twice contracted; Zdd symmetric */
    for (int k = 0; k < 3; k++) {
        axpy(dl[k], ipk_d[k], ipdd, 3);
        axpy(dl[k], Yk_d[k], Ydd, 9);
        axpy(2.0 * dl[k], Sd[k], Zdd, 9);
    }
    /* Every entry of the loop over j below pairs h_j, Ad_j (the prior ad_j, Ad_j), a_j or A_j with one
     * vector or matrix made once here: dot3(x, A_j y) = <A_j, x y^T>, <Z, A_j Y> = <A_j, Z Y^T> and
     * <A_j^T Th, Y> = <A_j, Th Y^T> move every product with a prior out of the loop. */
    double v3[3], m33[9], h[3], u[3], WH[9], WA[9], WG[9], Xd2[9];
    mv(Ad, t->Ip, h);                                    /* h = m (beta + Ad Ip + Th ipd) */
    axpy(1.0, beta, h, 3);
    mv(Th, ipd, v3);
    axpy(1.0, v3, h, 3);
    for (int r = 0; r < 3; r++) h[r] *= mi;
    mm(Ad, t->X, WH);                                    /* WH = Ad X + Th Yd^T + m beta Ip^T (X symmetric) */
    mmt(Th, Yd, m33);
    axpy(1.0, m33, WH, 9);
    add_outer(mi, beta, t->Ip, WH);
    mv(Hdd, t->Ip, u);                                   /* u = m (hdd + Hdd Ip + 2 Ad ipd + Th ipdd) */
    axpy(1.0, hdd, u, 3);
    mv(Ad, ipd, v3);
    axpy(2.0, v3, u, 3);
    mv(Th, ipdd, v3);
    axpy(1.0, v3, u, 3);
    for (int r = 0; r < 3; r++) u[r] *= mi;
    /* WA = Hdd X + Ad (Yd + 2 Yd^T) + Th Ydd^T + m (hdd Ip^T + beta ipd^T) */
    for (int r = 0; r < 3; r++)
        for (int q = 0; q < 3; q++) Xd2[3 * r + q] = Yd[3 * r + q] + 2.0 * Yd[3 * q + r];
    mm(Hdd, t->X, WA);
    mm(Ad, Xd2, m33);
    axpy(1.0, m33, WA, 9);
    mmt(Th, Ydd, m33);
    axpy(1.0, m33, WA, 9);
    add_outer(mi, hdd, t->Ip, WA);
    add_outer(mi, beta, ipd, WA);
    mm(Th, Zdd, WG);                                     /* WG = Th Zdd + 2 Ad Yd + 2 m beta ipd^T */
    mm(Ad, Yd, m33);
    axpy(2.0, m33, WG, 9);
    add_outer(2.0 * mi, beta, ipd, WG);
    for (int j = 0; j < P; j++) {
        const double *aj = a + 3 * j, *Aj = A + 9 * j;
        /* Cases 1 and 2, prior s, through ad_j and Ad_j: in both halves (twice in grad) */
        const double tau = dot3(had + 3 * j, h) + frob(hAd + 9 * j, WH);
        Md[j] += tau + dot3(aj, u) + frob(Aj, WA);       /* the rest of Cases 1 and 2 */
        grad[j] += 2.0 * tau + frob(Aj, WG);             /* Cases 2 and 3, prior s */
    }
    /* The local entries: with Ud = Ad^T Th, GA = Ad^T Ad + Hdd^T Th (<Ad, Ad Y^T> = <Ad^T Ad, Y>, and
     * <Ad, Ad (Y + Y^T)> = 2 <Ad^T Ad, Y>, Ad^T Ad symmetric), bA = Ad^T beta, bT = Th^T beta. */
    double Ud[9], G[9], GA[9], bA[3], bT[3];
    mtm(Ad, Th, Ud);
    mtm(Ad, Ad, G);
    mtm(Hdd, Th, GA);
    axpy(1.0, G, GA, 9);
    for (int r = 0; r < 3; r++) {
        bA[r] = Ad[r] * beta[0] + Ad[3 + r] * beta[1] + Ad[6 + r] * beta[2];
        bT[r] = Th[r] * beta[0] + Th[3 + r] * beta[1] + Th[6 + r] * beta[2];
    }
    for (int k = 0; k < 3; k++) {
        const double shared = mi * (dot3(bA, t->Ipk[k]) + dot3(bT, ipk_d[k]));
        for (int r = 0; r < 9; r++) m33[r] = Yk_d[k][r] + 2.0 * Sd[k][r];
        Md[P + k] += shared + mi * dot3(hdd, c[k]) + frob(GA, t->Y[k]) + frob(Ud, m33);   /* Case 2, 3 prior s */
        grad[P + k] += 2.0 * (shared + frob(G, t->Y[k]) + frob(Ud, Yd_s[k]));             /* Case 1, 2 */
    }
}

/* What the recursion reports of the section tips besides the dynamics; each pointer may be NULL. */
typedef struct {
    double *tips;   /* N x 3, Psi after each section's joint (docs/design.md, Conventions) */
    double *R;      /* N x 9, the tip frames' rotation Theta there, row-major */
    double *J;      /* N x 3 x n, d tip_i / dq (zero beyond section i) */
    double *v;      /* N x 3, d tip_i / dt = J_i dq */
    double *P_g;    /* Eq. 25 */
} tip_outputs;

/* After section i: its tip frame and the tip's derivatives (a_j = d Psi / dw'_j, j < 3(i+1)) into out,
 * and with F (N x 3, forces at the tips) the generalized force of F_i, sum_j a_j . F_i, added to M->Fw. */
static void tip_terms(ca_model *M, int i, const double *Th, const double *Psi, const double *F,
                      const tip_outputs *out)
{
    const int n = M->n, P = 3 * (i + 1);
    const double *a = M->a;
    if (F)
        for (int j = 0; j < P; j++) M->Fw[j] += dot3(a + 3 * j, F + 3 * i);
    if (out->tips) memcpy(out->tips + 3 * i, Psi, 3 * sizeof(double));
    if (out->R) {                                        /* Theta turned by Q_{i+1} (to_w): turn it back */
        if (i + 1 < M->N) mmt(Th, M->Q + 9 * (i + 1), out->R + 9 * i);
        else memcpy(out->R + 9 * i, Th, 9 * sizeof(double));
    }
    if (out->v) {
        double *v = out->v + 3 * i;
        v[0] = v[1] = v[2] = 0.0;
        for (int j = 0; j < P; j++) axpy(M->dw[j], a + 3 * j, v, 3);
    }
    if (out->J) {                                        /* d tip/dq = sum_b a_(3s+b) B'_s[b][c] per section s */
        double *J = out->J + (size_t)3 * n * i;
        memset(J, 0, sizeof(double) * 3 * (size_t)n);
        for (int s = 0; s <= i; s++)
            for (int r = 0; r < 3; r++)
                for (int c = 0; c < 3; c++) {
                    double v = 0.0;
                    for (int b = 0; b < 3; b++) v += a[3 * (3 * s + b) + r] * M->Bp[9 * s + 3 * b + c];
                    J[r * n + 3 * s + c] = v;
                }
    }
}

/* Section i's share of M->Mw and M->Gw (Eq. 39-51, 55), of *Pg (Eq. 25) and with coriolis of C dw, from its
 * tables tp and the base frame (Th, Psi) and its derivatives (M->a, M->A) carried up to it. */
HOT static void section_terms(ca_model *M, const tables_t *tp, int i, const double *Th, const double *Psi, double *Pg,
                          int coriolis)
{
    const int n = M->n, P = 3 * i;
    const double mi = M->m[i], *g = M->g;
    double *Mw = M->Mw, *Gw = M->Gw;
    double gram[6], c[3][3], tmp[3], m33[9];
    const double *a = M->a, *A = M->A;
    mtm(Th, Th, m33);
    sym6(m33, gram);
    for (int k = 0; k < 3; k++) mv(Th, tp->Ipk[k], c[k]);
    for (int k = 0; k < 3; k++) {                    /* Case 3 (Eq. 43, 51); Eq. 55, local case */
        Gw[P + k] -= mi * dot3(c[k], g);
        for (int j = 0; j <= k; j++) {               /* S_jk = S_kj */
            const double v = frob_sym(tp->S[j][k], gram);
            Mw[(P + j) * n + P + k] += v;
            if (j != k) Mw[(P + k) * n + P + j] += v;
        }
    }
    mv(Th, tp->Ip, tmp);
    *Pg -= mi * (dot3(Psi, g) + dot3(tmp, g));        /* Eq. 25 */
    double *b = M->b, *ab = M->ab, *AX = M->AX;
    for (int j = 0; j < P; j++) {
        mv(A + 9 * j, tp->Ip, b + 3 * j);
        for (int r = 0; r < 3; r++) ab[3 * j + r] = a[3 * j + r] + b[3 * j + r];
        mm(A + 9 * j, tp->X, AX + 9 * j);              /* A_j X^T, X symmetric */
    }
    for (int j = 0; j < P; j++) {
        const double *aj = a + 3 * j, *Aj = A + 9 * j;
        Gw[j] -= mi * dot3(ab + 3 * j, g);           /* Eq. 55, prior case */
        for (int k = j; k < P; k++) {                /* Case 1 (Eq. 39, 47), symmetric in j, k */
            const double v = mi * (dot3(aj, ab + 3 * k) + dot3(b + 3 * j, a + 3 * k)) + frob(Aj, AX + 9 * k);
            Mw[j * n + k] += v;
            if (k != j) Mw[k * n + j] += v;
        }
        double U[9];
        mtm(Aj, Th, U);
        for (int k = 0; k < 3; k++) {                /* Case 2 (Eq. 41, 49) */
            const double v = mi * dot3(aj, c[k]) + frob(U, tp->Y[k]);
            Mw[j * n + P + k] += v;
            Mw[(P + k) * n + j] += v;
        }
    }
    if (coriolis) coriolis_terms(M, tp, P, mi, Th, gram, (const double (*)[3])c);
}

/* Algorithm 1 in w-coordinates: with dynamics M->Mw, M->Gw, and with coriolis (which needs dynamics) M->Md,
 * M->grad (for C dw, velocity M->dw); with F (N x 3) the generalized force of the tip forces in M->Fw; the
 * tip outputs asked for in out. Without dynamics only the frame chain's rows are evaluated, and without
 * dynamics, F, J and v only the frames themselves are carried, not their derivatives: the tips alone. */
HOT static void recursion(ca_model *M, int dynamics, int coriolis, const double *F, const tip_outputs *out)
{
    const int N = M->N, n = M->n;
    const int derivatives = dynamics || F || out->J || out->v;
    memset(M->Mw, 0, sizeof(double) * (size_t)n * n);
    memset(M->Gw, 0, sizeof(double) * n);
    memset(M->Md, 0, sizeof(double) * n);
    memset(M->grad, 0, sizeof(double) * n);
    memset(M->Fw, 0, sizeof(double) * n);
    double Th[9], Psi[3] = {0, 0, 0}, Pg = 0.0;
    memcpy(Th, M->Q, sizeof Th);                         /* the base frame turned by Q_0 (see to_w) */
    for (int i = 0; i < N; i++) {
        const int P = 3 * i;
        const double *wi = M->w + 3 * i;                 /* tables depend on w only: the Jacobian's dq */
        const int32_t level = dynamics ? N_SETS : SET_FRAMES + 1;   /* the sets of rows needed */
        if (M->cached[i] < level || memcmp(M->cache_w + 3 * i, wi, 3 * sizeof(double))) {   /* columns reuse them */
            evaluate_tables(M, i, wi, level, M->cache + i);
            memcpy(M->cache_w + 3 * i, wi, 3 * sizeof(double));
            M->cached[i] = level;
        }
        const tables_t *tp = M->cache + i;
        const double *Q = M->Q + 9 * i;
        double tmp[3];
        const double *a = M->a, *A = M->A;
        if (dynamics) section_terms(M, tp, i, Th, Psi, &Pg, coriolis);
        /* Carry the base frame and its derivatives across the section and its joint (Eq. 28-33, 57) */
        double RJ[9], pJ[3], m33[9];                     /* the joint, between Q_i^T and Q_{i+1} */
        ztm(Q, M->RJ + 9 * i, m33);
        if (i + 1 < N) mz(m33, M->Q + 9 * (i + 1), RJ);
        else memcpy(RJ, m33, sizeof RJ);
        const double *dl = M->dw + P;
        const double *p = M->pJ + 3 * i;
        pJ[0] = Q[0] * p[0] + Q[3] * p[1];
        pJ[1] = Q[1] * p[0] + Q[4] * p[1];
        pJ[2] = p[2];
        double E[9], e0[3], Ek[3][9], ek[3][3], Ed[9] = {0}, ed[3] = {0}, Ekd[3][9], ekd[3][3];
        const int carry = derivatives && i + 1 < N;     /* past the last section only a is read (tip_terms) */
        mm(tp->Rt, RJ, E);
        mv(tp->Rt, pJ, e0);
        axpy(1.0, tp->pt, e0, 3);
        for (int k = 0; k < 3 && derivatives; k++) {
            mv(tp->Rtk[k], pJ, ek[k]);
            axpy(1.0, tp->ptk[k], ek[k], 3);
            if (!carry) continue;
            mm(tp->Rtk[k], RJ, Ek[k]);
            if (!coriolis) continue;
            axpy(dl[k], Ek[k], Ed, 9);
            axpy(dl[k], ek[k], ed, 3);
            double Rd[9] = {0}, rd[3] = {0};             /* the second derivatives contracted with dw first */
            for (int s = 0; s < 3; s++) {
                axpy(dl[s], tp->Rtks[k][s], Rd, 9);
                axpy(dl[s], tp->ptks[k][s], rd, 3);
            }
            mm(Rd, RJ, Ekd[k]);
            mv(Rd, pJ, ekd[k]);
            axpy(1.0, rd, ekd[k], 3);
        }
        double *a2 = M->a2, *A2 = M->A2, *ad2 = M->ad2, *Ad2 = M->Ad2, Adt[9] = {0}, v3[3];
        for (int j = 0; j < P && derivatives; j++) {
            const double *Aj = A + 9 * j;
            mv(Aj, e0, a2 + 3 * j);
            axpy(1.0, a + 3 * j, a2 + 3 * j, 3);
            if (!carry) continue;
            mm(Aj, E, A2 + 9 * j);
            if (!coriolis) continue;
            axpy(M->dw[j], Aj, Adt, 9);
            const double *Hj = M->Ad + 9 * j;            /* ad_j <- Ad_j e0 + ad_j + A_j ed, Ad_j <- Ad_j E + A_j Ed */
            mv(Hj, e0, ad2 + 3 * j);
            mv(Aj, ed, v3);
            for (int r = 0; r < 3; r++) ad2[3 * j + r] += M->ad[3 * j + r] + v3[r];
            mm(Hj, E, Ad2 + 9 * j);
            mm(Aj, Ed, m33);
            axpy(1.0, m33, Ad2 + 9 * j, 9);
        }
        for (int k = 0; k < 3 && derivatives; k++) {
            mv(Th, ek[k], a2 + 3 * (P + k));
            if (!carry) continue;
            mm(Th, Ek[k], A2 + 9 * (P + k));
            if (!coriolis) continue;
            mv(Adt, ek[k], ad2 + 3 * (P + k));           /* ad <- (sum_j dw_j A_j) ek + Theta ekd */
            mv(Th, ekd[k], v3);
            axpy(1.0, v3, ad2 + 3 * (P + k), 3);
            mm(Adt, Ek[k], Ad2 + 9 * (P + k));
            mm(Th, Ekd[k], m33);
            axpy(1.0, m33, Ad2 + 9 * (P + k), 9);
        }
        double *swap;
        swap = M->a; M->a = M->a2; M->a2 = swap;
        swap = M->A; M->A = M->A2; M->A2 = swap;
        swap = M->ad; M->ad = M->ad2; M->ad2 = swap;
        swap = M->Ad; M->Ad = M->Ad2; M->Ad2 = swap;
        mv(Th, e0, tmp);
        axpy(1.0, tmp, Psi, 3);
        double Th2[9];
        mm(Th, E, Th2);
        memcpy(Th, Th2, sizeof Th);
        tip_terms(M, i, Th, Psi, F, out);
    }
    if (out->P_g) *out->P_g = Pg;
}

/* -- from w to q, the elastic law, the solve -- */

/* The section coordinates at which the tables are evaluated, and their map from q.
 * The modal kinematics are covariant under rotations about the section's axis: with w = (u, v, s),
 * phi = |(u, v)|, Q the rotation by atan2(v, u) about z (acting alike on (u, v, s) and on task-frame
 * vectors) and w' = Q^T w = (phi, 0, s), T(Q w') = Q T(w') Q^T for the section's HTM T, for every w'.
 * So the section is evaluated in the coordinates w' = Q^T (B_i q_i + c_i), with Q held fixed: its base
 * frame turned by Q, its tables at v = 0 (a fifth of their terms), its joint preceded by Q^T and
 * followed by the next section's Q (`recursion`), and its forces mapped back to q with B'_i = Q^T B_i. Exact at every pose; at phi = 0,
 * Q = I. dq may be NULL (dw = 0). */
static void to_w(ca_model *M, const double *q, const double *dq)
{
    for (int i = 0; i < M->N; i++) {
        double w[3], *Q = M->Q + 9 * i, *Bp = M->Bp + 9 * i;
        mv(M->B + 9 * i, q + 3 * i, w);
        axpy(1.0, M->c + 3 * i, w, 3);
        const double phi = hypot(w[0], w[1]);
        const double cs = phi > 0.0 ? w[0] / phi : 1.0, sn = phi > 0.0 ? w[1] / phi : 0.0;
        const double rot[9] = {cs, -sn, 0.0, sn, cs, 0.0, 0.0, 0.0, 1.0};
        memcpy(Q, rot, sizeof rot);
        ztm(Q, M->B + 9 * i, Bp);
        M->w[3 * i] = phi;
        M->w[3 * i + 1] = 0.0;
        M->w[3 * i + 2] = w[2];
        if (dq) mv(Bp, dq + 3 * i, M->dw + 3 * i);
        else memset(M->dw + 3 * i, 0, 3 * sizeof(double));
    }
}

/* out = B'^T f_w', a generalized force in q-coordinates (add: out += instead). */
static void force_to_q(const ca_model *M, const double *fw, double *out, int add)
{
    for (int i = 0; i < M->N; i++) {
        const double *B = M->Bp + 9 * i, *f = fw + 3 * i;
        for (int a = 0; a < 3; a++) {
            const double v = B[a] * f[0] + B[3 + a] * f[1] + B[6 + a] * f[2];
            out[3 * i + a] = add ? out[3 * i + a] + v : v;
        }
    }
}

/* M->Mq = B'^T M_w' B', block by block; the blocks below the diagonal mirrored, so that M_q is exactly
 * symmetric (differences of M, as in ContinuumArm.mass_matrix_derivatives, would magnify any asymmetry). */
HOT static void inertia_to_q(ca_model *M)
{
    const int n = M->n;
    for (int i = 0; i < M->N; i++)
        for (int j = i; j < M->N; j++) {
            double blk[9], tmp[9], out[9];
            for (int r = 0; r < 3; r++)
                for (int c = 0; c < 3; c++) blk[3 * r + c] = M->Mw[(3 * i + r) * n + 3 * j + c];
            mtm(M->Bp + 9 * i, blk, tmp);
            mm(tmp, M->Bp + 9 * j, out);
            for (int r = 0; r < 3; r++)
                for (int c = 0; c < 3; c++) {
                    M->Mq[(3 * i + r) * n + 3 * j + c] = out[3 * r + c];
                    M->Mq[(3 * j + c) * n + 3 * i + r] = out[3 * r + c];
                }
        }
}

/* K(l) l of one actuator (Eq. 56, Sec. 4.3), K through 1 +- tanh(y) = 2 expit(+-2 y) as actuation.py does:
 * above = 1 / (1 + exp(a)), below = 1 / (1 + exp(b)). As a + b = 2 mu (lmax - lmin) > 0, one exp suffices:
 * that of the smaller |argument| (at most mu (lmax - lmin) if positive: no overflow), the other exp_span / it,
 * an expit below exp(-mu (lmax - lmin)) whose rounding is lost in K's (inf if it overflows: expit 0 where
 * actuation.py's clamp gives 1e-304). Both exps, clamped as actuation.py's, if exp_span is not finite. */
static double elastic_force(const ca_model *M, int k, double l)
{
    const double a = -2.0 * M->mu * (l - M->lmax[k]), b = 2.0 * M->mu * (l - M->lmin[k]), span = M->exp_span[k];
    double ea, eb;
    if (span == 0.0) ea = exp(fmin(a, EXP_MAX)), eb = exp(fmin(b, EXP_MAX));
    else if (fabs(a) <= fabs(b)) ea = exp(a), eb = span / ea;
    else eb = exp(b), ea = span / eb;
    return (M->Kmin[k] + M->Kmax * (1.0 / (1.0 + ea) + 1.0 / (1.0 + eb))) * l;
}

/* Solve A x = b in place (b becomes x) for a symmetric positive definite A (n x n, both triangles
 * stored) by A = L D L^T, L unit lower: no square root, and one division a column. The factorization
 * overwrites A: L below the diagonal, 1 / D_jj on it, and U = L D (the unscaled L_ij D_jj, what the
 * later columns need) above it, at the transposed place. Returns 1 if A is not positive definite to
 * working precision: a pivot D_jj at most n eps A_jj, the rounding of its sum (a singular A, whose last
 * pivot is rounding of either sign). */
HOT static int cholesky_solve(double *A, double *b, int n)
{
    for (int j = 0; j < n; j++) {
        const double a = A[j * n + j];
        double d = a;
        for (int k = 0; k < j; k++) d -= A[k * n + j] * A[j * n + k];           /* U_jk L_jk */
        if (!(d > n * DBL_EPSILON * a)) return 1;
        const double inv = 1.0 / d;
        A[j * n + j] = inv;
        for (int i = j + 1; i < n; i++) {
            double u = A[i * n + j];
            for (int k = 0; k < j; k++) u -= A[k * n + i] * A[j * n + k];       /* U_ik L_jk */
            A[j * n + i] = u;
            A[i * n + j] = u * inv;
        }
    }
    for (int i = 0; i < n; i++) {                                               /* L y = b */
        double v = b[i];
        for (int k = 0; k < i; k++) v -= A[i * n + k] * b[k];
        b[i] = v;
    }
    for (int i = n - 1; i >= 0; i--) {                                          /* L^T x = D^-1 y */
        double v = b[i] * A[i * n + i];
        for (int k = i + 1; k < n; k++) v -= A[k * n + i] * b[k];
        b[i] = v;
    }
    return 0;
}

/* -- the entry points -- */

static const tip_outputs NO_TIP_OUTPUTS = {NULL, NULL, NULL, NULL, NULL};

int32_t ca_forward_dynamics(ca_model *M, const double *q, const double *dq, const double *tau, const double *F,
                            double *ddq)
{
    const int n = M->n;
    to_w(M, q, dq);
    recursion(M, 1, 1, F, &NO_TIP_OUTPUTS);
    for (int k = 0; k < n; k++) M->Gw[k] += M->Md[k] - 0.5 * M->grad[k] - M->Fw[k];   /* C dw + G - J^T F, in w */
    force_to_q(M, M->Gw, ddq, 0);
    for (int k = 0; k < n; k++) ddq[k] = tau[k] - M->D[k] * dq[k] - elastic_force(M, k, q[k]) - ddq[k];
    inertia_to_q(M);
    return cholesky_solve(M->Mq, ddq, n);
}

int32_t ca_terms(ca_model *M, const double *q, const double *dq, const double *F, double *Mq, double *G,
                 double *Cdq, double *elastic, double *tau_ext, double *tips, double *P_g)
{
    const int n = M->n;
    const tip_outputs out = {tips, NULL, NULL, NULL, P_g};
    to_w(M, q, dq);
    recursion(M, 1, dq != NULL, F, &out);
    if (Mq) {
        inertia_to_q(M);
        memcpy(Mq, M->Mq, sizeof(double) * (size_t)n * n);
    }
    if (G) force_to_q(M, M->Gw, G, 0);
    if (Cdq && dq) {
        for (int k = 0; k < n; k++) M->rhs[k] = M->Md[k] - 0.5 * M->grad[k];
        force_to_q(M, M->rhs, Cdq, 0);
    }
    if (elastic)
        for (int k = 0; k < n; k++) elastic[k] = elastic_force(M, k, q[k]);
    if (tau_ext && F) force_to_q(M, M->Fw, tau_ext, 0);
    return 0;
}

int32_t ca_tip_kinematics(ca_model *M, const double *q, const double *dq, double *tips, double *R, double *J,
                          double *v)
{
    const tip_outputs out = {tips, R, J, dq ? v : NULL, NULL};
    to_w(M, q, dq);
    recursion(M, 0, 0, NULL, &out);
    return 0;
}

/* f = ddq at (q, dq) with x[j] (x = q or dq, held in x1 or x2) moved by h; then x[j] is restored. */
static int shifted(ca_model *M, double *x1, double *x2, double *xp, int j, double h, const double *tau,
                   const double *F, double *f)
{
    const double keep = xp[j];
    xp[j] = keep + h;
    const int failed = ca_forward_dynamics(M, x1, x2, tau, F, f);
    xp[j] = keep;
    return failed;
}

int32_t ca_state_jacobian(ca_model *M, const double *q, const double *dq, const double *tau, const double *F,
                          const double *ddq0, int32_t central, double *J_q, double *J_dq)
{
    const int n = M->n;
    double *x1 = M->x1, *x2 = M->x2, *f = M->f1, *fm = M->rhs, *f2 = M->f2, *fm2 = M->f3;
    memcpy(x1, q, sizeof(double) * n);
    memcpy(x2, dq, sizeof(double) * n);
    for (int which = 0; which < 2; which++) {
        const double *x = which ? dq : q;
        double *J = which ? J_dq : J_q, *xp = which ? x2 : x1;
        for (int j = 0; j < n; j++) {
            if (!central) {                              /* forward differences, steps sqrt(eps) max(|x|, 1e-3) */
                const double h = (x[j] + 1.4901161193847656e-08 * fmax(fabs(x[j]), 1e-3)) - x[j];
                if (shifted(M, x1, x2, xp, j, h, tau, F, f)) return 1;
                for (int k = 0; k < n; k++) J[k * n + j] = (f[k] - ddq0[k]) / h;
            } else if (which) {                          /* ddq is quadratic in dq: central differences are exact */
                const double h = (x[j] + 1e-2) - x[j];
                if (shifted(M, x1, x2, xp, j, h, tau, F, f) || shifted(M, x1, x2, xp, j, -h, tau, F, fm)) return 1;
                for (int k = 0; k < n; k++) J[k * n + j] = (f[k] - fm[k]) / (2.0 * h);
            } else {                                     /* fourth-order central differences, step 1e-5 m */
                const double h = (x[j] + 1e-5) - x[j];   /* (h mu)^4 ~ 2e-7 on the tanh law (mu = 2000 1/m) */
                if (shifted(M, x1, x2, xp, j, h, tau, F, f) || shifted(M, x1, x2, xp, j, -h, tau, F, fm)
                    || shifted(M, x1, x2, xp, j, 2.0 * h, tau, F, f2) || shifted(M, x1, x2, xp, j, -2.0 * h, tau, F, fm2))
                    return 1;
                for (int k = 0; k < n; k++) J[k * n + j] = (8.0 * (f[k] - fm[k]) - (f2[k] - fm2[k])) / (12.0 * h);
            }
        }
    }
    return 0;
}
