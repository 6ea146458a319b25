/* The payload's FMU slave in C (payload_slave.h): its rules over the equations of continuum_arm/model/payload.py,
 * the rules both C slaves share in slave_common.h.
 *
 * Values are numbers in value-reference order (payload_slave.py VARIABLES): inputs tip[3], tip velocity[3];
 * outputs F[3], mass[3], mass velocity[3]; parameters m, k, c, rest_length, g[3], mass0_at_rest,
 * mass0[3], mass0 velocity[3].
 */
#include "payload_slave.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "slave_common.h"

enum {
    TIP = 0, TIP_V = 3, F = 6, MASS = 9, MASS_V = 12, M = 15, K = 16, C = 17, REST = 18, G = 19, AT_REST = 22,
    MASS0 = 23, MASS0_V = 26, COUNT = 29,
};
_Static_assert(COUNT == CA_PAYLOAD_VARIABLES, "the layout of VARIABLES");

struct ca_payload {
    ca_fmi2_log_fn log;
    void *env;
    /* the model file */
    unsigned char *file;
    size_t file_size;
    uint64_t file_check;
    uint8_t causality[COUNT];
    const char *name[COUNT], *unit[COUNT];   /* into `file` */
    double start[COUNT];
    /* what changes */
    int mode;
    int initialized;           /* the parameters were accepted when initialization ended */
    double t0, t;
    double value[COUNT];       /* every variable, outputs included */
    double x[3], v[3];         /* the mass */
    char *refused;             /* why the parameters were refused, or NULL */
};

static variables variables_of(ca_payload *p)
{
    return (variables){COUNT, p->causality, p->name, p->unit, p->value};
}

/* ---------------------------------------------------------------------------------- the equations */

/* The parameters of the equations (payload.py PayloadParameters), from the values `x`. */
typedef struct {
    double m, k, c, rest_length, g[3];
} params;

static params params_of(const double *x)
{
    return (params){x[M], x[K], x[C], x[REST], {x[G], x[G + 1], x[G + 2]}};
}

/* rest(x_tip) = x_tip + d0 + m g / k, where the mass hangs at rest below a fixed tip (payload.rest_position). */
static void rest_position(const params *q, const double *x_tip, double *out)
{
    const double d0[3] = {0.0, 0.0, -q->rest_length};
    for (int i = 0; i < 3; i++) out[i] = x_tip[i] + d0[i] + q->m * q->g[i] / q->k;
}

/* F = k (x_m - x_tip - d0) + c (v_m - v_tip) (payload.tip_force). */
static void tip_force(const params *q, const double *x_tip, const double *v_tip, const double *x_m,
                      const double *v_m, double *out)
{
    const double d0[3] = {0.0, 0.0, -q->rest_length};
    for (int i = 0; i < 3; i++) out[i] = q->k * (x_m[i] - x_tip[i] - d0[i]) + q->c * (v_m[i] - v_tip[i]);
}

void ca_payload_propagator(double stiffness, double damping, double h, double phi[4])
{
    const double beta = damping / 2.0, w2 = stiffness - beta * beta, decay = exp(-beta * h);
    double EC, ES;   /* exp(-beta h) C and exp(-beta h) S */
    if (w2 > 0.0) {
        const double w = sqrt(w2);
        EC = decay * cos(w * h);
        ES = decay * (sin(w * h) / w);
    } else if (w2 < 0.0) {
        const double kappa = sqrt(-w2);
        if (kappa * h <= 1.0) {
            EC = decay * cosh(kappa * h);
            ES = decay * (sinh(kappa * h) / kappa);
        } else {   /* exp(-beta h) cosh(kappa h) may be 0 * inf: the two exponentials, kappa < beta */
            const double slow = exp((kappa - beta) * h), fast = exp(-(kappa + beta) * h);
            EC = (slow + fast) / 2.0;
            ES = (slow - fast) / (2.0 * kappa);
        }
    } else {
        EC = decay;
        ES = decay * h;
    }
    phi[0] = EC + beta * ES;
    phi[1] = ES;
    phi[2] = -stiffness * ES;
    phi[3] = EC - beta * ES;
}

/* The mass state after h seconds with the tip moving as x_tip + v_tip t (payload.step_held). */
static void step_held(const params *q, const double *x_tip, const double *v_tip, double *x, double *v, double h)
{
    double phi[4], rest[3], moved[3], rest_h[3];
    ca_payload_propagator(q->k / q->m, q->c / q->m, h, phi);
    rest_position(q, x_tip, rest);
    for (int i = 0; i < 3; i++) moved[i] = x_tip[i] + v_tip[i] * h;
    rest_position(q, moved, rest_h);
    for (int i = 0; i < 3; i++) {
        const double e = x[i] - rest[i], de = v[i] - v_tip[i];
        const double e_h = phi[0] * e + phi[1] * de, de_h = phi[2] * e + phi[3] * de;
        x[i] = rest_h[i] + e_h;
        v[i] = v_tip[i] + de_h;
    }
}

