/* thread_settings.h -- options of a real-time thread (realtime_tools' thread_priority):
 * each returns 0, or -1 and a reason in err (the caller warns and runs on). */
#ifndef VABH_THREAD_SETTINGS_H
#define VABH_THREAD_SETTINGS_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Lock the process's pages, present and future, in memory (mlockall). */
int vabh_rt_lock_memory(char *err, size_t err_len);
/* The calling thread under SCHED_FIFO at priority. */
int vabh_rt_fifo(int priority, char *err, size_t err_len);
/* The calling thread on CPU cpu only. */
int vabh_rt_affinity(int cpu, char *err, size_t err_len);

#ifdef __cplusplus
}
#endif

#endif /* VABH_THREAD_SETTINGS_H */
