/* The arm's FMU slave in C (slave.h), the one both FMUs run (the pythonfmu FMU through
 * continuum_arm/fmu/slave.py, the standalone FMU through fmi2.c): its rules over the kernel and the CVODE
 * driver, with their messages.
 *
 * Values are numbers in value-reference order, in the layout of variables.py `variables(N)` (n = 3N):
 * inputs tau[n], p[n], tip[i].F[3N]; outputs q[n], dq[n], tip[3N], tip velocity[3N], tip frame[9N],
 * p_limited[n]; parameters q0[n], dq0[n], 8 per section (L0, r, m, Ixx, Kmin, D, lmin, lmax), A[n],
 * 2 per joint (angle, offset), Kmax, mu, g[3], pressure_rate, rtol, atol, p_max, max_steps.
 */
#include "slave.h"

#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "platform.h"
#include "slave_common.h"
#include "solver.h"

#define BAR 1e5               /* Pa per bar */
#define INPUT_RTOL 1e-12      /* a change within rounding keeps the held input */
#define FIRST_STEP 1e-6       /* simulation.FIRST_STEP, s */
#define P_MIN -1.0            /* bar, a gauge pressure below vacuum */
#define LIMIT_WIDTHS 6.0      /* margin beyond the length limits, in units of 1/mu */
#define DOMAIN_FRACTION 0.2   /* of L0 beyond a length limit */
#define SECTION_FIELDS 8      /* L0, r, m, Ixx, Kmin, D, lmin, lmax */
#define N_SETS 3              /* the row sets R1, Rm, RI */
#define MAX_EXPONENT 1000     /* of a monomial in the model file (the kernel tabulates powers up to it) */

enum { L0_, R_, M_, IXX_, KMIN_, D_, LMIN_, LMAX_ };

typedef struct {
    int32_t *indptr, *indices;
    double *data;
} rowset;

/* Where each block of variables starts (value references). */
typedef struct {
    uint32_t tau, p, F, q, dq, tip, tipv, frame, plim, q0, dq0, section, area, joint, Kmax, mu, g, rate, rtol,
        atol, p_max, max_steps, params, count;
} layout;

/* The solver's side: time, state and the held inputs (simulation.ArmSimulator, HeldInputs). */
typedef struct {
    double t, t_ref;
    double *x, *tau_cmd, *p_cmd, *p_ref, *F;   /* 2n, n, n, n, n */
} sim_state;

struct ca_slave {
    ca_log_fn log;
    void *env;
    /* the model file */
    unsigned char *file;
    size_t file_size;
    uint64_t file_check;
    int N, n, order, n_mono;
    layout at;
    uint8_t *causality;
    const char **name, **unit;   /* into `file` */
    double *start;
    int32_t *exponents;
    rowset sets[N_SETS];
    /* what changes */
    int mode;
    double t0;
    double *value;               /* every variable, outputs included */
    int tips_stale;              /* the tip positions and frames lag the state: computed when read (fresh_tips) */
    int velocities_stale;        /* the tip velocities lag it (they cost the frames' derivatives too) */
    char *refused;               /* why the parameters were refused, or NULL */
    uint8_t *p_out, *l_out;      /* the range guards' excursions (n each) */
    ca_model *model;
    double *model_key;           /* the parameters `model` was built from (at.count - at.params) */
    ca_solver *solver;           /* NULL until initialized */
    double *solver_key;          /* the parameters `solver` was built from */
    sim_state sim, before;
    double *work;                /* scratch: n doubles */
};

/* ---------------------------------------------------------------------------------------- messages */

static void say(ca_slave *s, int status, text *b) { emit(s->log, s->env, status, b); }

static void sayf(ca_slave *s, int status, const char *fmt, ...)
{
    char line[1024];
    va_list args;
    va_start(args, fmt);
    vsnprintf(line, sizeof line, fmt, args);
    va_end(args);
    if (s->log) s->log(s->env, status, line);
}

/* [x0, x1, ...] as Python prints a list of floats; rows of `width` as a list of lists (width > 0). */
static void add_list(text *b, const double *x, int count, int width)
{
    add(b, "[");
    for (int k = 0; k < count; k++) {
        if (width && k % width == 0) add(b, "%s[", k ? ", " : "");
        else if (k) add(b, ", ");
        add(b, "%s", repr(x[k]).s);
        if (width && k % width == width - 1) add(b, "]");
    }
    add(b, "]");
}

/* "q[k+1] (lij)": actuator k (0-based) by its FMI name and the paper's l_ij. */
static void add_actuator(text *b, const ca_slave *s, int k)
{
    add(b, "%s (l%d%d)", s->name[s->at.q + k], k / 3 + 1, k % 3 + 1);
}

/* ------------------------------------------------------------------------------- the model file */

static layout layout_of(int N)
{
    const uint32_t n = 3 * (uint32_t)N;
    layout a;
    a.tau = 0;
    a.p = n;
    a.F = 2 * n;
    a.q = 3 * n;
    a.dq = 4 * n;
    a.tip = 5 * n;
    a.tipv = 6 * n;
    a.frame = 7 * n;
    a.plim = 10 * n;
    a.q0 = 11 * n;
    a.dq0 = 12 * n;
    a.section = 13 * n;
    a.area = a.section + SECTION_FIELDS * (uint32_t)N;
    a.joint = a.area + n;
    a.Kmax = a.joint + 2 * (uint32_t)N;
    a.mu = a.Kmax + 1;
    a.g = a.mu + 1;
    a.rate = a.g + 3;
    a.rtol = a.rate + 1;
    a.atol = a.rtol + 1;
    a.p_max = a.atol + 1;
    a.max_steps = a.p_max + 1;
    a.count = a.max_steps + 1;
    a.params = a.q0;
    return a;
}

