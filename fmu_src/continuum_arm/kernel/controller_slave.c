/* The tracking controller's FMU slave in C (controller_slave.h): its law over the path table of its
 * model file, the rules the C slaves share in slave_common.h.
 *
 * Values are numbers in value-reference order (fmu/controller_slave.py `variables`): inputs tip[3];
 * outputs p[n], target[3]; parameters frequency, t_hold, Kp, Ki, p_max, rate_limit, dynamics.
 */
#include "controller_slave.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "slave_common.h"

enum { TIP = 0, P = 3 };   /* the first input and the first output; the others follow from n */
enum { FREQUENCY, T_HOLD, KP, KI, P_MAX, RATE_LIMIT, DYNAMICS, N_PARAMETERS };

struct ca_controller {
    ca_fmi2_log_fn log;
    void *env;
    /* the model file */
    unsigned char *file;
    size_t file_size;
    uint64_t file_check;
    uint32_t n, n_points, count;    /* pressures, rows of the path, variables */
    uint32_t target, params;        /* value references of target.x and of the first parameter */
    uint8_t *causality;
    const char **name, **unit;
    double *start;
    double *table, *gain;           /* the n_points rows of 3 + 3 n and Gp (n x 3), copied from `file` */
    /* what changes */
    int mode;
    int initialized;
    int clipping, limiting;         /* an episode is going on (logged when it started) */
    double t0, t;
    double *value;                  /* every variable, outputs included */
    double integral[3];
    double *work;                   /* 2 n: the feedforward, the commands before the limits */
    unsigned char *flags;           /* 2 n: clipped, rate-limited */
    char *refused;
};

static variables variables_of(ca_controller *c)
{
    return (variables){c->count, c->causality, c->name, c->unit, c->value};
}

static double param(const ca_controller *c, int k) { return c->value[c->params + (uint32_t)k]; }

/* ------------------------------------------------------------------------------------- the law */

static size_t row_size(const ca_controller *c) { return 3 + 3 * (size_t)c->n; }

/* The phase (laps) and its rate w (laps/s) at time t. */
static void phase_at(const ca_controller *c, double t, double *phase, double *rate)
{
    const double tau = t - c->t0 - param(c, T_HOLD);
    *phase = tau > 0.0 ? param(c, FREQUENCY) * tau : 0.0;
    *rate = tau >= 0.0 ? param(c, FREQUENCY) : 0.0;
}

/* The target r (3) and the feedforward p_ff (n) at time t: the rows interpolated in the phase. */
static void path_at(const ca_controller *c, double t, double *r, double *p_ff)
{
    double phase, w;
    phase_at(c, t, &phase, &w);
    const double s = (phase - floor(phase)) * c->n_points;
    uint32_t j = (uint32_t)floor(s);
    const double a = s - floor(s);
    if (j >= c->n_points) j = 0;   /* s rounded up to n_points */
    const double *lo = c->table + j * row_size(c), *hi = c->table + ((j + 1) % c->n_points) * row_size(c);
    for (int i = 0; i < 3; i++) r[i] = (1.0 - a) * lo[i] + a * hi[i];
    const double dyn = param(c, DYNAMICS);
    for (uint32_t k = 0; k < c->n; k++) {
        double x[3];
        for (uint32_t m = 0; m < 3; m++) x[m] = (1.0 - a) * lo[3 + m * c->n + k] + a * hi[3 + m * c->n + k];
        p_ff[k] = x[0] + dyn * (w * x[1] + w * w * x[2]);
    }
}

/* The outputs of time t with the commands `p` (n). */
static void set_outputs(ca_controller *c, double t, const double *p)
{
    double r[3];
    path_at(c, t, r, c->work);
    memcpy(c->value + P, p, sizeof(double) * c->n);
    memcpy(c->value + c->target, r, sizeof r);
}

/* A warning, once per episode: "t = <t> s: <what>: p[k] = <commanded> bar, ..." for the pressures in `which`. */
static void episode(ca_controller *c, int *going, int now, double t, const char *what, const double *commanded,
                    const unsigned char *which)
{
    if (now && !*going) {
        text b = {0};
        add(&b, "t = %s s: %s:", repr(t).s, what);
        const char *sep = " ";
        for (uint32_t k = 0; k < c->n; k++)
            if (which[k]) {
                add(&b, "%s%s = %s bar", sep, c->name[P + k], repr(commanded[k]).s);
                sep = ", ";
            }
        add(&b, " (commanded); the integral of the error is held while it lasts; logged once per episode");
        emit(c->log, c->env, CA_WARNING, &b);
    }
    *going = now;
}

