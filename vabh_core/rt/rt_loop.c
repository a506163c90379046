/* rt_loop.c -- the hard loop (see rt_loop.h). C11: <stdatomic.h>, POSIX clocks.
 * Its hand-offs are the primitives triple_buffer.h and spsc_ring.h. */
#define _POSIX_C_SOURCE 200809L
#include "rt_loop.h"

#include <math.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "coupled.h"
#include "spsc_ring.h"
#include "triple_buffer.h"
#include "vabh_sections.h"

#define EVENT_CAPACITY 256 /* a power of two, as every ring's */

/* one sample out through the ring */
typedef struct sample_entry {
    int64_t sample;
    double excitation, acceleration, force;
} sample_entry;

/* The statistics as the loop keeps them: every field atomic, written by the loop alone
 * (a relaxed load and store, no read-modify-write), read field by field by anyone
 * (vabh_rt_get_stats: each figure whole). */
typedef struct loop_stats {
    _Atomic int64_t samples, late, ring_drops, ring_waits, swaps;
    _Atomic int64_t input_faults, saturated, state_saturated;
    _Atomic int diverged;
    _Atomic int64_t late_hist[VABH_LATE_BINS], late_overflow;
    _Atomic double late_min_us, late_max_us, late_sum_us;
    _Atomic int64_t compute_hist[VABH_COMPUTE_BINS], compute_overflow;
    _Atomic double compute_max_ns, wall_s;
} loop_stats;

static void inc(_Atomic int64_t *x)
{
    atomic_store_explicit(x, atomic_load_explicit(x, memory_order_relaxed) + 1,
                          memory_order_relaxed);
}

static void put(_Atomic int64_t *x, int64_t v) { atomic_store_explicit(x, v, memory_order_relaxed); }
static void put_d(_Atomic double *x, double v) { atomic_store_explicit(x, v, memory_order_relaxed); }
static int64_t get(_Atomic int64_t *x) { return atomic_load_explicit(x, memory_order_relaxed); }
static double get_d(_Atomic double *x) { return atomic_load_explicit(x, memory_order_relaxed); }

typedef struct slot {
    vabh_coeffs q;
    uint32_t config_id;
    int64_t apply_from;
    int enabled;
    double force_limit_n, acceleration_limit_m_s2, divergence_rms_m_s2;
    long window_len;
    int arithmetic;  /* VABH_ARITH_FLOAT64: q; else c */
    vabh_coupled c;
} slot;

struct vabh_rt {
    vabh_rt_config cfg;
    vabh_io io;
    double *excitation;
    /* out of the loop, to the consumer: samples (sample_entry) and events (vabh_rt_event) */
    vabh_ring samples, events;
    /* controllers: a triple buffer; the newest taken is staged (the loop's slot of the
     * buffer, not copied) until it applies, then copied to the loop's own active one */
    slot slots[3];
    vabh_triple tb;
    const slot *staged;
    slot active;
    int have_staged;
    vabh_state state;
    vabh_guard guard;
    vabh_coupled_state cstate;  /* float32 / q31: their state and guard */
    vabh_coupled_guard cguard;
    /* control */
    _Atomic int stop, paused, finished;
    _Atomic int64_t hold, sample, end;
    /* statistics: written by the loop only, read by anyone */
    loop_stats st;
};

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* Sections and guard of a configuration into a slot (b1..a2 are n-long arrays). */
static void set_slot(slot *s, int n, double d, const double *b1, const double *b2,
                     const double *a1, const double *a2, const slot *meta)
{
    int k;
    s->q.n_sections = n;
    s->q.d = d;
    for (k = 0; k < n; ++k) {
        s->q.b1[k] = b1[k];
        s->q.b2[k] = b2[k];
        s->q.a1[k] = a1[k];
        s->q.a2[k] = a2[k];
    }
    s->config_id = meta->config_id;
    s->apply_from = meta->apply_from;
    s->enabled = meta->enabled;
    s->force_limit_n = meta->force_limit_n;
    s->acceleration_limit_m_s2 = meta->acceleration_limit_m_s2;
    s->divergence_rms_m_s2 = meta->divergence_rms_m_s2;
    s->window_len = meta->window_len;
    s->arithmetic = meta->arithmetic;
}

