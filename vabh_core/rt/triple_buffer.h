/* triple_buffer.h -- a wait-free triple buffer: one writer, one reader, three slots.
 *
 * realtime_tools' RealtimeBuffer without its lock: the writer fills the slot
 * vabh_triple_back() names and publishes it; the reader takes the newest published
 * slot (vabh_triple_take) and reads vabh_triple_front(). Neither ever waits: a
 * publish and a take are one atomic exchange each, and the three indices are always
 * distinct, so the writer never writes the slot the reader reads. The slots
 * themselves are the caller's (an array of three of anything).
 */
#ifndef VABH_TRIPLE_BUFFER_H
#define VABH_TRIPLE_BUFFER_H

#include <stdatomic.h>

#define VABH_TRIPLE_FRESH 4 /* bit of middle: the slot there has not been taken */

typedef struct vabh_triple vabh_triple;
struct vabh_triple {
    _Atomic int middle;  /* the slot between them, and VABH_TRIPLE_FRESH */
    int back;            /* the writer's */
    int front;           /* the reader's */
};

static inline void vabh_triple_init(vabh_triple *t)
{
    t->back = 0;
    t->front = 1;
    atomic_store(&t->middle, 2);
}

/* Writer: the slot to fill before vabh_triple_publish. */
static inline int vabh_triple_back(const vabh_triple *t) { return t->back; }

/* Writer: hand the filled back slot over; a slot not yet taken is replaced. */
static inline void vabh_triple_publish(vabh_triple *t)
{
    const int old = atomic_exchange_explicit(&t->middle, t->back | VABH_TRIPLE_FRESH,
                                             memory_order_acq_rel);
    t->back = old & ~VABH_TRIPLE_FRESH;
}

/* Reader: 1 and the newest published slot in front, or 0 (front unchanged) if none. */
static inline int vabh_triple_take(vabh_triple *t)
{
    int m = atomic_load_explicit(&t->middle, memory_order_acquire);
    if (!(m & VABH_TRIPLE_FRESH)) {
        return 0;
    }
    m = atomic_exchange_explicit(&t->middle, t->front, memory_order_acq_rel);
    t->front = m & ~VABH_TRIPLE_FRESH;
    return 1;
}

/* Reader: the slot it reads. */
static inline int vabh_triple_front(const vabh_triple *t) { return t->front; }

#endif /* VABH_TRIPLE_BUFFER_H */