/* Parse the model file held in s->file; 0 on success, else the reason in `why`. */
static int parse_model(ca_slave *s, char *why, size_t why_size)
{
    reader r = {s->file, s->file_size, 0, 0};
    if (s->file_size < 8 + 8 || memcmp(s->file, CA_MODEL_MAGIC, 8) != 0) {
        snprintf(why, why_size, "not a model file of this FMU (%zu bytes, expected the magic \"%s\")",
                 s->file_size, CA_MODEL_MAGIC);
        return 1;
    }
    uint64_t check;
    memcpy(&check, s->file + s->file_size - 8, 8);
    if (check != fnv1a(s->file, s->file_size - 8)) {
        snprintf(why, why_size, "the model file of %zu bytes is damaged (its check does not match)", s->file_size);
        return 1;
    }
    r.size -= 8;
    take(&r, 8);
    const uint32_t format = take_u32(&r);
    if (format != CA_MODEL_FORMAT) {
        snprintf(why, why_size, "model file format %u, expected %d: rebuild the FMU", format, CA_MODEL_FORMAT);
        return 1;
    }
    const uint32_t N = take_u32(&r), order = take_u32(&r), count = take_u32(&r), n_mono = take_u32(&r);
    if (r.bad || N < 1 || N > 1000 || n_mono < 1 || n_mono > 1000000 || count != layout_of((int)N).count) {
        snprintf(why, why_size, "model file of %u sections with %u variables and %u monomials: expected "
                 "52 N + 10 variables", N, count, n_mono);
        return 1;
    }
    s->N = (int)N;
    s->n = 3 * (int)N;
    s->order = (int)order;
    s->n_mono = (int)n_mono;
    s->at = layout_of(s->N);
    s->causality = calloc(count, 1);
    s->name = calloc(count, sizeof *s->name);
    s->unit = calloc(count, sizeof *s->unit);
    s->start = calloc(count, sizeof *s->start);
    if (!s->causality || !s->name || !s->unit || !s->start) { snprintf(why, why_size, "out of memory"); return 1; }
    for (uint32_t v = 0; v < count; v++) {
        const uint8_t *c = take(&r, 1);
        s->causality[v] = c ? *c : 0;
        s->name[v] = take_string(&r);
        s->unit[v] = take_string(&r);
        s->start[v] = take_f64(&r);
        const int expected = v < s->at.q ? CA_INPUT : v < s->at.params ? CA_OUTPUT : CA_PARAMETER;
        if (!r.bad && s->causality[v] != expected) {
            snprintf(why, why_size, "variable %u (%s) of the model file has causality %u, expected %d", v,
                     s->name[v], s->causality[v], expected);
            return 1;
        }
    }
    const void *e = take(&r, sizeof(int32_t) * 4 * (size_t)n_mono);
    s->exponents = e ? malloc(sizeof(int32_t) * 4 * (size_t)n_mono) : NULL;
    if (s->exponents) memcpy(s->exponents, e, sizeof(int32_t) * 4 * (size_t)n_mono);
    for (uint32_t k = 0; s->exponents && k < 4 * n_mono; k++) {
        if (s->exponents[k] < 0 || s->exponents[k] > MAX_EXPONENT) {
            snprintf(why, why_size, "monomial %u of the model file has the exponent %d: expected 0 ... %d", k / 4,
                     s->exponents[k], MAX_EXPONENT);
            return 1;
        }
    }
    for (int k = 0; k < N_SETS && !r.bad; k++) {
        rowset *set = &s->sets[k];
        const void *p = take(&r, sizeof(int32_t) * (CA_REDUCED_ROWS + 1));
        if (!p) break;
        set->indptr = malloc(sizeof(int32_t) * (CA_REDUCED_ROWS + 1));
        if (!set->indptr) { r.bad = 1; break; }
        memcpy(set->indptr, p, sizeof(int32_t) * (CA_REDUCED_ROWS + 1));
        const int32_t nnz = set->indptr[CA_REDUCED_ROWS];
        int ok = set->indptr[0] == 0 && nnz >= 0;
        for (int row = 0; ok && row < CA_REDUCED_ROWS; row++) ok = set->indptr[row] <= set->indptr[row + 1];
        const void *idx = ok ? take(&r, sizeof(int32_t) * (size_t)nnz) : NULL;
        const void *dat = idx ? take(&r, sizeof(double) * (size_t)nnz) : NULL;
        set->indices = dat ? malloc(sizeof(int32_t) * (size_t)nnz + 1) : NULL;
        set->data = dat ? malloc(sizeof(double) * (size_t)nnz + 1) : NULL;
        if (!set->indices || !set->data) { r.bad = 1; break; }
        memcpy(set->indices, idx, sizeof(int32_t) * (size_t)nnz);
        memcpy(set->data, dat, sizeof(double) * (size_t)nnz);
        for (int32_t j = 0; j < nnz; j++)
            if (set->indices[j] < 0 || set->indices[j] >= (int32_t)n_mono) r.bad = 1;
    }
    if (r.bad || !s->exponents || r.at != r.size) {
        snprintf(why, why_size, "the model file of %zu bytes is truncated or malformed (read %zu of %zu)",
                 s->file_size, r.at, r.size);
        return 1;
    }
    return 0;
}

/* ---------------------------------------------------------------------------------- the model */

static double param(const ca_slave *s, const double *key, uint32_t vr) { return key[vr - s->at.params]; }

static double section_value(const ca_slave *s, const double *key, int i, int field)
{
    return param(s, key, s->at.section + SECTION_FIELDS * (uint32_t)i + (uint32_t)field);
}

/* The reduced table of a section of mass m and inertia Ixx: R1 + m Rm + Ixx RI, exact zeros dropped,
 * appended to the CSR arrays at `nnz` (capacity enough for the union of the three patterns). */
static void combine(const ca_slave *s, double m, double Ixx, int32_t *indptr, int32_t *indices, double *data)
{
    const rowset *R = s->sets;
    const double w[N_SETS] = {1.0, m, Ixx};
    int32_t used = 0;
    indptr[0] = 0;
    for (int row = 0; row < CA_REDUCED_ROWS; row++) {
        int32_t at[N_SETS], end[N_SETS];
        for (int k = 0; k < N_SETS; k++) { at[k] = R[k].indptr[row]; end[k] = R[k].indptr[row + 1]; }
        for (;;) {
            int32_t col = INT32_MAX;
            for (int k = 0; k < N_SETS; k++) if (at[k] < end[k] && R[k].indices[at[k]] < col) col = R[k].indices[at[k]];
            if (col == INT32_MAX) break;
            double part[N_SETS];
            for (int k = 0; k < N_SETS; k++) {
                part[k] = at[k] < end[k] && R[k].indices[at[k]] == col ? R[k].data[at[k]++] : 0.0;
            }
            const double v = part[0] + w[1] * part[1] + w[2] * part[2];
            if (v != 0.0) { indices[used] = col; data[used] = v; used++; }
        }
        indptr[row + 1] = used;
    }
    (void)w[0];
}