/* The outputs with the mass state now and the tip where the held inputs put it `dt` after they were
 * set, with the parameters of the values `key`. */
static void outputs_at(ca_payload *p, const double *key, double dt)
{
    const params q = params_of(key);
    const double *x_tip = p->value + TIP, *v_tip = p->value + TIP_V;
    double moved[3];
    for (int i = 0; i < 3; i++) moved[i] = x_tip[i] + v_tip[i] * dt;
    tip_force(&q, moved, v_tip, p->x, p->v, p->value + F);
    memcpy(p->value + MASS, p->x, sizeof p->x);
    memcpy(p->value + MASS_V, p->v, sizeof p->v);
}

/* ------------------------------------------------------------------------------- the model file */

static uint8_t expected_causality(uint32_t vr) { return vr < F ? CA_INPUT : vr < M ? CA_OUTPUT : CA_PARAMETER; }

/* Parse the model file held in p->file; 0 on success, else the reason in `why`. */
static int parse_file(ca_payload *p, char *why, size_t why_size)
{
    if (p->file_size < 8 + 4 + 4 + 8 || memcmp(p->file, CA_PAYLOAD_MAGIC, 8) != 0) {
        snprintf(why, why_size, "not a model file of this FMU (%zu bytes, expected the magic \"%s\")", p->file_size,
                 CA_PAYLOAD_MAGIC);
        return 1;
    }
    uint64_t check;
    memcpy(&check, p->file + p->file_size - 8, 8);
    if (check != fnv1a(p->file, p->file_size - 8)) {
        snprintf(why, why_size, "the model file of %zu bytes is damaged (its check does not match)", p->file_size);
        return 1;
    }
    reader r = {p->file, p->file_size - 8, 8, 0};
    const uint32_t format = take_u32(&r), count = take_u32(&r);
    if (format != CA_PAYLOAD_FORMAT) {
        snprintf(why, why_size, "model file format %u, expected %d: rebuild the FMU", format, CA_PAYLOAD_FORMAT);
        return 1;
    }
    if (count != COUNT) {
        snprintf(why, why_size, "model file of %u variables, expected %d: rebuild the FMU", count, COUNT);
        return 1;
    }
    for (uint32_t vr = 0; vr < COUNT; vr++) {
        const uint8_t *c = take(&r, 1);
        p->causality[vr] = c ? *c : 0;
        p->name[vr] = take_string(&r);
        p->unit[vr] = take_string(&r);
        p->start[vr] = take_f64(&r);
        if (!r.bad && p->causality[vr] != expected_causality(vr)) {
            snprintf(why, why_size, "variable %u (%s) of the model file has causality %u, expected %u", vr,
                     p->name[vr], p->causality[vr], expected_causality(vr));
            return 1;
        }
    }
    if (r.bad || r.at != r.size) {
        snprintf(why, why_size, "the model file of %zu bytes is truncated or malformed (read %zu of %zu)",
                 p->file_size, r.at, r.size);
        return 1;
    }
    return 0;
}

/* -------------------------------------------------------------------------- instance lifetime */

int ca_payload_reset(ca_payload *p)
{
    free(p->refused);
    p->refused = NULL;
    p->mode = CA_INSTANTIATED;
    p->initialized = 0;
    p->t0 = p->t = 0.0;
    memcpy(p->value, p->start, sizeof p->value);
    memcpy(p->x, p->start + MASS0, sizeof p->x);
    memcpy(p->v, p->start + MASS0_V, sizeof p->v);
    outputs_at(p, p->start, 0.0);   /* with the built parameters until initialization ends */
    return CA_OK;
}

void ca_payload_free(ca_payload *p)
{
    if (!p) return;
    free(p->refused);
    free(p->file);
    free(p);
}

ca_payload *ca_payload_new(const void *file, size_t size, ca_fmi2_log_fn log, void *env)
{
    ca_payload *p = calloc(1, sizeof *p);
    if (!p) {
        if (log) log(env, CA_ERROR, "instantiate: out of memory");
        return NULL;
    }
    p->log = log;
    p->env = env;
    p->file = copy_model_file(file, size, log, env);
    if (!p->file) {
        ca_payload_free(p);
        return NULL;
    }
    p->file_size = size;
    char why[512];
    if (parse_file(p, why, sizeof why)) {
        emitf(log, env, CA_ERROR, "instantiate: %s", why);
        ca_payload_free(p);
        return NULL;
    }
    p->file_check = fnv1a(p->file, p->file_size);
    ca_payload_reset(p);
    return p;
}

