/* rt_loop_bench.c -- bench/rt.py's C driver: the hard loop's C measured without Python.
 *
 * Built by bench/rt.py against a folder of the loop's sources (today's, or another
 * revision's, to compare), with bench_data.h (the nominal plant twin, controller,
 * guard and excitation) written by it.
 *
 *   rt_loop_bench ratio N ROUNDS   the loop (vabh_rt_run, plant twin, free pace) against a
 *                                  bare loop of the same guarded step and twin, N samples,
 *                                  interleaved rounds: prints each round's two rates
 *   rt_loop_bench swaps S MS       realtime pace for S seconds, a new configuration
 *                                  published every MS ms: for each swap, the samples of the
 *                                  100 us after it that started more than one period behind
 *                                  the schedule of the sample before it (read times taken
 *                                  by a backend wrapped around the twin)
 */
#define _POSIX_C_SOURCE 200809L
#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "rt_loop.h"
#if __has_include("twin.h")
#include "twin.h"
#endif
#if __has_include("vabh_sections.h")
#include "vabh_sections.h"
#else
#include "vabh_controller.h"
#endif

#include "bench_data.h"

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static vabh_rt_coeffs controller(uint32_t id)
{
    vabh_rt_coeffs c;
    memset(&c, 0, sizeof c);
    c.config_id = id;
    c.apply_from = -1; /* at once */
    c.enabled = 1;
    c.n_sections = BD_N_SECTIONS;
    c.d = bd_d;
    c.b1 = bd_b1;
    c.b2 = bd_b2;
    c.a1 = bd_a1;
    c.a2 = bd_a2;
    c.force_limit_n = BD_FORCE_LIMIT_N;
    c.acceleration_limit_m_s2 = BD_ACCELERATION_LIMIT_M_S2;
    c.divergence_rms_m_s2 = BD_DIVERGENCE_RMS_M_S2;
    c.window_len = BD_WINDOW;
    return c;
}

static vabh_io twin(void)
{
    vabh_io io;
    char err[256];
    if (vabh_twin_io(&io, BD_N_MODES, bd_A, bd_B, bd_C, BD_D, err, sizeof err) != 0) {
        fprintf(stderr, "%s\n", err);
        exit(1);
    }
    return io;
}

static vabh_guard bare_guard; /* 2 MB: not on the stack */

/* The bare loop: the loop's per-sample work and nothing else. */
static double bare(long n_samples, double *checksum)
{
    vabh_io io = twin();
    vabh_coeffs q;
    vabh_state s;
    double t0, sum = 0.0;
    memset(&q, 0, sizeof q);
    q.n_sections = BD_N_SECTIONS;
    q.d = bd_d;
    memcpy(q.b1, bd_b1, sizeof bd_b1);
    memcpy(q.b2, bd_b2, sizeof bd_b2);
    memcpy(q.a1, bd_a1, sizeof bd_a1);
    memcpy(q.a2, bd_a2, sizeof bd_a2);
    vabh_reset(&s);
    memset(&bare_guard, 0, sizeof bare_guard);
    bare_guard.force_limit_n = BD_FORCE_LIMIT_N;
    bare_guard.acceleration_limit_m_s2 = BD_ACCELERATION_LIMIT_M_S2;
    bare_guard.divergence_rms_m_s2 = BD_DIVERGENCE_RMS_M_S2;
    bare_guard.window_len = BD_WINDOW;
    bare_guard.enabled = 1;
    t0 = now_s();
    io.write(io.ctx, 0, bd_exc[0]);
    for (long n = 0; n < n_samples; ++n) {
        double a, u;
        io.read(io.ctx, n, &a);
        u = vabh_step_guarded_with(&q, &bare_guard, &s, a);
        io.write(io.ctx, n + 1, bd_exc[(n + 1) % BD_P] + u);
        sum += u;
    }
    t0 = now_s() - t0;
    *checksum = sum;
    vabh_twin_free(&io);
    return (double)n_samples / t0;
}

/* The loop itself at free pace on the twin, its ring big enough for the run. */
static double loop(long n_samples, double *checksum)
{
    vabh_rt_config cfg = {BD_FS, bd_exc, BD_P, n_samples, VABH_PACE_FREE, n_samples};
    vabh_rt_coeffs c = controller(0);
    vabh_io io = twin();
    char err[256];
    vabh_rt *rt = vabh_rt_create(&cfg, io, &c, err, sizeof err);
    double t0, sum = 0.0;
    long got;
    int64_t *s = malloc(sizeof(int64_t) * (size_t)n_samples);
    double *e = malloc(sizeof(double) * (size_t)n_samples);
    double *a = malloc(sizeof(double) * (size_t)n_samples);
    double *u = malloc(sizeof(double) * (size_t)n_samples);
    if (rt == NULL || !s || !e || !a || !u) {
        fprintf(stderr, "loop: %s\n", rt == NULL ? err : "out of memory");
        exit(1);
    }
    t0 = now_s();
    vabh_rt_run(rt);
    t0 = now_s() - t0;
    got = vabh_rt_drain(rt, n_samples, s, e, a, u);
    for (long k = 0; k < got; ++k) {
        sum += u[k];
    }
    *checksum = got == n_samples ? sum : -1.0;
    vabh_rt_destroy(rt);
    vabh_twin_free(&io);
    free(s); free(e); free(a); free(u);
    return (double)n_samples / t0;
}