/* The kernel model of the parameters `key` (kinematics.section_map, joint_transforms; the packed
 * parameters of kernel.h), NULL if it cannot be built. */
static ca_model *build_model(const ca_slave *s, const double *key)
{
    const int N = s->N, n = s->n;
    size_t cap = 0;
    for (int k = 0; k < N_SETS; k++) cap += (size_t)s->sets[k].indptr[CA_REDUCED_ROWS];
    const size_t n_params = 2 * (size_t)N + 12 * (size_t)N + 3 + 12 * (size_t)N + 4 * (size_t)n + 2;
    int32_t *indptr = malloc(sizeof(int32_t) * (size_t)N * (CA_REDUCED_ROWS + 1));
    int32_t *indices = malloc(sizeof(int32_t) * cap * (size_t)N + 1);
    double *data = malloc(sizeof(double) * cap * (size_t)N + 1);
    double *p = malloc(sizeof(double) * n_params);
    ca_model *model = NULL;
    if (indptr && indices && data && p) {
        size_t nnz = 0;
        for (int i = 0; i < N; i++) {
            int32_t *rows = indptr + (size_t)i * (CA_REDUCED_ROWS + 1);
            combine(s, section_value(s, key, i, M_), section_value(s, key, i, IXX_), rows, indices + nnz, data + nnz);
            nnz += (size_t)rows[CA_REDUCED_ROWS];
        }
        double *m = p, *Ixx = m + N, *RJ = Ixx + N, *pJ = RJ + 9 * N, *g = pJ + 3 * N, *B = g + 3, *c = B + 9 * N;
        double *Kmin = c + 3 * N, *lmin = Kmin + n, *lmax = lmin + n, *D = lmax + n;
        const double sqrt3 = sqrt(3.0);
        for (int i = 0; i < N; i++) {
            const double r = section_value(s, key, i, R_);
            const double angle = param(s, key, s->at.joint + 2 * (uint32_t)i);
            const double offset = param(s, key, s->at.joint + 2 * (uint32_t)i + 1);
            m[i] = section_value(s, key, i, M_);
            Ixx[i] = section_value(s, key, i, IXX_);
            const double cz = cos(angle), sz = sin(angle);
            const double Ri[9] = {cz, -sz, 0.0, sz, cz, 0.0, 0.0, 0.0, 1.0};
            memcpy(RJ + 9 * i, Ri, sizeof Ri);
            pJ[3 * i] = 0.0;
            pJ[3 * i + 1] = 0.0;
            pJ[3 * i + 2] = offset;
            const double Bi[9] = {-2.0 / (3 * r), 1.0 / (3 * r), 1.0 / (3 * r),
                                  0.0, -1.0 / (sqrt3 * r), 1.0 / (sqrt3 * r),
                                  1.0 / 3, 1.0 / 3, 1.0 / 3};
            memcpy(B + 9 * i, Bi, sizeof Bi);
            c[3 * i] = 0.0;
            c[3 * i + 1] = 0.0;
            c[3 * i + 2] = section_value(s, key, i, L0_);
            for (int j = 0; j < 3; j++) {
                Kmin[3 * i + j] = section_value(s, key, i, KMIN_);
                lmin[3 * i + j] = section_value(s, key, i, LMIN_);
                lmax[3 * i + j] = section_value(s, key, i, LMAX_);
                D[3 * i + j] = section_value(s, key, i, D_);
            }
        }
        for (int k = 0; k < 3; k++) g[k] = param(s, key, s->at.g + (uint32_t)k);
        D[n] = param(s, key, s->at.Kmax);
        D[n + 1] = param(s, key, s->at.mu);
        model = ca_model_new(N, s->n_mono, s->exponents, indptr, indices, data, p);
    }
    free(indptr);
    free(indices);
    free(data);
    free(p);
    return model;
}

static size_t n_keys(const ca_slave *s) { return s->at.count - s->at.params; }

/* The model of the parameters `key`, reusing the instance's when they did not change. */
static ca_model *model_for(ca_slave *s, const double *key)
{
    if (s->model && memcmp(s->model_key, key, sizeof(double) * n_keys(s)) == 0) return s->model;
    ca_model *model = build_model(s, key);
    if (!model) return NULL;
    ca_model_free(s->model);
    s->model = model;
    memcpy(s->model_key, key, sizeof(double) * n_keys(s));
    return model;
}

/* ------------------------------------------------------------------------ parameter validation */

/* One rule of parameters.py: (predicate, the text after "expected a finite number"). */
enum { ANY, POSITIVE, NON_NEGATIVE };
static const char *const RELATION[] = {"", " > 0", " >= 0"};

static int obeys(double x, int rule)
{
    return isfinite(x) && (rule == ANY || (rule == POSITIVE ? x > 0.0 : x >= 0.0));
}

static int check(const ca_slave *s, text *b, uint32_t vr, int rule, const char *unit, int *count)
{
    const double x = s->value[vr];
    if (obeys(x, rule)) return 1;
    add(b, "\n  %s = %s: expected a finite number%s (%s)", s->name[vr], repr(x).s, RELATION[rule], unit);
    ++*count;
    return 0;
}

/* Every problem of the parameters, one line each. The rules of the
 * arm's parameters are those of continuum_arm/model/parameters.py (SectionParameters.__post_init__ and
 * _arm_problems: _SECTION_SCALARS, _ARM_SCALARS, lmin < lmax, area), with its units and order; the
 * FMI names replace its field paths. Returns the count. */
