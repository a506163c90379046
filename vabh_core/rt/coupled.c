/* coupled.c -- the VABH in float32 and q31 for the hard loop (see coupled.h).
 *
 * The arithmetic of vabh_core.control.targets' generated C, written once for any
 * coefficients: the same operations in the same order (build without
 * contraction: -std=c11 keeps -ffp-contract=off), so vabh_core.control.targets.GuardModel
 * is this code's model bit for bit.
 */
#include "coupled.h"

void vabh_coupled_reset(const vabh_coupled *c, vabh_coupled_state *s)
{
    int k;
    (void)c;
    for (k = 0; k < VABH_MAX_SECTIONS; ++k) {
        s->fx1[k] = 0.0f;
        s->fx2[k] = 0.0f;
        s->qx1[k] = 0;
        s->qx2[k] = 0;
    }
    s->saturated = 0;
}

void vabh_coupled_guard_clear(vabh_coupled_guard *g)
{
    /* O(1): an entry of the window is read only once written since (g->n counts them) */
    g->n = 0;
    g->pos = 0;
    g->ss = 0;
}

static float step_f32(const vabh_coupled *c, vabh_coupled_state *s, float u)
{
    float y = c->fd * u;
    int k;
    for (k = 0; k < c->n_sections; ++k) {
        const float x1 = s->fx1[k], x2 = s->fx2[k];
        y += c->f[6][k] * x1 + c->f[7][k] * x2;
        s->fx1[k] = x1 + ((c->f[0][k] * x1 + c->f[1][k] * x2) + c->f[4][k] * u);
        s->fx2[k] = x2 + ((c->f[2][k] * x1 + c->f[3][k] * x2) + c->f[5][k] * u);
    }
    return y;
}

static int32_t sat32(int64_t v, vabh_coupled_state *s)
{
    if (v > INT32_MAX || v < INT32_MIN) {
        s->saturated += 1;
        s->saturated_total += 1;
        return v > INT32_MAX ? INT32_MAX : INT32_MIN;
    }
    return (int32_t)v;
}

static int32_t step_q31(const vabh_coupled *c, vabh_coupled_state *s, int32_t u)
{
    int64_t y = (int64_t)c->qd * u;
    int k;
    for (k = 0; k < c->n_sections; ++k) {
        const int32_t x1 = s->qx1[k], x2 = s->qx2[k];
        const int f = c->shift[k];
        const int64_t half = (int64_t)1 << (f - 1);
        const int64_t a1 = (int64_t)c->q[0][k] * x1 + (int64_t)c->q[1][k] * x2
                           + (int64_t)c->q[4][k] * u;
        const int64_t a2 = (int64_t)c->q[2][k] * x1 + (int64_t)c->q[3][k] * x2
                           + (int64_t)c->q[5][k] * u;
        y += (int64_t)c->q[6][k] * x1 + (int64_t)c->q[7][k] * x2;
        s->qx1[k] = sat32((int64_t)x1 + ((a1 + half) >> f), s);
        s->qx2[k] = sat32((int64_t)x2 + ((a2 + half) >> f), s);
    }
    return sat32((y + ((int64_t)1 << (c->out_shift - 1))) >> c->out_shift, s);
}

/* the window's sum in the order of vabh_core.control.guard: add the new, drop the oldest; 1 when
   the window is full and beyond the threshold */
static int window_add(vabh_coupled_guard *g, int64_t sq, int64_t threshold)
{
    g->ss += sq;
    g->n += 1;
    if (g->n > g->window_len) {
        g->ss -= g->window[g->pos];
        g->n = g->window_len;
    }
    g->window[g->pos] = sq;
    if (++g->pos == g->window_len) {
        g->pos = 0;
    }
    return g->n == g->window_len && g->ss > (int64_t)g->n * threshold;
}

static float guarded_f32(const vabh_coupled *c, vabh_coupled_guard *g, vabh_coupled_state *s,
                         float u)
{
    const float fl = c->f_force_limit, al = c->f_acceleration_limit, dr = c->f_divergence_rms;
    float y;
    if (!(u <= al && u >= -al)) { /* NaN fails too */
        vabh_coupled_reset(c, s);
        g->input_faults += 1;
        return 0.0f;
    }
    if (!g->enabled) {
        return 0.0f;
    }
    y = step_f32(c, s, u);
    if (!(y <= fl && y >= -fl)) {
        if (y != y) {
            y = 0.0f;
        } else {
            g->saturated += 1;
            y = y > 0 ? fl : -fl;
        }
    }
    if (window_add(g, (int32_t)(u * u * c->square_scale),
                   dr < al ? (int32_t)(dr * dr * c->square_scale)
                           : (int64_t)1 << (VABH_SQUARE_BITS + 1))) {
        g->enabled = 0;
        g->diverged = 1;
        return 0.0f;
    }
    return y;
}

static int32_t guarded_q31(const vabh_coupled *c, vabh_coupled_guard *g, vabh_coupled_state *s,
                           int32_t u)
{
    const int32_t fl = c->q_force_limit, al = c->q_acceleration_limit;
    const int32_t dr = c->q_divergence_rms >> VABH_Q31_SQUARE_SHIFT;
    const int32_t us = u >> VABH_Q31_SQUARE_SHIFT;
    int32_t y;
    if (!(u <= al && u >= -al)) {
        vabh_coupled_reset(c, s);
        g->input_faults += 1;
        return 0;
    }
    if (!g->enabled) {
        return 0;
    }
    y = step_q31(c, s, u);
    if (!(y <= fl && y >= -fl)) {
        g->saturated += 1;
        y = y > 0 ? fl : -fl;
    }
    if (window_add(g, (int64_t)us * us, (int64_t)dr * dr)) {
        g->enabled = 0;
        g->diverged = 1;
        return 0;
    }
    return y;
}

/* VABH_FROM_SI of the q31 export: rounded half away from zero, saturated, NaN -> INT32_MIN */
static int32_t q31_from_si(double x, double k)
{
    const double v = x * k;
    if (x != x) {
        return INT32_MIN;
    }
    if (v >= 2147483647.0) {
        return INT32_MAX;
    }
    if (v <= -2147483647.0) {
        return -INT32_MAX;
    }
    return (int32_t)(v >= 0 ? v + 0.5 : v - 0.5);
}

double vabh_coupled_step_si(const vabh_coupled *c, vabh_coupled_guard *g,
                            vabh_coupled_state *s, double acceleration)
{
    if (c->arithmetic == VABH_ARITH_Q31) {
        const int32_t y = guarded_q31(c, g, s, q31_from_si(acceleration, c->from_si));
        return (double)y * c->to_si;
    }
    return (double)guarded_f32(c, g, s, (float)acceleration);
}