/* ------------------------------------------------------------------------------- the model file */

static uint8_t expected_causality(const ca_controller *c, uint32_t vr)
{
    return vr < P ? CA_INPUT : vr < c->params ? CA_OUTPUT : CA_PARAMETER;
}

static int parse_file(ca_controller *c, char *why, size_t why_size)
{
    if (c->file_size < 8 + 4 * 4 + 8 || memcmp(c->file, CA_CONTROLLER_MAGIC, 8) != 0) {
        snprintf(why, why_size, "not a model file of this FMU (%zu bytes, expected the magic \"%s\")", c->file_size,
                 CA_CONTROLLER_MAGIC);
        return 1;
    }
    uint64_t check;
    memcpy(&check, c->file + c->file_size - 8, 8);
    if (check != fnv1a(c->file, c->file_size - 8)) {
        snprintf(why, why_size, "the model file of %zu bytes is damaged (its check does not match)", c->file_size);
        return 1;
    }
    reader r = {c->file, c->file_size - 8, 8, 0};
    const uint32_t format = take_u32(&r);
    c->n = take_u32(&r);
    c->n_points = take_u32(&r);
    c->count = take_u32(&r);
    if (format != CA_CONTROLLER_FORMAT) {
        snprintf(why, why_size, "model file format %u, expected %d: rebuild the FMU", format, CA_CONTROLLER_FORMAT);
        return 1;
    }
    if (c->n < 1 || c->n > 3000 || c->n_points < 2 || c->count != c->n + 6 + N_PARAMETERS) {
        snprintf(why, why_size, "model file of %u pressures, %u path rows, %u variables: expected >= 1 pressures, "
                 ">= 2 rows and 13 variables more than pressures", c->n, c->n_points, c->count);
        return 1;
    }
    c->target = P + c->n;
    c->params = c->target + 3;
    c->causality = calloc(c->count, 1);
    c->name = calloc(c->count, sizeof *c->name);
    c->unit = calloc(c->count, sizeof *c->unit);
    c->start = calloc(c->count, sizeof *c->start);
    c->value = calloc(c->count, sizeof *c->value);
    c->work = calloc(2 * (size_t)c->n, sizeof *c->work);
    c->flags = calloc(2 * (size_t)c->n, 1);
    if (!c->causality || !c->name || !c->unit || !c->start || !c->value || !c->work || !c->flags) {
        snprintf(why, why_size, "out of memory");
        return 1;
    }
    for (uint32_t vr = 0; vr < c->count; vr++) {
        const uint8_t *kind = take(&r, 1);
        c->causality[vr] = kind ? *kind : 0;
        c->name[vr] = take_string(&r);
        c->unit[vr] = take_string(&r);
        c->start[vr] = take_f64(&r);
        if (!r.bad && c->causality[vr] != expected_causality(c, vr)) {
            snprintf(why, why_size, "variable %u (%s) of the model file has causality %u, expected %u", vr,
                     c->name[vr], c->causality[vr], expected_causality(c, vr));
            return 1;
        }
    }
    const size_t table = (size_t)c->n_points * row_size(c), gain = 3 * (size_t)c->n;
    const void *rows = take(&r, table * sizeof(double)), *g = take(&r, gain * sizeof(double));
    if (r.bad || r.at != r.size) {
        snprintf(why, why_size, "the model file of %zu bytes is truncated or malformed (read %zu of %zu)",
                 c->file_size, r.at, r.size);
        return 1;
    }
    c->table = malloc(table * sizeof(double));
    c->gain = malloc(gain * sizeof(double));
    if (!c->table || !c->gain) {
        snprintf(why, why_size, "out of memory");
        return 1;
    }
    memcpy(c->table, rows, table * sizeof(double));
    memcpy(c->gain, g, gain * sizeof(double));
    for (size_t k = 0; k < table; k++)
        if (!isfinite(c->table[k])) {
            snprintf(why, why_size, "the path table holds a non-finite number (row %zu)", k / row_size(c));
            return 1;
        }
    for (size_t k = 0; k < gain; k++)
        if (!isfinite(c->gain[k])) {
            snprintf(why, why_size, "the gain holds a non-finite number (entry %zu)", k);
            return 1;
        }
    return 0;
}