static int parameter_problems(const ca_slave *s, text *b)
{
    static const struct { int rule; const char *unit; } FIELD[SECTION_FIELDS] = {
        {POSITIVE, "m"}, {POSITIVE, "m"}, {POSITIVE, "kg"}, {POSITIVE, "kg m^2"},
        {NON_NEGATIVE, "N/m"}, {NON_NEGATIVE, "N s/m"}, {ANY, "m"}, {ANY, "m"}};
    const layout *a = &s->at;
    int count = 0;
    for (int i = 0; i < s->N; i++) {
        const uint32_t base = a->section + SECTION_FIELDS * (uint32_t)i, joint = a->joint + 2 * (uint32_t)i;
        int limits = 1;
        for (int f = 0; f < SECTION_FIELDS; f++) {
            const int ok = check(s, b, base + (uint32_t)f, FIELD[f].rule, FIELD[f].unit, &count);
            if (f == LMIN_ || f == LMAX_) limits &= ok;
        }
        check(s, b, joint, ANY, "rad", &count);
        check(s, b, joint + 1, ANY, "m", &count);
        const double lmin = s->value[base + LMIN_], lmax = s->value[base + LMAX_];
        if (limits && !(lmin < lmax)) {
            add(b, "\n  %s = %s: expected lmin < lmax = %s (m)", s->name[base + LMIN_], repr(lmin).s, repr(lmax).s);
            count++;
        }
        for (int j = 0; j < 3; j++) check(s, b, a->area + 3 * (uint32_t)i + (uint32_t)j, NON_NEGATIVE, "m^2", &count);
    }
    for (int k = 0; k < 3; k++) check(s, b, a->g + (uint32_t)k, ANY, "m/s^2", &count);
    check(s, b, a->Kmax, NON_NEGATIVE, "N/m", &count);
    check(s, b, a->mu, NON_NEGATIVE, "1/m", &count);
    check(s, b, a->rate, NON_NEGATIVE, "bar/s", &count);
    for (int k = 0; k < s->n; k++) check(s, b, a->q0 + (uint32_t)k, ANY, "m", &count);
    for (int k = 0; k < s->n; k++) check(s, b, a->dq0 + (uint32_t)k, ANY, "m/s", &count);
    const double budget = s->value[a->max_steps];
    if (!(isfinite(budget) && budget >= 1.0 && budget == floor(budget))) {
        add(b, "\n  max_steps = %s: expected a whole number >= 1 (solver steps per doStep)", repr(budget).s);
        count++;
    }
    const uint32_t positive[] = {a->rtol, a->atol, a->p_max};
    for (int k = 0; k < 3; k++) {
        const double x = s->value[positive[k]];
        if (!(isfinite(x) && x > 0.0)) {
            add(b, "\n  %s = %s: expected a finite number > 0", s->name[positive[k]], repr(x).s);
            count++;
        }
    }
    return count;
}

/* -------------------------------------------------------------------------- instance lifetime */

static void sim_free(sim_state *m) { free(m->x); }

static int sim_alloc(sim_state *m, int n)
{
    m->x = calloc(6 * (size_t)n, sizeof(double));
    if (!m->x) return 1;
    m->tau_cmd = m->x + 2 * n;
    m->p_cmd = m->tau_cmd + n;
    m->p_ref = m->p_cmd + n;
    m->F = m->p_ref + n;
    return 0;
}

static void sim_copy(sim_state *to, const sim_state *from, int n)
{
    to->t = from->t;
    to->t_ref = from->t_ref;
    memcpy(to->x, from->x, sizeof(double) * 6 * (size_t)n);
}

static void drop_solver(ca_slave *s)
{
    ca_solver_free(s->solver);
    s->solver = NULL;
}

/* The outputs of the pose q, dq: the tips and their frames, with `velocities` their velocities too, from
 * one pass of the recursion (without velocities one that carries no derivatives of the frames, the
 * cheaper one). */
static void tip_outputs(ca_slave *s, ca_model *model, const double *q, const double *dq, int velocities)
{
    double *R = s->value + s->at.frame;
    ca_tip_kinematics(model, q, dq, s->value + s->at.tip, R, NULL, velocities ? s->value + s->at.tipv : NULL);
    s->tips_stale = 0;
    s->velocities_stale = !velocities;
}

/* The tip outputs of the current state (positions and frames; with `velocities` the velocities too),
 * computed once per step and only when read: one pass of the recursion costs several times the rest of
 * a doStep's bookkeeping. The positions and frames are the same to the bit from either pass. */
static void fresh_tips(ca_slave *s, int velocities)
{
    if (s->tips_stale || (velocities && s->velocities_stale))
        tip_outputs(s, s->model, s->sim.x, s->sim.x + s->n, velocities);
}

/* The outputs before initialization ends: the start pose of the start parameters, at rest. */
static void initial_outputs(ca_slave *s)
{
    const layout *a = &s->at;
    s->tips_stale = s->velocities_stale = 0;
    for (uint32_t v = a->q; v < a->params; v++) s->value[v] = v < a->tip || v >= a->plim ? 0.0 : NAN;
    memcpy(s->value + a->q, s->start + a->q0, sizeof(double) * (size_t)s->n);
    memcpy(s->value + a->dq, s->start + a->dq0, sizeof(double) * (size_t)s->n);
    ca_model *model = model_for(s, s->start + a->params);
    if (model) tip_outputs(s, model, s->value + a->q, s->value + a->dq, 1);
    else sayf(s, CA_WARNING, "cannot compute the start tips: the kernel model of the start parameters could not be built");
}

int ca_slave_reset(ca_slave *s)
{
    drop_solver(s);
    free(s->refused);
    s->refused = NULL;
    s->mode = CA_INSTANTIATED;
    s->t0 = 0.0;
    memcpy(s->value, s->start, sizeof(double) * s->at.count);
    memset(s->p_out, 0, (size_t)s->n);
    memset(s->l_out, 0, (size_t)s->n);
    initial_outputs(s);
    return CA_OK;
}

