/* test_loop.c -- rt_loop.h, the loop on a backend of this test's: a pure gain plant,
 * a_n = g f_n, under a direct term alone (u_n = -d a_n, clipped at the force limit). It
 * writes f_{n+1} = e_{n+1} + u_n (one sample of delay); the ring holds (n, e_n, a_n, u_n)
 * in order; a controller published while the loop holds applies from its sample (a swap
 * event there), one with the same id changes only the limits (no swap); the end is an
 * event. Every figure is checked against the rule computed here. */
#define _POSIX_C_SOURCE 200809L
#include <pthread.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

#include "check.h"
#include "coupled.h"
#include "rt_loop.h"

#define END 3000
#define P 7

static double g = 0.8, f_now = 0.0, written[END + 2];

static int rd(void *c, int64_t n, double *a) { (void)c; (void)n; *a = g * f_now; return 0; }
static int wr(void *c, int64_t n, double f)
{
    (void)c;
    f_now = f;
    if (n <= END + 1) {
        written[n] = f;
    }
    return 0;
}
static void cl(void *c) { (void)c; }

static vabh_rt_coeffs controller(uint32_t id, double d, double force_limit, int64_t from)
{
    vabh_rt_coeffs c;
    memset(&c, 0, sizeof c);
    c.config_id = id;
    c.apply_from = from;
    c.enabled = 1;
    c.n_sections = 0;
    c.d = d;
    c.force_limit_n = force_limit;
    c.acceleration_limit_m_s2 = 1e9;
    c.divergence_rms_m_s2 = 1e9;
    c.window_len = 100;
    return c;
}

static void *run(void *rt) { vabh_rt_run(rt); return NULL; }

/* the statistics read while the loop runs: the samples counted never go back, nor pass
 * the loop's own count */
static void wait_for(vabh_rt *rt, int64_t sample)
{
    static vabh_rt_stats st;
    const struct timespec d = {0, 1000000};
    int64_t seen = 0;
    while (vabh_rt_sample(rt) < sample && !vabh_rt_finished(rt)) {
        vabh_rt_get_stats(rt, &st);
        CHECK(st.samples >= seen && st.samples <= vabh_rt_sample(rt));
        seen = st.samples;
        nanosleep(&d, NULL);
    }
}

static int64_t s[END], dummy;
static double e[END], a[END], u[END];

int main(void)
{
    double exc[P];
    vabh_io io = {NULL, NULL, rd, wr, cl};
    vabh_rt_config cfg = {1000.0, exc, P, 5000, VABH_PACE_FREE, END};
    vabh_rt_coeffs c0 = controller(0, 0.5, 1e9, 0), c1 = controller(1, 0.25, 1e9, 1000);
    vabh_rt_coeffs c1_clipped = controller(1, 0.25, 0.05, 2000);
    vabh_rt_event ev[8];
    char err[256];
    pthread_t t;
    vabh_rt *rt;
    long got;
    for (int k = 0; k < P; ++k) {
        exc[k] = 0.1 * (k + 1) - 0.35;
    }
    rt = vabh_rt_create(&cfg, io, &c0, err, sizeof err);
    CHECK(rt != NULL);
    vabh_rt_hold(rt, 500);
    CHECK(pthread_create(&t, NULL, run, rt) == 0);
    wait_for(rt, 500);
    CHECK(vabh_rt_sample(rt) == 500);
    CHECK(vabh_rt_publish(rt, &c1) == 0); /* applies from 1000 */
    vabh_rt_hold(rt, 1500);
    wait_for(rt, 1500);
    CHECK(vabh_rt_publish(rt, &c1_clipped) == 0); /* the same id: limits only, from 2000 */
    vabh_rt_hold(rt, 0);
    CHECK(pthread_join(t, NULL) == 0);
    CHECK(vabh_rt_finished(rt) && vabh_rt_sample(rt) == END);
    got = vabh_rt_drain(rt, END, s, e, a, u);
    CHECK(got == END && vabh_rt_drain(rt, 1, &dummy, e, a, u) == 0);
    CHECK(written[0] == exc[0]);
    for (long n = 0; n < END; ++n) {
        const double d = n < 1000 ? 0.5 : 0.25, lim = n < 2000 ? 1e9 : 0.05;
        double want = -d * a[n];
        want = want > lim ? lim : want < -lim ? -lim : want;
        CHECK(s[n] == n && e[n] == exc[n % P]);
        CHECK(a[n] == g * written[n]); /* the force held from n on */
        CHECK(u[n] == want);
        CHECK(written[n + 1] == exc[(n + 1) % P] + u[n]);
    }
    CHECK(vabh_rt_events(rt, ev, 8) == 3);
    CHECK(ev[0].kind == VABH_EVENT_SWAP && ev[0].config_id == 0 && ev[0].sample == 0);
    CHECK(ev[1].kind == VABH_EVENT_SWAP && ev[1].config_id == 1 && ev[1].sample == 1000);
    CHECK(ev[2].kind == VABH_EVENT_END && ev[2].config_id == 1 && ev[2].sample == END);
    CHECK(vabh_rt_events(rt, ev, 8) == 0);
    {
        static vabh_rt_stats st;
        vabh_rt_get_stats(rt, &st);
        CHECK(st.samples == END && st.swaps == 2 && st.ring_drops == 0 && st.saturated > 0);
    }
    vabh_rt_destroy(rt);
    printf("ok: %d samples, two swaps and a change of limits where published\n", END);
    return 0;
}
