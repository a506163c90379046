/* vabh_io.h -- the hard loop's I/O: a user's DAQ implements these four (see the guide,
 * "A backend for your DAQ"); the plant twin (twin.h) is the built-in one. */
#ifndef VABH_IO_H
#define VABH_IO_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct vabh_io vabh_io;
struct vabh_io {
    void *ctx;
    /* Open the device; 0 on success, else a reason in err. */
    int (*open)(void *ctx, char *err, size_t err_len);
    /* The acceleration of sample n (m/s^2); 0 on success. */
    int (*read)(void *ctx, int64_t n, double *acceleration);
    /* The force on the structure held from sample n on (N); 0 on success. */
    int (*write)(void *ctx, int64_t n, double force);
    void (*close)(void *ctx);
};

/* A shared library backend exports this: fill io from args; 0 on success, else err. */
typedef int (*vabh_io_backend_fn)(vabh_io *io, const char *args, char *err, size_t err_len);
#define VABH_IO_BACKEND_SYMBOL "vabh_io_backend"

#ifdef __cplusplus
}
#endif

#endif /* VABH_IO_H */