void ca_slave_free(ca_slave *s)
{
    if (!s) return;
    drop_solver(s);
    ca_model_free(s->model);
    for (int k = 0; k < N_SETS; k++) {
        free(s->sets[k].indptr);
        free(s->sets[k].indices);
        free(s->sets[k].data);
    }
    sim_free(&s->sim);
    sim_free(&s->before);
    free(s->exponents);
    free(s->causality);
    free(s->name);
    free(s->unit);
    free(s->start);
    free(s->value);
    free(s->refused);
    free(s->p_out);
    free(s->model_key);
    free(s->file);
    free(s);
}

ca_slave *ca_slave_new(const void *model, size_t size, ca_log_fn log, void *env)
{
    ca_slave *s = calloc(1, sizeof *s);
    if (!s) {
        if (log) log(env, CA_ERROR, "instantiate: out of memory");
        return NULL;
    }
    s->log = log;
    s->env = env;
    s->file = copy_model_file(model, size, log, env);
    if (!s->file) {
        ca_slave_free(s);
        return NULL;
    }
    s->file_size = size;
    char why[512];
    if (parse_model(s, why, sizeof why)) {
        sayf(s, CA_ERROR, "instantiate: %s", why);
        ca_slave_free(s);
        return NULL;
    }
    s->file_check = fnv1a(s->file, s->file_size);
    s->value = calloc(s->at.count, sizeof(double));
    s->p_out = calloc(2 * (size_t)s->n, 1);
    s->model_key = calloc(2 * n_keys(s) + (size_t)s->n, sizeof(double));
    if (!s->value || !s->p_out || !s->model_key || sim_alloc(&s->sim, s->n) || sim_alloc(&s->before, s->n)) {
        sayf(s, CA_ERROR, "instantiate: out of memory");
        ca_slave_free(s);
        return NULL;
    }
    s->l_out = s->p_out + s->n;
    s->solver_key = s->model_key + n_keys(s);
    s->work = s->solver_key + n_keys(s);
    ca_slave_reset(s);
    return s;
}

ca_slave *ca_slave_new_from_file(const char *path, ca_log_fn log, void *env)
{
    size_t size;
    unsigned char *bytes = read_model_file(path, &size, log, env);
    if (!bytes) return NULL;
    ca_slave *s = ca_slave_new(bytes, size, log, env);
    free(bytes);
    return s;
}

/* ------------------------------------------------------------------------------- the interface */

uint32_t ca_slave_n_variables(const ca_slave *s) { return s->at.count; }
int32_t ca_slave_n_sections(const ca_slave *s) { return s->N; }
int ca_slave_mode(const ca_slave *s) { return s->mode; }
ca_model *ca_slave_model(ca_slave *s) { return s->model; }
ca_solver *ca_slave_solver(ca_slave *s) { return s->solver; }

int ca_slave_causality(const ca_slave *s, uint32_t vr) { return vr < s->at.count ? s->causality[vr] : -1; }

const char *ca_slave_name(const ca_slave *s, uint32_t vr) { return vr < s->at.count ? s->name[vr] : NULL; }

static variables variables_of(ca_slave *s)
{
    return (variables){s->at.count, s->causality, s->name, s->unit, s->value};
}

int ca_slave_get_real(ca_slave *s, const uint32_t *vr, size_t n, double *values)
{
    int tips = 0, velocities = 0;
    for (size_t k = 0; k < n; k++) {
        tips |= s->at.tip <= vr[k] && vr[k] < s->at.plim;
        velocities |= s->at.tipv <= vr[k] && vr[k] < s->at.frame;
    }
    if (tips) fresh_tips(s, velocities);
    const variables v = variables_of(s);
    return get_values(s->log, s->env, &v, vr, n, values);
}

int ca_slave_set_real(ca_slave *s, const uint32_t *vr, size_t n, const double *values)
{
    variables v = variables_of(s);
    return set_values(s->log, s->env, &v, s->mode, vr, n, values);
}

int ca_slave_not_real(ca_slave *s, const char *function, const uint32_t *vr, size_t n, const char *type)
{
    return not_real(s->log, s->env, function, vr, n, type);
}

int ca_slave_setup_experiment(ca_slave *s, double start_time)
{
    s->t0 = start_time;
    return CA_OK;
}

int ca_slave_enter_initialization(ca_slave *s)
{
    s->mode = CA_INITIALIZATION;
    return CA_OK;
}

int ca_slave_terminate(ca_slave *s)
{
    s->mode = CA_TERMINATED;
    return CA_OK;
}

double ca_slave_time(const ca_slave *s) { return s->solver ? s->sim.t : s->t0; }

/* ---------------------------------------------------------------------------- held inputs */

static double p_limited(const ca_slave *s, int k)
{
    return ca_limited_pressure(fmax(s->sim.t - s->sim.t_ref, 0.0), s->sim.p_ref[k], s->sim.p_cmd[k],
                               s->value[s->at.rate]);
}

/* Hold tau, p, F from now on (ArmSimulator.set_inputs): nothing changes when they equal the held ones;
 * otherwise the limiter restarts from its output now and the solver restarts. */
static void hold(ca_slave *s, const double *tau, const double *p, const double *F)
{
    const int n = s->n;
    sim_state *m = &s->sim;
    int same = 1;
    for (int k = 0; k < n && same; k++) same = tau[k] == m->tau_cmd[k] && p[k] == m->p_cmd[k] && F[k] == m->F[k];
    if (same) return;
    for (int k = 0; k < n; k++) s->work[k] = p_limited(s, k);
    memcpy(m->p_ref, s->work, sizeof(double) * n);
    m->t_ref = m->t;
    memcpy(m->tau_cmd, tau, sizeof(double) * n);
    memcpy(m->p_cmd, p, sizeof(double) * n);
    memcpy(m->F, F, sizeof(double) * n);
    ca_solver_set_inputs(s->solver, m->t_ref, m->tau_cmd, m->p_cmd, m->p_ref, m->F);
}

/* Put the solver at the slave's sim state (time, x, held inputs); the next advance starts a new run. */
static void sync_solver(ca_slave *s)
{
    ca_solver_set_state(s->solver, s->sim.t, s->sim.x);
    ca_solver_set_inputs(s->solver, s->sim.t_ref, s->sim.tau_cmd, s->sim.p_cmd, s->sim.p_ref, s->sim.F);
}

