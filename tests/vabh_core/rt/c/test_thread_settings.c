/* test_thread_settings.c -- thread_settings.h: each option is had (0) or refused with its
 * reason (-1 and a message naming it); a CPU affinity that is had holds. */
#define _GNU_SOURCE
#include <sched.h>
#include <string.h>

#include "check.h"
#include "thread_settings.h"

int main(void)
{
    char err[256];
    cpu_set_t now;
    int cpu = -1, rc;
    CHECK(sched_getaffinity(0, sizeof now, &now) == 0);
    for (int k = 0; k < CPU_SETSIZE && cpu < 0; ++k) {
        if (CPU_ISSET(k, &now)) {
            cpu = k;
        }
    }
    err[0] = '\0';
    CHECK(vabh_rt_affinity(cpu, err, sizeof err) == 0 && err[0] == '\0');
    CHECK(sched_getaffinity(0, sizeof now, &now) == 0);
    CHECK(CPU_COUNT(&now) == 1 && CPU_ISSET(cpu, &now) && sched_getcpu() == cpu);
    CHECK(vabh_rt_affinity(-1, err, sizeof err) == -1);
    CHECK(strcmp(err, "CPU affinity -1: no such CPU") == 0);
    CHECK(vabh_rt_affinity(CPU_SETSIZE, err, sizeof err) == -1 && strstr(err, "no such CPU"));
    err[0] = '\0';
    rc = vabh_rt_fifo(10, err, sizeof err);
    CHECK(rc == 0 ? err[0] == '\0' : strncmp(err, "SCHED_FIFO 10: ", 15) == 0);
    printf("ok: affinity %d held; SCHED_FIFO %s\n", cpu, rc == 0 ? "had" : err);
    err[0] = '\0';
    rc = vabh_rt_fifo(1000, err, sizeof err); /* beyond any priority */
    CHECK(rc == -1 && strncmp(err, "SCHED_FIFO 1000: ", 17) == 0);
    err[0] = '\0';
    rc = vabh_rt_lock_memory(err, sizeof err);
    CHECK(rc == 0 ? err[0] == '\0' : strncmp(err, "mlockall: ", 10) == 0);
    return 0;
}