static int fill_slot(slot *s, const vabh_rt_coeffs *c)
{
    slot meta;
    if (c->n_sections < 0 || c->n_sections > VABH_MAX_SECTIONS || c->window_len < 1
            || c->window_len > VABH_WINDOW_CAPACITY) {
        return -1;
    }
    meta.config_id = c->config_id;
    meta.apply_from = c->apply_from;
    meta.enabled = c->enabled;
    meta.force_limit_n = c->force_limit_n;
    meta.acceleration_limit_m_s2 = c->acceleration_limit_m_s2;
    meta.divergence_rms_m_s2 = c->divergence_rms_m_s2;
    meta.window_len = c->window_len;
    meta.arithmetic = VABH_ARITH_FLOAT64;
    if (c->coupled != NULL) { /* the coupled form: copied whole, the direct form left empty */
        const int a = c->coupled->arithmetic, n = c->coupled->n_sections;
        if ((a != VABH_ARITH_FLOAT32 && a != VABH_ARITH_Q31) || n < 0 || n > VABH_MAX_SECTIONS) {
            return -1;
        }
        meta.arithmetic = a;
        set_slot(s, 0, 0.0, NULL, NULL, NULL, NULL, &meta);
        s->c = *c->coupled;
        return 0;
    }
    set_slot(s, c->n_sections, c->d, c->b1, c->b2, c->a1, c->a2, &meta);
    return 0;
}

static void copy_slot(slot *dst, const slot *src)
{
    set_slot(dst, src->q.n_sections, src->q.d, src->q.b1, src->q.b2, src->q.a1, src->q.a2, src);
    if (src->arithmetic != VABH_ARITH_FLOAT64) {
        dst->c = src->c;
    }
}

/* The same coupled controller (its guard's limits aside): a republish of limits only. */
static int same_coupled(const vabh_coupled *a, const vabh_coupled *b)
{
    return a->arithmetic == b->arithmetic && a->n_sections == b->n_sections
           && memcmp(a->f, b->f, sizeof a->f) == 0 && memcmp(&a->fd, &b->fd, sizeof a->fd) == 0
           && memcmp(a->q, b->q, sizeof a->q) == 0
           && memcmp(a->shift, b->shift, sizeof a->shift) == 0 && a->qd == b->qd
           && a->out_shift == b->out_shift && memcmp(&a->from_si, &b->from_si, sizeof(double)) == 0
           && memcmp(&a->to_si, &b->to_si, sizeof(double)) == 0;
}

static void push_event(vabh_rt *rt, int kind, uint32_t id, int64_t n)
{
    vabh_rt_event *e = vabh_ring_claim(&rt->events);
    if (e == NULL) {
        return; /* the consumer is far behind: the statistics still count it */
    }
    *e = (vabh_rt_event){kind, id, n};
    vabh_ring_commit(&rt->events);
}

/* activate() for a controller in float32 / q31: its own state and guard (the limits are
 * the controller's, in its samples). */
static void activate_coupled(vabh_rt *rt, int64_t n, int limits_only)
{
    slot *a = &rt->active;
    if (limits_only) {
        if (a->window_len != rt->cguard.window_len) {
            rt->cguard.window_len = a->window_len;
            vabh_coupled_guard_clear(&rt->cguard);
        }
        return;
    }
    vabh_coupled_reset(&a->c, &rt->cstate);
    rt->cguard.window_len = a->window_len;
    rt->cguard.enabled = a->enabled;
    rt->cguard.diverged = 0;
    vabh_coupled_guard_clear(&rt->cguard);
    inc(&rt->st.swaps);
    push_event(rt, VABH_EVENT_SWAP, a->config_id, n);
}

/* The active controller becomes the staged one: zero state, its guard, an empty window.
 * The same configuration again (same config_id) changes only the guard's limits. */
static void activate(vabh_rt *rt, int64_t n)
{
    slot *a = &rt->active;
    const slot *s = rt->staged;
    int limits_only = n > 0 && s->config_id == a->config_id && s->arithmetic == a->arithmetic
                      && (a->arithmetic == VABH_ARITH_FLOAT64 || same_coupled(&s->c, &a->c));
    copy_slot(a, s);
    rt->have_staged = 0;
    if (a->arithmetic != VABH_ARITH_FLOAT64) {
        activate_coupled(rt, n, limits_only);
        return;
    }
    rt->guard.force_limit_n = a->force_limit_n;
    rt->guard.acceleration_limit_m_s2 = a->acceleration_limit_m_s2;
    rt->guard.divergence_rms_m_s2 = a->divergence_rms_m_s2;
    if (limits_only) {
        if (a->window_len != rt->guard.window_len) {
            rt->guard.window_len = a->window_len;
            vabh_guard_clear(&rt->guard);
        }
        return;
    }
    vabh_reset(&rt->state);
    rt->guard.window_len = a->window_len;
    rt->guard.enabled = a->enabled;
    rt->guard.diverged = 0;
    vabh_guard_clear(&rt->guard);
    inc(&rt->st.swaps);
    push_event(rt, VABH_EVENT_SWAP, a->config_id, n);
}