/* A new solver for the model and the parameters `key`, at the sim state; NULL if CVODE cannot be made. */
static ca_solver *new_solver(ca_slave *s, ca_model *model, const double *key)
{
    const layout *a = &s->at;
    const double budget = param(s, key, a->max_steps);
    const long max_steps = budget >= (double)LONG_MAX ? LONG_MAX : (long)budget;
    return ca_solver_new(model, key + (a->area - a->params), param(s, key, a->rate), param(s, key, a->rtol),
                         param(s, key, a->atol), FIRST_STEP, max_steps, 0);
}

static void outputs_of_sim(ca_slave *s)
{
    const layout *a = &s->at;
    const int n = s->n;
    memcpy(s->value + a->q, s->sim.x, sizeof(double) * n);
    memcpy(s->value + a->dq, s->sim.x + n, sizeof(double) * n);
    for (int k = 0; k < n; k++) s->value[a->plim + (uint32_t)k] = p_limited(s, k);
    s->tips_stale = s->velocities_stale = 1;
}

/* --------------------------------------------------------------------------- initialization */

static int all_finite(const double *x, int n)
{
    for (int k = 0; k < n; k++) if (!isfinite(x[k])) return 0;
    return 1;
}

int ca_slave_exit_initialization(ca_slave *s)
{
    const layout *a = &s->at;
    const int n = s->n;
    s->mode = CA_STEPPING;
    free(s->refused);
    s->refused = NULL;
    drop_solver(s);
    text problems = {0};
    int count;
    if (!isfinite(s->t0)) {
        add(&problems, "\n  start time = %s: expected a finite number (s)", repr(s->t0).s);
        count = 1;
    } else {
        count = parameter_problems(s, &problems);
    }
    const double *key = s->value + a->params;
    ca_model *model = count ? NULL : model_for(s, key);
    if (!count && !model) {
        add(&problems, "\n  MemoryError: ca_model_new failed");
        count = 1;
    }
    sim_state *m = &s->sim;
    m->t = m->t_ref = s->t0;
    memcpy(m->x, s->value + a->q0, sizeof(double) * n);
    memcpy(m->x + n, s->value + a->dq0, sizeof(double) * n);
    memset(m->tau_cmd, 0, sizeof(double) * 4 * n);
    s->solver = count ? NULL : new_solver(s, model, key);
    if (!count && !s->solver) {
        add(&problems, "\n  RuntimeError: ca_solver_new failed (SUNDIALS could not create the CVODE solver)");
        count = 1;
    }
    if (count) {
        s->refused = refusal(s->log, s->env, count, &problems, "\nEvery doStep of this instance will be discarded; "
                             "set valid parameters in a new instance (or after fmi2Reset).");
        return CA_ERROR;
    }
    memcpy(s->solver_key, key, sizeof(double) * n_keys(s));
    memset(s->p_out, 0, 2 * (size_t)n);
    sync_solver(s);
    if (all_finite(s->value + a->tau, 3 * n)) hold(s, s->value + a->tau, s->value + a->p, s->value + a->F);
    outputs_of_sim(s);   /* otherwise the first doStep reports the inputs */
    return CA_OK;
}

/* ----------------------------------------------------------------------------------- doStep */

/* The call a doStep's messages name, "doStep(t = 0.1 s, h = 0.001 s)", formatted when a message needs
 * it: the shortest round-trip text of two numbers costs more than a step's own bookkeeping. */
typedef struct {
    double t, h;
    char text[128];
} step_call;

static const char *where_of(step_call *c)
{
    if (!c->text[0]) snprintf(c->text, sizeof c->text, "doStep(t = %s s, h = %s s)", repr(c->t).s, repr(c->h).s);
    return c->text;
}

/* Why doStep(t, h) cannot run, into b; 0 when it can. */
static int step_refusal(ca_slave *s, double t, double h, text *b)
{
    const variables v = variables_of(s);
    return refusal_of_step(b, s->refused, s->solver != NULL, s->mode, s->sim.t, t, h, &v, s->at.tau, s->at.q);
}

/* `next`, except where it differs from `held` by no more than rounding: there `held`. */
static void unless_rounding(double *out, const double *next, const double *held, int n)
{
    for (int k = 0; k < n; k++) out[k] = fabs(next[k] - held[k]) <= INPUT_RTOL * fabs(held[k]) ? held[k] : next[k];
}

static void add_inputs(text *b, const ca_slave *s)
{
    add(b, "tau = ");
    add_list(b, s->sim.tau_cmd, s->n, 0);
    add(b, " N, p = ");
    add_list(b, s->sim.p_cmd, s->n, 0);
    add(b, " bar, tip forces = ");
    add_list(b, s->sim.F, s->n, 3);
    add(b, " N");
}

/* Why the solver needed so many steps: the largest actuator force, the
 * generalized force of the held tip forces included, against the elastic force at that actuator's
 * length limit (beyond it the tanh law stiffens by Kmax, Sec. 4.3). */
static void add_likely_cause(text *b, ca_slave *s)
{
    const int n = s->n;
    const layout *a = &s->at;
    double *force = s->work;
    ca_terms(s->model, s->sim.x, NULL, s->sim.F, NULL, NULL, NULL, NULL, force, NULL, NULL);
    int k = 0;
    for (int j = 0; j < n; j++) {
        force[j] += s->sim.tau_cmd[j] + s->value[a->area + (uint32_t)j] * p_limited(s, j) * BAR;
        if (fabs(force[j]) > fabs(force[k])) k = j;
    }
    const uint32_t base = a->section + SECTION_FIELDS * (uint32_t)(k / 3);
    const double Kmin = s->value[base + KMIN_], lmin = s->value[base + LMIN_], lmax = s->value[base + LMAX_];
    const double Kmax = s->value[a->Kmax];
    const double limit = fmax(fabs((Kmin + Kmax / 2.0) * lmin), fabs((Kmin + Kmax / 2.0) * lmax));
    if (fabs(force[k]) > limit) {
        add(b, "the force of %.4g N on ", force[k]);
        add_actuator(b, s, k);
        add(b, " is beyond the %.4g N that hold it at its length limit: it drives the actuator into the stiff "
            "end of its limit law (Kmax = %.3g N/m), where the solver must take tiny steps; lower that input "
            "(tau[%d] in N, p[%d] in bar, or the tip forces) or raise max_steps", limit, Kmax, k + 1, k + 1);
    } else {
        add(b, "no actuator force is beyond its length limits (largest: %.4g N on ", force[k]);
        add_actuator(b, s, k);
        add(b, "); the motion itself needs more steps: raise max_steps, or loosen rtol/atol");
    }
}

