/* rt_loop.h -- the VABH per sample at one sample of delay, in C (vabh's hard loop).
 *
 * One loop thread owns the timing and never calls Python, DDS, a lock or the
 * allocator. Per sample n it reads the acceleration a_n from its I/O backend,
 * computes the control force u_n = vabh_step_guarded_with(...) (the code that
 * `vabh export --format c` generates; or, asked for, vabh_coupled_step_si: the
 * arithmetic of `vabh export --target`, float32 or q31), and writes f_{n+1} = e_{n+1} + u_n, which
 * the backend holds from sample n + 1 on: one sample of delay. e is the
 * excitation, one precomputed period repeated.
 *
 * Hand-offs: a new controller arrives through a triple buffer (triple_buffer.h: the
 * writer never waits, the loop never waits) and applies from a given sample with a
 * zero state; samples (e_n, a_n, u_n) and events leave through preallocated
 * single-producer, single-consumer rings (spsc_ring.h). Everything is allocated by
 * vabh_rt_create; nothing the loop does at a swap grows with the divergence window.
 */
#ifndef VABH_RT_LOOP_H
#define VABH_RT_LOOP_H

#include <stddef.h>
#include <stdint.h>

#include "vabh_io.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The loop's I/O (vabh_io.h): a user's DAQ, or the built-in plant twin (twin.h). */

enum { VABH_PACE_FREE = 0, VABH_PACE_REALTIME = 1 };
enum { VABH_EVENT_SWAP = 1, VABH_EVENT_DIVERGED = 2, VABH_EVENT_IO_ERROR = 3,
       VABH_EVENT_END = 4 };

#define VABH_LATE_BINS 1000  /* lateness histogram: 1 us bins, then overflow */
#define VABH_COMPUTE_BINS 2000  /* compute time histogram: 10 ns bins, then overflow */

typedef struct vabh_rt_config vabh_rt_config;
struct vabh_rt_config {
    double sample_rate_hz;
    const double *excitation;  /* one period, copied */
    long excitation_len;
    long ring_capacity;        /* samples; rounded up to a power of two */
    int pace;                  /* VABH_PACE_FREE or VABH_PACE_REALTIME */
    int64_t end_sample;        /* stop before this sample (0: never) */
};

/* One controller configuration (the guard's limits travel with it; published again with
 * the same config_id, only the limits change: the filter keeps its state). */
typedef struct vabh_coupled vabh_coupled; /* coupled.h */
typedef struct vabh_rt_coeffs vabh_rt_coeffs;
struct vabh_rt_coeffs {
    uint32_t config_id;
    int64_t apply_from;        /* first sample it applies to (earlier: at once) */
    int enabled;
    int n_sections;
    double d;
    const double *b1, *b2, *a1, *a2;
    double force_limit_n, acceleration_limit_m_s2, divergence_rms_m_s2;
    long window_len;
    /* NULL: the direct form above in float64 (the export's vabh_step_guarded_with);
     * else the controller in a microcontroller's arithmetic (coupled.h), with its guard's
     * limits in its samples (n_sections, d, b1..a2 and the SI limits are then unused) */
    const vabh_coupled *coupled;
};

typedef struct vabh_rt_event vabh_rt_event;
struct vabh_rt_event {
    int kind;
    uint32_t config_id;
    int64_t sample;
};

typedef struct vabh_rt_stats vabh_rt_stats;
struct vabh_rt_stats {
    int64_t samples;           /* samples done */
    int64_t late;              /* samples that started more than one period late */
    int64_t ring_drops;        /* samples the full ring could not take (realtime pace) */
    int64_t ring_waits;        /* times the loop waited for the ring (free pace) */
    int64_t swaps;
    int64_t input_faults, saturated;
    int64_t state_saturated;   /* q31: states or force saturated at full scale, never wrapped */
    int diverged;
    int64_t late_hist[VABH_LATE_BINS];     /* lateness in whole us */
    int64_t late_overflow;
    double late_min_us, late_max_us, late_sum_us;
    int64_t compute_hist[VABH_COMPUTE_BINS];  /* compute time per sample, 10 ns bins */
    int64_t compute_overflow;
    double compute_max_ns;
    double wall_s;             /* from the first sample to the last */
};

typedef struct vabh_rt vabh_rt;

/* Allocate the loop; NULL and a reason in err if the config or the backend cannot open. */
vabh_rt *vabh_rt_create(const vabh_rt_config *cfg, vabh_io io, const vabh_rt_coeffs *first,
                        char *err, size_t err_len);
void vabh_rt_destroy(vabh_rt *rt);

/* Run the loop on the calling thread until stopped or end_sample; returns samples done. */
int64_t vabh_rt_run(vabh_rt *rt);

/* From any other thread (wait-free for the loop): */
int vabh_rt_publish(vabh_rt *rt, const vabh_rt_coeffs *c);  /* -1 if too many sections */
void vabh_rt_stop(vabh_rt *rt);
void vabh_rt_pause(vabh_rt *rt, int paused);
void vabh_rt_hold(vabh_rt *rt, int64_t sample);  /* free pace: wait before it (0: none) */
void vabh_rt_end(vabh_rt *rt, int64_t sample);   /* stop before it (0: never) */
int64_t vabh_rt_sample(vabh_rt *rt);        /* the next sample the loop computes */
int vabh_rt_finished(vabh_rt *rt);

/* The consumer side of the ring: up to max samples into the arrays; returns the count. */
long vabh_rt_drain(vabh_rt *rt, long max, int64_t *sample, double *excitation,
                   double *acceleration, double *force);
/* Swap and fault events, oldest first; returns the count. */
int vabh_rt_events(vabh_rt *rt, vabh_rt_event *out, int max);
/* A copy of the statistics (read while the loop runs: each figure whole, an atomic). */
void vabh_rt_get_stats(vabh_rt *rt, vabh_rt_stats *out);

/* Options of the loop thread: thread_settings.h. */

#ifdef __cplusplus
}
#endif

#endif /* VABH_RT_LOOP_H */