ca_payload *ca_payload_new_from_file(const char *path, ca_fmi2_log_fn log, void *env)
{
    size_t size;
    unsigned char *bytes = read_model_file(path, &size, log, env);
    if (!bytes) return NULL;
    ca_payload *p = ca_payload_new(bytes, size, log, env);
    free(bytes);
    return p;
}

/* ------------------------------------------------------------------------------- the interface */

uint32_t ca_payload_n_variables(const ca_payload *p) { (void)p; return COUNT; }
int ca_payload_causality(const ca_payload *p, uint32_t vr) { return vr < COUNT ? p->causality[vr] : -1; }
const char *ca_payload_name(const ca_payload *p, uint32_t vr) { return vr < COUNT ? p->name[vr] : NULL; }
int ca_payload_mode(const ca_payload *p) { return p->mode; }
double ca_payload_time(const ca_payload *p) { return p->t; }

int ca_payload_get_real(ca_payload *p, const uint32_t *vr, size_t n, double *values)
{
    const variables v = variables_of(p);
    return get_values(p->log, p->env, &v, vr, n, values);
}

int ca_payload_set_real(ca_payload *p, const uint32_t *vr, size_t n, const double *values)
{
    variables v = variables_of(p);
    return set_values(p->log, p->env, &v, p->mode, vr, n, values);
}

int ca_payload_not_real(ca_payload *p, const char *function, const uint32_t *vr, size_t n, const char *type)
{
    return not_real(p->log, p->env, function, vr, n, type);
}

int ca_payload_setup_experiment(ca_payload *p, double start_time)
{
    p->t0 = start_time;
    return CA_OK;
}

int ca_payload_enter_initialization(ca_payload *p)
{
    p->mode = CA_INITIALIZATION;
    return CA_OK;
}

int ca_payload_terminate(ca_payload *p)
{
    p->mode = CA_TERMINATED;
    return CA_OK;
}

/* --------------------------------------------------------------------------- initialization */

/* Every problem of the parameters and the start of the mass, each naming the variable, its value and
 * the rule, in the order and words of payload.py PayloadParameters (the finite numbers, then their
 * ranges, then the gravity), then the start flag, the start of the mass and the start time. Returns
 * the count. */
static int parameter_problems(const ca_payload *p, text *b)
{
    static const struct { uint32_t vr; const char *rule; int positive; } RANGE[] = {
        {M, "> 0 (kg)", 1}, {K, "> 0 (N/m)", 1}, {C, ">= 0 (N s/m)", 0}, {REST, ">= 0 (m)", 0}};
    const double *x = p->value;
    int count = 0;
    for (int i = 0; i < 4; i++)
        if (!isfinite(x[RANGE[i].vr])) problem(b, &count, p->name[RANGE[i].vr], x[RANGE[i].vr], "a finite number");
    for (int i = 0; i < 4; i++) {
        const double value = x[RANGE[i].vr];
        if (isfinite(value) && !(RANGE[i].positive ? value > 0.0 : value >= 0.0))
            problem(b, &count, p->name[RANGE[i].vr], value, RANGE[i].rule);
    }
    if (!(isfinite(x[G]) && isfinite(x[G + 1]) && isfinite(x[G + 2]))) {
        add(b, "\n  %s, %s, %s = (%s, %s, %s): expected 3 finite numbers (m/s^2)", p->name[G], p->name[G + 1],
            p->name[G + 2], repr(x[G]).s, repr(x[G + 1]).s, repr(x[G + 2]).s);
        count++;
    }
    const double flag = x[AT_REST];
    if (!(flag == 0.0 || flag == 1.0)) problem(b, &count, p->name[AT_REST], flag, "0 or 1");
    const uint32_t start = flag == 1.0 ? TIP : MASS0;
    for (uint32_t vr = start; vr < start + 6; vr++)
        if (!isfinite(x[vr])) problem(b, &count, p->name[vr], x[vr], "a finite number");
    if (!isfinite(p->t0)) problem(b, &count, "start time", p->t0, "a finite number (s)");
    return count;
}

int ca_payload_exit_initialization(ca_payload *p)
{
    p->mode = CA_STEPPING;
    p->initialized = 0;
    free(p->refused);
    p->refused = NULL;
    text problems = {0};
    const int count = parameter_problems(p, &problems);
    if (count) {
        p->refused = refusal(p->log, p->env, count, &problems, "\nEvery doStep of this instance will be discarded.");
        return CA_ERROR;
    }
    const params q = params_of(p->value);
    p->initialized = 1;
    p->t = p->t0;
    if (p->value[AT_REST] == 1.0) {
        rest_position(&q, p->value + TIP, p->x);
        memset(p->v, 0, sizeof p->v);
    } else {
        memcpy(p->x, p->value + MASS0, sizeof p->x);
        memcpy(p->v, p->value + MASS0_V, sizeof p->v);
    }
    outputs_at(p, p->value, 0.0);
    return CA_OK;
}