/* The range guards: warnings for values newly out of range, once per excursion. */
static void warn_pressures(ca_slave *s, const double *p, step_call *call)
{
    const double p_max = s->value[s->at.p_max];
    for (int k = 0; k < s->n; k++) {
        const int out = !(P_MIN <= p[k] && p[k] <= p_max);
        if (out && !s->p_out[k])
            sayf(s, CA_WARNING, "%s: pressure command %s = %.6g bar is outside [%g, %g] bar (the regulators of Sec. "
                 "5.1 deliver 0 - 9 bar; parameter p_max): pascals typed as bar?", where_of(call),
                 s->name[s->at.p + (uint32_t)k], p[k], P_MIN, p_max);
        s->p_out[k] = (uint8_t)out;
    }
}

static double limit_of(const ca_slave *s, int k, int field)
{
    return s->value[s->at.section + SECTION_FIELDS * (uint32_t)(k / 3) + (uint32_t)field];
}

static void warn_lengths(ca_slave *s, step_call *call)
{
    const double *q = s->sim.x, margin = LIMIT_WIDTHS / s->value[s->at.mu];
    for (int k = 0; k < s->n; k++) {
        const double lmin = limit_of(s, k, LMIN_), lmax = limit_of(s, k, LMAX_);
        const int out = !(lmin - margin <= q[k] && q[k] <= lmax + margin);
        if (out && !s->l_out[k]) {
            const int above = q[k] > lmax;
            text b = {0};
            add(&b, "%s: at t = %s s ", where_of(call), repr(s->sim.t).s);
            add_actuator(&b, s, k);
            add(&b, " = %.6g m is beyond %s = %g m by more than %g mm (%.6g m): the actuator is on its stop, outside "
                "the range the modal kinematics are fitted for", q[k], above ? "lmax" : "lmin", above ? lmax : lmin,
                margin * 1e3, above ? lmax + margin : lmin - margin);
            say(s, CA_WARNING, &b);
        }
        s->l_out[k] = (uint8_t)out;
    }
}

/* Why q is outside the modal kinematics' domain, into b; 0 when inside. */
static int outside_domain(ca_slave *s, text *b)
{
    const double *q = s->sim.x;
    int worst = 0;
    double worst_excess = -INFINITY;
    for (int k = 0; k < s->n; k++) {
        const double beyond = fmax(q[k] - limit_of(s, k, LMAX_), limit_of(s, k, LMIN_) - q[k]);
        const double excess = beyond - DOMAIN_FRACTION * limit_of(s, k, L0_);
        if (excess > worst_excess || isnan(excess)) { worst = k; worst_excess = excess; if (isnan(excess)) break; }
    }
    const int k = worst;
    const double lmin = limit_of(s, k, LMIN_), lmax = limit_of(s, k, LMAX_);
    const double beyond = fmax(q[k] - lmax, lmin - q[k]), domain = DOMAIN_FRACTION * limit_of(s, k, L0_);
    if (beyond <= domain) return 0;
    add_actuator(b, s, k);
    add(b, " = %.6g m is %.4g mm beyond its length limits [%g, %g] m, more than %g L0 = %g mm: outside the domain "
        "of the modal kinematics", q[k], beyond * 1e3, lmin, lmax, DOMAIN_FRACTION, domain * 1e3);
    return 1;
}

int ca_slave_do_step(ca_slave *s, double t, double h)
{
    const layout *a = &s->at;
    const int n = s->n;
    step_call call = {.t = t, .h = h};
    text b = {0};
    if (step_refusal(s, t, h, &b)) {
        say(s, CA_ERROR, &b);
        return CA_DISCARD;
    }
    sim_state *m = &s->sim;
    const double t_kept = m->t;   /* where a discarded step leaves the state */
    double *in = malloc(sizeof(double) * 3 * (size_t)n);
    if (!in) {
        sayf(s, CA_ERROR, "%s discarded: out of memory; state and outputs kept at t = %s s", where_of(&call),
             repr(t_kept).s);
        return CA_DISCARD;
    }
    unless_rounding(in, s->value + a->tau, m->tau_cmd, n);
    unless_rounding(in + n, s->value + a->p, m->p_cmd, n);
    unless_rounding(in + 2 * n, s->value + a->F, m->F, n);
    warn_pressures(s, in + n, &call);
    sim_copy(&s->before, m, n);
    hold(s, in, in + n, in + 2 * n);
    free(in);
    const double t1 = fmax(t + h, m->t);
    if (ca_solver_advance(s->solver, t1, m->x)) {
        ca_solver_restart(s->solver);
        const char *problem = ca_solver_message(s->solver);
        add(&b, "%s discarded: integration failed: %s", where_of(&call), problem);
        if (strstr(problem, "CV_TOO_MUCH_WORK")) {
            add(&b, ": its budget of %.0f steps per advance is used up (parameter max_steps); likely cause: ",
                s->value[a->max_steps]);
            add_likely_cause(&b, s);
        }
        add(&b, "; state and outputs kept at t = %s s (the inputs held since then: ", repr(t_kept).s);
        add_inputs(&b, s);
        add(&b, ")");
        say(s, CA_ERROR, &b);
        return CA_DISCARD;
    }
    m->t = t1;
    text outside = {0};
    if (outside_domain(s, &outside)) {
        add(&b, "%s discarded: at t = %s s %s; state and outputs kept at t = %s s (lower the inputs: ", where_of(&call),
            repr(t + h).s, outside.p, repr(t_kept).s);
        add_inputs(&b, s);
        add(&b, ")");
        free(outside.p);
        sim_copy(m, &s->before, n);
        sync_solver(s);
        say(s, CA_ERROR, &b);
        return CA_DISCARD;
    }
    warn_lengths(s, &call);
    outputs_of_sim(s);
    return CA_OK;
}

