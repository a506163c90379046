/* vabh_sections.h -- the VABH as parallel second-order sections behind the per-sample guard.
 *
 * Hand-written, generic: the coefficients are data (vabh_coeffs), so one build runs any
 * design of at most VABH_MAX_SECTIONS sections, with a divergence window of at most
 * VABH_WINDOW_CAPACITY samples (both set by the build: -DVABH_MAX_SECTIONS=N ...). The hard
 * loop compiles it; `vabh export --format c` writes the part between the markers into the
 * exported vabh_controller.h, after the design's macros (vabh_core.control.export), so
 * this file is the one text of both. The guard is vabh_core.control.guard's, per sample.
 */
#ifndef VABH_SECTIONS_H
#define VABH_SECTIONS_H

#if !defined(VABH_MAX_SECTIONS) || !defined(VABH_WINDOW_CAPACITY)
#error "VABH_MAX_SECTIONS and VABH_WINDOW_CAPACITY: the build sets the capacities"
#endif

#ifdef __cplusplus
extern "C" {
#endif

typedef double vabh_real;

/* vabh export: begin */
/* A controller: d + sum of n_sections (b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) */
typedef struct vabh_coeffs vabh_coeffs;
struct vabh_coeffs {
    int n_sections;
    vabh_real d;
    vabh_real b1[VABH_MAX_SECTIONS];
    vabh_real b2[VABH_MAX_SECTIONS];
    vabh_real a1[VABH_MAX_SECTIONS];
    vabh_real a2[VABH_MAX_SECTIONS];
};

typedef struct vabh_state vabh_state;
struct vabh_state {
    vabh_real s1[VABH_MAX_SECTIONS];
    vabh_real s2[VABH_MAX_SECTIONS];
};

/* Zero the filter state (call once before the first step). */
void vabh_reset(vabh_state *s);

/* One sample of the controller c: acceleration (m/s^2) in, control force (N) out. */
double vabh_step_with(const vabh_coeffs *c, vabh_state *s, double acceleration);

/* The safety rules (vabh_core.control.guard), per sample. */
typedef struct vabh_guard vabh_guard;
struct vabh_guard {
    double force_limit_n;            /* |force| is clipped here */
    double acceleration_limit_m_s2;  /* beyond (or non-finite): zero force, filter restarted */
    double divergence_rms_m_s2;      /* RMS over the window beyond this: disabled */
    long window_len;                 /* samples of the window (<= VABH_WINDOW_CAPACITY) */
    int enabled;                     /* 0: zero force */
    long input_faults;               /* samples refused as input faults */
    long saturated;                  /* samples clipped */
    int diverged;                    /* set when the divergence rule disabled the VABH */
    long n;                          /* samples in the window so far */
    long pos;                        /* next slot of the window */
    double ss;                       /* sum of squares over the window */
    double window[VABH_WINDOW_CAPACITY];
};

/* Empty the divergence window (a new configuration starts with none), in constant time. */
void vabh_guard_clear(vabh_guard *g);

/* One sample through the guard and the controller c: control force (N), never NaN. */
double vabh_step_guarded_with(const vabh_coeffs *c, vabh_guard *g, vabh_state *s,
                              double acceleration);
/* vabh export: end */

#ifdef __cplusplus
}
#endif

#endif /* VABH_SECTIONS_H */
