/* What the C slaves share (slave.c, the arm's; payload_slave.c, the payload's): messages (a growing
 * text, numbers written as Python's repr writes them, as the library's messages do), the rules of getReal, setReal and of a doStep's call, the FNV-1a
 * check, little-endian records read from and written into byte buffers (model files, FMU states) with
 * the envelope of an FMU state, and reading a whole file.
 *
 * Included by each slave's .c file: the functions are static, so each slave's object is complete in
 * itself and exports none of them. Nothing is global but constant tables.
 */
#ifndef CONTINUUM_ARM_SLAVE_COMMON_H
#define CONTINUUM_ARM_SLAVE_COMMON_H

#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_model.h"
#include "platform.h"

#define TIME_RTOL 1e-9        /* slack on currentCommunicationPoint (as fmpy's isclose) */

static const char *const MODES[] = {"instantiated", "initialization", "stepping", "terminated"};

/* ---------------------------------------------------------------------------------------- messages */

typedef struct {
    char *p;
    size_t len, cap;
    int failed;
} text;

static inline void add(text *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

static inline void add(text *b, const char *fmt, ...)
{
    if (b->failed) return;
    va_list args;
    va_start(args, fmt);
    va_list again;
    va_copy(again, args);
    int need = vsnprintf(NULL, 0, fmt, args);
    va_end(args);
    if (need < 0 || b->len + (size_t)need + 1 > b->cap) {
        size_t cap = b->cap ? b->cap : 256;
        while (need >= 0 && cap < b->len + (size_t)need + 1) cap *= 2;
        char *p = need < 0 ? NULL : realloc(b->p, cap);
        if (!p) { b->failed = 1; va_end(again); return; }
        b->p = p;
        b->cap = cap;
    }
    vsnprintf(b->p + b->len, b->cap - b->len, fmt, again);
    va_end(again);
    b->len += (size_t)need;
}

/* Log the text (one call) and empty it. */
static inline void emit(ca_fmi2_log_fn log, void *env, int status, text *b)
{
    if (log) log(env, status, b->failed || !b->p ? "(out of memory for the message)" : b->p);
    free(b->p);
    *b = (text){0};
}

static inline char *copy_text(const char *t)
{
    const size_t n = strlen(t) + 1;
    char *c = malloc(n);
    return c ? memcpy(c, t, n) : NULL;
}

/* The parameters refused at the end of initialization: logs "parameters refused at the end of
 * initialization (<count> problems):" with the problems (then emptied) and `advice` after them, at
 * error level, and returns that message without the advice (malloc'ed), the reason every doStep of
 * the instance then gives. */
static inline char *refusal(ca_fmi2_log_fn log, void *env, int count, text *problems, const char *advice)
{
    text b = {0};
    add(&b, "parameters refused at the end of initialization (%d problem%s):%s", count, count != 1 ? "s" : "",
        problems->failed ? " (out of memory for the list)" : problems->p ? problems->p : "");
    free(problems->p);
    *problems = (text){0};
    char *reason = b.failed ? NULL : copy_text(b.p);
    add(&b, "%s", advice);
    emit(log, env, CA_ERROR, &b);
    return reason ? reason : copy_text("parameters refused (out of memory for the message)");
}

static inline void emitf(ca_fmi2_log_fn log, void *env, int status, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

static inline void emitf(ca_fmi2_log_fn log, void *env, int status, const char *fmt, ...)
{
    char line[1024];
    va_list args;
    va_start(args, fmt);
    vsnprintf(line, sizeof line, fmt, args);
    va_end(args);
    if (log) log(env, status, line);
}

/* x as Python's repr(float) writes it: the shortest digits that read back as x, fixed notation for
 * exponents -4 ... 15 (with ".0" for whole numbers), else d.ddde+XX. */
typedef struct { char s[40]; } number;

static inline number repr(double x)
{
    number out;
    if (isnan(x)) { strcpy(out.s, "nan"); return out; }
    if (isinf(x)) { strcpy(out.s, x > 0 ? "inf" : "-inf"); return out; }
    if (x == 0.0) { strcpy(out.s, signbit(x) ? "-0.0" : "0.0"); return out; }
    char tmp[40];
    for (int p = 0; p < 17; p++) {
        snprintf(tmp, sizeof tmp, "%.*e", p, x);
        if (strtod(tmp, NULL) == x) break;
    }
    const char *c = tmp;
    char *o = out.s;
    if (*c == '-') *o++ = *c++;
    char digits[24];
    int nd = 0;
    for (; *c && *c != 'e'; c++) if (*c >= '0' && *c <= '9') digits[nd++] = *c;
    const int e = atoi(c + 1);
    while (nd > 1 && digits[nd - 1] == '0') nd--;
    if (e >= -4 && e < 16) {
        if (e < 0) {
            o += sprintf(o, "0.");
            for (int k = 0; k < -e - 1; k++) *o++ = '0';
            for (int k = 0; k < nd; k++) *o++ = digits[k];
        } else {
            for (int k = 0; k <= e; k++) *o++ = k < nd ? digits[k] : '0';
            *o++ = '.';
            if (nd <= e + 1) *o++ = '0';
            for (int k = e + 1; k < nd; k++) *o++ = digits[k];
        }
        *o = '\0';
    } else {
        *o++ = digits[0];
        if (nd > 1) {
            *o++ = '.';
            for (int k = 1; k < nd; k++) *o++ = digits[k];
        }
        sprintf(o, "e%c%02d", e < 0 ? '-' : '+', abs(e));
    }
    return out;
}

/* One line of a refusal of the parameters, counted: "\n  <name> = <value>: expected <rule>". */
static inline void problem(text *b, int *count, const char *name, double x, const char *rule)
{
    add(b, "\n  %s = %s: expected %s", name, repr(x).s, rule);
    ++*count;
}

/* ------------------------------------------------------------------------------------ variables */

/* A slave's variables as the shared rules see them: value references 0 ... count - 1. */
typedef struct {
    uint32_t count;
    const uint8_t *causality;   /* CA_INPUT, CA_OUTPUT, CA_PARAMETER */
    const char **name, **unit;
    double *value;              /* every variable, outputs included */
} variables;

static inline int known_variable(ca_fmi2_log_fn log, void *env, const variables *v, const char *call, uint32_t vr)
{
    if (vr < v->count) return 1;
    emitf(log, env, CA_ERROR, "%s: value reference %u: no such variable (this FMU has 0 ... %u)", call, vr,
          v->count - 1);
    return 0;
}

/* fmi2GetReal: an input or parameter gives its value, an output the last computed
 * one; an unknown value reference NaN and an error line. Returns the worst status. */
static inline int get_values(ca_fmi2_log_fn log, void *env, const variables *v, const uint32_t *vr, size_t n,
                             double *out)
{
    int status = CA_OK;
    for (size_t k = 0; k < n; k++) {
        if (known_variable(log, env, v, "getReal", vr[k])) out[k] = v->value[vr[k]];
        else { out[k] = NAN; status = CA_ERROR; }
    }
    return status;
}

/* fmi2SetReal: store the values, validated when initialization ends (parameters) or
 * at the next doStep (inputs); refused with an error line each, the others stored: an unknown value
 * reference, an output, a parameter after the end of initialization (the instance in `mode`). */
static inline int set_values(ca_fmi2_log_fn log, void *env, variables *v, int mode, const uint32_t *vr, size_t n,
                             const double *values)
{
    int status = CA_OK;
    for (size_t k = 0; k < n; k++) {
        const uint32_t i = vr[k];
        if (!known_variable(log, env, v, "setReal", i)) {
            status = CA_ERROR;
        } else if (v->causality[i] == CA_OUTPUT) {
            emitf(log, env, CA_ERROR, "%s is an output; setting it to %s is ignored", v->name[i], repr(values[k]).s);
            status = CA_ERROR;
        } else if (v->causality[i] == CA_PARAMETER && mode != CA_INSTANTIATED && mode != CA_INITIALIZATION) {
            emitf(log, env, CA_ERROR, "%s is a fixed parameter; it can only be set before the end of initialization "
                  "(now %s); %s is ignored", v->name[i], MODES[mode], repr(values[k]).s);
            status = CA_ERROR;
        } else {
            v->value[i] = values[k];
        }
    }
    return status;
}

/* A getter or setter of another type than Real (`function` its name, `type` "Integer", "Boolean" or
 * "String"): every variable of these FMUs is a Real, so the call is refused with an error line
 * (CA_NOT_REAL_FORMAT, as fmi2.c refuses them) and CA_ERROR; n = 0 is CA_OK. */
static inline int not_real(ca_fmi2_log_fn log, void *env, const char *function, const uint32_t *vr, size_t n,
                           const char *type)
{
    if (n == 0) return CA_OK;
    emitf(log, env, CA_ERROR, CA_NOT_REAL_FORMAT, function, vr[0], n > 1 ? " (and the others)" : "", type);
    return CA_ERROR;
}

/* Why doStep(t, h) cannot run, into b; 0 when it can. `refused`: the refusal
 * of the parameters (or NULL); `ready`: initialized for stepping (in `mode`), at the time `now`; the
 * inputs are the variables first_input ... end_input - 1. The message starts "doStep(t = <t> s, h =
 * <h> s) discarded: " (written only for a refusal: repr costs microseconds). */
static inline int refusal_of_step(text *b, const char *refused, int ready, int mode, double now, double t, double h,
                                  const variables *v, uint32_t first_input, uint32_t end_input)
{
    uint32_t bad = first_input;
    while (bad < end_input && isfinite(v->value[bad])) bad++;
    const int wrong_time = !(isfinite(t) && fabs(t - now) <= TIME_RTOL * fmax(1.0, fabs(now)));
    if (!refused && ready && mode == CA_STEPPING && isfinite(h) && h > 0.0 && !wrong_time && bad == end_input)
        return 0;
    add(b, "doStep(t = %s s, h = %s s) discarded: ", repr(t).s, repr(h).s);
    if (refused) {
        add(b, "%s", refused);
    } else if (!ready || mode != CA_STEPPING) {
        add(b, "the instance is %s, not initialized for stepping", MODES[mode]);
    } else if (!(isfinite(h) && h > 0.0)) {
        add(b, "step size h = %s s: expected a finite number > 0; state and outputs kept at t = %s s", repr(h).s,
            repr(now).s);
    } else if (wrong_time) {
        add(b, "currentCommunicationPoint t = %s s: expected the end of the last step, %s s; state and outputs kept "
            "at t = %s s", repr(t).s, repr(now).s, repr(now).s);
    } else {
        add(b, "input ");
        for (uint32_t i = bad; i < end_input; i++)
            if (!isfinite(v->value[i]))
                add(b, "%s%s = %s (%s)", i > bad ? ", " : "", v->name[i], repr(v->value[i]).s, v->unit[i]);
        add(b, ": expected a finite number; state and outputs kept at t = %s s", repr(now).s);
    }
    return 1;
}

/* ------------------------------------------------------------------------ records in byte buffers */

static inline uint64_t fnv1a(const unsigned char *p, size_t n)
{
    uint64_t h = 1469598103934665603ULL;
    for (size_t k = 0; k < n; k++) h = (h ^ p[k]) * 1099511628211ULL;
    return h;
}

typedef struct {
    const unsigned char *p;
    size_t size, at;
    int bad;
} reader;

static inline const void *take(reader *r, size_t n)
{
    if (r->bad || n > r->size - r->at) { r->bad = 1; return NULL; }
    const void *p = r->p + r->at;
    r->at += n;
    return p;
}

static inline uint32_t take_u32(reader *r)
{
    uint32_t v = 0;
    const void *p = take(r, 4);
    if (p) memcpy(&v, p, 4);
    return v;
}

static inline double take_f64(reader *r)
{
    double v = 0.0;
    const void *p = take(r, 8);
    if (p) memcpy(&v, p, 8);
    return v;
}

static inline const char *take_string(reader *r)
{
    if (r->bad) return NULL;
    const unsigned char *end = memchr(r->p + r->at, '\0', r->size - r->at);
    if (!end) { r->bad = 1; return NULL; }
    const char *str = (const char *)(r->p + r->at);
    r->at = (size_t)(end - r->p) + 1;
    return str;
}

/* A writer with p NULL only counts the bytes. */
typedef struct {
    unsigned char *p;
    size_t at, size;
} writer;

static inline void put(writer *w, const void *data, size_t n)
{
    if (w->p && w->at + n <= w->size) memcpy(w->p + w->at, data, n);
    w->at += n;
}

static inline void put_u32(writer *w, uint32_t v) { put(w, &v, 4); }
static inline void put_f64(writer *w, double v) { put(w, &v, 8); }

/* The envelope of an FMU state: char magic[8]; uint32 format; uint32 size (of the whole buffer); uint64
 * model (the check of the model file the instance was made from); the slave's fields; uint64 check:
 * FNV-1a of every byte before it. */
#define STATE_HEADER (8 + 4 + 4 + 8)

static inline void begin_state(writer *w, const char *magic, uint32_t format, uint64_t model)
{
    put(w, magic, 8);
    put_u32(w, format);
    put_u32(w, 0);   /* the size, filled in by end_state */
    put(w, &model, 8);
}

static inline void end_state(writer *w)
{
    const uint32_t size = (uint32_t)(w->at + 8);
    if (w->p && w->at + 8 <= w->size) {
        memcpy(w->p + 12, &size, 4);
        const uint64_t check = fnv1a(w->p, w->at);
        put(w, &check, 8);
    } else {
        w->at += 8;
    }
}

/* Open the envelope of the state in `buffer` for `call`: 0 and `r` on the slave's fields, or 1 with an
 * error line naming what is wrong (NULL, truncated, another kind of FMU's - `kind` names this one's -,
 * another format, padded, damaged, of another model file than `model`). */
static inline int open_state(ca_fmi2_log_fn log, void *env, const char *call, const char *kind, const char *magic,
                             uint32_t format, uint64_t model, const void *buffer, size_t size, reader *r)
{
    const unsigned char *p = buffer;
    if (!buffer) { emitf(log, env, CA_ERROR, "%s: the state buffer is NULL", call); return 1; }
    if (size < STATE_HEADER + 8) {
        emitf(log, env, CA_ERROR, "%s: the buffer of %zu bytes is truncated: a state of this FMU has at least %d", call,
              size, STATE_HEADER + 8);
        return 1;
    }
    if (memcmp(p, magic, 8) != 0) {
        emitf(log, env, CA_ERROR, "%s: not an FMU state of %s (its first bytes are not \"%s\")", call, kind, magic);
        return 1;
    }
    uint32_t found, stated;
    uint64_t owner, check;
    memcpy(&found, p + 8, 4);
    memcpy(&stated, p + 12, 4);
    memcpy(&owner, p + 16, 8);
    if (found != format) {
        emitf(log, env, CA_ERROR, "%s: state format %u, expected %u", call, found, format);
        return 1;
    }
    if (stated != size) {
        emitf(log, env, CA_ERROR, "%s: the buffer has %zu bytes, the state it holds %u: truncated or padded", call,
              size, stated);
        return 1;
    }
    memcpy(&check, p + size - 8, 8);
    if (check != fnv1a(p, size - 8)) {
        emitf(log, env, CA_ERROR, "%s: the state of %zu bytes is damaged (its check does not match)", call, size);
        return 1;
    }
    if (owner != model) {
        emitf(log, env, CA_ERROR, "%s: the state belongs to another FMU (model file %016llx, this one's %016llx)",
              call, (unsigned long long)owner, (unsigned long long)model);
        return 1;
    }
    *r = (reader){p, size - 8, STATE_HEADER, 0};
    return 0;
}

/* ------------------------------------------------------------------------------------------ files */

/* The content of the file `path` (malloc'ed, *size its bytes), NULL when it cannot be read (a folder,
 * say) or memory runs out. Read to its end: ftell does not size a folder (LONG_MAX on Linux). */
static inline unsigned char *read_file(const char *path, size_t *size)
{
    FILE *f = path ? ca_fopen(path, "rb") : NULL;
    size_t cap = 1 << 16, used = 0;
    unsigned char *bytes = f ? malloc(cap) : NULL;
    while (bytes) {
        used += fread(bytes + used, 1, cap - used, f);
        if (used < cap) break;   /* the end, or an error */
        unsigned char *more = realloc(bytes, cap *= 2);
        if (!more) free(bytes);
        bytes = more;
    }
    if (bytes && ferror(f)) {
        free(bytes);
        bytes = NULL;
    }
    if (f) fclose(f);
    *size = bytes ? used : 0;
    return bytes;
}

/* A slave's own copy of its model file (size bytes at file), malloc'ed; NULL, said to log, if there is
 * none or no memory for it. */
static inline unsigned char *copy_model_file(const void *file, size_t size, ca_fmi2_log_fn log, void *env)
{
    unsigned char *copy = file ? malloc(size ? size : 1) : NULL;
    if (!copy) {
        emitf(log, env, CA_ERROR, "instantiate: %s", file ? "out of memory" : "no model file (NULL)");
        return NULL;
    }
    return memcpy(copy, file, size);
}

/* The model file at path, read whole (read_file); NULL, said to log, if it cannot be read. */
static inline unsigned char *read_model_file(const char *path, size_t *size, ca_fmi2_log_fn log, void *env)
{
    unsigned char *bytes = read_file(path, size);
    if (!bytes)
        emitf(log, env, CA_ERROR, "instantiate: cannot read the model file %s (missing or unreadable: rebuild the FMU)",
              path ? path : "(NULL)");
    return bytes;
}

#endif
