/* twin.c -- the plant twin (see twin.h). */
#include "twin.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct twin {
    int n;
    double *A, *B, *C, *x;
    double D, f;
    double noise;      /* RMS of the acceleration sensor's white noise (0: none) */
    uint64_t rng[4];   /* xoshiro256** state */
    double spare;      /* Box-Muller's second normal */
    int has_spare;
} twin;

/* xoshiro256** (Blackman & Vigna 2018), seeded by splitmix64: a fixed cost per sample,
 * no allocation, no lock. */
static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

static uint64_t xoshiro(uint64_t *s)
{
    const uint64_t r = rotl(s[1] * 5, 7) * 9, t = s[1] << 17;
    s[2] ^= s[0]; s[3] ^= s[1]; s[1] ^= s[2]; s[0] ^= s[3];
    s[2] ^= t; s[3] = rotl(s[3], 45);
    return r;
}

static double normal(twin *w)
{
    double u1, u2, r;
    if (w->has_spare) {
        w->has_spare = 0;
        return w->spare;
    }
    u1 = ((double)(xoshiro(w->rng) >> 11) + 1.0) * 0x1.0p-53; /* (0, 1]: log is finite */
    u2 = (double)(xoshiro(w->rng) >> 11) * 0x1.0p-53;
    r = sqrt(-2.0 * log(u1));
    w->spare = r * sin(6.283185307179586 * u2);
    w->has_spare = 1;
    return r * cos(6.283185307179586 * u2);
}

static int twin_read(void *ctx, int64_t n, double *acceleration)
{
    twin *w = ctx;
    const double f = w->f;
    double acc[4] = {0.0, 0.0, 0.0, 0.0}; /* four partial sums: no single chain of adds */
    int k;
    (void)n;
    for (k = 0; k < w->n; ++k) {
        const double *A = w->A + 4 * k, *B = w->B + 2 * k, *C = w->C + 2 * k;
        double x0 = w->x[2 * k], x1 = w->x[2 * k + 1];
        acc[k & 3] += C[0] * x0 + C[1] * x1;
        w->x[2 * k] = A[0] * x0 + A[1] * x1 + B[0] * f;
        w->x[2 * k + 1] = A[2] * x0 + A[3] * x1 + B[1] * f;
    }
    *acceleration = w->D * f + ((acc[0] + acc[1]) + (acc[2] + acc[3]));
    if (w->noise > 0.0) /* the sensor's: the controller and the ring see it */
        *acceleration += w->noise * normal(w);
    return 0;
}

static int twin_write(void *ctx, int64_t n, double force)
{
    (void)n;
    ((twin *)ctx)->f = force;
    return 0;
}

static void twin_close(void *ctx) { (void)ctx; }

int vabh_twin_io(vabh_io *io, int n_modes, const double *A, const double *B, const double *C,
                 double D, char *err, size_t err_len)
{
    twin *w = calloc(1, sizeof *w);
    size_t n = (size_t)(n_modes > 0 ? n_modes : 1);
    if (w == NULL || n_modes < 1) {
        snprintf(err, err_len, "plant twin: %s", n_modes < 1 ? "no mode" : "out of memory");
        free(w);
        return -1;
    }
    w->n = n_modes;
    w->A = malloc(sizeof(double) * 4 * n);
    w->B = malloc(sizeof(double) * 2 * n);
    w->C = malloc(sizeof(double) * 2 * n);
    w->x = calloc(2 * n, sizeof(double));
    if (!w->A || !w->B || !w->C || !w->x) {
        snprintf(err, err_len, "plant twin: out of memory");
        free(w->A); free(w->B); free(w->C); free(w->x); free(w);
        return -1;
    }
    memcpy(w->A, A, sizeof(double) * 4 * n);
    memcpy(w->B, B, sizeof(double) * 2 * n);
    memcpy(w->C, C, sizeof(double) * 2 * n);
    w->D = D;
    io->ctx = w;
    io->open = NULL;
    io->read = twin_read;
    io->write = twin_write;
    io->close = twin_close;
    return 0;
}

void vabh_twin_noise(vabh_io *io, double rms, uint64_t seed)
{
    twin *w = io->ctx;
    int k;
    w->noise = rms;
    w->has_spare = 0;
    for (k = 0; k < 4; ++k) { /* splitmix64 */
        uint64_t z = (seed += 0x9e3779b97f4a7c15ULL);
        z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
        z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
        w->rng[k] = z ^ (z >> 31);
    }
}

void vabh_twin_free(vabh_io *io)
{
    twin *w = io->ctx;
    if (w != NULL) {
        free(w->A); free(w->B); free(w->C); free(w->x); free(w);
        io->ctx = NULL;
    }
}