vabh_rt *vabh_rt_create(const vabh_rt_config *cfg, vabh_io io, const vabh_rt_coeffs *first,
                        char *err, size_t err_len)
{
    vabh_rt *rt;
    slot *first_slot;
    if (cfg->sample_rate_hz <= 0 || cfg->excitation_len < 1 || cfg->ring_capacity < 1) {
        snprintf(err, err_len, "bad loop configuration (sample rate, excitation or ring size)");
        return NULL;
    }
    rt = calloc(1, sizeof *rt);
    if (rt == NULL) {
        snprintf(err, err_len, "out of memory for the loop");
        return NULL;
    }
    rt->cfg = *cfg;
    rt->io = io;
    rt->excitation = malloc(sizeof(double) * (size_t)cfg->excitation_len);
    /* the rings zeroed: every page the loop will touch touched here, none faulted in there */
    if (!rt->excitation
            || vabh_ring_init(&rt->samples, sizeof(sample_entry), cfg->ring_capacity) != 0
            || vabh_ring_init(&rt->events, sizeof(vabh_rt_event), EVENT_CAPACITY) != 0) {
        snprintf(err, err_len, "out of memory for a ring of %ld samples", cfg->ring_capacity);
        vabh_rt_destroy(rt);
        return NULL;
    }
    memcpy(rt->excitation, cfg->excitation, sizeof(double) * (size_t)cfg->excitation_len);
    rt->cfg.excitation = rt->excitation;
    vabh_triple_init(&rt->tb);
    first_slot = &rt->slots[vabh_triple_front(&rt->tb)];
    rt->staged = first_slot;
    if (fill_slot(first_slot, first) != 0) {
        snprintf(err, err_len, "the first controller has %d sections (at most %d) or a window of "
                 "%ld samples (at most %d)", first->n_sections, VABH_MAX_SECTIONS,
                 first->window_len, VABH_WINDOW_CAPACITY);
        vabh_rt_destroy(rt);
        return NULL;
    }
    rt->have_staged = 1; /* the first controller applies from sample 0 */
    vabh_guard_clear(&rt->guard); /* its limits are the first controller's, at sample 0 */
    vabh_coupled_guard_clear(&rt->cguard);
    /* the windows touched here, never faulted in by the loop; a clear there is O(1) */
    memset(rt->guard.window, 0, sizeof rt->guard.window);
    memset(rt->cguard.window, 0, sizeof rt->cguard.window);
    vabh_coupled_reset(NULL, &rt->cstate);
    if (io.open != NULL && io.open(io.ctx, err, err_len) != 0) {
        rt->io.close = NULL; /* never opened */
        vabh_rt_destroy(rt);
        return NULL;
    }
    put_d(&rt->st.late_min_us, INFINITY);
    atomic_store(&rt->end, cfg->end_sample);
    return rt;
}

void vabh_rt_destroy(vabh_rt *rt)
{
    if (rt == NULL) {
        return;
    }
    if (rt->io.close != NULL) {
        rt->io.close(rt->io.ctx);
    }
    free(rt->excitation);
    vabh_ring_free(&rt->samples);
    vabh_ring_free(&rt->events);
    free(rt);
}

int vabh_rt_publish(vabh_rt *rt, const vabh_rt_coeffs *c)
{
    if (fill_slot(&rt->slots[vabh_triple_back(&rt->tb)], c) != 0) {
        return -1;
    }
    vabh_triple_publish(&rt->tb);
    return 0;
}

void vabh_rt_stop(vabh_rt *rt) { atomic_store(&rt->stop, 1); }
void vabh_rt_pause(vabh_rt *rt, int paused) { atomic_store(&rt->paused, paused); }
void vabh_rt_hold(vabh_rt *rt, int64_t sample) { atomic_store(&rt->hold, sample); }
void vabh_rt_end(vabh_rt *rt, int64_t sample) { atomic_store(&rt->end, sample); }
int64_t vabh_rt_sample(vabh_rt *rt) { return atomic_load(&rt->sample); }
int vabh_rt_finished(vabh_rt *rt) { return atomic_load(&rt->finished); }

static void pause_briefly(void)
{
    struct timespec d = {0, 50000}; /* 50 us: a waiting loop gives its core away */
    nanosleep(&d, NULL);
}