/* -------------------------------------------------------------------------- instance lifetime */

int ca_controller_reset(ca_controller *c)
{
    free(c->refused);
    c->refused = NULL;
    c->mode = CA_INSTANTIATED;
    c->initialized = c->clipping = c->limiting = 0;
    c->t0 = c->t = 0.0;
    memcpy(c->value, c->start, sizeof(double) * c->count);
    memset(c->integral, 0, sizeof c->integral);
    path_at(c, 0.0, c->value + c->target, c->work);
    memset(c->value + P, 0, sizeof(double) * c->n);
    return CA_OK;
}

void ca_controller_free(ca_controller *c)
{
    if (!c) return;
    free(c->refused);
    free(c->causality);
    free(c->name);
    free(c->unit);
    free(c->start);
    free(c->value);
    free(c->work);
    free(c->flags);
    free(c->table);
    free(c->gain);
    free(c->file);
    free(c);
}

ca_controller *ca_controller_new(const void *file, size_t size, ca_fmi2_log_fn log, void *env)
{
    ca_controller *c = calloc(1, sizeof *c);
    if (!c) {
        if (log) log(env, CA_ERROR, "instantiate: out of memory");
        return NULL;
    }
    c->log = log;
    c->env = env;
    c->file = copy_model_file(file, size, log, env);
    if (!c->file) {
        ca_controller_free(c);
        return NULL;
    }
    c->file_size = size;
    char why[512];
    if (parse_file(c, why, sizeof why)) {
        emitf(log, env, CA_ERROR, "instantiate: %s", why);
        ca_controller_free(c);
        return NULL;
    }
    c->file_check = fnv1a(c->file, c->file_size);
    ca_controller_reset(c);
    return c;
}

ca_controller *ca_controller_new_from_file(const char *path, ca_fmi2_log_fn log, void *env)
{
    size_t size;
    unsigned char *bytes = read_model_file(path, &size, log, env);
    if (!bytes) return NULL;
    ca_controller *c = ca_controller_new(bytes, size, log, env);
    free(bytes);
    return c;
}

/* ------------------------------------------------------------------------------- the interface */

int ca_controller_mode(const ca_controller *c) { return c->mode; }
double ca_controller_time(const ca_controller *c) { return c->t; }

int ca_controller_get_real(ca_controller *c, const uint32_t *vr, size_t n, double *values)
{
    const variables v = variables_of(c);
    return get_values(c->log, c->env, &v, vr, n, values);
}

int ca_controller_set_real(ca_controller *c, const uint32_t *vr, size_t n, const double *values)
{
    variables v = variables_of(c);
    return set_values(c->log, c->env, &v, c->mode, vr, n, values);
}

int ca_controller_not_real(ca_controller *c, const char *function, const uint32_t *vr, size_t n, const char *type)
{
    return not_real(c->log, c->env, function, vr, n, type);
}

int ca_controller_setup_experiment(ca_controller *c, double start_time)
{
    c->t0 = start_time;
    return CA_OK;
}

int ca_controller_enter_initialization(ca_controller *c)
{
    c->mode = CA_INITIALIZATION;
    return CA_OK;
}

int ca_controller_terminate(ca_controller *c)
{
    c->mode = CA_TERMINATED;
    return CA_OK;
}

/* --------------------------------------------------------------------------- initialization */

static int parameter_problems(const ca_controller *c, text *b)
{
    static const struct { int k; const char *rule; } RULE[] = {
        {FREQUENCY, "a finite number >= 0 (Hz)"}, {T_HOLD, "a finite number >= 0 (s)"},
        {KP, "a finite number >= 0"}, {KI, "a finite number >= 0 (1/s)"},
        {P_MAX, "a finite number > 0 (bar)"}, {RATE_LIMIT, "a finite number >= 0 (bar/s; 0: no limit)"},
        {DYNAMICS, "0 or 1 (1: the inverse dynamics in the feedforward)"}};
    int count = 0;
    for (size_t i = 0; i < sizeof RULE / sizeof RULE[0]; i++) {
        const int k = RULE[i].k;
        const double x = param(c, k);
        const int ok = k == DYNAMICS ? (x == 0.0 || x == 1.0) : k == P_MAX ? (isfinite(x) && x > 0.0)
                                                                          : (isfinite(x) && x >= 0.0);
        if (!ok) problem(b, &count, c->name[c->params + (uint32_t)k], x, RULE[i].rule);
    }
    if (!isfinite(c->t0)) problem(b, &count, "start time", c->t0, "a finite number (s)");
    return count;
}

