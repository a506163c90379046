/* thread_settings.c -- see thread_settings.h. POSIX, with Linux's CPU affinity. */
#define _GNU_SOURCE
#include "thread_settings.h"

#include <errno.h>
#include <pthread.h>
#include <sched.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>

int vabh_rt_lock_memory(char *err, size_t err_len)
{
    if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
        snprintf(err, err_len, "mlockall: %s", strerror(errno));
        return -1;
    }
    return 0;
}

int vabh_rt_fifo(int priority, char *err, size_t err_len)
{
    struct sched_param p;
    int e;
    memset(&p, 0, sizeof p);
    p.sched_priority = priority;
    e = pthread_setschedparam(pthread_self(), SCHED_FIFO, &p);
    if (e != 0) {
        snprintf(err, err_len, "SCHED_FIFO %d: %s", priority, strerror(e));
        return -1;
    }
    return 0;
}

int vabh_rt_affinity(int cpu, char *err, size_t err_len)
{
    cpu_set_t set;
    int e;
    if (cpu < 0 || cpu >= CPU_SETSIZE) {
        snprintf(err, err_len, "CPU affinity %d: no such CPU", cpu);
        return -1;
    }
    CPU_ZERO(&set);
    CPU_SET(cpu, &set);
    e = pthread_setaffinity_np(pthread_self(), sizeof set, &set);
    if (e != 0) {
        snprintf(err, err_len, "CPU affinity %d: %s", cpu, strerror(e));
        return -1;
    }
    return 0;
}