/* Take a controller the writer published (wait-free: one exchange, no copy). */
static void take_published(vabh_rt *rt)
{
    if (vabh_triple_take(&rt->tb)) {
        rt->staged = &rt->slots[vabh_triple_front(&rt->tb)];
        rt->have_staged = 1;
    }
}

static void record_lateness(loop_stats *st, double late_us)
{
    long bin = (long)late_us;
    if (bin < VABH_LATE_BINS) {
        inc(&st->late_hist[bin]);
    } else {
        inc(&st->late_overflow);
    }
    if (late_us < get_d(&st->late_min_us)) {
        put_d(&st->late_min_us, late_us);
    }
    if (late_us > get_d(&st->late_max_us)) {
        put_d(&st->late_max_us, late_us);
    }
    put_d(&st->late_sum_us, get_d(&st->late_sum_us) + late_us);
}

int64_t vabh_rt_run(vabh_rt *rt)
{
    const double T = 1.0 / rt->cfg.sample_rate_hz;
    const long P = rt->cfg.excitation_len;
    const int realtime = rt->cfg.pace == VABH_PACE_REALTIME;
    int64_t n = atomic_load(&rt->sample);
    long p = (long)(n % P); /* n's place in the excitation's period: no division a sample */
    double f_next, t0 = 0.0, deadline = 0.0, start = now_s();
    int first = 1;
    /* the force held from sample n on: e_n plus the force computed at n - 1 (none yet) */
    if (n == 0 && rt->io.write(rt->io.ctx, 0, rt->excitation[0]) != 0) {
        push_event(rt, VABH_EVENT_IO_ERROR, 0, 0);
        atomic_store(&rt->finished, 1);
        return 0;
    }
    while (!atomic_load_explicit(&rt->stop, memory_order_relaxed)) {
        double a, u, t_c0 = 0.0, dt_ns;
        sample_entry *out;
        int64_t hold;
        /* the clock costs ~70 ns a read here: free pace times one sample in 64 */
        const int timed = realtime || (n & 63) == 0;
        int64_t end = atomic_load_explicit(&rt->end, memory_order_relaxed);
        if (end > 0 && n >= end) {
            push_event(rt, VABH_EVENT_END, rt->active.config_id, n);
            break;
        }
        hold = atomic_load_explicit(&rt->hold, memory_order_acquire);
        if (atomic_load_explicit(&rt->paused, memory_order_relaxed)
                || (hold > 0 && n >= hold)) {
            take_published(rt); /* a set made during the hold applies from the hold */
            pause_briefly();
            first = 1; /* paced again from here: a pause is not lateness */
            continue;
        }
        if (realtime) {
            double t = now_s(), late;
            if (first) {
                t0 = t;
                deadline = t;
                first = 0;
            }
            while ((t = now_s()) < deadline) {
                /* busy: a sleep's wake-up takes longer than a period on these machines */
            }
            t_c0 = t;
            late = (t - deadline) * 1e6;
            record_lateness(&rt->st, late);
            if (late > T * 1e6) {
                inc(&rt->st.late);
                deadline = t; /* counted, never made up in a burst: the schedule moves on */
            }
            deadline += T;
        } else if (first) {
            t0 = now_s();
            first = 0;
        }
        if (timed && !realtime) {
            t_c0 = now_s();
        }
        take_published(rt);
        if (rt->have_staged && (rt->staged->apply_from <= n || n == 0)) {
            activate(rt, n);
        }
        if (rt->io.read(rt->io.ctx, n, &a) != 0) {
            push_event(rt, VABH_EVENT_IO_ERROR, rt->active.config_id, n);
            break;
        }
        if (rt->active.arithmetic == VABH_ARITH_FLOAT64) {
            int was_enabled = rt->guard.enabled;
            u = vabh_step_guarded_with(&rt->active.q, &rt->guard, &rt->state, a);
            if (was_enabled && rt->guard.diverged) {
                push_event(rt, VABH_EVENT_DIVERGED, rt->active.config_id, n);
            }
        } else {
            int was_enabled = rt->cguard.enabled;
            u = vabh_coupled_step_si(&rt->active.c, &rt->cguard, &rt->cstate, a);
            if (was_enabled && rt->cguard.diverged) {
                push_event(rt, VABH_EVENT_DIVERGED, rt->active.config_id, n);
            }
        }
        const long p_next = p + 1 == P ? 0 : p + 1;
        f_next = rt->excitation[p_next] + u;
        if (rt->io.write(rt->io.ctx, n + 1, f_next) != 0) {
            push_event(rt, VABH_EVENT_IO_ERROR, rt->active.config_id, n);
            break;
        }
        if (timed) {
            dt_ns = (now_s() - t_c0) * 1e9;
            if ((long)(dt_ns / 10.0) < VABH_COMPUTE_BINS) {
                inc(&rt->st.compute_hist[(long)(dt_ns / 10.0)]);
            } else {
                inc(&rt->st.compute_overflow);
            }
            if (dt_ns > get_d(&rt->st.compute_max_ns)) {
                put_d(&rt->st.compute_max_ns, dt_ns);
            }
        }
        /* out through the ring: free pace waits for room, realtime drops and counts */
        while ((out = vabh_ring_claim(&rt->samples)) == NULL) {
            if (realtime || atomic_load_explicit(&rt->stop, memory_order_relaxed)) {
                break;
            }
            inc(&rt->st.ring_waits);
            pause_briefly();
        }
        if (out != NULL) {
            *out = (sample_entry){n, rt->excitation[p], a, u};
            vabh_ring_commit(&rt->samples);
        } else if (realtime) {
            inc(&rt->st.ring_drops);
        } else {
            break; /* stopped while waiting for room: this sample is not delivered, nor counted */
        }
        n += 1;
        p = p_next;
        atomic_store_explicit(&rt->sample, n, memory_order_release);
        put(&rt->st.samples, n);
        /* the guards' counts (one of them counts: the arithmetic is the loop's) */
        put(&rt->st.input_faults, rt->guard.input_faults + rt->cguard.input_faults);
        put(&rt->st.saturated, rt->guard.saturated + rt->cguard.saturated);
        put(&rt->st.state_saturated, rt->cstate.saturated_total);
        atomic_store_explicit(&rt->st.diverged, rt->active.arithmetic == VABH_ARITH_FLOAT64
                              ? rt->guard.diverged : rt->cguard.diverged, memory_order_relaxed);
        if ((n & 1023) == 0) {
            put_d(&rt->st.wall_s, now_s() - start);
        }
    }
    (void)t0;
    put_d(&rt->st.wall_s, now_s() - start);
    atomic_store(&rt->finished, 1);
    return n;
}

