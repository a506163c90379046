/* twin.h -- the hard loop's built-in backend: the discrete modal plant of
 * vabh_core.control.loop (ZOH, 2x2 per mode), a = C x + D f, then x <- A x + B f,
 * with an acceleration sensor's white Gaussian noise from its own seeded generator
 * (xoshiro256**, seeded by splitmix64: a fixed cost per sample, no allocation, no lock). */
#ifndef VABH_TWIN_H
#define VABH_TWIN_H

#include <stddef.h>
#include <stdint.h>

#include "vabh_io.h"

#ifdef __cplusplus
extern "C" {
#endif

/* io becomes the twin of A (n,2,2), B (n,2), C (n,2) row-major (copied) and D; 0, or -1
 * and a reason in err. */
int vabh_twin_io(vabh_io *io, int n_modes, const double *A, const double *B, const double *C,
                 double D, char *err, size_t err_len);
/* The twin's sensor: white Gaussian noise of RMS rms (0: none), seeded. */
void vabh_twin_noise(vabh_io *io, double rms, uint64_t seed);
void vabh_twin_free(vabh_io *io);

#ifdef __cplusplus
}
#endif

#endif /* VABH_TWIN_H */
