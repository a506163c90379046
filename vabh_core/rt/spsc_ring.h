/* spsc_ring.h -- a wait-free single-producer, single-consumer ring of fixed-size entries.
 *
 * One type for the loop's samples and its events: the capacity a power of two
 * (indices masked with &, never %), head and tail on cache lines of their own (the
 * producer's stores do not evict the consumer's line), storage allocated once by
 * vabh_ring_init. The producer claims a slot (NULL when full), fills it in place and
 * commits it; the consumer reads up to vabh_ring_count entries with vabh_ring_at and
 * releases them.
 */
#ifndef VABH_SPSC_RING_H
#define VABH_SPSC_RING_H

#include <stdalign.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdlib.h>

typedef struct vabh_ring vabh_ring;
struct vabh_ring {
    unsigned char *buf;
    size_t entry;        /* bytes per entry */
    long cap, mask;
    alignas(64) _Atomic long head;  /* the producer's: next entry to write */
    alignas(64) _Atomic long tail;  /* the consumer's: next entry to read */
    alignas(64) char end_;          /* tail alone on its line */
};

/* Storage for at least capacity entries (rounded up to a power of two); 0, or -1. */
static inline int vabh_ring_init(vabh_ring *r, size_t entry, long capacity)
{
    long cap = 1;
    if (capacity < 1 || entry == 0) {
        return -1;
    }
    while (cap < capacity) {
        cap <<= 1;
    }
    r->buf = calloc((size_t)cap, entry);
    if (r->buf == NULL) {
        return -1;
    }
    /* every page written once here (calloc's may be mapped only when first written): none
     * is faulted in on the producer's path */
    for (size_t k = 0; k < (size_t)cap * entry; k += 4096) {
        ((volatile unsigned char *)r->buf)[k] = 0;
    }
    r->entry = entry;
    r->cap = cap;
    r->mask = cap - 1;
    atomic_store(&r->head, 0);
    atomic_store(&r->tail, 0);
    return 0;
}

static inline void vabh_ring_free(vabh_ring *r)
{
    free(r->buf);
    r->buf = NULL;
}

/* Producer: the free entry to fill, or NULL when the ring is full. */
static inline void *vabh_ring_claim(vabh_ring *r)
{
    const long h = atomic_load_explicit(&r->head, memory_order_relaxed);
    if (h - atomic_load_explicit(&r->tail, memory_order_acquire) >= r->cap) {
        return NULL;
    }
    return r->buf + (size_t)(h & r->mask) * r->entry;
}

/* Producer: the claimed entry becomes the consumer's. */
static inline void vabh_ring_commit(vabh_ring *r)
{
    const long h = atomic_load_explicit(&r->head, memory_order_relaxed);
    atomic_store_explicit(&r->head, h + 1, memory_order_release);
}

/* Consumer: entries ready to read. */
static inline long vabh_ring_count(vabh_ring *r)
{
    return atomic_load_explicit(&r->head, memory_order_acquire)
           - atomic_load_explicit(&r->tail, memory_order_relaxed);
}

/* Consumer: the k-th ready entry (k < vabh_ring_count), oldest first. */
static inline const void *vabh_ring_at(vabh_ring *r, long k)
{
    const long t = atomic_load_explicit(&r->tail, memory_order_relaxed);
    return r->buf + (size_t)((t + k) & r->mask) * r->entry;
}

/* Consumer: the n oldest entries read, their room the producer's again. */
static inline void vabh_ring_release(vabh_ring *r, long n)
{
    const long t = atomic_load_explicit(&r->tail, memory_order_relaxed);
    atomic_store_explicit(&r->tail, t + n, memory_order_release);
}

#endif /* VABH_SPSC_RING_H */