int ca_controller_exit_initialization(ca_controller *c)
{
    c->mode = CA_STEPPING;
    c->initialized = 0;
    free(c->refused);
    c->refused = NULL;
    text problems = {0};
    const int count = parameter_problems(c, &problems);
    if (count) {
        c->refused = refusal(c->log, c->env, count, &problems, "\nEvery doStep of this instance will be discarded.");
        return CA_ERROR;
    }
    c->initialized = 1;
    c->t = c->t0;
    memset(c->integral, 0, sizeof c->integral);
    double r[3];
    path_at(c, c->t0, r, c->work);
    if (param(c, RATE_LIMIT) > 0.0) memset(c->work, 0, sizeof(double) * c->n);   /* the limiter starts at 0 */
    for (uint32_t k = 0; k < c->n; k++) c->work[k] = fmin(fmax(c->work[k], 0.0), param(c, P_MAX));
    memcpy(c->value + P, c->work, sizeof(double) * c->n);
    memcpy(c->value + c->target, r, sizeof r);
    return CA_OK;
}

/* ----------------------------------------------------------------------------------- doStep */

int ca_controller_do_step(ca_controller *c, double t, double h)
{
    text b = {0};
    const variables v = variables_of(c);
    if (refusal_of_step(&b, c->refused, c->initialized, c->mode, c->t, t, h, &v, TIP, P)) {
        emit(c->log, c->env, CA_ERROR, &b);
        return CA_DISCARD;
    }
    const uint32_t n = c->n;
    double r[3], e[3], integral[3];
    path_at(c, c->t, r, c->work);
    const int feedback = c->t - c->t0 - param(c, T_HOLD) >= 0.0;
    for (int i = 0; i < 3; i++) {
        e[i] = r[i] - c->value[TIP + i];
        integral[i] = c->integral[i] + (feedback ? h * e[i] : 0.0);
    }
    double *p = c->value + P, *commanded = c->work + n;
    unsigned char *clipped = c->flags, *limited = c->flags + n;
    path_at(c, t + 1.5 * h, r, c->work);   /* the feedforward of the middle of the step it is held over */
    path_at(c, t + h, r, commanded);       /* the target at t + h (`commanded` only as scratch here) */
    const double p_max = param(c, P_MAX), step = param(c, RATE_LIMIT) * h;
    int any_clipped = 0, any_limited = 0;
    for (uint32_t k = 0; k < n; k++) {
        double u = c->work[k];
        if (feedback)
            for (int i = 0; i < 3; i++) u += c->gain[3 * k + i] * (param(c, KP) * e[i] + param(c, KI) * integral[i]);
        commanded[k] = u;
        clipped[k] = !(u >= 0.0 && u <= p_max);
        u = fmin(fmax(u, 0.0), p_max);
        const double last = p[k];
        limited[k] = step > 0.0 && fabs(u - last) > step;
        if (limited[k]) u = u > last ? last + step : last - step;
        p[k] = u;
        any_clipped |= clipped[k];
        any_limited |= limited[k];
    }
    if (!(any_clipped || any_limited)) memcpy(c->integral, integral, sizeof integral);
    char what[160];
    snprintf(what, sizeof what, "pressure commands beyond [0, p_max = %s bar], clipped", repr(p_max).s);
    episode(c, &c->clipping, any_clipped, t, what, commanded, clipped);
    snprintf(what, sizeof what, "the rate limit of %s bar/s binds", repr(param(c, RATE_LIMIT)).s);
    episode(c, &c->limiting, any_limited, t, what, commanded, limited);
    c->t = t + h;
    memcpy(c->value + c->target, r, sizeof r);
    return CA_OK;
}

