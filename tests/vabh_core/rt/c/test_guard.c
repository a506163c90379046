/* test_guard.c -- the guards' clear is O(1) and changes no verdict.
 *
 * Two guards see the same accelerations and are cleared at the same samples (a swap:
 * enabled again, window emptied, its length sometimes changed). The reference zeroes its
 * whole window at each clear, as the loop did; the tested one has its window filled with
 * a huge value just before each clear, so a stale entry read after the clear would
 * disable it at once. Their forces must agree bit for bit, sample for sample, and the
 * divergence rule must have tripped and the windows wrapped for the run to count. */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "check.h"
#include "coupled.h"
#include "vabh_sections.h"

static vabh_guard ref_g, new_g;
static vabh_coupled_guard ref_c, new_c;
static uint64_t rng = 0x9e3779b97f4a7c15ULL;

static double uniform(void) /* [-1, 1) */
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (double)(rng >> 11) * 0x1.0p-52 - 1.0;
}

/* the acceleration of sample n: a level that changes every 2500 samples, around the bound */
static double acceleration(long n)
{
    static const double level[] = {5.0, 60.0, 20.0, 45.0, 1.0, 80.0};
    return level[(n / 2500) % 6] * uniform();
}

static long next_window(long n) { return 16 + (n * 7919) % 200; }

static void swap_float64(vabh_guard *g, long window_len, int poison)
{
    long k;
    for (k = 0; k < VABH_WINDOW_CAPACITY; ++k) {
        g->window[k] = poison ? 1e300 : 0.0;
    }
    g->window_len = window_len;
    g->enabled = 1;
    g->diverged = 0;
    vabh_guard_clear(g);
}

static void swap_coupled(vabh_coupled_guard *g, long window_len, int poison)
{
    long k;
    for (k = 0; k < VABH_WINDOW_CAPACITY; ++k) {
        g->window[k] = poison ? INT64_MAX / 4 : 0;
    }
    g->window_len = window_len;
    g->enabled = 1;
    g->diverged = 0;
    vabh_coupled_guard_clear(g);
}

static vabh_coeffs one_section(void)
{
    vabh_coeffs c;
    memset(&c, 0, sizeof c);
    c.n_sections = 1;
    c.d = 0.25;
    c.b1[0] = 0.1;
    c.b2[0] = -0.05;
    c.a1[0] = -1.5;
    c.a2[0] = 0.7;
    return c;
}

static void test_float64(long samples, int *trips)
{
    const vabh_coeffs c = one_section();
    vabh_state rs, ns;
    long n;
    memset(&ref_g, 0, sizeof ref_g);
    memset(&new_g, 0, sizeof new_g);
    ref_g.window_len = new_g.window_len = 2000;
    ref_g.force_limit_n = new_g.force_limit_n = 4.0;
    ref_g.acceleration_limit_m_s2 = new_g.acceleration_limit_m_s2 = 70.0;
    ref_g.divergence_rms_m_s2 = new_g.divergence_rms_m_s2 = 30.0;
    vabh_reset(&rs);
    vabh_reset(&ns);
    for (n = 0; n < samples; ++n) {
        const double a = acceleration(n);
        double fr, fn;
        if (n % 997 == 0) { /* a swap: sometimes the same length, sometimes another */
            const long w = n % 3 == 0 ? ref_g.window_len : next_window(n);
            swap_float64(&ref_g, w, 0);
            swap_float64(&new_g, w, 1);
        }
        fr = vabh_step_guarded_with(&c, &ref_g, &rs, a);
        fn = vabh_step_guarded_with(&c, &new_g, &ns, a);
        CHECK(memcmp(&fr, &fn, sizeof fr) == 0);
        CHECK(ref_g.diverged == new_g.diverged && ref_g.enabled == new_g.enabled);
        CHECK(memcmp(&ref_g.ss, &new_g.ss, sizeof ref_g.ss) == 0);
        *trips += ref_g.diverged && n % 997 == 996;
    }
    CHECK(ref_g.input_faults == new_g.input_faults && ref_g.input_faults > 0);
    CHECK(ref_g.saturated == new_g.saturated && ref_g.saturated > 0);
}

static vabh_coupled coupled(int arithmetic)
{
    vabh_coupled c;
    memset(&c, 0, sizeof c);
    c.arithmetic = arithmetic;
    c.n_sections = 0; /* the direct term alone: the guard is what is tested */
    c.fd = 0.05f;
    c.qd = 1 << 29;
    c.out_shift = 31;
    c.from_si = 2147483648.0 / 140.0; /* q31: full scale twice the acceleration limit */
    c.to_si = 8.0 / 2147483648.0;
    c.f_force_limit = 4.0f;
    c.f_acceleration_limit = 70.0f;
    c.f_divergence_rms = 30.0f;
    c.square_scale = (float)(1073741824.0 / (70.0 * 70.0));
    c.q_force_limit = (int32_t)(4.0 / c.to_si);
    c.q_acceleration_limit = (int32_t)(70.0 * c.from_si);
    c.q_divergence_rms = (int32_t)(30.0 * c.from_si);
    return c;
}

static void test_coupled(int arithmetic, long samples, int *trips)
{
    const vabh_coupled c = coupled(arithmetic);
    vabh_coupled_state rs, ns;
    long n;
    memset(&rs, 0, sizeof rs);
    memset(&ns, 0, sizeof ns);
    memset(&ref_c, 0, sizeof ref_c);
    memset(&new_c, 0, sizeof new_c);
    for (n = 0; n < samples; ++n) {
        const double a = acceleration(n);
        double fr, fn;
        if (n % 997 == 0) {
            const long w = n % 3 == 0 && n > 0 ? ref_c.window_len : next_window(n);
            swap_coupled(&ref_c, w, 0);
            swap_coupled(&new_c, w, 1);
        }
        fr = vabh_coupled_step_si(&c, &ref_c, &rs, a);
        fn = vabh_coupled_step_si(&c, &new_c, &ns, a);
        CHECK(memcmp(&fr, &fn, sizeof fr) == 0);
        CHECK(ref_c.diverged == new_c.diverged && ref_c.enabled == new_c.enabled);
        CHECK(ref_c.ss == new_c.ss);
        *trips += ref_c.diverged && n % 997 == 996;
    }
    CHECK(ref_c.input_faults == new_c.input_faults && ref_c.input_faults > 0);
}

int main(void)
{
    const long samples = 200000;
    int t64 = 0, t32 = 0, tq = 0;
    test_float64(samples, &t64);
    test_coupled(VABH_ARITH_FLOAT32, samples, &t32);
    test_coupled(VABH_ARITH_Q31, samples, &tq);
    /* the divergence rule tripped in some configurations and not in others */
    CHECK(t64 > 0 && t64 < samples / 997);
    CHECK(t32 > 0 && t32 < samples / 997);
    CHECK(tq > 0 && tq < samples / 997);
    printf("ok: %ld samples, swaps every 997; diverged configurations: float64 %d, "
           "float32 %d, q31 %d of %ld\n", samples, t64, t32, tq, samples / 997);
    return 0;
}
