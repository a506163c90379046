/* test_twin.c -- twin.h, the built-in backend: its acceleration is the modal plant's,
 * a_n = C x_n + D f_n, x_{n+1} = A x_n + B f_n, computed here mode by mode in long
 * double (within 1e-13 of the RMS); its sensor noise is seeded (the same seed, the same
 * stream; another, another), centred, of the RMS asked and white (lag-1 correlation
 * within 5 standard errors of 0). */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "check.h"
#include "twin.h"

#define MODES 7
#define N 20000
#define NOISE_N 400000

static double A[MODES][4], B[MODES][2], C[MODES][2];

static void plant(void)
{
    for (int k = 0; k < MODES; ++k) { /* lightly damped rotations, as ZOH modes are */
        const double r = 0.999 - 0.0001 * k, w = 0.01 * (k + 1);
        A[k][0] = r * cos(w);
        A[k][1] = r * sin(w);
        A[k][2] = -r * sin(w);
        A[k][3] = r * cos(w);
        B[k][0] = 1e-3 * (k + 1);
        B[k][1] = -2e-3;
        C[k][0] = 1.0 + k;
        C[k][1] = 0.5;
    }
}

static double force(long n) { return sin(0.003 * (double)n) + 0.2 * cos(0.17 * (double)n); }

static void test_plant(void)
{
    vabh_io io;
    char err[128];
    long double x[MODES][2];
    double se = 0.0, ss = 0.0;
    memset(x, 0, sizeof x);
    CHECK(vabh_twin_io(&io, 0, &A[0][0], &B[0][0], &C[0][0], 0.1, err, sizeof err) == -1);
    CHECK(strcmp(err, "plant twin: no mode") == 0);
    CHECK(vabh_twin_io(&io, MODES, &A[0][0], &B[0][0], &C[0][0], 0.1, err, sizeof err) == 0);
    vabh_twin_noise(&io, 0.0, 1);
    CHECK(io.open == NULL && io.read != NULL && io.write != NULL);
    for (long n = 0; n < N; ++n) {
        const double f = force(n);
        long double ref = 0.1L * f;
        double a;
        CHECK(io.write(io.ctx, n, f) == 0);
        CHECK(io.read(io.ctx, n, &a) == 0);
        for (int k = 0; k < MODES; ++k) {
            const long double x0 = x[k][0], x1 = x[k][1];
            ref += C[k][0] * x0 + C[k][1] * x1;
            x[k][0] = A[k][0] * x0 + A[k][1] * x1 + B[k][0] * f;
            x[k][1] = A[k][2] * x0 + A[k][3] * x1 + B[k][1] * f;
        }
        se += (double)((a - ref) * (a - ref));
        ss += (double)(ref * ref);
    }
    CHECK(ss > 0 && sqrt(se / ss) < 1e-13);
    io.close(io.ctx);
    vabh_twin_free(&io);
    CHECK(io.ctx == NULL);
}

/* NOISE_N samples of a twin with no plant response (B = 0): the noise alone */
static void noise(uint64_t seed, double rms, double *out)
{
    static const double zA[4] = {0, 0, 0, 0}, zB[2] = {0, 0}, zC[2] = {0, 0};
    vabh_io io;
    char err[128];
    CHECK(vabh_twin_io(&io, 1, zA, zB, zC, 0.0, err, sizeof err) == 0);
    vabh_twin_noise(&io, rms, seed);
    for (long n = 0; n < NOISE_N; ++n) {
        CHECK(io.write(io.ctx, n, 1.0) == 0 && io.read(io.ctx, n, &out[n]) == 0);
    }
    vabh_twin_free(&io);
}

static double a1[NOISE_N], a2[NOISE_N], a3[NOISE_N];

static void test_noise(void)
{
    const double rms = 0.3, se = 1.0 / sqrt((double)NOISE_N);
    double m = 0.0, s2 = 0.0, lag = 0.0;
    noise(42, rms, a1);
    noise(42, rms, a2);
    noise(43, rms, a3);
    CHECK(memcmp(a1, a2, sizeof a1) == 0);
    CHECK(memcmp(a1, a3, sizeof a1) != 0);
    for (long n = 0; n < NOISE_N; ++n) {
        m += a1[n];
        s2 += a1[n] * a1[n];
        lag += n > 0 ? a1[n] * a1[n - 1] : 0.0;
    }
    m /= NOISE_N;
    s2 /= NOISE_N;
    lag /= (NOISE_N - 1) * s2;
    CHECK(fabs(m) < 5 * rms * se);                      /* centred */
    CHECK(fabs(sqrt(s2) / rms - 1.0) < 5 * se / sqrt(2.0)); /* its RMS */
    CHECK(fabs(lag) < 5 * se);                          /* white */
    printf("ok: plant within 1e-13; noise mean %.2e, RMS %.5f of %.1f, lag-1 %.2e\n", m,
           sqrt(s2), rms, lag);
}

int main(void)
{
    plant();
    test_plant();
    test_noise();
    return 0;
}