/* -------------------------------------------------------------------------------- FMU state */

static void write_state(const ca_controller *c, writer *w)
{
    const size_t refused = c->refused ? strlen(c->refused) : 0;
    begin_state(w, CA_CONTROLLER_STATE_MAGIC, CA_CONTROLLER_STATE_FORMAT, c->file_check);
    put_u32(w, (uint32_t)c->mode);
    put_u32(w, (uint32_t)c->initialized);
    put_u32(w, (uint32_t)c->clipping);
    put_u32(w, (uint32_t)c->limiting);
    put_f64(w, c->t0);
    put_f64(w, c->t);
    put(w, c->value, sizeof(double) * c->count);
    put(w, c->integral, sizeof c->integral);
    put_u32(w, (uint32_t)refused);
    put(w, c->refused ? c->refused : "", refused);
    end_state(w);
}

size_t ca_controller_state_size(const ca_controller *c)
{
    writer w = {NULL, 0, 0};
    write_state(c, &w);
    return w.at;
}

int ca_controller_get_state(ca_controller *c, void *buffer, size_t size)
{
    const size_t need = ca_controller_state_size(c);
    if (!buffer || size < need) {
        emitf(c->log, c->env, CA_ERROR, "getFMUstate: a buffer of %zu bytes, expected at least %zu",
              buffer ? size : 0, need);
        return CA_ERROR;
    }
    writer w = {buffer, 0, size};
    write_state(c, &w);
    return CA_OK;
}

typedef struct {
    uint32_t mode, initialized, clipping, limiting, refused_len;
    double t0, t;
    const unsigned char *values, *integral, *refused;
} parsed_state;

static int parse_state(ca_controller *c, const char *call, const void *buffer, size_t size, parsed_state *st)
{
    reader r;
    if (open_state(c->log, c->env, call, "a tracking controller", CA_CONTROLLER_STATE_MAGIC,
                   CA_CONTROLLER_STATE_FORMAT, c->file_check, buffer, size, &r))
        return 1;
    st->mode = take_u32(&r);
    st->initialized = take_u32(&r);
    st->clipping = take_u32(&r);
    st->limiting = take_u32(&r);
    st->t0 = take_f64(&r);
    st->t = take_f64(&r);
    st->values = take(&r, sizeof(double) * c->count);
    st->integral = take(&r, sizeof c->integral);
    st->refused_len = take_u32(&r);
    st->refused = take(&r, st->refused_len);
    if (r.bad || r.at != r.size || st->mode > CA_TERMINATED || st->initialized > 1 || st->clipping > 1
        || st->limiting > 1 || (st->initialized && st->refused_len)) {
        emitf(c->log, c->env, CA_ERROR, "%s: the state of %zu bytes is malformed (mode %u, initialized %u)", call,
              size, st->mode, st->initialized);
        return 1;
    }
    return 0;
}

int ca_controller_check_state(ca_controller *c, const void *buffer, size_t size)
{
    parsed_state st;
    return parse_state(c, "deSerializeFMUstate", buffer, size, &st) ? CA_ERROR : CA_OK;
}

int ca_controller_set_state(ca_controller *c, const void *buffer, size_t size)
{
    parsed_state st;
    if (parse_state(c, "setFMUstate", buffer, size, &st)) return CA_ERROR;
    char *refused = NULL;
    if (st.refused_len) {
        refused = malloc(st.refused_len + 1);
        if (!refused) {
            emitf(c->log, c->env, CA_ERROR, "setFMUstate: out of memory; the instance is unchanged");
            return CA_ERROR;
        }
        memcpy(refused, st.refused, st.refused_len);
        refused[st.refused_len] = '\0';
    }
    free(c->refused);
    c->refused = refused;
    c->mode = (int)st.mode;
    c->initialized = (int)st.initialized;
    c->clipping = (int)st.clipping;
    c->limiting = (int)st.limiting;
    c->t0 = st.t0;
    c->t = st.t;
    memcpy(c->value, st.values, sizeof(double) * c->count);
    memcpy(c->integral, st.integral, sizeof c->integral);
    return CA_OK;
}

/* --------------------------------------------------------------------- the model of fmi2.c */

CA_FMI2_MODEL_OF(ca_controller_fmi2_model, ca_controller, CA_CONTROLLER_FILE);