/* ----------------------------------------------------------------------------------- doStep */

int ca_payload_do_step(ca_payload *p, double t, double h)
{
    text b = {0};
    const variables v = variables_of(p);
    if (refusal_of_step(&b, p->refused, p->initialized, p->mode, p->t, t, h, &v, TIP, F)) {
        emit(p->log, p->env, CA_ERROR, &b);
        return CA_DISCARD;
    }
    const params q = params_of(p->value);
    step_held(&q, p->value + TIP, p->value + TIP_V, p->x, p->v, h);
    p->t = t + h;
    outputs_at(p, p->value, h);
    return CA_OK;
}

/* -------------------------------------------------------------------------------- FMU state */

static void write_state(const ca_payload *p, writer *w)
{
    const size_t refused = p->refused ? strlen(p->refused) : 0;
    begin_state(w, CA_PAYLOAD_STATE_MAGIC, CA_PAYLOAD_STATE_FORMAT, p->file_check);
    put_u32(w, (uint32_t)p->mode);
    put_u32(w, (uint32_t)p->initialized);
    put_f64(w, p->t0);
    put_f64(w, p->t);
    put(w, p->value, sizeof p->value);
    put(w, p->x, sizeof p->x);
    put(w, p->v, sizeof p->v);
    put_u32(w, (uint32_t)refused);
    put(w, p->refused ? p->refused : "", refused);
    end_state(w);
}

size_t ca_payload_state_size(const ca_payload *p)
{
    writer w = {NULL, 0, 0};
    write_state(p, &w);
    return w.at;
}

int ca_payload_get_state(ca_payload *p, void *buffer, size_t size)
{
    const size_t need = ca_payload_state_size(p);
    if (!buffer || size < need) {
        emitf(p->log, p->env, CA_ERROR, "getFMUstate: a buffer of %zu bytes, expected at least %zu", buffer ? size : 0,
              need);
        return CA_ERROR;
    }
    writer w = {buffer, 0, size};
    write_state(p, &w);
    return CA_OK;
}

/* A state read from a buffer, pointing into it. */
typedef struct {
    uint32_t mode, initialized, refused_len;
    double t0, t;
    const unsigned char *values, *x, *v, *refused;
} parsed_state;

static int parse_state(ca_payload *p, const char *call, const void *buffer, size_t size, parsed_state *st)
{
    reader r;
    if (open_state(p->log, p->env, call, "a payload", CA_PAYLOAD_STATE_MAGIC, CA_PAYLOAD_STATE_FORMAT, p->file_check,
                   buffer, size, &r))
        return 1;
    st->mode = take_u32(&r);
    st->initialized = take_u32(&r);
    st->t0 = take_f64(&r);
    st->t = take_f64(&r);
    st->values = take(&r, sizeof p->value);
    st->x = take(&r, sizeof p->x);
    st->v = take(&r, sizeof p->v);
    st->refused_len = take_u32(&r);
    st->refused = take(&r, st->refused_len);
    if (r.bad || r.at != r.size || st->mode > CA_TERMINATED || st->initialized > 1
        || (st->initialized && st->refused_len)) {
        emitf(p->log, p->env, CA_ERROR, "%s: the state of %zu bytes is malformed (mode %u, initialized %u)", call, size,
              st->mode, st->initialized);
        return 1;
    }
    return 0;
}

int ca_payload_check_state(ca_payload *p, const void *buffer, size_t size)
{
    parsed_state st;
    return parse_state(p, "deSerializeFMUstate", buffer, size, &st) ? CA_ERROR : CA_OK;
}

int ca_payload_set_state(ca_payload *p, const void *buffer, size_t size)
{
    parsed_state st;
    if (parse_state(p, "setFMUstate", buffer, size, &st)) return CA_ERROR;
    char *refused = NULL;
    if (st.refused_len) {
        refused = malloc(st.refused_len + 1);
        if (!refused) {
            emitf(p->log, p->env, CA_ERROR, "setFMUstate: out of memory; the instance is unchanged");
            return CA_ERROR;
        }
        memcpy(refused, st.refused, st.refused_len);
        refused[st.refused_len] = '\0';
    }
    free(p->refused);
    p->refused = refused;
    p->mode = (int)st.mode;
    p->initialized = (int)st.initialized;
    p->t0 = st.t0;
    p->t = st.t;
    memcpy(p->value, st.values, sizeof p->value);
    memcpy(p->x, st.x, sizeof p->x);
    memcpy(p->v, st.v, sizeof p->v);
    return CA_OK;
}

/* --------------------------------------------------------------------- the model of fmi2.c */

CA_FMI2_MODEL_OF(ca_payload_fmi2_model, ca_payload, CA_PAYLOAD_FILE);
