/* vabh_sections.c -- the sections and the guard (see vabh_sections.h); `vabh export` writes
 * the part between the markers into the exported vabh_controller.c. */
#include <math.h>

#include "vabh_sections.h"

/* vabh export: begin */
void vabh_reset(vabh_state *s)
{
    int k;
    for (k = 0; k < VABH_MAX_SECTIONS; ++k) {
        s->s1[k] = 0;
        s->s2[k] = 0;
    }
}

double vabh_step_with(const vabh_coeffs *c, vabh_state *s, double acceleration)
{
    const vabh_real x = (vabh_real)acceleration;
    vabh_real y = c->d * x;
    int k;
    for (k = 0; k < c->n_sections; ++k) {
        const vabh_real yk = s->s1[k];
        s->s1[k] = c->b1[k] * x - c->a1[k] * yk + s->s2[k];
        s->s2[k] = c->b2[k] * x - c->a2[k] * yk;
        y += yk;
    }
    return -(double)y;
}

void vabh_guard_clear(vabh_guard *g)
{
    /* O(1): an entry of the window is read only once written since (g->n counts them) */
    g->n = 0;
    g->pos = 0;
    g->ss = 0.0;
}

double vabh_step_guarded_with(const vabh_coeffs *c, vabh_guard *g, vabh_state *s,
                              double acceleration)
{
    double y, sq;
    if (!(fabs(acceleration) <= g->acceleration_limit_m_s2)) { /* NaN fails too */
        vabh_reset(s);
        g->input_faults += 1;
        return 0.0;
    }
    if (!g->enabled) {
        return 0.0;
    }
    y = vabh_step_with(c, s, acceleration);
    if (!(fabs(y) <= g->force_limit_n)) {
        if (y != y) {
            y = 0.0;
        } else {
            g->saturated += 1;
            y = y > 0 ? g->force_limit_n : -g->force_limit_n;
        }
    }
    /* the window's sum in the order of vabh_core.control.guard: add the new, drop the oldest */
    sq = acceleration * acceleration;
    /* window: begin */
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
    /* window: end */
    if (g->n == g->window_len
            && sqrt((g->ss > 0.0 ? g->ss : 0.0) / (double)g->n) > g->divergence_rms_m_s2) {
        g->enabled = 0;
        g->diverged = 1;
        return 0.0;
    }
    return y;
}
/* vabh export: end */