/* -------------------------------------------------------------------------------- FMU state */

/* Write the state (or, with w->p NULL, count its bytes). */
static void write_state(const ca_slave *s, writer *w)
{
    const int n = s->n;
    const size_t refused = s->refused ? strlen(s->refused) : 0;
    begin_state(w, CA_STATE_MAGIC, CA_STATE_FORMAT, s->file_check);
    put_u32(w, (uint32_t)s->mode);
    put_f64(w, s->t0);
    put(w, s->value, sizeof(double) * s->at.count);
    put_u32(w, (uint32_t)refused);
    put(w, s->refused ? s->refused : "", refused);
    put(w, s->p_out, 2 * (size_t)n);
    put_u32(w, s->solver != NULL);
    if (s->solver) {
        put(w, s->solver_key, sizeof(double) * n_keys(s));
        put_f64(w, s->sim.t);
        put_f64(w, s->sim.t_ref);
        put(w, s->sim.x, sizeof(double) * 6 * (size_t)n);
    }
    end_state(w);
}

size_t ca_slave_state_size(const ca_slave *s)
{
    writer w = {NULL, 0, 0};
    write_state(s, &w);
    return w.at;
}

int ca_slave_get_state(ca_slave *s, void *buffer, size_t size)
{
    const size_t need = ca_slave_state_size(s);
    if (!buffer || size < need) {
        sayf(s, CA_ERROR, "getFMUstate: a buffer of %zu bytes, expected at least %zu", buffer ? size : 0, need);
        return CA_ERROR;
    }
    if (s->solver) ca_solver_restart(s->solver);
    fresh_tips(s, 1);   /* the state holds the outputs */
    writer w = {buffer, 0, size};
    write_state(s, &w);
    return CA_OK;
}

/* A state read from a buffer, pointing into it. */
typedef struct {
    uint32_t mode, refused_len, has_sim;
    double t0, t, t_ref;
    const unsigned char *values, *refused, *excursions, *key, *x;
} parsed_state;

static int parse_state(ca_slave *s, const char *call, const void *buffer, size_t size, parsed_state *st)
{
    reader r;
    if (open_state(s->log, s->env, call, "a continuum arm", CA_STATE_MAGIC, CA_STATE_FORMAT, s->file_check, buffer,
                   size, &r))
        return 1;
    st->mode = take_u32(&r);
    st->t0 = take_f64(&r);
    st->values = take(&r, sizeof(double) * s->at.count);
    st->refused_len = take_u32(&r);
    st->refused = take(&r, st->refused_len);
    st->excursions = take(&r, 2 * (size_t)s->n);
    st->has_sim = take_u32(&r);
    if (st->has_sim == 1) {
        st->key = take(&r, sizeof(double) * n_keys(s));
        st->t = take_f64(&r);
        st->t_ref = take_f64(&r);
        st->x = take(&r, sizeof(double) * 6 * (size_t)s->n);
    }
    if (r.bad || r.at != r.size || st->mode > CA_TERMINATED || st->has_sim > 1) {
        sayf(s, CA_ERROR, "%s: the state of %zu bytes is malformed (mode %u, solver %u)", call, size, st->mode,
             st->has_sim);
        return 1;
    }
    return 0;
}

int ca_slave_check_state(ca_slave *s, const void *buffer, size_t size)
{
    parsed_state st;
    return parse_state(s, "deSerializeFMUstate", buffer, size, &st) ? CA_ERROR : CA_OK;
}

int ca_slave_set_state(ca_slave *s, const void *buffer, size_t size)
{
    parsed_state st;
    if (parse_state(s, "setFMUstate", buffer, size, &st)) return CA_ERROR;
    char *refused = NULL;
    if (st.refused_len) {
        refused = malloc(st.refused_len + 1);
        if (!refused) { sayf(s, CA_ERROR, "setFMUstate: out of memory; the instance is unchanged"); return CA_ERROR; }
        memcpy(refused, st.refused, st.refused_len);
        refused[st.refused_len] = '\0';
    }
    /* Build the state's model (unless it is the instance's) and solver before anything changes. */
    ca_solver *solver = NULL;
    ca_model *model = NULL;
    double *key = st.has_sim ? malloc(sizeof(double) * n_keys(s)) : NULL;
    if (key) {
        memcpy(key, st.key, sizeof(double) * n_keys(s));
        const int same = s->model && memcmp(s->model_key, key, sizeof(double) * n_keys(s)) == 0;
        model = same ? s->model : build_model(s, key);
        solver = model ? new_solver(s, model, key) : NULL;
        if (!solver && model != s->model) ca_model_free(model);
    }
    if (st.has_sim && !solver) {
        free(key);
        free(refused);
        sayf(s, CA_ERROR, "setFMUstate failed, the instance is unchanged: the model or the CVODE solver of the "
             "state's parameters could not be built");
        return CA_ERROR;
    }
    drop_solver(s);
    if (model && model != s->model) {
        ca_model_free(s->model);
        s->model = model;
        memcpy(s->model_key, key, sizeof(double) * n_keys(s));
    }
    if (key) memcpy(s->solver_key, key, sizeof(double) * n_keys(s));
    free(key);
    drop_solver(s);
    s->solver = solver;
    s->mode = (int)st.mode;
    s->t0 = st.t0;
    memcpy(s->value, st.values, sizeof(double) * s->at.count);
    s->tips_stale = s->velocities_stale = 0;
    free(s->refused);
    s->refused = refused;
    memcpy(s->p_out, st.excursions, 2 * (size_t)s->n);
    if (solver) {
        s->sim.t = st.t;
        s->sim.t_ref = st.t_ref;
        memcpy(s->sim.x, st.x, sizeof(double) * 6 * (size_t)s->n);
        sync_solver(s);
    }
    return CA_OK;
}

/* --------------------------------------------------------------------- the model of fmi2.c */

CA_FMI2_MODEL_OF(ca_arm_fmi2_model, ca_slave, CA_MODEL_FILE);
