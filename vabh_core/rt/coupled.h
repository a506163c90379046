/* coupled.h -- the VABH in a microcontroller's arithmetic, for the hard loop.
 *
 * The coupled form relative to 1 (vabh_core.control.realization): per section
 * x' = x + ((E x) + B u), force = d u + sum C x, in float32 or q31 (32-bit
 * states and coefficients, 64-bit sums, a state rounded half up at its
 * section's scale and saturated), behind the per-sample guard in the same
 * arithmetic: the operations, in the order, of `vabh export --target`'s C
 * (vabh_core.control.targets), so the loop's force is the target's bit for bit.
 * Coefficients are data (vabh_coupled), so one build runs any design of at most
 * VABH_MAX_SECTIONS sections. No allocation, no lock, no libm.
 */
#ifndef VABH_COUPLED_H
#define VABH_COUPLED_H

#include <stdint.h>

#include "vabh_sections.h" /* VABH_MAX_SECTIONS, VABH_WINDOW_CAPACITY */

#ifdef __cplusplus
extern "C" {
#endif

enum { VABH_ARITH_FLOAT64 = 0, VABH_ARITH_FLOAT32 = 1, VABH_ARITH_Q31 = 2 };

/* One controller as a target stores it, with its guard's limits in samples. */
typedef struct vabh_coupled vabh_coupled;
struct vabh_coupled {
    int arithmetic;            /* VABH_ARITH_FLOAT32 or VABH_ARITH_Q31 */
    int n_sections;
    /* float32: e11, e12, e21, e22, b1, b2, c1, c2 per section, and d */
    float f[8][VABH_MAX_SECTIONS];
    float fd;
    /* q31: the same as 32-bit mantissas, each section's power of two, the force's */
    int32_t q[8][VABH_MAX_SECTIONS];
    int32_t shift[VABH_MAX_SECTIONS];
    int32_t qd;
    int out_shift;
    double from_si;            /* q31: samples per m/s^2 (2^31 / input full scale) */
    double to_si;              /* q31: N per sample (output full scale / 2^31) */
    /* the guard's limits as samples of the arithmetic */
    float f_force_limit, f_acceleration_limit, f_divergence_rms, square_scale;
    int32_t q_force_limit, q_acceleration_limit, q_divergence_rms;
};

typedef struct vabh_coupled_state vabh_coupled_state;
struct vabh_coupled_state {
    float fx1[VABH_MAX_SECTIONS], fx2[VABH_MAX_SECTIONS];
    int32_t qx1[VABH_MAX_SECTIONS], qx2[VABH_MAX_SECTIONS];
    long saturated;            /* q31: states or force beyond full scale (saturated) */
    long saturated_total;      /* the same since the loop began (reset never clears it) */
};

/* The guard's running figures (its limits are the controller's). */
typedef struct vabh_coupled_guard vabh_coupled_guard;
struct vabh_coupled_guard {
    long window_len;
    int enabled;
    long input_faults, saturated;
    int diverged;
    long n, pos;
    int64_t ss;                /* the window's sum of squares, as integers (exact) */
    int64_t window[VABH_WINDOW_CAPACITY];
};

#define VABH_SQUARE_BITS 30    /* float32: the acceleration limit squared is 2^30 at most */
#define VABH_Q31_SQUARE_SHIFT 12

void vabh_coupled_reset(const vabh_coupled *c, vabh_coupled_state *s);
void vabh_coupled_guard_clear(vabh_coupled_guard *g);

/* One sample in SI: acceleration (m/s^2) to the target's sample, through the guard
 * and the controller, the force sample back to N. */
double vabh_coupled_step_si(const vabh_coupled *c, vabh_coupled_guard *g,
                            vabh_coupled_state *s, double acceleration);

#ifdef __cplusplus
}
#endif

#endif /* VABH_COUPLED_H */