long vabh_rt_drain(vabh_rt *rt, long max, int64_t *sample, double *excitation,
                   double *acceleration, double *force)
{
    const long ready = vabh_ring_count(&rt->samples);
    long k, n = ready < max ? ready : max;
    for (k = 0; k < n; ++k) {
        const sample_entry *e = vabh_ring_at(&rt->samples, k);
        sample[k] = e->sample;
        excitation[k] = e->excitation;
        acceleration[k] = e->acceleration;
        force[k] = e->force;
    }
    vabh_ring_release(&rt->samples, n);
    return n;
}

int vabh_rt_events(vabh_rt *rt, vabh_rt_event *out, int max)
{
    const long ready = vabh_ring_count(&rt->events);
    int k, n = ready < max ? (int)ready : max;
    for (k = 0; k < n; ++k) {
        out[k] = *(const vabh_rt_event *)vabh_ring_at(&rt->events, k);
    }
    vabh_ring_release(&rt->events, n);
    return n;
}

void vabh_rt_get_stats(vabh_rt *rt, vabh_rt_stats *out)
{
    loop_stats *st = &rt->st;
    int k;
    out->samples = get(&st->samples);
    out->late = get(&st->late);
    out->ring_drops = get(&st->ring_drops);
    out->ring_waits = get(&st->ring_waits);
    out->swaps = get(&st->swaps);
    out->input_faults = get(&st->input_faults);
    out->saturated = get(&st->saturated);
    out->state_saturated = get(&st->state_saturated);
    out->diverged = atomic_load_explicit(&st->diverged, memory_order_relaxed);
    for (k = 0; k < VABH_LATE_BINS; ++k) {
        out->late_hist[k] = get(&st->late_hist[k]);
    }
    out->late_overflow = get(&st->late_overflow);
    out->late_min_us = get_d(&st->late_min_us);
    out->late_max_us = get_d(&st->late_max_us);
    out->late_sum_us = get_d(&st->late_sum_us);
    for (k = 0; k < VABH_COMPUTE_BINS; ++k) {
        out->compute_hist[k] = get(&st->compute_hist[k]);
    }
    out->compute_overflow = get(&st->compute_overflow);
    out->compute_max_ns = get_d(&st->compute_max_ns);
    out->wall_s = get_d(&st->wall_s);
}
