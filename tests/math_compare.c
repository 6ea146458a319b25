/* kernel/platform_win_math.c (compiled for Linux with -DCA_MATH_TEST) against the GNU C library, for
 * tests/fmu/test_windows.py:
 *
 *   math_compare plain|fused|dispatch N
 *
 * compares exp and pow (their variants without or with fused multiply-adds, or the ones the processor
 * selects) and hypot with the C library's at N pseudo-random arguments each: exp over |x| < 750 and the
 * ranges of the stiffness law, pow over bases 1e-12 .. 1e3 and exponents -10 .. 10 (CVODE's step-size
 * ratios among them), hypot over magnitudes 2^-500 .. 2^500 and ratios 0 .. 1. Prints
 * "exp MISMATCHES pow MISMATCHES hypot MISMATCHES of N" and the first mismatch of each; exit status 1 on
 * any. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

double exp_plain(double), exp_fused(double), ca_exp(double), ca_hypot(double, double);
double pow_plain(double, double), pow_fused(double, double), ca_pow(double, double);

static uint64_t state = 88172645463325252ull;
static uint64_t next(void)
{
    state ^= state << 13;
    state ^= state >> 7;
    state ^= state << 17;
    return state;
}
static double uniform(void) { return (double)(next() >> 11) * 0x1.0p-53; }

int main(int argc, char **argv)
{
    if (argc != 3) return 2;
    const int plain = strcmp(argv[1], "plain") == 0, fused = strcmp(argv[1], "fused") == 0;
    double (*f)(double) = plain ? exp_plain : fused ? exp_fused : ca_exp;
    double (*p)(double, double) = plain ? pow_plain : fused ? pow_fused : ca_pow;
    const long n = atol(argv[2]);
    static const double spans[] = {1500.0, 40.0, 1e-3, 1e-17};
    long bad_exp = 0, bad_pow = 0, bad_hypot = 0;
    for (long i = 0; i < n; i++) {
        const double x = (uniform() - 0.5) * spans[i % 4];
        const double e = exp(x), g = f(x);
        if (memcmp(&e, &g, sizeof e) != 0 && bad_exp++ == 0) printf("exp(%a) = %a, not %a\n", x, e, g);
        const double b = exp((uniform() - 0.8) * 34.0), y = (uniform() - 0.5) * (i % 3 ? 20.0 : 0.5);
        const double q = pow(b, y), r = p(b, y);
        if (memcmp(&q, &r, sizeof q) != 0 && bad_pow++ == 0) printf("pow(%a, %a) = %a, not %a\n", b, y, q, r);
        const double u = (uniform() - 0.5) * ldexp(1.0, (int)(next() % 1000) - 500);
        const double v = i % 2 ? u * uniform() : (uniform() - 0.5) * ldexp(1.0, (int)(next() % 1000) - 500);
        const double h = hypot(u, v), k = ca_hypot(u, v);
        if (h != k && bad_hypot++ == 0) printf("hypot(%a, %a) = %a, not %a\n", u, v, h, k);
    }
    printf("exp %ld pow %ld hypot %ld of %ld\n", bad_exp, bad_pow, bad_hypot, n);
    return bad_exp || bad_pow || bad_hypot;
}
