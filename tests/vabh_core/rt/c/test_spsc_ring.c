/* test_spsc_ring.c -- spsc_ring.h, the one ring of the loop's samples and events: its
 * capacity rounded up to a power of two, full and empty as counted, entries in order
 * across the wrap, of any size; and under two threads every entry arrives once, in
 * order, whole. A side that finds the ring full (or empty) yields its core: on a loaded
 * machine the other thread may be off the CPU, and a spin would only wait for it. */
#include <pthread.h>
#include <sched.h>
#include <stdint.h>

#include "check.h"
#include "spsc_ring.h"

typedef struct { int64_t n; double x, y, z; } sample; /* as the loop's samples */
typedef struct { int kind; uint32_t id; int64_t n; } event; /* as its events */

#define ENTRIES 2000000

static vabh_ring ring;

static void one_thread(void)
{
    vabh_ring r;
    CHECK(vabh_ring_init(&r, sizeof(event), 0) == -1);
    CHECK(vabh_ring_init(&r, sizeof(event), 5) == 0);
    CHECK(r.cap == 8 && r.mask == 7);
    CHECK(vabh_ring_count(&r) == 0);
    for (int round = 0; round < 5; ++round) { /* 40 entries through 8 slots: wrapped */
        for (int k = 0; k < 8; ++k) {
            event *e = vabh_ring_claim(&r);
            CHECK(e != NULL);
            *e = (event){round, (uint32_t)k, 8 * round + k};
            vabh_ring_commit(&r);
        }
        CHECK(vabh_ring_claim(&r) == NULL); /* full */
        CHECK(vabh_ring_count(&r) == 8);
        for (int k = 0; k < 8; ++k) {
            const event *e = vabh_ring_at(&r, k);
            CHECK(e->kind == round && e->id == (uint32_t)k && e->n == 8 * round + k);
        }
        vabh_ring_release(&r, 3);
        CHECK(vabh_ring_count(&r) == 5);
        CHECK(((const event *)vabh_ring_at(&r, 0))->n == 8 * round + 3);
        vabh_ring_release(&r, 5);
        CHECK(vabh_ring_count(&r) == 0);
    }
    vabh_ring_free(&r);
    CHECK(vabh_ring_init(&r, sizeof(sample), 1 << 10) == 0 && r.cap == 1 << 10);
    vabh_ring_free(&r);
}

static void *producer(void *arg)
{
    (void)arg;
    for (int64_t n = 0; n < ENTRIES; ++n) {
        sample *s;
        while ((s = vabh_ring_claim(&ring)) == NULL) {
            sched_yield();
        }
        *s = (sample){n, 0.5 * (double)n, -(double)n, (double)(n * 3)};
        vabh_ring_commit(&ring);
    }
    return NULL;
}

static void two_threads(void)
{
    pthread_t p;
    int64_t next = 0;
    CHECK(vabh_ring_init(&ring, sizeof(sample), 1000) == 0);
    CHECK(pthread_create(&p, NULL, producer, NULL) == 0);
    while (next < ENTRIES) {
        const long ready = vabh_ring_count(&ring);
        CHECK(ready >= 0 && ready <= ring.cap);
        if (ready == 0) {
            sched_yield();
        }
        for (long k = 0; k < ready; ++k) {
            const sample *s = vabh_ring_at(&ring, k);
            CHECK(s->n == next && s->x == 0.5 * (double)next && s->y == -(double)next
                  && s->z == (double)(next * 3));
            next += 1;
        }
        vabh_ring_release(&ring, ready);
    }
    CHECK(pthread_join(p, NULL) == 0);
    CHECK(vabh_ring_count(&ring) == 0);
    vabh_ring_free(&ring);
    printf("ok: %d entries through %d slots, once each, in order\n", ENTRIES, 1024);
}

int main(void)
{
    one_thread();
    two_threads();
    return 0;
}
