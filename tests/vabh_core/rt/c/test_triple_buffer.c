/* test_triple_buffer.c -- triple_buffer.h: the reader takes the newest slot published, a
 * take without a publish takes nothing, the three indices stay distinct; and under two
 * threads the reader never sees a slot half written nor an older one after a newer. */
#include <pthread.h>
#include <stdint.h>

#include "check.h"
#include "triple_buffer.h"

#define WORDS 512
#define PUBLISHES 200000

static vabh_triple tb;
static int64_t slots[3][WORDS];

static int distinct(const vabh_triple *t)
{
    const int m = atomic_load(&((vabh_triple *)t)->middle) & ~VABH_TRIPLE_FRESH;
    return t->back != t->front && t->back != m && t->front != m && m >= 0 && m < 3;
}

static void put(int64_t v)
{
    int64_t *s = slots[vabh_triple_back(&tb)];
    for (int k = 0; k < WORDS; ++k) {
        s[k] = v;
    }
    vabh_triple_publish(&tb);
}

static void one_thread(void)
{
    vabh_triple_init(&tb);
    CHECK(distinct(&tb));
    CHECK(!vabh_triple_take(&tb)); /* nothing published */
    put(1);
    put(2); /* replaces 1, not yet taken */
    CHECK(distinct(&tb));
    CHECK(vabh_triple_take(&tb));
    CHECK(slots[vabh_triple_front(&tb)][0] == 2);
    CHECK(!vabh_triple_take(&tb)); /* taken once only */
    CHECK(slots[vabh_triple_front(&tb)][0] == 2);
    put(3);
    CHECK(vabh_triple_take(&tb) && slots[vabh_triple_front(&tb)][0] == 3);
    CHECK(distinct(&tb));
}

static void *writer(void *arg)
{
    (void)arg;
    for (int64_t v = 1; v <= PUBLISHES; ++v) {
        put(v);
    }
    return NULL;
}

static void two_threads(void)
{
    pthread_t w;
    int64_t last = 0, takes = 0;
    vabh_triple_init(&tb);
    for (int k = 0; k < 3; ++k) {
        for (int j = 0; j < WORDS; ++j) {
            slots[k][j] = 0;
        }
    }
    CHECK(pthread_create(&w, NULL, writer, NULL) == 0);
    while (last < PUBLISHES) {
        if (vabh_triple_take(&tb)) {
            const int64_t *s = slots[vabh_triple_front(&tb)];
            for (int k = 1; k < WORDS; ++k) {
                CHECK(s[k] == s[0]); /* whole: never written while read */
            }
            CHECK(s[0] > last); /* newer than the last taken */
            last = s[0];
            takes += 1;
        }
    }
    CHECK(pthread_join(w, NULL) == 0);
    printf("ok: %lld takes of %d publishes, each whole and newer\n", (long long)takes,
           PUBLISHES);
}

int main(void)
{
    one_thread();
    two_threads();
    return 0;
}