static int ratio(long n_samples, int rounds)
{
    for (int r = 0; r < rounds; ++r) {
        double cb, cl;
        const double rb = bare(n_samples, &cb), rl = loop(n_samples, &cl);
        /* the same forces, or the comparison is void */
        printf("round %d bare %.6g loop %.6g same_forces %d\n", r, rb, rl, cb == cl);
    }
    return 0;
}

/* ------------------------------------------------------------- swaps at realtime pace */
typedef struct timed_io {
    vabh_io inner;
    double *t;
    long cap;
} timed_io;

static int timed_read(void *ctx, int64_t n, double *acceleration)
{
    timed_io *w = ctx;
    if (n < w->cap) {
        w->t[n] = now_s();
    }
    return w->inner.read(w->inner.ctx, n, acceleration);
}

static int timed_write(void *ctx, int64_t n, double force)
{
    timed_io *w = ctx;
    return w->inner.write(w->inner.ctx, n, force);
}

static void timed_close(void *ctx) { (void)ctx; }

typedef struct publisher {
    vabh_rt *rt;
    double interval_s;
    atomic_int stop;
    int published;
} publisher;

static void *publish_every(void *arg)
{
    publisher *p = arg;
    const long ns = (long)(p->interval_s * 1e9);
    const struct timespec d = {ns / 1000000000L, ns % 1000000000L};
    while (!atomic_load(&p->stop)) {
        vabh_rt_coeffs c = controller((uint32_t)(1 + p->published));
        nanosleep(&d, NULL);
        /* applied half an interval later: the publisher's wake-up (which may take the
         * loop's core) is not the swap's */
        c.apply_from = vabh_rt_sample(p->rt) + (int64_t)(0.5 * p->interval_s * BD_FS);
        if (vabh_rt_publish(p->rt, &c) == 0) {
            p->published += 1;
        }
    }
    return NULL;
}

static int cmp_double(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* samples of [s, s + w) more than one period behind the schedule of sample s - 1 */
static int late_after(const double *t, long s, long w, double T)
{
    int late = 0;
    for (long n = s; n < s + w; ++n) {
        late += t[n] - t[s - 1] - (double)(n - s + 1) * T > T;
    }
    return late;
}

static int swaps(double seconds, double interval_ms)
{
    const long n = (long)(seconds * BD_FS), w = (long)(100e-6 * BD_FS + 0.5);
    const double T = 1.0 / BD_FS;
    timed_io tio;
    vabh_rt_config cfg = {BD_FS, bd_exc, BD_P, n, VABH_PACE_REALTIME, n};
    vabh_rt_coeffs c = controller(0);
    vabh_io io = {&tio, NULL, timed_read, timed_write, timed_close};
    publisher pub;
    pthread_t th;
    vabh_rt_event ev[64];
    char err[256];
    vabh_rt *rt;
    long n_swaps = 0, late = 0, late_ctrl = 0, worst = 0, k;
    double worst_us = 0.0, *delay_us = calloc((size_t)(seconds * 1e3 / interval_ms) + 64,
                                               sizeof(double));
    tio.inner = twin();
    tio.cap = n;
    tio.t = calloc((size_t)n, sizeof(double));
    rt = vabh_rt_create(&cfg, io, &c, err, sizeof err);
    if (rt == NULL || tio.t == NULL) {
        fprintf(stderr, "swaps: %s\n", rt == NULL ? err : "out of memory");
        return 1;
    }
    pub.rt = rt;
    pub.interval_s = 1e-3 * interval_ms;
    atomic_store(&pub.stop, 0);
    pub.published = 0;
    pthread_create(&th, NULL, publish_every, &pub);
    vabh_rt_run(rt);
    atomic_store(&pub.stop, 1);
    pthread_join(th, NULL);
    while ((k = vabh_rt_events(rt, ev, 64)) > 0) {
        for (long j = 0; j < k; ++j) {
            const long s = (long)ev[j].sample;
            /* a control anchor a quarter interval on (no publish, no swap near it): the
             * machine's own lateness */
            const long ctrl = s + (long)(0.25e-3 * interval_ms * BD_FS);
            int l;
            double d_us;
            if (ev[j].kind != VABH_EVENT_SWAP || s < 1 || ctrl + w >= n) {
                continue;
            }
            l = late_after(tio.t, s, w, T);
            n_swaps += 1;
            late += l;
            worst = l > worst ? l : worst;
            late_ctrl += late_after(tio.t, ctrl, w, T);
            d_us = (tio.t[s] - tio.t[s - 1] - T) * 1e6;
            worst_us = d_us > worst_us ? d_us : worst_us;
            delay_us[n_swaps - 1] = d_us;
        }
    }
    qsort(delay_us, (size_t)n_swaps, sizeof(double), cmp_double);
    printf("swaps %ld published %d window_samples %ld late_after_swaps %ld worst_per_swap %ld "
           "late_at_control_anchors %ld median_swap_delay_us %.2f worst_swap_delay_us %.1f\n",
           n_swaps, pub.published, w, late, worst, late_ctrl,
           n_swaps ? delay_us[n_swaps / 2] : 0.0, worst_us);
    free(delay_us);
    vabh_rt_destroy(rt);
    vabh_twin_free(&tio.inner);
    free(tio.t);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc == 4 && strcmp(argv[1], "ratio") == 0) {
        return ratio(atol(argv[2]), atoi(argv[3]));
    }
    if (argc == 4 && strcmp(argv[1], "swaps") == 0) {
        return swaps(atof(argv[2]), atof(argv[3]));
    }
    fprintf(stderr, "usage: rt_loop_bench ratio N ROUNDS | swaps SECONDS INTERVAL_MS\n");
    return 2;
}
